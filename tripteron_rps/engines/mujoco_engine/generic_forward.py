"""MuJoCo forward dynamics of a section-9 mechanism: accelerations under given forces.

The model is `mujoco_build.forward_model`: the tree with MuJoCo's own equalities for the
closures (connect, weld, two connects for a revolute) and the locks (joint equalities), so
these checks use none of the shared core's closure rows. Two methods at a state (q, qd):

* ``"mujoco"``: `mj_forward` with ``qfrc_applied`` = S tau. MuJoCo's constraints are soft:
  with impedance d = `mujoco_build.SOLIMP` [0] the constraint-space acceleration keeps a
  fraction (1 - d) / d ~ 1e-4 of its unconstrained value, and MuJoCo leaves out the
  velocity-product term Jdot qd of the closures (exact only at rest, qd = 0).
* ``"kkt"``: the hard-constraint system of the same model at rest (qd = 0, where Jdot qd
  vanishes): [M J^T; J 0] [qdd; -f] = [S tau - h; 0] with M (`mj_fullM`), h = qfrc_bias
  and J = MuJoCo's equality Jacobian ``efc_J``, by minimum-norm least squares (redundant
  welds are legal): exact to round-off.
"""

from __future__ import annotations

import mujoco
import numpy as np

from tripteron_rps.engines.mujoco_engine import generic_build as mujoco_build


def forward_accelerations(engine, q, qd, act, method="mujoco"):
    """Tree accelerations of MuJoCo's forward dynamics at one state.

    Args:
        engine: A `mujoco_engine.generic.Engine` (its gravity and coordinates).
        q, qd: qpos (nq,) [rad or m], qvel (nv,) of a closed state (MuJoCo order).
        act: Actuator forces (n_act,) [N or N m], ``name_mot`` order.
        method: ``"mujoco"`` or ``"kkt"`` (module docstring; ``"kkt"`` needs qd = 0).

    Returns:
        qacc, shape (nv,) [rad/s^2 or m/s^2].
    """
    m = _forward_model(engine)
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qd
    d.qfrc_applied[:] = engine.selection @ np.asarray(act, dtype=float)
    mujoco.mj_forward(m, d)
    if method == "mujoco":
        return d.qacc.copy()
    if method != "kkt":
        raise ValueError(f"unknown forward-dynamics method {method!r} (mujoco or kkt)")
    if np.any(qd):
        raise ValueError("the kkt method is exact at rest only (qd = 0)")
    nv, nc = m.nv, d.nefc
    mass = np.zeros((nv, nv))
    mujoco.mj_fullM(m, d, mass)
    jac = d.efc_J.reshape(nc, nv)
    kkt = np.zeros((nv + nc, nv + nc))
    kkt[:nv, :nv], kkt[:nv, nv:], kkt[nv:, :nv] = mass, jac.T, jac
    rhs = np.concatenate([d.qfrc_applied - d.qfrc_bias, np.zeros(nc)])
    return np.linalg.lstsq(kkt, rhs, rcond=None)[0][:nv]


def _forward_model(engine):
    """The engine's forward model (built once per engine, dense constraint Jacobian)."""
    if getattr(engine, "_forward", None) is None:
        engine._forward = mujoco_build.forward_model(engine.mm)
    return engine._forward
