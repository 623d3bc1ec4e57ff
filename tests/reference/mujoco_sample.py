"""One sample of the MuJoCo engine with MuJoCo's full stages: the reference of its passes.

`Engine.run` solves every sample in the batched passes of `engines.mujoco_engine.passes`, which
call only the MuJoCo stages each step reads. These functions do the same per sample with the
full `mj_fwdPosition` / `mj_fwdVelocity`, for the tests to compare with.
"""

from __future__ import annotations

import mujoco

from tripteron_rps.engines import actuation


def rates(e, jac, qd_act, qdd_act):
    """Tree rates and M qdd + h of engine `e` at the closed configuration in `e.d`.

    Returns:
        (qd (nv,), qdd (nv,), M qdd + h (nv,) [N, N m]).
    """
    m, d = e.m, e.d
    qd = actuation.complete_rates(jac, e.act, e.passive, qd_act)
    d.qvel[:] = qd
    mujoco.mj_fwdVelocity(m, d)
    qdd = actuation.complete_rates(jac, e.act, e.passive, qdd_act, bias=e._drift(qd))
    mass = e._mass
    mujoco.mj_fullM(m, d, mass)
    return qd, qdd, mass @ qdd + d.qfrc_bias


def load_state(e, q, qd, qdd):
    """Put a sample's qpos, qvel, qacc into `e.d` with positions and velocities computed."""
    m, d = e.m, e.d
    d.qpos[:] = q
    mujoco.mj_fwdPosition(m, d)
    d.qvel[:] = qd
    mujoco.mj_fwdVelocity(m, d)
    d.qacc[:] = qdd


def raw_wrenches(e, lam):
    """`mj_rnePostConstraint` with efc_force = lam on the state in `e.d`.

    Returns:
        (cfrc_int of the tree-wrench bodies (n_tree, 6) [moment; force], their c-frame
        origins subtree_com[body_rootid] (n_tree, 3) [m]).
    """
    d = e.d
    d.efc_force[:] = 0.0
    d.efc_force[:e.n_rows] = lam
    mujoco.mj_rnePostConstraint(e.m, d)
    return d.cfrc_int[e.tree_body], d.subtree_com[e.tree_root]
