"""Paper 2: the 3-RPS, Rahmani Hanzaki and Yoosefi (DeNOC matrices, cut spherical joints).

* `closure`: the loop-closure equations of the platform and their Newton solve;
* `kinematics`: forward kinematics along a trajectory of leg lengths (continuation from the
  level home pose), the workspace and singularity measure;
* `denoc`: the DeNOC blocks (twist propagation, Newton-Euler) in the fast component-first form;
* `dynamics`: inverse dynamics (eqs. 17-34, then eq. 8), the output table of docs/columns.md
  (`solve`) and the energy rate the harness checks.
"""

from .dynamics import E0_MIN, energy_rate, solve

__all__ = ["E0_MIN", "energy_rate", "solve"]
