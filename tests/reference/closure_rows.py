"""Closure rows frame by frame: the reference form of `engines.closed_loop.ClosureSet`.

One `FrameKinematics` per closure frame (world pose, frame Jacobian, velocity-product
acceleration), and the closure residuals, Jacobian and drift as plain per-closure loops, in
the row order of `ClosureSet` (see `tripteron_rps.engines.closed_loop` for the rows of each
closure kind).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tripteron_rps.engines.closed_loop import _PAIRS


@dataclass
class FrameKinematics:
    """Kinematics of one closure frame in world axes, from the engine.

    Attributes:
        pos: World position of the frame origin [m], shape (3,).
        rot: Frame axes in world (columns), shape (3, 3).
        jac: [d(pos)/dt; angular velocity] = jac @ qd, shape (6, nv) (Pinocchio
            ``LOCAL_WORLD_ALIGNED`` frame Jacobian; MuJoCo ``mj_jac`` jacp over jacr).
        drift: jac' @ qd = [classical acceleration of the origin; angular acceleration] at
            qdd = 0, shape (6,) [m/s^2, rad/s^2] (Pinocchio `getFrameClassicalAcceleration`
            after forward kinematics with zero qdd; MuJoCo ``mj_jacDot`` @ qvel).
    """

    pos: np.ndarray
    rot: np.ndarray
    jac: np.ndarray | None = None
    drift: np.ndarray | None = None



def _cross(a, b):
    """Cross product of two 3-vectors (np.cross costs ~20 us per call on small arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])



def _angular(closure, fa, fb):
    """World vectors (u_A, w_B) of each angular row."""
    return [(fa.rot[:, i], fb.rot[:, j]) for i, j in _PAIRS[closure.kind]]



def residual(closures, frames_a, frames_b):
    """Constraint residuals c(q): [p_B - p_A [m], u_A . w_B [-] ...] per closure, shape (m,)."""
    out = []
    for cl, fa, fb in zip(closures, frames_a, frames_b, strict=True):
        out.extend(fb.pos - fa.pos)
        out.extend(u @ w for u, w in _angular(cl, fa, fb))
    return np.asarray(out)



def jacobian(closures, frames_a, frames_b):
    """Constraint Jacobian J_c = dc/dq (in velocity coordinates), shape (m, nv)."""
    rows = []
    for cl, fa, fb in zip(closures, frames_a, frames_b, strict=True):
        rows.append(fb.jac[:3] - fa.jac[:3])
        for u, w in _angular(cl, fa, fb):
            rows.append((_cross(w, u) @ (fb.jac[3:] - fa.jac[3:]))[None])
    return np.concatenate(rows, axis=0)



def drift(closures, frames_a, frames_b, qd):
    """Velocity-product term J_c' qd of the closures, shape (m,): J_c qdd + drift = 0.

    Point rows: a_B - a_A (classical accelerations at qdd = 0). Angular rows g = u_A . w_B:
    g'' = m . (alpha_B - alpha_A) + m' . (omega_B - omega_A), m = w_B x u_A,
    m' = (omega_B x w_B) x u_A + w_B x (omega_A x u_A).

    Args:
        closures, frames_a, frames_b: As for `residual`, with `jac` and `drift` set.
        qd: Tree velocity, shape (nv,).
    """
    out = []
    for cl, fa, fb in zip(closures, frames_a, frames_b, strict=True):
        out.extend(fb.drift[:3] - fa.drift[:3])
        if not _PAIRS[cl.kind]:
            continue
        om_a, om_b = fa.jac[3:] @ qd, fb.jac[3:] @ qd
        for u, w in _angular(cl, fa, fb):
            m = _cross(w, u)
            m_dot = _cross(_cross(om_b, w), u) + _cross(w, _cross(om_a, u))
            out.append(m @ (fb.drift[3:] - fa.drift[3:]) + m_dot @ (om_b - om_a))
    return np.asarray(out)
