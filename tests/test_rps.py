"""The analytical 3-RPS model: kinematics, DeNOC inverse dynamics, joint wrenches.

Every check is engine-free and uses physics that the model does not use in the same form:
finite differences of the solved poses, the closure equations on the output pose, the energy
balance from the links' CoM motion, Newton-Euler about each body's CoM with the output
wrenches, the joints' free directions, and a static pose solved by hand.

Tolerance tiers (absolute): closure 1e-12 m (Newton stops below 1e-14 m after a step
of at most 1e-8 m, or at 2.5e-16 m); forces and moments 1e-10 N, N m (outputs are ~10 N, so this
is ~1e4 ulp); power 1e-9 W (round-off); finite differences: central, step h, error
h^2 |x'''| / 6 + eps |x| / h, stated per test.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import tripteron_rps as tr
from tripteron_rps import rps
from tripteron_rps.columns import RPS_COLUMNS
from tripteron_rps.geometry.spatial import quat_to_rot
from tripteron_rps.rps.kinematics import kinematics

TRAJECTORIES = Path(__file__).resolve().parent.parent / "validate" / "trajectories"
TOL_CLOSURE = 1e-12  # [m]
TOL_WRENCH = 1e-10  # [N, N m]
TOL_POWER = 1e-9  # [W]
COL = {c: i for i, c in enumerate(RPS_COLUMNS)}
PARAMS = tr.load_params("rps")
FILES = ["rps_paper_literal", "rps_paper_literal_gravity", "rps_smooth"]


def random_trajectory(seed, n=200, amp=0.035, gravity=None):
    """Seeded leg lengths 0.3 m + sum of two sinusoids per leg with exact rates, t in [0, 2] s."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, n)
    a = rng.uniform(0.3, 0.5, (2, 3)) * amp
    w = rng.uniform(1.0, 6.0, (2, 3))
    ph = rng.uniform(0.0, 2 * np.pi, (2, 3))
    arg = w[:, None, :] * t[None, :, None] + ph[:, None, :]
    d = 0.3 + (a[:, None, :] * np.sin(arg)).sum(0)
    dd = (a[:, None, :] * w[:, None, :] * np.cos(arg)).sum(0)
    ddd = -(a[:, None, :] * w[:, None, :] ** 2 * np.sin(arg)).sum(0)
    return tr.Trajectory.from_arrays("rps", t, d, dd, ddd, gravity=gravity, name=f"random{seed}")


CASES = [(name, tr.load_trajectory(TRAJECTORIES / f"{name}.toml")) for name in FILES]
CASES += [(f"random{s}", random_trajectory(s)) for s in (1, 2)]
CASE_IDS = [c[0] for c in CASES]


@pytest.fixture(scope="module", params=CASES, ids=CASE_IDS)
def case(request):
    name, traj = request.param
    out = rps.solve(PARAMS, traj)
    kin = kinematics(PARAMS, traj.t, traj.q, traj.qd, traj.qdd)
    g = PARAMS.gravity if traj.gravity is None else traj.gravity
    return name, traj, out, kin, g


def wrench(out, joint, leg):
    """(force (N, 3), moment (N, 3)) of output columns `joint`_`leg`_*."""
    i = COL[f"{joint}_{leg}_fx"]
    return out[:, i:i + 3], out[:, i + 3:i + 6]


def bodies(kin):
    """CoM position, velocity, acceleration, angular velocity and acceleration of all 7 links.

    Written here from the leg geometry (not from the DeNOC twists): lower leg CoM at
    A_k + c_l x_k, upper leg CoM at B_k - c_u x_k, platform CoM at the centroid; both legs of
    leg k turn with theta_dot_k about u_k.
    """
    P = PARAMS
    u = P.revolute_axes
    out = []
    for k in range(3):
        w = kin["theta_dot"][:, k:k + 1] * u[k]
        al = kin["theta_ddot"][:, k:k + 1] * u[k]
        x, xd, xdd = kin["x"][:, k], kin["x_dot"][:, k], kin["x_ddot"][:, k]
        c_l, c_u = P.lower.com_distance, P.upper.com_distance
        out.append(dict(name=f"lower {k + 1}", m=P.lower.mass, C=P.base_points[k] + c_l * x,
                        v=c_l * xd, a=c_l * xdd, w=w, al=al, x=x,
                        Ia=P.lower.inertia_axial, It=P.lower.inertia_transverse))
        out.append(dict(name=f"upper {k + 1}", m=P.upper.mass, C=kin["B"][:, k] - c_u * x,
                        v=kin["B_dot"][:, k] - c_u * xd, a=kin["B_ddot"][:, k] - c_u * xdd,
                        w=w, al=al, x=x, Ia=P.upper.inertia_axial, It=P.upper.inertia_transverse))
    R = kin["R"]
    out.append(dict(name="platform", m=P.platform_mass, C=kin["p"], v=kin["v"], a=kin["a"],
                    w=kin["omega"], al=kin["alpha"],
                    I=R @ (P.platform_inertia_com[:, None] * np.swapaxes(R, 1, 2))))
    for b in out[:-1]:
        xx = b["x"][:, :, None] * b["x"][:, None, :]
        b["I"] = b["It"] * (np.eye(3) - xx) + b["Ia"] * xx
    return out


def test_closure_and_quaternion(case):
    """Loop closure of the output pose: u_k.(B_k - A_k) = 0 and |B_k - A_k| = d_k, <= 1e-12 m."""
    name, traj, out, _, _ = case
    e = out[:, COL["e0"]:COL["e3"] + 1]
    p = out[:, COL["px"]:COL["pz"] + 1]
    assert np.abs(np.linalg.norm(e, axis=1) - 1).max() < 1e-14, name
    assert (e[:, 0] >= 0).all(), name
    B = p[:, None, :] + np.einsum("nij,kj->nki", quat_to_rot(e), PARAMS.platform_points)
    leg = B - PARAMS.base_points
    plan = np.einsum("ki,nki->nk", PARAMS.revolute_axes, leg)
    length = np.linalg.norm(leg, axis=2) - traj.q
    assert np.abs(plan).max() <= TOL_CLOSURE, name
    assert np.abs(length).max() <= TOL_CLOSURE, name
    assert (p[:, 2] > 0).all(), f"{name}: platform above the base"
    np.testing.assert_array_equal(out[:, :4], np.column_stack([traj.t, traj.q]))


def test_kinematics_against_finite_differences():
    """Velocities and accelerations (pose, legs) vs central differences of the level below.

    Leg lengths are evaluated at t and t +- h (h = 1e-5 s) for 20 seeded times: truncation
    h^2 |x'''| / 6 ~ 1e-9, round-off eps |x| / h ~ 1e-11, so 1e-7 [m/s, rad/s, ...] is safe.
    """
    h, tol = 1e-5, 1e-7
    rng = np.random.default_rng(4)
    times = np.sort(rng.uniform(0.1, 1.9, 20))
    a, w, ph = 0.012, np.array([2.0, 3.0, 5.0]), np.array([0.3, 1.2, 2.5])

    def legs(t):
        arg = w * t[:, None] + ph
        return (0.3 + a * np.sin(arg), a * w * np.cos(arg), -a * w**2 * np.sin(arg))

    ks = []
    for s in (-1.0, 0.0, 1.0):
        t = times + s * h
        ks.append(kinematics(PARAMS, t, *legs(t)))
    km, k0, kp = ks
    fd = lambda key: (kp[key] - km[key]) / (2 * h)  # noqa: E731
    np.testing.assert_allclose(fd("p"), k0["v"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("v"), k0["a"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("omega"), k0["alpha"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("B"), k0["B_dot"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("B_dot"), k0["B_ddot"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("x"), k0["x_dot"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("x_dot"), k0["x_ddot"], atol=tol, rtol=0)
    # angular velocity from the rotation matrices: skew(omega) = R_dot R^T
    Wm = fd("R") @ np.swapaxes(k0["R"], 1, 2)
    omega_fd = np.stack([Wm[:, 2, 1], Wm[:, 0, 2], Wm[:, 1, 0]], axis=1)
    np.testing.assert_allclose(omega_fd, k0["omega"], atol=tol, rtol=0)
    # revolute rates: x_k = cos(beta) z + sin(beta) r_k turns by beta about u_k = z x r_k
    radial = PARAMS.base_points / PARAMS.base_radius
    ang = [np.arctan2(np.einsum("nki,ki->nk", k["x"], radial), k["x"][:, :, 2]) for k in ks]
    np.testing.assert_allclose((ang[2] - ang[0]) / (2 * h), k0["theta_dot"], atol=tol, rtol=0)
    np.testing.assert_allclose(fd("theta_dot"), k0["theta_ddot"], atol=tol, rtol=0)


def test_power_balance(case):
    """sum_k act_k d_k' = d/dt (T + V), T and V from the CoM motion of all 7 links, <= 1e-9 W."""
    name, traj, out, kin, g = case
    power_in = np.einsum("nk,nk->n", out[:, COL["act_1"]:COL["act_3"] + 1], traj.qd)
    dE = np.zeros_like(power_in)
    for b in bodies(kin):
        dE += b["m"] * np.einsum("ni,ni->n", b["v"], b["a"] + [0.0, 0.0, g])
        dE += np.einsum("ni,nij,nj->n", b["w"], b["I"], b["al"])
    assert np.abs(power_in - dE).max() <= TOL_POWER, name
    # the model's own d/dt (T + V) (used by the harness's energy rows) is the same
    assert np.abs(rps.energy_rate(PARAMS, traj) - dE).max() <= TOL_POWER, name


def test_newton_euler_every_body(case):
    """Newton and Euler (about the CoM) on all 7 bodies with the output wrenches, <= 1e-10.

    Lower leg k: rl_k at A_k and -pu_k at the upper rod's lower end; upper leg k: pu_k there
    and -sp_k at B_k; platform: sp_1..3 at B_1..3. Weights along -z.
    """
    name, traj, out, kin, g = case
    bs = {b["name"]: b for b in bodies(kin)}
    O_u = PARAMS.base_points + (traj.q - PARAMS.upper.length)[..., None] * kin["x"]
    loads = {b: [] for b in bs}
    for k in range(3):
        leg = str(k + 1)
        for joint, point, first, second in (
            ("rl", np.broadcast_to(PARAMS.base_points[k], O_u[:, k].shape), None, "lower"),
            ("pu", O_u[:, k], "lower", "upper"),
            ("sp", kin["B"][:, k], "upper", "platform"),
        ):
            f, m = wrench(out, joint, leg)
            other = "platform" if second == "platform" else f"{second} {leg}"
            loads[other].append((f, m, point))
            if first is not None:
                loads[f"{first} {leg}"].append((-f, -m, point))
    for bname, b in bs.items():
        F = sum(f for f, _, _ in loads[bname]) + b["m"] * np.array([0.0, 0.0, -g])
        Mc = sum(m + np.cross(pt - b["C"], f) for f, m, pt in loads[bname])
        Iw = np.einsum("nij,nj->ni", b["I"], b["w"])
        euler = np.einsum("nij,nj->ni", b["I"], b["al"]) + np.cross(b["w"], Iw)
        assert np.abs(F - b["m"] * b["a"]).max() <= TOL_WRENCH, f"{name}: Newton, {bname}"
        assert np.abs(Mc - euler).max() <= TOL_WRENCH, f"{name}: Euler, {bname}"


def test_joint_free_directions(case):
    """What a joint cannot carry, <= 1e-10: revolute k no moment about u_k; the spherical
    joints no moment; the prismatic joint's force along x_k is the actuator force (its only
    free direction, which the actuator fills); it carries every moment, the other forces."""
    name, traj, out, kin, _ = case
    for k in range(3):
        leg = str(k + 1)
        _, m_rl = wrench(out, "rl", leg)
        f_pu, _ = wrench(out, "pu", leg)
        _, m_sp = wrench(out, "sp", leg)
        assert np.abs(m_rl @ PARAMS.revolute_axes[k]).max() <= TOL_WRENCH, f"{name}: rl_{leg}"
        along = np.einsum("ni,ni->n", f_pu, kin["x"][:, k])
        assert np.abs(along - out[:, COL[f"act_{leg}"]]).max() <= TOL_WRENCH, f"{name}: pu_{leg}"
        assert np.abs(m_sp).max() <= TOL_WRENCH, f"{name}: sp_{leg}"


def test_static_home_pose_by_hand():
    """Level home pose at rest, g = 9.81: each leg's vertical plane is a symmetry plane.

    So the ball force of leg k on the platform is F_k = a r_k + c z (r_k radial): vertical
    balance of the platform gives c = m_p g / 3; moments about u_k of leg k (lower + upper, the
    actuator internal) give a; the legs' force balances then give every wrench.
    """
    P, g = PARAMS, 9.81
    d0 = P.home_leg_length
    h = np.sqrt(d0**2 - (P.base_radius - P.platform_radius) ** 2)
    m_l, m_u, m_p = P.lower.mass, P.upper.mass, P.platform_mass
    s_l, s_u = P.lower.com_distance, d0 - P.upper.com_distance  # CoM distances from A_k
    c = m_p * g / 3
    dr = P.platform_radius - P.base_radius  # radial offset B_k - A_k
    # moment about u_k = z x r_k of (rho r + zeta z) x (F_r r + F_z z) is (zeta F_r - rho F_z)
    a = (dr / d0 * g * (m_l * s_l + m_u * s_u) + dr * c) / h
    traj = tr.Trajectory.from_arrays("rps", [0.0], [[d0] * 3], np.zeros((1, 3)), np.zeros((1, 3)))
    out = rps.solve(P.with_gravity(g), traj)
    z = np.array([0.0, 0.0, 1.0])
    for k in range(3):
        leg = str(k + 1)
        r = P.base_points[k] / P.base_radius
        x = (dr * r + h * z) / d0
        F = a * r + c * z  # leg on platform
        pu_f = F + m_u * g * z
        L_u, c_u = P.upper.length, P.upper.com_distance
        pu_m = np.cross(L_u * x, F) + np.cross((L_u - c_u) * x, m_u * g * z)
        rl_f = pu_f + m_l * g * z
        rl_m = pu_m + np.cross((d0 - L_u) * x, pu_f) + np.cross(s_l * x, m_l * g * z)
        expect = {"sp": (F, np.zeros(3)), "pu": (pu_f, pu_m), "rl": (rl_f, rl_m)}
        for joint, (f, m) in expect.items():
            got_f, got_m = wrench(out, joint, leg)
            np.testing.assert_allclose(got_f[0], f, atol=TOL_WRENCH, rtol=0, err_msg=joint + leg)
            np.testing.assert_allclose(got_m[0], m, atol=TOL_WRENCH, rtol=0, err_msg=joint + leg)
        assert abs(out[0, COL[f"act_{leg}"]] - pu_f @ x) <= TOL_WRENCH
    np.testing.assert_allclose(out[0, COL["px"]:COL["e3"] + 1], [0, 0, h, 1, 0, 0, 0],
                               atol=1e-15, rtol=0)


def test_batch_row_equals_single_sample():
    """A one-sample call (solved from the home pose) equals that row of a batch call (solved
    warm-started along the trajectory): same branch, both closed to ~1e-16 m, so 1e-10."""
    traj = random_trajectory(5, n=120)
    batch = rps.solve(PARAMS, traj)
    for i in (0, 37, 119):
        one = tr.Trajectory.from_arrays("rps", traj.t[i:i + 1], traj.q[i:i + 1],
                                        traj.qd[i:i + 1], traj.qdd[i:i + 1])
        np.testing.assert_allclose(rps.solve(PARAMS, one)[0], batch[i], atol=TOL_WRENCH, rtol=0,
                                   err_msg=f"row {i}")


def test_gravity_override_and_superposition():
    """traj.gravity overrides params.gravity; the wrenches are affine in g (static + dynamic)."""
    traj = random_trajectory(6, n=50)
    out0 = rps.solve(PARAMS, tr.Trajectory.from_arrays("rps", traj.t, traj.q, traj.qd, traj.qdd,
                                                       gravity=0.0))
    np.testing.assert_allclose(out0, rps.solve(PARAMS.with_gravity(0.0), traj), atol=0, rtol=0)
    out9 = rps.solve(PARAMS, traj)
    out18 = rps.solve(PARAMS.with_gravity(2 * PARAMS.gravity), traj)
    np.testing.assert_allclose(out18 - out9, out9 - out0, atol=TOL_WRENCH, rtol=0)


def _traj(d, t=None):
    d = np.atleast_2d(np.asarray(d, dtype=float))
    t = np.arange(len(d)) * 0.01 if t is None else t
    return tr.Trajectory.from_arrays("rps", t, d, np.zeros_like(d), np.zeros_like(d))


@pytest.mark.parametrize("d, t_bad, leg", [
    ([[0.3, 0.3, 0.3], [0.3, 0.16, 0.3]], 0.01, "2"),  # d = L_upper: excluded
    ([[0.3, 0.3, 0.3], [0.3, 0.3, 0.3], [0.3, 0.3, 0.3600001]], 0.02, "3"),  # beyond L_l + L_u
    ([[0.1, 0.3, 0.3]], 0.0, "1"),
])
def test_leg_length_out_of_range(d, t_bad, leg):
    """Legs are admissible for L_upper < d_k <= L_lower + L_upper (0.16 < d_k <= 0.36 m)."""
    d = np.asarray(d)
    with pytest.raises(tr.WorkspaceError) as exc:
        rps.solve(PARAMS, _traj(d))
    assert exc.value.t == pytest.approx(t_bad) and exc.value.limb == leg, str(exc.value)


def test_cannot_assemble_names_time_and_leg():
    """Leg 1 shrinks from 0.30 to 0.20 m with legs 2, 3 at 0.30 m: the assembly folds (the
    closure Jacobian's sigma ratio falls to 0) near d1 = 0.23 m and there is none beyond; the
    error names the first sample without one, and every earlier sample does assemble."""
    t = np.linspace(0.0, 1.0, 101)
    d = np.column_stack([0.3 - 0.1 * t, np.full_like(t, 0.3), np.full_like(t, 0.3)])
    with pytest.raises(tr.WorkspaceError) as exc:
        rps.solve(PARAMS, _traj(d, t))
    err = exc.value
    assert err.t is not None and 0.5 < err.t < 0.8 and "assembled" in err.message, str(err)
    i = int(round(err.t * 100))
    out = rps.solve(PARAMS, _traj(d[:i], t[:i]))
    assert out.shape[0] == i


def test_singular_pose_threshold():
    """A pose whose sigma_min/sigma_max is below params.singular_tol is refused (time, leg).

    At d = (0.24, 0.30, 0.30) m the ratio is ~0.29 (approaching the fold of the test above);
    with the threshold raised to 0.35 that sample is reported, the earlier ones are not.
    """
    params = dataclasses.replace(PARAMS, singular_tol=0.35)
    d = np.array([[0.3, 0.3, 0.3], [0.27, 0.3, 0.3], [0.24, 0.3, 0.3]])
    with pytest.raises(tr.WorkspaceError) as exc:
        rps.solve(params, _traj(d))
    assert exc.value.t == pytest.approx(0.02) and "singular" in exc.value.message, str(exc.value)
    assert exc.value.limb in {"1", "2", "3"}


def test_cli_reports_workspace_error(tmp_path, run_cli):
    """The CLI error rule holds for the 3-RPS: exit 2, one line naming file, time, leg."""
    f = tmp_path / "legs.toml"
    f.write_text('mechanism = "rps"\n[time]\nstart = 0.0\nstop = 1.0\nstep = 0.1\n[motion]\n'
                 'd1 = "0.3"\nd2 = "0.3 - 0.25*t"\nd3 = "0.3"\n')
    status, out, err = run_cli("solve", "rps", f, "--out", tmp_path / "o.csv")
    assert status == 2 and not (tmp_path / "o.csv").exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "t=0.6 s" in lines[0], err
    assert "limb 2" in lines[0], err
