"""Pinocchio engine kinematics (the speed paths): the coarse-to-fine pass and its pieces.

What is checked, and the tolerances:

* The coarse-to-fine pass gives the sequential pass's closed configurations and tables: both
  converge every sample to `NEWTON_TOL` (1e-14) on the same branch, so q differs by ~1e-14
  (`Q_ROUNDOFF` 1e-12 rad or m) and the table by round-off (`ROUNDOFF` 1e-10 N, N m, as the
  engine tests).
* Its errors are the sequential pass's: a smooth input that leaves the workspace between two
  coarse samples names the same first bad sample and limb.
* ``data.J`` masked and shifted equals `getFrameJacobian` (LOCAL_WORLD_ALIGNED) bit for bit, and
  the batched closure rows equal the per-sample ones (`EXACT` 1e-15 on rows of order 1).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import tripteron_rps as tr
from tripteron_rps.engines.pinocchio_engine import build as pinocchio_state
from tripteron_rps.engines.pinocchio_engine import inverse as engine
from tripteron_rps.engines.pinocchio_engine import kinematics

Q_ROUNDOFF = 1e-12  # [m, rad]
ROUNDOFF = 1e-10  # [N, N m]
EXACT = 1e-15  # [m, -]


def _eq71(t, y_drift=0.0):
    """eq. (71) motion, Y drifting by y_drift [m/s] (to leave the workspace smoothly)."""
    s4, c4, s2, c2 = np.sin(4 * t), np.cos(4 * t), np.sin(2 * t), np.cos(2 * t)
    q = np.stack([0.7 + 0.1 * s4, 0.4 + 0.1 * s2 + y_drift * t, 0.2 + 0.1 * s2], axis=1)
    qd = np.stack([0.4 * c4, 0.2 * c2 + y_drift, 0.2 * c2], axis=1)
    qdd = np.stack([-1.6 * s4, -0.4 * s2, -0.4 * s2], axis=1)
    return tr.Trajectory.from_arrays("tripteron", t, q, qd, qdd)


def _rps_smooth(t):
    arg = 2 * np.pi * t[:, None] + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    w = 2 * np.pi
    return tr.Trajectory.from_arrays("rps", t, 0.3 + 0.03 * np.sin(arg),
                                     0.03 * w * np.cos(arg), -0.03 * w**2 * np.sin(arg))


def _sequential(monkeypatch, params, traj, variant):
    with monkeypatch.context() as m:
        m.setattr(kinematics, "STRIDES", ())
        return engine.solve_detailed(params, traj, variant)


def _stride(params, traj):
    inputs = engine._tripteron_inputs if traj.mechanism == "tripteron" else engine._rps_inputs
    return kinematics._stride(traj.t, inputs(params, traj)[0])


@pytest.mark.parametrize(("mechanism", "variant"), [("tripteron", "modified"),
                                                    ("tripteron", "original"),
                                                    ("rps", "modified")])
def test_coarse_to_fine_equals_the_sequential_pass(monkeypatch, mechanism, variant):
    """Same closed configurations, residuals within NEWTON_TOL, same table to round-off."""
    t = np.linspace(0.0, 1.5, 601)
    traj = _eq71(t) if mechanism == "tripteron" else _rps_smooth(t)
    params = tr.load_params(mechanism)
    assert _stride(params, traj) > 1, "the trajectory must exercise the coarse-to-fine pass"
    fast, slow = engine.solve_detailed(params, traj, variant), _sequential(
        monkeypatch, params, traj, variant)
    assert fast.closure_residual.max() <= kinematics.NEWTON_TOL, mechanism
    np.testing.assert_allclose(fast.q, slow.q, atol=Q_ROUNDOFF, err_msg=mechanism)
    np.testing.assert_allclose(fast.table, slow.table, atol=ROUNDOFF, err_msg=mechanism)


def test_errors_between_coarse_samples_are_those_of_the_sequential_pass(monkeypatch):
    """Y drifts smoothly out of the x limb's reach: the coarse pass fails at a coarse sample,
    the trajectory is redone sequentially and the error names the first unreachable sample."""
    params = tr.load_params("tripteron")
    traj = _eq71(np.linspace(0.0, 1.0, 401), y_drift=0.6)  # [m/s]
    assert _stride(params, traj) > 1
    with pytest.raises(tr.WorkspaceError) as fast:
        engine.solve(params, traj)
    with pytest.raises(tr.WorkspaceError) as slow:
        _sequential(monkeypatch, params, traj, "modified")
    assert fast.value.t == slow.value.t and fast.value.limb == slow.value.limb == "x"
    assert fast.value.t not in traj.t[::kinematics._stride(traj.t, engine._tripteron_inputs(
        params, traj)[0])], "the first bad sample should lie between coarse samples"


@pytest.mark.parametrize(("mechanism", "variant"), [("tripteron", "original"),
                                                    ("rps", "modified")])
def test_world_jacobian_frames_and_batched_rows(mechanism, variant):
    """Engine.frame_jacobians (data.J) == getFrameJacobian; batch_rows == stacked_rows, at
    seeded random (unassembled) configurations."""
    eng = pinocchio_state.engine(tr.load_params(mechanism), variant)
    model = eng.model
    rng = np.random.default_rng(11)
    qs = [pin.normalize(model, rng.uniform(-1.0, 1.0, model.nq)) for _ in range(5)]
    rows, rot, trans, world = [], [], [], []
    for q in qs:
        rows.append(eng.evaluate(q))  # getFrameJacobian path (also fills data.J, oMi)
        rot.append(np.array(eng.rot_views))
        trans.append(np.array(eng.trans_views))
        world.append(eng.world_jac.copy())
    f_rot, f_pos = eng.frame_poses(np.array(rot), np.array(trans))
    jac = eng.frame_jacobians(np.array(world), f_pos)
    res, jc = eng.closure_set.batch_rows(f_pos, f_rot, jac)
    for i, q in enumerate(qs):
        eng.evaluate(q)
        np.testing.assert_allclose(jac[i], eng.jac, atol=EXACT, rtol=0)
        np.testing.assert_allclose(f_pos[i], eng.pos, atol=EXACT, rtol=0)
        np.testing.assert_allclose(res[i], rows[i][0], atol=EXACT, rtol=0)
        np.testing.assert_allclose(jc[i], rows[i][1], atol=EXACT, rtol=0)
    np.testing.assert_allclose(eng.closure_set.batch_residual(f_pos, f_rot), res, atol=EXACT)
