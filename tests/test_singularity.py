"""One definition of a singular pose per mechanism, shared by every model (docs/singularity.md).

Physics: a parallel mechanism is singular where its passive block (the closure equations'
Jacobian with respect to the passive coordinates, at locked actuators) loses rank: the
actuator forces that hold a load become unbounded (like 1 / sigma_min) and a pose error
delta of a solver moves them by ~ delta / (L sigma_min^2) relative. The measure is that
block's sigma_min / sigma_max, dimensionless:

* Tripteron, per limb: the EE joint's velocity per unit tip speed of the upper and lower links,
  B_i = [e x u_hat, e x l_hat]; sigma_min / sigma_max = tan(phi' / 2), phi' the elbow angle
  from stretched or folded (`tripteron.kinematics.singularity_measure`);
* 3-RPS: the closure Jacobian of eq. (16) on the platform pose (p, r_p dtheta)
  (`rps.kinematics.singularity_measure`).

Tolerances: the loosest Newton tolerance of the models on a closure, `NEWTON` = 1e-14 m, moves
a force by at most ~ NEWTON / (L measure^2) relative (L the link or platform lever, the
bound above); `ROUNDOFF_SVD` 1e-12 for two computations of one singular-value ratio of O(1)
numbers; the finite-difference step `H` = 1e-6 (m, rad) gives a central-difference error
~ H^2 = 1e-12 plus round-off ~ 1e-16 / H = 1e-10 of the O(1) Jacobian entries.
"""

from __future__ import annotations

import sys

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from tripteron_rps import load_params, load_trajectory, solve_array, workspace
from tripteron_rps.engines.mujoco_engine import forward as mujoco_forward
from tripteron_rps.engines.mujoco_engine import log as mujoco_log
from tripteron_rps.engines.pinocchio_engine import inverse as pe
from tripteron_rps.errors import TripteronRpsError, WorkspaceError
from tripteron_rps.params import MODELS_DIR
from tripteron_rps.rps.kinematics import kinematics as rps_kinematics
from tripteron_rps.trajectory import Trajectory, peek_mechanism
from tripteron_rps.tripteron.kinematics import singularity_measure

MODELS = ("analytic", "pinocchio", "mujoco")
NEWTON = 1e-14  # [m] the loosest closure tolerance of the three models (Pinocchio's)
ROUNDOFF_SVD = 1e-12  # [-]
H = 1e-6  # [m, rad] finite-difference step
FD = 1e-8  # [-] central differences with step H (module docstring), with margin
TRIPTERON, RPS = load_params("tripteron"), load_params("rps")
FOLD_TARGET = np.array([0.25, 0.25, 0.161])  # [m] legs whose straight path from home folds


def _stretched(params, short, n=None):
    """x limb `short` [m] (scalar or per sample) short of stretched; X moves as eq. (71)."""
    short = np.atleast_1d(np.asarray(short, dtype=float))
    n = short.size if n is None else n
    short = np.broadcast_to(short, (n,))
    t = np.arange(n) * 0.01
    limb = params.limbs[0]  # lambda_x = (0, Y - b_y - c_y, Z - b_z - c_z)
    reach = params.upper.length + params.lower.length - short
    q = np.stack([0.7 + 0.1 * np.sin(4 * t), limb.b[1] + limb.c[1] + reach,
                  np.full(n, limb.b[2] + limb.c[2])], axis=1)
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    qd[:, 0], qdd[:, 0] = 0.4 * np.cos(4 * t), -1.6 * np.sin(4 * t)
    return Trajectory.from_arrays("tripteron", t, q, qd, qdd)


def _short_for(params, measure):
    """How far [m] the x limb is short of stretched when its measure is `measure` (inverted)."""
    u, l = params.upper.length, params.lower.length
    cos_phi = (1 - measure**2) / (1 + measure**2)  # measure^2 = (1 - cos) / (1 + cos)
    return u + l - np.sqrt(u * u + l * l + 2 * u * l * cos_phi)


def _rps_path(s, n=None):
    """Legs on the straight path from home towards `FOLD_TARGET`, s per sample (n: at rest)."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    if n is not None:
        s = np.full(n, s[0])
    t = np.arange(s.size) * 0.01
    d = 0.3 + s[:, None] * (FOLD_TARGET - 0.3)
    d_dot = np.gradient(d, t, axis=0) if s.size > 1 else 0 * d  # seeds the pose predictions
    return Trajectory.from_arrays("rps", t, d, d_dot, 0 * d)


def _rps_measure_at(s):
    """The 3-RPS measure at path parameter s, reached from home in 40 samples."""
    return workspace.singularity_measure(RPS, _rps_path(np.linspace(0.0, s, 40)))[-1]


def _errors(params, traj):
    """str() of the WorkspaceError of each model (each must raise one)."""
    out = {}
    for model in MODELS:
        with pytest.raises(WorkspaceError) as exc:
            solve_array(params, traj, model=model)
        out[model] = exc.value
    return out


def test_tripteron_models_reject_the_same_samples_with_the_measure():
    """The stretched-leg case and its approach: every model names the same sample, limb and measure.

    The x limb moves from 1e-2 m to 1e-12 m short of stretched; the first sample whose
    measure is below singular_tol is refused by all three models with one message that
    gives the measure.
    """
    short = np.geomspace(1e-2, 1e-12, 11)
    traj = _stretched(TRIPTERON, short)
    measure = singularity_measure(TRIPTERON, traj.q)[:, 0]
    first = int(np.argmax(measure < TRIPTERON.singular_tol))
    assert 0 < first < short.size - 1
    errors = _errors(TRIPTERON, traj)
    texts = {str(e) for e in errors.values()}
    assert len(texts) == 1, texts
    err = errors["analytic"]
    assert (err.t, err.limb) == (traj.t[first], "x")
    assert (f"singular pose: elbow sigma_min/sigma_max = {measure[first]:.3g} < threshold "
            f"{TRIPTERON.singular_tol:.3g}") in err.message
    # 1e-12 m short of stretched everywhere (a 5.9e6 N case): refused at sample 0
    errors = _errors(TRIPTERON, _stretched(TRIPTERON, 1e-12, n=6))
    assert len({str(e) for e in errors.values()}) == 1
    assert errors["mujoco"].t == 0.0 and "singular pose" in errors["mujoco"].message


def test_rps_models_reject_the_same_samples_with_the_measure():
    """Legs driven towards a fold of the assembly: all three models refuse the same sample.

    The path from home towards (0.25, 0.25, 0.161) m ends in a fold near s = 0.72350 (where
    the assembly ceases to exist); the samples approach s = 0.7235 geometrically, so the
    measure falls through singular_tol before the assembly is lost.
    """
    s = 0.7235 - (0.7235 - 0.6) * np.geomspace(1.0, 1e-5, 12)
    traj = _rps_path(s)
    measure = workspace.singularity_measure(RPS, traj)
    first = int(np.argmax(measure < RPS.singular_tol))
    assert 0 < first < s.size - 1
    errors = _errors(RPS, traj)
    assert len({str(e) for e in errors.values()}) == 1, {str(e) for e in errors.values()}
    err = errors["pinocchio"]
    assert err.t == traj.t[first] and err.limb in ("1", "2", "3")
    assert (f"singular pose: sigma_min/sigma_max = {measure[first]:.3g} < threshold "
            f"{RPS.singular_tol:.3g}") in err.message


def _max_pair_difference(params, traj, first_force):
    tables = {m: solve_array(params, traj, model=m)[:, first_force:] for m in MODELS}
    scale = np.abs(tables["analytic"]).max()
    diff = max(np.abs(tables[a] - tables[b]).max() for a in MODELS for b in MODELS if a < b)
    return diff, scale


def test_just_outside_the_threshold_is_solved_and_the_models_agree():
    """Poses with a measure of 1.05 singular_tol are accepted, and the models agree to the
    bound NEWTON / (L measure^2) relative (L: the lower link 0.392 m; the platform radius)."""
    m = 1.05 * TRIPTERON.singular_tol
    traj = _stretched(TRIPTERON, _short_for(TRIPTERON, m), n=12)
    np.testing.assert_allclose(singularity_measure(TRIPTERON, traj.q)[:, 0], m, rtol=1e-6)
    diff, scale = _max_pair_difference(TRIPTERON, traj, 4)
    assert diff <= NEWTON / (TRIPTERON.lower.length * m**2) * scale, (diff, scale)
    # 3-RPS: the path parameter where the measure is 1.05 singular_tol, by bisection
    target, lo, hi = 1.05 * RPS.singular_tol, 0.6, 0.7235
    for _ in range(16):  # s to 2e-6: the measure (~ sqrt(s* - s)) to ~1 %
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rps_measure_at(mid) > target else (lo, mid)
    traj = _rps_path(lo, n=6)
    m = workspace.singularity_measure(RPS, traj)
    assert np.all((m >= RPS.singular_tol) & (m <= 1.1 * RPS.singular_tol)), m
    diff, scale = _max_pair_difference(RPS, traj, 11)
    assert diff <= NEWTON / (RPS.platform_radius * m.min() ** 2) * scale, (diff, scale)


def test_tripteron_measure_is_the_passive_block_ratio_from_pinocchio():
    """Per limb, sigma_min / sigma_max of the passive block from Pinocchio's own Jacobians.

    At the engine's solved configuration, the EE joint centre r - c_i (r: Pinocchio's EE
    frame) moves with the joint rates of pu_i, ul_i as J_pu, J_ul (`getJointJacobian` of
    ul_i, shifted to the point). The link rates are omega_u = pu', omega_l = pu' + ul', so in
    tip speeds (|u| omega_u, |l| omega_l) the block is [(J_pu - J_ul) / |u|, J_ul / |l|]; its
    SVD ratio must equal the closed form (round-off).
    """
    traj = _stretched(TRIPTERON, _short_for(TRIPTERON, 0.03), n=6)
    eq71 = load_trajectory(MODELS_DIR.parent / "validate" / "trajectories"
                           / "tripteron_paper_eq71.toml")
    for trj in (traj, Trajectory.from_arrays("tripteron", eq71.t[::400], eq71.q[::400],
                                             eq71.qd[::400], eq71.qdd[::400])):
        res = pe.solve_detailed(TRIPTERON, trj)
        eng = pe.pinocchio_state.engine(TRIPTERON, "modified")
        model, data, ids = eng.model, eng.model.createData(), eng.sys.joint_ids
        ee = res.table[:, 1:4]
        expected = singularity_measure(TRIPTERON, trj.q)
        for n, q in enumerate(res.q):
            pin.computeJointJacobians(model, data, q)
            for k, limb in enumerate(TRIPTERON.limbs):
                jid = ids[f"ul_{limb.name}"]
                jac = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                arm = ee[n] - limb.c - data.oMi[jid].translation
                cols = [model.joints[ids[f"{j}_{limb.name}"]].idx_v for j in ("pu", "ul")]
                lin = jac[:3, cols] + np.cross(jac[3:, cols].T, arm).T  # at the EE joint
                block = np.stack([(lin[:, 0] - lin[:, 1]) / TRIPTERON.upper.length,
                                  lin[:, 1] / TRIPTERON.lower.length], axis=1)
                sv = np.linalg.svd(block, compute_uv=False)
                assert sv[1] / sv[0] == pytest.approx(expected[n, k], rel=ROUNDOFF_SVD * 1e2,
                                                      abs=ROUNDOFF_SVD), (n, limb.name)


def _rps_closure(p, rot, d):
    """Eq. (16) written out: planarity u_k . (B_k - A_k), length |B_k - A_k| - d_k [m]."""
    leg = p + rot @ RPS.platform_points.T - RPS.base_points.T  # (3, 3 legs)
    return np.concatenate([np.einsum("ki,ik->k", RPS.revolute_axes, leg),
                           np.linalg.norm(leg, axis=0) - d])


def test_rps_measure_is_the_closure_jacobian_ratio_by_finite_differences():
    """The 3-RPS measure equals sigma_min / sigma_max of d(eq. 16) / d(p, r_p theta) at locked
    legs, by central differences of the closure written out above (step H, tolerance FD)."""
    s = np.linspace(0.0, 0.72, 8)
    traj = _rps_path(s)
    measure = workspace.singularity_measure(RPS, traj)
    assert measure.min() < 0.1 < measure.max()  # near and far from the fold
    kin = rps_kinematics(RPS, traj.t, traj.q, traj.qd, traj.qdd)
    for n in range(s.size):
        p, rot, d = kin["p"][n][:, None], kin["R"][n], traj.q[n]
        jac = np.zeros((6, 6))
        for j in range(6):
            step = np.zeros(6)
            step[j] = H
            moved = []
            for sign in (1.0, -1.0):
                turn = Rotation.from_rotvec(sign * step[3:] / RPS.platform_radius).as_matrix()
                moved.append(_rps_closure(p + sign * step[:3, None], turn @ rot, d))
            jac[:, j] = (moved[0] - moved[1]) / (2 * H)
        sv = np.linalg.svd(jac, compute_uv=False)
        assert sv[-1] / sv[0] == pytest.approx(measure[n], rel=FD), n


def test_catalogue_trajectories_are_far_from_the_threshold():
    """Every catalogue trajectory of the two papers' mechanisms stays at least 10x above
    singular_tol (min measure)."""
    folder = MODELS_DIR.parent / "validate" / "trajectories"
    for path in sorted(folder.glob("*.toml")):
        if peek_mechanism(path) not in ("tripteron", "rps"):
            continue  # a mechanism folder's trajectory: the generic engines' own measure
        traj = load_trajectory(path)
        params = TRIPTERON if traj.mechanism == "tripteron" else RPS
        assert workspace.singularity_measure(params, traj).min() >= 10 * params.singular_tol


def test_mujoco_warnings_are_routed_and_no_log_file(tmp_path, monkeypatch, capfd):
    """MuJoCo on bad inputs writes no MUJOCO_LOG.TXT into the current folder, prints no raw
    `WARNING:` line but `warning: mujoco: ...` lines, and the forward solve refuses a value
    MuJoCo would zero (1e12 N > its 1e10 limit) instead of returning a wrong acceleration.

    The RK4 replay under 9e9 N forces diverges (qacc above 1e10): MuJoCo's QACC warning.
    """
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(mujoco_log, "_WARNED", set())
    traj = _stretched(TRIPTERON, 0.1, n=5)
    with pytest.raises(TripteronRpsError, match="actuator force not finite or above") as exc:
        mujoco_forward.forward_accelerations(TRIPTERON, traj, np.full((5, 3), 1e12))
    assert exc.value.t == 0.0
    mujoco_forward.simulate(TRIPTERON, traj, np.full((5, 3), 9e9))
    sys.stderr.flush()
    err = capfd.readouterr().err
    assert "warning: mujoco: Nan, Inf or huge value in QACC" in err, err
    assert not [line for line in err.splitlines() if not line.startswith("warning: mujoco: ")]
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT
