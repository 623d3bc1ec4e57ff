"""Paper 1: the Tripteron (3-PRRR), Arian, Danaei and Tale-Masouleh (2018).

* `kinematics`: inverse kinematics of position, velocity and acceleration (eqs. 5-47), the
  workspace and elbow-singularity measure;
* `dynamics`: Newton-Euler inverse dynamics of the modified mechanism (eqs. 48-70), the output
  table of docs/columns.md (`solve`) and the energy rate the harness checks.
"""

from .dynamics import energy_rate, joint_wrenches, solve

__all__ = ["energy_rate", "joint_wrenches", "solve"]
