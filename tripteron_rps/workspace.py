"""The workspace of each mechanism: the one accept/reject decision shared by every model.

A sample is refused when it is out of reach or singular, by the analytical kinematics'
definitions (docs/singularity.md): `tripteron.kinematics.check_workspace` (each limb's reach
and its elbow measure, `tripteron.kinematics.singularity_measure`) and
`rps.kinematics.check_workspace` (leg lengths, assembly, the platform's closure-Jacobian
measure, `rps.kinematics.singularity_measure`), both against the parameter file's
``singular_tol``. The analytical models take the decision inside their kinematics; the engines
call `check` on the trajectory before solving their own kinematics from the loop constraints,
so all models refuse the same samples with the same message.
"""

from __future__ import annotations

from .rps import kinematics as rps_kinematics
from .tripteron import kinematics as tripteron_kinematics


def check(params, traj):
    """Raise `WorkspaceError` at the trajectory's first unreachable or singular sample.

    Args:
        params: TripteronParams or RpsParams.
        traj: Trajectory of the same mechanism (t, q, qd, qdd).
    """
    if params.mechanism == "tripteron":
        tripteron_kinematics.check_workspace(params, traj.q, traj.t)
    else:
        rps_kinematics.check_workspace(params, traj.t, traj.q, traj.qd, traj.qdd)


def singularity_measure(params, traj):
    """The singularity measure of every sample: Tripteron (N, 3) per limb, 3-RPS (N,) [-]."""
    if params.mechanism == "tripteron":
        return tripteron_kinematics.singularity_measure(params, traj.q)
    return rps_kinematics.singularity_measure(params, traj.t, traj.q, traj.qd, traj.qdd)
