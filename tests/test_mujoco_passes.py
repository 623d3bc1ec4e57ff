"""The MuJoCo engine's fast per-sample passes (`mujoco_engine.passes`) and `mj_step` simulation.

The passes are a speed rewrite of the per-sample engine calls (`Engine.close`, and
`reference.mujoco_sample`'s `rates`, `load_state`, `raw_wrenches`, which use the full
`mj_fwdPosition` / `mj_fwdVelocity`): what is checked is that they compute the same numbers.

* Newton: `passes.Newton` takes the same iterates as `closed_loop.newton_passive` on
  `Engine.evaluate` (same start, tolerance): the same q to round-off (`Q_ROUNDOFF`, 1e-14 rad
  or m; two LAPACK builds may round the step differently) and the same iteration count.
* Batched rates and tree inverse dynamics equal the per-sample reference `rates` (1e-12 in m/s,
  m/s^2 and N, N m: round-off of O(10) quantities), and `wrench_pass`'s `cfrc_int` equals
  `raw_wrenches` after the full `load_state` (`FORCE_ROUNDOFF`, 1e-10 N, N m).
* `simulate(method="mujoco")` by `mj_step` with the control callback is the RK4 of
  `_rk4_step` with the same stage forces and equality time constant: on the Tripteron (hinges
  and slides only) the two codes differ by round-off in how they sum the stage slopes; on the
  3-RPS (a free joint) also by `_rk4_step`'s second-order treatment of the rotation, ~1e-14 m
  per 5 ms here; bound 1e-12 m over 20 steps. The callback is removed afterwards.
* Why `mj_step`'s RK4 and not `_rk4_step` for the free joint: on a torque-free asymmetric
  body, MuJoCo's RK4 converges at fourth order (error ratio 16 per halving of the step), while
  `_rk4_step`, which takes every stage from the step's start configuration with the stage's
  body-frame angular velocity (no dexp correction), converges at second order (ratio 4).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from reference import mujoco_sample as ms

from tripteron_rps.columns import COLUMNS
from tripteron_rps.engines import actuation
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.mujoco_engine import build as mjcf
from tripteron_rps.engines.mujoco_engine import forward as mf
from tripteron_rps.engines.mujoco_engine import inverse as mj
from tripteron_rps.engines.mujoco_engine import passes
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import Trajectory

Q_ROUNDOFF = 1e-14  # [rad, m]: Newton iterates, LAPACK round-off of one step
RATE_ROUNDOFF = 1e-12  # [m/s, m/s^2, N, N m]: rates and M qdd + h of O(10) magnitude
FORCE_ROUNDOFF = 1e-10  # [N, N m]: as tests/test_engine_mujoco.py
SIM_ROUNDOFF = 1e-12  # [m]: two RK4 implementations over 20 steps
VARIANTS = [("tripteron", "modified"), ("tripteron", "original"), ("rps", "modified")]


def _trajectory(mech, t):
    """Paper eq. (71) (Tripteron) or validate/trajectories/rps_smooth.toml, exact rates."""
    if mech == "tripteron":
        w = np.array([4.0, 2.0, 2.0])  # [rad/s]
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        return Trajectory.from_arrays(mech, t, np.array([0.7, 0.4, 0.2]) + 0.1 * s,
                                      0.1 * w * c, -0.1 * w**2 * s)
    arg = 2 * np.pi * t[:, None] + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    w = 2 * np.pi
    return Trajectory.from_arrays(mech, t, 0.3 + 0.03 * np.sin(arg), 0.03 * w * np.cos(arg),
                                  -0.03 * w**2 * np.sin(arg))


def test_lagrange_weights_extrapolate_cubics_exactly():
    """Row i extrapolates any cubic through samples i-4..i-1 to t_i (uneven steps)."""
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.5e-3, 2e-3, 40))
    w = passes.lagrange_weights(t)
    np.testing.assert_allclose(w[4:].sum(axis=1), 1.0, atol=1e-12)
    assert not w[:4].any()
    coef = rng.normal(size=4)
    f = np.polyval(coef, t - t[0])
    pred = np.einsum("nj,nj->n", w[4:], np.stack([f[j:j + 36] for j in range(4)], axis=1))
    np.testing.assert_allclose(pred, f[4:], atol=1e-12)


@pytest.mark.parametrize("mech,variant", VARIANTS)
def test_newton_takes_the_newton_passive_iterates(mech, variant):
    """From a perturbed closed pose, both Newton codes reach the same q in as many steps."""
    e = mj.engine(load_params(mech), variant)
    q0 = e.built.home_qpos.copy()
    dv = np.zeros(e.m.nv)
    dv[e.passive] = 1e-3 * np.random.default_rng(1).normal(size=e.passive.size)
    mujoco.mj_integratePos(e.m, q0, dv, 1.0)
    ref = cl.newton_passive(e.evaluate, q0, e.passive, integrate=e.integrate,
                            tol=mj.TOL_CLOSE_FALLBACK, max_iter=30)
    q, err, it = e.newton.solve(q0.copy(), mj.TOL_CLOSE_FALLBACK)
    assert it == ref.iterations and it >= 2, (mech, variant, it, ref.iterations)
    np.testing.assert_allclose(q, ref.q, rtol=0, atol=Q_ROUNDOFF)
    assert err <= mj.TOL_CLOSE_FALLBACK


@pytest.mark.parametrize("mech,variant", VARIANTS)
def test_passes_equal_the_per_sample_engine_calls(mech, variant):
    """kinematics and wrench_pass vs the reference rates / load_state / raw_wrenches per sample."""
    p = load_params(mech)
    e = mj.engine(p, variant)
    traj = _trajectory(mech, np.linspace(0.0, 0.3, 31))
    kin = e.kinematics(traj)
    assert kin["residual"].max() <= mj.TOL_CLOSE_FALLBACK
    tau, lam, report = actuation.solve_actuation(e.selection, kin["jac"], kin["tau_tree"])
    null = report.nullspace[:, e.act.size:]
    cfrc, com, _sites, _pos, _quat = passes.wrench_pass(e, kin["q"], kin["qd"], kin["qdd"],
                                                          lam, null)
    _a, ad, add = e.inputs(traj)
    for i in (0, 3, 4, 17, 30):
        res, jac = e.evaluate(kin["q"][i])
        np.testing.assert_array_equal(jac, kin["jac"][i])
        for batched, single in zip((kin["qd"][i], kin["qdd"][i], kin["tau_tree"][i]),
                                   ms.rates(e, jac, ad[i], add[i]), strict=True):
            np.testing.assert_allclose(batched, single, rtol=0, atol=RATE_ROUNDOFF)
        ms.load_state(e, kin["q"][i], kin["qd"][i], kin["qdd"][i])
        for j in range(null.shape[2] + 1):
            ref, ref_com = ms.raw_wrenches(e, lam[i] + (null[i, :, j - 1] if j else 0.0))
            np.testing.assert_allclose(cfrc[j, i], ref, rtol=0, atol=FORCE_ROUNDOFF)
            np.testing.assert_array_equal(com[i], ref_com)


def test_singular_elbow_after_the_warm_start():
    """A Tripteron limb stretched straight at sample 8 (fast Newton path): t and limb named.

    lambda_x = (0, Y - 0.09, Z - 0.063) reaches u + l = 0.835 m at Y = 0.925 m (elbow angle 0).
    """
    t = np.arange(10) * 0.01
    q = np.tile([0.7, 0.8, 0.063], (10, 1))
    q[:, 1] = [0.80, 0.82, 0.84, 0.86, 0.88, 0.90, 0.91, 0.92, 0.925, 0.925]
    traj = Trajectory.from_arrays("tripteron", t, q, 0 * q, 0 * q)
    with pytest.raises(WorkspaceError, match="singular|reach") as exc:
        mj.solve(load_params("tripteron"), traj)
    assert exc.value.t == pytest.approx(t[8]) and exc.value.limb == "x", str(exc.value)


def _python_rk4(p, fine, act):
    """The first `simulate`: `_rk4_step` with `_acceleration` (mj_forward) per stage."""
    e = mj.engine(p)
    t = fine.t
    kin = e.closed_states(Trajectory.from_arrays(fine.mechanism, t[:1], fine.q[:1],
                                                 fine.qd[:1], fine.qdd[:1]))
    m, d = e.m, mujoco.MjData(e.m)
    q, v = kin["q"][0].copy(), kin["qd"][0].copy()
    out = []
    for k in range((t.size - 1) // 2):
        h = t[2 * k + 2] - t[2 * k]
        n_sub = max(1, int(np.ceil(h / mf.SUBSTEP - 1e-9)))
        dt = h / n_sub
        m.eq_solref[:] = [max(2 * dt, mjcf.SOLREF[0]), 1.0]
        for f0, fh, f1 in mf._stage_forces(act, k, n_sub):
            q, v = mf._rk4_step(mf._acceleration, m, d, q, v, dt, f0, fh, f1)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out.append(mf._position(e, d))
    m.eq_solref[:] = mjcf.SOLREF
    return np.array(out)


@pytest.mark.parametrize("mech", ["tripteron", "rps"])
def test_simulate_by_mj_step_is_the_python_rk4(mech):
    """`simulate` (mj_step + control callback) = `_rk4_step` stage by stage, 20 steps."""
    p = load_params(mech)
    fine = _trajectory(mech, np.arange(41) * 2.5e-4)  # h = 0.5 ms: 5 sub-steps per step
    table = mj.solve(p, fine)  # the engine's own inverse dynamics: forces that hold the motion
    act = table[:, [i for i, c in enumerate(COLUMNS[mech]) if c.startswith("act_")]]
    timestep = mj.engine(p).m.opt.timestep
    pos = mf.simulate(p, fine, act)
    assert mujoco.get_mjcb_control() is None
    assert mj.engine(p).m.opt.timestep == timestep
    np.testing.assert_allclose(pos[1:], _python_rk4(p, fine, act), rtol=0, atol=SIM_ROUNDOFF)


_FREE_BODY = """<mujoco><option gravity="0 0 0" integrator="RK4"/><worldbody><body>
<freejoint/><inertial pos="0 0 0" mass="1" diaginertia="1 2 3"/></body></worldbody></mujoco>"""


def test_rk4_order_on_a_free_body():
    """Torque-free tumbling body, 1 s: mj_step RK4 4th order, `_rk4_step` 2nd (rotation)."""
    m = mujoco.MjModel.from_xml_string(_FREE_BODY)
    d = mujoco.MjData(m)
    omega = np.array([1.0, 0.3, 2.0])  # [rad/s] body frame: tumbling, |omega| not conserved

    def mj_step(h):
        mujoco.mj_resetData(m, d)
        d.qvel[3:] = omega
        m.opt.timestep = h
        for _ in range(round(1.0 / h)):
            mujoco.mj_step(m, d)
        return d.qpos[3:].copy()

    def python_rk4(h):
        q, v = m.qpos0.copy(), np.concatenate([np.zeros(3), omega])
        for _ in range(round(1.0 / h)):
            q, v = mf._rk4_step(mf._acceleration, m, d, q, v, h, np.zeros(0), np.zeros(0),
                                np.zeros(0))
        return q[3:]

    ref = mj_step(1 / 2560)
    for run, order in ((mj_step, 4), (python_rk4, 2)):
        err = [np.abs(run(h) - ref).max() for h in (1 / 40, 1 / 80, 1 / 160)]
        ratios = np.array(err[:-1]) / np.array(err[1:])
        np.testing.assert_allclose(ratios, 2.0**order, rtol=0.1, err_msg=run.__name__)
