"""Pinocchio forward dynamics of the mechanisms: accelerations under given actuator forces, and RK4.

The closed-loop mechanism is the tree of the generated URDF with the loop closures of
`system.pinocchio_system` as `RigidConstraintModel`s (``CONTACT_3D`` at each spherical centre,
two on the axis of each revolute closure). `pinocchio.constraintDynamics` (pin 4.1) solves the
hard-constraint forward dynamics, the KKT system M qdd + h = S tau + J_c^T lambda,
J_c qdd = -J_c' qd - Kp e - Kd e', by proximal iterations on a regularised Cholesky factor:

* The constraint rows are rank deficient: a revolute closure as two points on its axis repeats
  the translation along the axis (modified Tripteron: 9 rows, rank 8) and the original
  Tripteron adds three self-stress rotations (12 rows, rank 7); the 3-RPS balls have full rank
  (9 of 9). The proximal method does not need full rank: its fixed point solves the KKT system,
  and qdd is unique even where lambda is not.
* `PROX_MU` = 1e-3 (m/s^2)/N, the units of the Delassus matrix J_c M^-1 J_c^T. On the catalogue
  trajectories that matrix's smallest nonzero eigenvalue sigma is >= 0.12 (Tripteron) or
  >= 0.98 (3-RPS) and its largest <= 24. Each iteration then shrinks the multiplier error by
  mu / (sigma + mu) <= 8e-3, and `PROX_TOL` = 1e-10 N (the change of the multipliers, which are
  <= 40 N) is reached in 3-7 iterations. A smaller mu should in theory converge faster, but with
  redundant rows the regularised factor has condition ~1/mu: the null-space part of lambda
  wanders by ~eps |lambda| / mu per iteration and the stop test never fires (measured: 100
  iterations at mu = 1e-8, giving the same qdd). The absolute-residual test is switched off
  (accuracy 0): in pin 4.1 it stays at ~20 with redundant rows however far the solve has
  converged.
* `forward_accelerations`: Baumgarte gains zero (the engine's states are closed to 1e-14 m).
* `simulate`: classical RK4 in Runge-Kutta-Munthe-Kaas form, with critically damped Baumgarte
  stabilisation of every constraint point's separation e (`BAUMGARTE_OMEGA`; the reasons are
  in `simulate`).

Actuator forces enter as joint torques tau = S act on the actuated joints (Tripteron: the rail
prismatic joints, force along +rail on the slider; 3-RPS: the leg prismatic joints, positive
extending), the `act_*` convention of docs/columns.md. The closed states come from the
Pinocchio engine's own kinematics (`pinocchio.solve_detailed`), never from the analytical model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from tripteron_rps.engines import rk4
from tripteron_rps.engines.pinocchio_engine import inverse as pin_engine
from tripteron_rps.engines.pinocchio_engine import system

PROX_MU = 1e-3  # [m/s^2 / N] proximal regularisation of constraintDynamics (module docstring)
PROX_TOL = 1e-10  # [N] stop when no multiplier changes by more between proximal iterations
PROX_MAX_ITER = 50  # proximal iterations at most (3-7 needed, module docstring)
#: Baumgarte natural frequency of `simulate` [rad/s]: Kp = omega^2 [1/s^2], Kd = 2 omega [1/s]
#: (critically damped closure error). See `simulate` for the choice.
BAUMGARTE_OMEGA = 20.0


class _Forward:
    """Preallocated Pinocchio model, data and constraint models of one mechanism.

    Args:
        params: TripteronParams or RpsParams, gravity already the effective one.
        variant: Tripteron ``"modified"`` or ``"original"``.
        omega: Baumgarte natural frequency [rad/s] (0: no stabilisation).
    """

    def __init__(self, params, variant, omega=0.0):
        self.sys = system.pinocchio_system(params, variant)
        self.model = self.sys.model
        self.data = self.model.createData()
        gains = pin.BaumgarteCorrectorParameters(omega**2, 2.0 * omega)
        for cm in self.sys.constraint_models:
            cm.setBaumgarteCorrectorParameters(gains)
        self.cms = pin.StdVec_RigidConstraintModel(self.sys.constraint_models)
        self.cds = pin.StdVec_RigidConstraintData([cm.createData() for cm in self.cms])
        pin.initConstraintDynamics(self.model, self.data, self.cms, self.cds)
        # absolute residual 0: stop on the multipliers' change only (the absolute test of
        # pin 4.1 does not fall below ~10 with redundant rows, whatever the accuracy)
        self.prox = pin.ProximalSettings(0.0, PROX_TOL, PROX_MU, PROX_MAX_ITER)
        self.actuated = self.sys.actuated
        self.tau = np.zeros(self.model.nv)
        # Joints whose integrate is not q + v (the 3-RPS platform's free flyer): RKMK correction
        self.lie = any(self.model.nqs[j] != self.model.nvs[j] for j in range(1, self.model.njoints))
        self.iterations = 0  # largest proximal iteration count since construction

    def acceleration(self, q, v, act):
        """Tree acceleration qdd (nv,) [m/s^2, rad/s^2] under actuator forces act (3,) [N]."""
        self.tau[self.actuated] = act
        a = pin.constraintDynamics(self.model, self.data, q, v, self.tau, self.cms, self.cds,
                                   self.prox)
        self.iterations = max(self.iterations, self.prox.iter)
        return a.copy()

    def observe(self, q):
        """Position and closure error at q.

        Returns:
            (Tripteron EE reference point r / 3-RPS platform centroid [m] (3,), largest
            separation of the constraint points [m]).
        """
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q)
        err = 0.0
        for cm in self.cms:
            p1 = d.oMi[cm.joint1_id].act(cm.joint1_placement.translation)
            p2 = d.oMi[cm.joint2_id].act(cm.joint2_placement.translation)
            err = max(err, float(np.max(np.abs(p1 - p2))))
        return d.oMf[self.sys.ee_frame].translation.copy(), err

    def rate(self, q0, xi, v, act):
        """RKMK stage: (xi', v') at q = integrate(q0, xi) with velocity v.

        xi' = dexp^-1 v: with q(t) = integrate(q0, xi(t)), q's velocity is
        dIntegrate/dv (q0, xi) xi' = v. Identity for 1-dof joints (the Tripteron).
        """
        q = pin.integrate(self.model, q0, xi)
        a = self.acceleration(q, v, act)
        if not self.lie:
            return v, a
        jac = pin.dIntegrate(self.model, q0, xi, pin.ArgumentPosition.ARG1)
        return np.linalg.solve(jac, v), a


def _effective(params, traj, variant):
    variant = variant if params.mechanism == "tripteron" else "modified"
    return params.with_gravity(traj.effective_gravity(params)), variant


def forward_accelerations(params, traj, act, variant="modified"):
    """Actuated accelerations of Pinocchio's constrained forward dynamics at the trajectory states.

    Each sample's state is the Pinocchio engine's closed configuration and consistent velocity
    (`pinocchio.solve_detailed`: Newton to 1e-14, J_c qd = 0); `constraintDynamics` with
    tau = S act and zero Baumgarte gains gives qdd.

    Args:
        params: TripteronParams or RpsParams.
        traj: Trajectory (its states; gravity = traj.gravity if set, else params.gravity).
        act: Actuator forces [N], shape (N, 3) (the `act_*` columns).
        variant: Tripteron ``"modified"`` or ``"original"``.

    Returns:
        Accelerations of the actuated coordinates, shape (N, 3): slider p_i'' [m/s^2]
        (Tripteron, p_i = r . e_i - b_i . e_i) or leg lengths d_k'' (3-RPS).

    Raises:
        WorkspaceError: unreachable or singular pose (from the engine's kinematics).
    """
    return forward_chunk(params, traj, act, variant)[0]


def forward_chunk(params, traj, act, variant="modified", start=None):
    """(`forward_accelerations`, the last sample's q (nq,)): one chunk of a trajectory.

    `start`: None, or the closed q before sample 0 (`pinocchio.solve_detailed`), e.g. the
    previous chunk's returned one (`tripteron_rps.chunks`).
    """
    out = forward_detailed(params, traj, act, variant, start)
    return out["qdd"][:, out["actuated"]], out["q"][-1].copy()


def forward_detailed(params, traj, act, variant="modified", start=None):
    """`forward_accelerations` with the whole tree's rates, for the tests.

    Returns:
        dict: ``q`` (N, nq), ``qd`` (N, nv) the engine's states; ``qdd_kinematic`` (N, nv) the
        engine's accelerations of the trajectory (J_c qdd = -J_c' qd, actuated ones given);
        ``qdd`` (N, nv) the forward dynamics' accelerations under `act`; ``iterations`` the
        largest proximal iteration count; ``actuated`` the actuated velocity indices (3,).
    """
    params, variant = _effective(params, traj, variant)
    kin = pin_engine.solve_detailed(params, traj, variant, start)
    fwd = _Forward(params, variant)
    act = np.asarray(act, dtype=float).reshape(len(traj), 3)
    qdd = np.empty_like(kin.a)
    for i in range(len(traj)):
        qdd[i] = fwd.acceleration(kin.q[i], kin.v[i], act[i])
    return {"q": kin.q, "qd": kin.v, "qdd_kinematic": kin.a, "qdd": qdd,
            "iterations": fwd.iterations, "actuated": fwd.actuated}


def _exact_states(params, fine, variant, coarse):
    """The engine's closed states at coarse samples `coarse` (`rk4.exact_states`)."""
    def solve_piece(piece, start):
        kin = pin_engine.solve_detailed(params, piece, variant, start)
        return (kin.q, kin.v), kin.q[-1].copy()

    return rk4.exact_states(fine, coarse, solve_piece)


def _rk4_step(fwd, q, v, h, u0, u_half, u1):
    """One classical RK4 step of (q, qd) over h [s], stage forces u0, u_half, u1 (3,) [N].

    Runge-Kutta-Munthe-Kaas form (`rk4.rkmk4_step`): the stages integrate the tangent increment
    xi from q, with xi' = dIntegrate(q, xi)^-1 qd (`_Forward.rate`), and the new configuration
    is ``pinocchio.integrate(q, xi)``. That keeps the step 4th order on the 3-RPS platform's
    free flyer. Stages that take xi' = qd directly neglect the commutator of the rotations, and
    that error is O(h^3) per step (measured: the error ratio per halving of h falls from ~20
    to ~3).
    """
    return rk4.rkmk4_step(fwd.rate, lambda q0, xi: pin.integrate(fwd.model, q0, xi), q, v, h,
                          u0, u_half, u1)


def simulate(params, fine, act, t_end=None, variant="modified", omega=BAUMGARTE_OMEGA,
             restart_every=None, windows=None):
    """RK4 simulation with Pinocchio's constrained forward dynamics from the exact initial state.

    The step h is twice the step of `fine` (a trajectory sampled at h / 2), so each RK4 stage
    gets the actuator force of its own time: stage 1 at t_k, stages 2 and 3 at t_k + h / 2,
    stage 4 at t_k + h. The initial state is the Pinocchio engine's closed configuration and
    consistent velocity at fine.t[0].

    Closure drift: every constraint point's separation e obeys e'' + Kd e' + Kp e = 0 with the
    critically damped gains Kp = omega^2, Kd = 2 omega (Baumgarte). From a closed, consistent
    state e = 0 is the exact solution, so the gains only act on the integration error and do not
    change the motion being approximated; the step stays 4th order. omega = 20 rad/s gives
    h omega <= 0.2 for every step used here (h <= 1e-2 s), well inside RK4's real stability
    interval (2.78). That matters because RK4 evaluates its stages off the manifold, with
    violations of O(h^2 |v|^2 curvature) that the gains amplify. Measured on the catalogue at
    its own steps: omega = 0 lets the closures drift (rps_smooth 5.4e-8 m, tilted circle
    5.9e-10 m, against 3.0e-9 and 2.8e-11 m at omega = 20), and omega = 50 makes the
    end-effector drift larger (eq. (71): 2.1e-8 m against 1.6e-10 m at omega = 20).

    Args:
        params: TripteronParams or RpsParams.
        fine: Trajectory on the half-step grid t_0, t_0 + h/2, ..., an odd number of samples.
        act: Actuator forces on that grid [N], shape (len(fine), 3).
        t_end: Stop at the last coarse sample with t <= t_end [s] (None: the whole grid).
        variant: Tripteron ``"modified"`` or ``"original"``.
        omega: Baumgarte natural frequency [rad/s] (default `BAUMGARTE_OMEGA`; 0 switches the
            stabilisation off).
        restart_every: Windowed replay (`rk4.restart_samples`): after every this many coarse
            steps the state is reset to the engine's exact one (None: one replay throughout).
            The position at a restart sample is the end of the window before it.
        windows: (first, stop): only windows first..stop-1 (`rk4.replay_span`); the positions
            then start at window `first`'s first sample.

    Returns:
        Simulated positions on the coarse grid (fine.t[::2], up to t_end), shape (N_out, 3):
        the EE reference point r (Tripteron) or the platform centroid (3-RPS) [m].
    """
    return simulate_detailed(params, fine, act, t_end, variant, omega,
                             restart_every, windows)["position"]


def simulate_detailed(params, fine, act, t_end=None, variant="modified",
                      omega=BAUMGARTE_OMEGA, restart_every=None, windows=None):
    """`simulate` with diagnostics.

    Returns:
        dict: ``t`` (N_out,) [s], ``position`` (N_out, 3) [m], ``closure`` (N_out,) largest
        constraint-point separation [m], ``q`` (N_out, nq), ``qd`` (N_out, nv), ``iterations``
        the largest proximal iteration count.
    """
    params, variant = _effective(params, fine, variant)
    t, act, n_out = rk4.half_step_grid(fine.t, act, t_end)
    fwd = _Forward(params, variant, omega)
    starts, k0, k1 = rk4.replay_span(n_out, restart_every, windows)
    exact_q, exact_v = _exact_states(params, fine, variant, starts)
    restart = {int(k) - k0: j for j, k in enumerate(starts)}
    t, act, n_out = t[2 * k0:2 * k1 + 1], act[2 * k0:2 * k1 + 1], k1 - k0 + 1
    q, v = exact_q[0], exact_v[0]
    out = {"t": t[::2][:n_out].copy(), "position": np.zeros((n_out, 3)),
           "closure": np.zeros(n_out), "q": np.zeros((n_out, q.size)),
           "qd": np.zeros((n_out, v.size))}
    for k in range(n_out):
        if k:
            h = t[2 * k] - t[2 * k - 2]
            q, v = _rk4_step(fwd, q, v, h, act[2 * k - 2], act[2 * k - 1], act[2 * k])
        out["position"][k], out["closure"][k] = fwd.observe(q)
        out["q"][k], out["qd"][k] = q, v
        if k in restart:  # the next window starts from the exact state
            q, v = exact_q[restart[k]], exact_v[restart[k]]
    out["iterations"] = fwd.iterations
    return out
