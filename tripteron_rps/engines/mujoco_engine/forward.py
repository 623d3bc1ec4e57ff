"""MuJoCo forward dynamics of the mechanisms: accelerations under given actuator forces, and RK4.

Both use MuJoCo's own forward dynamics (`mj_forward`) on the model of `mjcf.build`, whose
loop closures are equality constraints, soft as every MuJoCo constraint is:

* impedance d = `mjcf.SOLIMP` [0] = 0.9999 (mjMAXIMP, the stiffest MuJoCo allows): the
  constraint regulariser is R = (1 - d) / d * A_ii, so at an exactly closed state with
  consistent velocity (reference acceleration a_ref = -b J v - k r = 0) the constraint
  acceleration J qacc + Jdot v is ~1e-4 of its unconstrained value instead of 0. The actuated
  accelerations therefore differ from the exact (hard-constraint) ones by that leakage; the
  harness's ``forward_soft`` tier is this model property, not round-off.
* reference dynamics `mjcf.SOLREF` = (time constant 2 ms, damping ratio 1) in `forward_
  accelerations`; in `simulate` the time constant is max(2 ms, 2 h) for the RK4 step h, the
  stable minimum of a critically damped constraint under explicit integration.

Actuator forces enter as `ctrl` of the model's motors (gear 1: a force [N] along the rail or
leg axis on the slider / upper leg, the `act_*` convention of docs/columns.md).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from tripteron_rps.engines import rk4
from tripteron_rps.engines.mujoco_engine import build as mjcf
from tripteron_rps.engines.mujoco_engine import inverse
from tripteron_rps.errors import TripteronRpsError

#: Largest RK4 sub-step of `simulate` [s]. The equality time constant is max(2 ms, twice the
#: sub-step), i.e. 2 ms here: MuJoCo's ``refsafe`` clamps it to twice ``opt.timestep`` (the
#: model's 1 ms, which the first implementation integrated under), and `simulate` keeps that.
SUBSTEP = 1e-4
#: Baumgarte rate of `simulate(method="kkt")` [1/s] (critically damped closure drift).
BAUMGARTE = 50.0


def _own_model(e):
    """A copy of engine `e`'s model for forward dynamics, equality reference `mjcf.SOLREF`.

    The engine (and its model) is cached and shared with the inverse dynamics: the options
    forward dynamics sets (solref, timestep, integrator) go into this copy only.
    """
    m = copy.copy(e.m)
    m.eq_solref[:] = mjcf.SOLREF
    return m


def forward_accelerations(params, traj, act, variant="modified", method="mujoco"):
    """`forward_chunk`'s accelerations: those of MuJoCo's forward dynamics, shape (N, 3)."""
    return forward_chunk(params, traj, act, variant, method)[0]


def forward_chunk(params, traj, act, variant="modified", method="mujoco", start=None):
    """Actuated accelerations of MuJoCo's forward dynamics at the trajectory's states.

    Each sample's state is the engine's closed configuration and consistent velocity
    (`Engine.closed_states`, exact to 1e-14); `mj_forward` with ctrl = act gives qacc
    (``method="mujoco"``, soft constraints), or the hard-constraint KKT system of the same
    MuJoCo model (``method="kkt"``, `kkt_acceleration`).

    Args:
        params: TripteronParams or RpsParams.
        traj: Trajectory (its states; gravity = traj.gravity if set, else params.gravity).
        act: Actuator forces [N], shape (N, 3) (the `act_*` columns).
        variant: Tripteron ``"modified"`` or ``"original"``.
        method: ``"mujoco"`` or ``"kkt"``.
        start: None, or the closed qpos before sample 0 (`Engine.closed_states`).

    Returns:
        (accelerations of the actuated coordinates, shape (N, 3): slider p_i'' [m/s^2]
        (Tripteron, p_i = r . e_i - b_i . e_i) or leg lengths d_k'' (3-RPS); the last
        sample's qpos (nq,), the next chunk's `start`).

    Raises:
        TripteronRpsError: MuJoCo found a non-finite or huge actuator force, position,
            velocity or acceleration (its ``mjWARN_BAD*`` warnings) at a sample (the first one
            named).
    """
    e = inverse.engine_for(params, traj, variant)
    kin = e.closed_states(traj, start)
    m = _own_model(e)
    d = mujoco.MjData(m)
    act = np.asarray(act, dtype=float).reshape(traj.t.size, 3)
    out = np.zeros((traj.t.size, 3))
    if method == "kkt":
        for i in range(traj.t.size):
            out[i] = kkt_acceleration(e, kin["q"][i], kin["qd"][i], act[i])[e.act]
        return out, kin["q"][-1].copy()
    if method != "mujoco":
        raise ValueError(f"unknown forward-dynamics method {method!r} (mujoco or kkt)")
    qpos, qvel, ctrl, qacc = d.qpos, d.qvel, d.ctrl, d.qacc
    for i, (q, v) in enumerate(zip(kin["q"], kin["qd"], strict=True)):
        qpos[:], qvel[:], ctrl[:] = q, v, act[i]
        mujoco.mj_forward(m, d)
        _check_values(d, traj.t[i])
        out[i] = qacc[e.act]
    return out, kin["q"][-1].copy()


#: MuJoCo's bad-value warnings: after each, MuJoCo has zeroed the value or reset the state.
_BAD_VALUES = {int(mujoco.mjtWarning.mjWARN_BADCTRL): "actuator force",
               int(mujoco.mjtWarning.mjWARN_BADQACC): "acceleration",
               int(mujoco.mjtWarning.mjWARN_BADQPOS): "position",
               int(mujoco.mjtWarning.mjWARN_BADQVEL): "velocity"}


def _check_values(d, t):
    """Raise at a MuJoCo bad-value warning of `d` (its result would be silently wrong).

    Args:
        d: MjData after `mj_forward`; t: the sample's time [s].
    """
    for kind, what in _BAD_VALUES.items():
        if d.warning[kind].number:
            raise TripteronRpsError(f"MuJoCo forward dynamics: {what} not finite or above "
                                    "MuJoCo's limit (mjMAXVAL = 1e10)", t=float(t))


def kkt_acceleration(e, q, v, ctrl, stabilise=0.0):
    """Hard-constraint forward dynamics of the MuJoCo model: qacc of the KKT system.

    [M  J_c^T; J_c  0] [qacc; -lambda] = [S ctrl - qfrc_bias; -Jdot_c v - 2 a J_c v - a^2 c]
    with M (`mj_fullM`), qfrc_bias, J_c = efc_J and c = efc_pos of the equalities, Jdot_c v
    (`Engine._drift`) and Baumgarte rate a = `stabilise` [1/s].

    Args:
        e: `mujoco_engine.inverse.Engine` (its data is overwritten).
        q, v: qpos (nq,), qvel (nv,); ctrl: actuator forces (3,) [N].

    Returns:
        qacc, shape (nv,).
    """
    res, jac = e.evaluate(q)
    e.d.qvel[:] = v
    mujoco.mj_fwdVelocity(e.m, e.d)
    nv, nc = e.m.nv, res.size
    mass = np.zeros((nv, nv))
    mujoco.mj_fullM(e.m, e.d, mass)
    kkt = np.zeros((nv + nc, nv + nc))
    kkt[:nv, :nv], kkt[:nv, nv:], kkt[nv:, :nv] = mass, jac.T, jac
    rhs = np.concatenate([e.selection @ ctrl - e.d.qfrc_bias,
                          -e._drift(v) - 2 * stabilise * (jac @ v) - stabilise**2 * res])
    return np.linalg.lstsq(kkt, rhs, rcond=None)[0][:nv]


def _accelerator(e, method, stabilise):
    if method == "mujoco":
        return _acceleration
    if method == "kkt":
        return lambda m, d, q, v, ctrl: kkt_acceleration(e, q, v, ctrl, stabilise)
    raise ValueError(f"unknown forward-dynamics method {method!r} (mujoco or kkt)")


def _acceleration(m, d, q, v, ctrl):
    d.qpos[:], d.qvel[:], d.ctrl[:] = q, v, ctrl
    mujoco.mj_forward(m, d)
    return d.qacc.copy()


def _rk4_step(accel, m, d, q, v, h, u0, u_half, u1):
    """One RK4 step of (qpos, qvel) over h with the stage forces u0, u_half, u1.

    Classical RK4 in the coordinates of hinges and slides; every stage configuration is the
    step's start moved by `mj_integratePos`, which is only second order for a free or ball
    joint's rotation (`_simulate_mj_step`).
    """
    a1 = accel(m, d, q, v, u0)
    q2 = q.copy()
    mujoco.mj_integratePos(m, q2, v, h / 2)
    v2 = v + h / 2 * a1
    a2 = accel(m, d, q2, v2, u_half)
    q3 = q.copy()
    mujoco.mj_integratePos(m, q3, v2, h / 2)
    v3 = v + h / 2 * a2
    a3 = accel(m, d, q3, v3, u_half)
    q4 = q.copy()
    mujoco.mj_integratePos(m, q4, v3, h)
    v4 = v + h * a3
    a4 = accel(m, d, q4, v4, u1)
    q = q.copy()
    mujoco.mj_integratePos(m, q, (v + 2 * v2 + 2 * v3 + v4) / 6.0, h)
    return q, v + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0


def _position(e, d):
    """Tripteron EE reference point r, or 3-RPS platform centroid [m], shape (3,)."""
    if e.params.mechanism == "tripteron":
        return d.site_xpos[e.pose_site].copy()
    return d.xpos[e.pose_body].copy()


def _stage_forces(act, k, n_sub):
    """Actuator forces of the RK4 stages of coarse step k, shape (n_sub, 3, 3) [N].

    The force on [t_k, t_k + h] is the quadratic through its three grid values act[2k],
    act[2k + 1], act[2k + 2]; sub-step j's stages (1; 2 and 3; 4) take it at s = j / n_sub,
    (j + 0.5) / n_sub, (j + 1) / n_sub of the step (each sub-step's row: those three forces).
    """
    u0, u_half, u1 = act[2 * k], act[2 * k + 1], act[2 * k + 2]
    c1, c2 = -3 * u0 + 4 * u_half - u1, 2 * u0 - 4 * u_half + 2 * u1
    s0 = np.arange(n_sub) / n_sub
    s = np.stack([s0, s0 + 0.5 / n_sub, s0 + 1.0 / n_sub], axis=1)[..., None]  # (n_sub, 3, 1)
    return u0 + s * c1 + s * s * c2


def _simulate_mj_step(e, m, d, t, act, n_out, out, restart, substep=SUBSTEP):
    """`simulate`'s ``mujoco`` method: MuJoCo's own RK4 (`mj_step`, mjINT_RK4) per sub-step.

    Each stage's actuator force is set by a control callback (`mujoco.set_mjcb_control`,
    called in every stage's forward pass before the actuation stage) from the stage time:
    d.time is reset to 0 before each sub-step, so the stages run at exactly 0, dt/2, dt/2 and
    dt. The callback is global to the process: it is installed for this loop only. The model
    `m` is `simulate`'s own copy (`_own_model`): its timestep, integrator, equality solref and
    autoreset are set here.

    On hinges and slides this is `_rk4_step` to round-off (the stage slopes are summed in
    another order). On a free joint (the 3-RPS platform) MuJoCo 4's RK4 composes the stage
    rotations differently and converges at fourth order, where `_rk4_step` (every stage from
    the step's start with the stage's body-frame angular velocity, no dexp correction) is
    second order in the rotation (tests/test_mujoco_passes.py, a tumbling free body).
    """
    ctrl = d.ctrl
    current = [None, 1.0]  # this sub-step's stage forces (3, 3), its length dt [s]

    def control(_m, data):
        ctrl[:] = current[0][int(2.0 * data.time / current[1] + 0.5)]

    previous = mujoco.get_mjcb_control()
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)  # NaN stays visible
    mujoco.set_mjcb_control(control)
    try:
        for k in range(n_out - 1):
            h = t[2 * k + 2] - t[2 * k]
            n_sub = max(1, int(np.ceil(h / substep - 1e-9)))
            dt = h / n_sub
            m.opt.timestep = dt
            m.eq_solref[:] = [max(2.0 * dt, mjcf.SOLREF[0]), 1.0]  # module docstring
            current[1] = dt
            for forces in _stage_forces(act, k, n_sub):
                current[0] = forces
                d.time = 0.0
                mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            out[k + 1] = _position(e, d)
            if k + 1 in restart:
                restart[k + 1](d)
    finally:
        mujoco.set_mjcb_control(previous)
    return out


def _exact_states(e, fine, coarse):
    """The engine's closed states at coarse samples `coarse` (`rk4.exact_states`)."""
    def solve_piece(piece, start):
        kin = e.closed_states(piece, start)
        return (kin["q"], kin["qd"]), kin["q"][-1].copy()

    return rk4.exact_states(fine, coarse, solve_piece)


def simulate(params, fine, act, t_end=None, variant="modified", method="mujoco",
             restart_every=None, windows=None, substep=SUBSTEP):
    """RK4 simulation with MuJoCo's forward dynamics from the trajectory's exact initial state.

    The step h is twice the step of `fine` (a trajectory sampled at h / 2), so each RK4 stage
    gets the actuator force of its own time: stage 1 at t_k, stages 2 and 3 at t_k + h / 2,
    stage 4 at t_k + h (RK4, positions advanced on the configuration manifold by
    `mj_integratePos`). Sub-steps of at most `SUBSTEP` divide h; on each the force is the
    quadratic through the three grid values of its step.

    Args:
        params: TripteronParams or RpsParams.
        fine: Trajectory on the half-step grid t_0, t_0 + h/2, ..., an odd number of samples.
        act: Actuator forces on that grid [N], shape (len(fine), 3).
        t_end: Stop at the last coarse sample with t <= t_end [s] (None: the whole grid).
        variant: Tripteron ``"modified"`` or ``"original"``.
        method: ``"mujoco"`` (`mj_forward`, soft constraints, equality time constant as in
            `SUBSTEP`; MuJoCo's RK4, `_simulate_mj_step`) or ``"kkt"`` (`kkt_acceleration`,
            Baumgarte rate `BAUMGARTE`, `_rk4_step`: second order in a free joint's rotation).
        restart_every: Windowed replay (`rk4.restart_samples`): after every this many coarse
            steps the simulation restarts from the engine's exact state with fresh MjData
            (`mj_resetData`: no solver warm start carried over); None: one replay throughout.
            The position at a restart sample is the end of the window before it.
        windows: (first, stop): only windows first..stop-1 (`rk4.replay_span`); the positions
            then start at window `first`'s first sample.
        substep: Largest RK4 sub-step [s] (default `SUBSTEP`); the equality time constant is
            max(2 ms, 2 substep).

    Returns:
        Simulated positions on the coarse grid (fine.t[::2], up to t_end), shape (N_out, 3):
        the EE reference point r (Tripteron) or the platform centroid (3-RPS) [m].
    """
    e = inverse.engine_for(params, fine, variant)
    t, act, n_out = rk4.half_step_grid(fine.t, act, t_end)
    accel = _accelerator(e, method, BAUMGARTE)  # validates the method
    starts, k0, k1 = rk4.replay_span(n_out, restart_every, windows)
    exact_q, exact_v = _exact_states(e, fine, starts)
    t, act, n_out = t[2 * k0:2 * k1 + 1], act[2 * k0:2 * k1 + 1], k1 - k0 + 1
    m = _own_model(e)
    d = mujoco.MjData(m)
    q, v = exact_q[0].copy(), exact_v[0].copy()
    out = np.zeros((n_out, 3))
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    out[0] = _position(e, d)

    def reset(j):
        def to_exact(data):
            mujoco.mj_resetData(m, data)
            data.qpos[:], data.qvel[:] = exact_q[j], exact_v[j]
        return to_exact

    restart = {int(k) - k0: reset(j) for j, k in enumerate(starts) if k > k0}
    if method == "mujoco":
        d.qvel[:] = v
        return _simulate_mj_step(e, m, d, t, act, n_out, out, restart, substep)
    for k in range(n_out - 1):
        h = t[2 * k + 2] - t[2 * k]
        n_sub = max(1, int(np.ceil(h / substep - 1e-9)))
        dt = h / n_sub
        for f0, f_half, f1 in _stage_forces(act, k, n_sub):
            q, v = _rk4_step(accel, m, d, q, v, dt, f0, f_half, f1)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[k + 1] = _position(e, d)
        if k + 1 in restart:
            restart[k + 1](d)
            q, v = d.qpos.copy(), d.qvel.copy()
    return out
