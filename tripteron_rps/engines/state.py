"""Column names of an engine's tree state (`solve --state`): q, qd, qdd of every tree joint.

One coordinate: ``q_<joint>``, ``qd_<joint>``, ``qdd_<joint>`` (rad or m, per s, per s^2).
A joint of several coordinates gets a suffix per coordinate, in the engine's own order and
convention:

* free joint: position ``x, y, z`` [m] then the unit quaternion (MuJoCo ``qw, qx, qy, qz``,
  Pinocchio ``qx, qy, qz, qw``); velocity ``vx, vy, vz`` [m/s] and ``wx, wy, wz`` [rad/s]
  (MuJoCo: linear in world axes, angular in body axes; Pinocchio: both in body axes);
* ball (spherical) joint: the quaternion as above, angular velocity ``wx, wy, wz`` (body axes);
* any other multi-coordinate joint: ``_0, _1, ...``.
"""

from __future__ import annotations

import numpy as np

_MJ_FREE_Q = ("x", "y", "z", "qw", "qx", "qy", "qz")
_PIN_FREE_Q = ("x", "y", "z", "qx", "qy", "qz", "qw")
_FREE_V = ("vx", "vy", "vz", "wx", "wy", "wz")
_BALL_V = ("wx", "wy", "wz")


def _names(joint, suffixes):
    return [f"{joint}_{s}" for s in suffixes] if len(suffixes) > 1 else [joint]


def mujoco_names(m):
    """(qpos names (nq,), qvel names (nv,)) of a compiled `mujoco.MjModel`, in qpos order."""
    q, v = [""] * m.nq, [""] * m.nv
    for j in range(m.njnt):
        name, kind = m.joint(j).name, int(m.jnt_type[j])
        if kind == 0:  # mjJNT_FREE
            qs, vs = _MJ_FREE_Q, _FREE_V
        elif kind == 1:  # mjJNT_BALL
            qs, vs = _MJ_FREE_Q[3:], _BALL_V
        else:  # slide, hinge
            qs, vs = ("",), ("",)
        qa, va, nq, nv = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), len(qs), len(vs)
        q[qa:qa + nq] = _names(name, qs)
        v[va:va + nv] = _names(name, vs)
    return q, v


def pinocchio_names(model):
    """(q names (nq,), v names (nv,)) of a `pinocchio.Model`, in configuration order."""
    q, v = [""] * model.nq, [""] * model.nv
    for j in range(1, model.njoints):
        joint, name = model.joints[j], model.names[j]
        kind = joint.shortname()
        if kind == "JointModelFreeFlyer":
            qs, vs = _PIN_FREE_Q, _FREE_V
        elif kind == "JointModelSpherical":
            qs, vs = _PIN_FREE_Q[3:], _BALL_V
        else:
            qs, vs = tuple(map(str, range(joint.nq))), tuple(map(str, range(joint.nv)))
        q[joint.idx_q:joint.idx_q + joint.nq] = _names(name, qs)
        v[joint.idx_v:joint.idx_v + joint.nv] = _names(name, vs)
    return q, v


def state_table(q_names, v_names, q, qd, qdd):
    """Column names and array (N, nq + 2 nv) of the state: every q_, then qd_, then qdd_."""
    names = ([f"q_{n}" for n in q_names] + [f"qd_{n}" for n in v_names]
             + [f"qdd_{n}" for n in v_names])
    return names, np.concatenate([q, qd, qdd], axis=1)
