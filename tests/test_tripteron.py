"""Tripteron analytical model: engine-free checks of kinematics and Newton-Euler.

Physics checked:
* kinematics: each velocity is the time derivative of the position level, each acceleration
  that of the velocity level (5-point central differences of the model's own lower level);
  loop closure of the solved positions (|u_i| = u, |l_i| = l, R1 + u + l = r - c);
* power balance sum act_i pdot_i = d/dt (T + V) on eq. (71), dE/dt from the model's rates;
* Newton and Euler on every body (sliders along their rail, upper and lower links with their
  full inertia tensors and gyroscopic terms computed here, the EE), with the output wrenches;
* no moment about a joint's free axes (revolutes, the universal's two axes, the spherical);
* a single-sample call equals the batch row; frame covariance under a rigid rotation of the
  whole mechanism; unreachable and singular poses raise `WorkspaceError` naming time and limb.
Tolerance tiers: see `tripteron_cases`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import tripteron_cases as tc

from tripteron_rps import tripteron
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.tripteron.dynamics import kinematics, solve
from tripteron_rps.tripteron.kinematics import singularity_measure

CASES = ["eq71", "multisine0", "multisine1", "random0", "random1"]


def case(name):
    """(params, traj) of a named case; the multi-sines over 3 s, random states as 'time' labels."""
    p = tc.params()
    if name == "eq71":
        return p, tc.eq71_trajectory()
    if name.startswith("multisine"):
        t = np.linspace(0.0, 3.0, 1501)
        return p, tc.Trajectory.from_arrays("tripteron", t, *tc.multisine(int(name[-1]))(t))
    return p, tc.states_trajectory(*tc.random_states(int(name[-1])))


def variants():
    """Parameter variants that exercise every term: other branch, masses, CoM ratios, gravity."""
    p = tc.params()
    flipped = tuple(dataclasses.replace(limb, elbow_sign=-limb.elbow_sign) for limb in p.limbs)
    yield "default", p
    yield "other-branch", dataclasses.replace(p, limbs=flipped)
    yield "uneven", dataclasses.replace(
        p, upper=dataclasses.replace(p.upper, com_ratio=0.3, mass=2.7),
        lower=dataclasses.replace(p.lower, com_ratio=0.8, inertia_com=np.array([3e-3, 0.05, 0.02])),
        slider_mass=1.3, ee_mass=0.4, gravity=3.7)


def rot(axis_angle):
    """Rotation matrix of a rotation vector [rad] (Rodrigues)."""
    theta = np.linalg.norm(axis_angle)
    k = np.asarray(axis_angle) / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def link_inertia_world(link, axis_hat, rail):
    """Inertia tensor about the CoM [kg m^2], (N, 3, 3); principal axes (link, rail, normal)."""
    normal = np.cross(axis_hat, rail)
    frames = np.stack([axis_hat, np.broadcast_to(rail, axis_hat.shape), normal], axis=-1)
    return np.einsum("nij,j,nkj->nik", frames, link.inertia_com, frames)


@pytest.mark.parametrize("name", ["eq71", "multisine0", "multisine1"])
def test_velocity_and_acceleration_match_finite_differences(name):
    p = tc.params()
    t = np.linspace(0.1, 3.0, 301)
    motion = tc.eq71 if name == "eq71" else tc.multisine(int(name[-1]))
    e = np.array([limb.axis for limb in p.limbs])[:, None, :]

    def level(t_eval, which):
        k = kinematics(p, *motion(t_eval))
        pos = dict(p=k.p[..., None], r1=k.r1, r2=k.r2, q=k.q_ee, cu=k.com_u, cl=k.com_l, u=k.u,
                   l=k.l)
        vel = dict(p=k.pd[..., None], r1=k.pd[..., None] * e, r2=k.pd[..., None] * e
                   + k.omega_u[..., None] * np.cross(e, k.u), q=np.broadcast_to(
                       motion(t_eval)[1], k.q_ee.shape), cu=k.v_u, cl=k.v_l,
                   u=k.omega_u[..., None] * np.cross(e, k.u),
                   l=k.omega_l[..., None] * np.cross(e, k.l))
        acc = dict(p=k.pdd[..., None], cu=k.a_u, cl=k.a_l, wu=k.alpha_u[..., None],
                   wl=k.alpha_l[..., None])
        rates = dict(p=k.pd[..., None], cu=k.v_u, cl=k.v_l, wu=k.omega_u[..., None],
                     wl=k.omega_l[..., None])
        return {"pos": pos, "vel": vel, "acc": acc, "rates": rates}[which]

    vel = level(t, "vel")
    for key in vel:
        fd = tc.derivative5(lambda s, key=key: level(s, "pos")[key], t)
        err = np.abs(fd - vel[key]).max()
        assert err <= tc.TOL_FD, f"{name}: d/dt {key} vs its velocity: {err:.3e}"
    acc = level(t, "acc")
    for key in acc:
        fd = tc.derivative5(lambda s, key=key: level(s, "rates")[key], t)
        err = np.abs(fd - acc[key]).max()
        assert err <= tc.TOL_FD, f"{name}: d/dt {key} rate vs its acceleration: {err:.3e}"


@pytest.mark.parametrize("name", CASES)
def test_loop_closure_of_solved_positions(name):
    p, traj = case(name)
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    for vec, length in ((k.u, p.upper.length), (k.l, p.lower.length)):
        err = np.abs(np.linalg.norm(vec, axis=-1) - length).max()
        assert err <= tc.TOL_EXACT, f"{name}: link length error {err:.3e} m"
    err = np.abs(k.r1 + k.u + k.l - k.q_ee).max()
    assert err <= tc.TOL_EXACT, f"{name}: loop closure error {err:.3e} m"
    e = np.array([limb.axis for limb in p.limbs])[:, None, :]
    err = max(np.abs((k.u * e).sum(-1)).max(), np.abs((k.l * e).sum(-1)).max())
    assert err <= tc.TOL_EXACT, f"{name}: links not normal to their rails: {err:.3e} m"


def energy_rate(p, traj, g):
    """d/dt (T + V) [W] from the model's own rates (the library's `energy_rate`), gravity g."""
    return tripteron.energy_rate(p.with_gravity(g), dataclasses.replace(traj, gravity=None))


@pytest.mark.parametrize("pname,p", list(variants()))
@pytest.mark.parametrize("name", CASES)
def test_power_balance(name, pname, p):
    _, traj = case(name)
    out = solve(p, traj)
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    power = (tc.act(out) * k.pd).sum(0)
    err = np.abs(power - energy_rate(p, traj, p.gravity)).max()
    assert err <= tc.TOL_POWER, f"{name}/{pname}: power balance residual {err:.3e} W"


def test_power_balance_eq71_trajectory_gravity_override():
    p = tc.params()
    traj = tc.eq71_trajectory(gravity=0.0)
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    err = np.abs((tc.act(solve(p, traj)) * k.pd).sum(0) - energy_rate(p, traj, 0.0)).max()
    assert err <= tc.TOL_POWER, f"eq71, g = 0 from the trajectory: residual {err:.3e} W"


@pytest.mark.parametrize("pname,p", list(variants()))
@pytest.mark.parametrize("name", CASES)
def test_newton_euler_on_every_body(name, pname, p):
    _, traj = case(name)
    out = solve(p, traj)
    k = kinematics(p, traj.q, traj.qd, traj.qdd)
    g_vec = np.array([0.0, 0.0, -p.gravity])
    f = {j: tc.columns(out, f"{j}_f") for j in ("pu", "ul", "le")}
    m = {j: tc.columns(out, f"{j}_m") for j in ("pu", "ul", "le")}
    tag = f"{name}/{pname}"
    for i, limb in enumerate(p.limbs):
        e = limb.axis
        # Slider, along its rail (the rail's reaction is normal to it): act e - F_pu + m g.
        res = tc.act(out)[i] - f["pu"][i] @ e + p.slider_mass * (g_vec @ e - k.pdd[i])
        assert np.abs(res).max() <= tc.TOL_WRENCH, f"{tag}: slider {limb.name} Newton"
        bodies = (("upper", p.upper, "pu", "ul", k.r1[i], k.r2[i], k.com_u[i], k.a_u[i],
                   k.u_hat[i], k.omega_u[i], k.alpha_u[i]),
                  ("lower", p.lower, "ul", "le", k.r2[i], k.q_ee[i], k.com_l[i], k.a_l[i],
                   k.l_hat[i], k.omega_l[i], k.alpha_l[i]))
        for body, link, j_in, j_out, p_in, p_out, com, acc, axis_hat, w, wd in bodies:
            res = f[j_in][i] - f[j_out][i] + link.mass * (g_vec - acc)
            assert np.abs(res).max() <= tc.TOL_WRENCH, f"{tag}: {body} {limb.name} Newton"
            inertia = link_inertia_world(link, axis_hat, e)
            omega, omega_d = w[:, None] * e, wd[:, None] * e
            h_dot = (np.einsum("nij,nj->ni", inertia, omega_d)
                     + np.cross(omega, np.einsum("nij,nj->ni", inertia, omega)))
            res = (m[j_in][i] - m[j_out][i] + np.cross(p_in - com, f[j_in][i])
                   - np.cross(p_out - com, f[j_out][i]) - h_dot)
            assert np.abs(res).max() <= tc.TOL_WRENCH, f"{tag}: {body} {limb.name} Euler"
    # End-effector: translation only, so dH/dt = 0 whatever its inertia.
    res = f["le"].sum(0) + p.ee_mass * (g_vec - traj.qdd)
    assert np.abs(res).max() <= tc.TOL_WRENCH, f"{tag}: EE Newton"
    res = (m["le"] + np.cross(k.q_ee - traj.q, f["le"])).sum(0)
    assert np.abs(res).max() <= tc.TOL_WRENCH, f"{tag}: EE Euler about r"


@pytest.mark.parametrize("name", CASES)
def test_no_moment_about_free_joint_axes(name):
    p, traj = case(name)
    out = solve(p, traj)
    m = {j: tc.columns(out, f"{j}_m") for j in ("pu", "ul", "le")}
    e_x, e_y, e_z = (limb.axis for limb in p.limbs)
    free = {"le_x": [e_x, e_y], "le_y": [np.eye(3)[a] for a in range(3)], "le_z": [e_z]}
    for limb in p.limbs:
        free[f"pu_{limb.name}"] = free[f"ul_{limb.name}"] = [limb.axis]
    for key, axes in free.items():
        joint, limb = key.split("_")
        moment = m[joint][tc.LIMBS.index(limb)]
        for axis in axes:
            err = np.abs(moment @ axis).max()
            assert err <= tc.TOL_WRENCH, f"{name}: {key} moment about free axis {axis}: {err:.3e}"
    # The constrained components are not trivially zero (the check above is not vacuous).
    assert np.abs(m["le"][0] @ e_z).max() > 1e-3 and np.abs(m["le"][2] @ e_x).max() > 1e-3


def test_single_sample_equals_batch_row():
    p = tc.params()
    traj = tc.states_trajectory(*tc.random_states(11, 9000))  # spans several solve blocks
    batch = solve(p, traj)
    for n in (0, 1, 777, 4095, 4096, 8192, len(traj.t) - 1):
        one = tc.Trajectory.from_arrays("tripteron", traj.t[n:n + 1], traj.q[n:n + 1],
                                        traj.qd[n:n + 1], traj.qdd[n:n + 1])
        row = solve(p, one)
        assert row.shape == (1, batch.shape[1])
        err = np.abs(row[0] - batch[n]).max()
        assert err <= tc.TOL_EXACT, f"random11 sample {n}: single call differs by {err:.3e}"


def test_output_layout_and_inputs():
    p, traj = case("eq71")
    out = solve(p, traj)
    assert out.shape == (len(traj.t), len(tc.TRIPTERON_COLUMNS))
    np.testing.assert_array_equal(out[:, 0], traj.t)
    np.testing.assert_array_equal(out[:, 1:4], traj.q)
    assert np.isfinite(out).all()


def test_frame_covariance_under_rigid_rotation():
    """Rotating the whole mechanism and motion (gravity off) rotates every force and moment."""
    p0 = tc.params(gravity=0.0)
    rmat = rot([0.3, -0.7, 0.5])
    limbs = tuple(dataclasses.replace(limb, axis=rmat @ limb.axis, b=rmat @ limb.b,
                                      c=rmat @ limb.c) for limb in p0.limbs)
    p1 = dataclasses.replace(p0, limbs=limbs)
    r, rd, rdd = tc.random_states(7, 500)
    out0 = solve(p0, tc.states_trajectory(r, rd, rdd))
    out1 = solve(p1, tc.states_trajectory(r @ rmat.T, rd @ rmat.T, rdd @ rmat.T))
    np.testing.assert_allclose(tc.act(out1), tc.act(out0), rtol=0, atol=tc.TOL_WRENCH)
    for prefix in ("pu_f", "pu_m", "ul_f", "ul_m", "le_f", "le_m"):
        err = np.abs(tc.columns(out1, prefix) - tc.columns(out0, prefix) @ rmat.T).max()
        assert err <= tc.TOL_WRENCH, f"rotated mechanism: {prefix} not covariant, {err:.3e}"


@pytest.mark.parametrize("limb,pose,kind", [
    ("x", [0.7, 1.0, 0.2], "out of reach"),     # |lambda_x| = 0.92 m > u + l = 0.835 m
    ("y", [1.05, 0.4, 0.093], "out of reach"),  # |lambda_y| = 0.03 m < |u - l| = 0.051 m
    ("z", [0.7, -0.1, 0.2], "out of reach"),    # |lambda_z| = 0.886 m > u + l
])
def test_unreachable_pose_names_time_and_limb(limb, pose, kind):
    p, traj = case("eq71")
    q = traj.q.copy()
    q[1234:1300] = pose
    bad = tc.Trajectory.from_arrays("tripteron", traj.t, q, traj.qd, traj.qdd)
    with pytest.raises(WorkspaceError) as info:
        solve(p, bad)
    err = info.value
    assert err.limb == limb and err.t == pytest.approx(traj.t[1234], abs=1e-15), str(err)
    assert kind in err.message and f"t=1.234 s: limb {limb}: " in str(err)


def test_singular_elbow_names_time_and_limb():
    p = tc.params()
    lim = p.limbs[2]  # the z limb, stretched straight: |lambda| = u + l (1 - 1e-14)
    direction = np.array([-0.6, -0.8, 0.0])
    reach = (p.upper.length + p.lower.length) * (1 - 1e-14)
    r_bad = lim.b + lim.c + reach * direction + 0.2 * lim.axis
    r, rd, rdd = tc.random_states(3, 20)
    r[[13, 17]] = r_bad
    with pytest.raises(WorkspaceError) as info:
        solve(p, tc.states_trajectory(r, rd, rdd))
    assert info.value.limb == "z" and info.value.t == 13.0 and "singular" in info.value.message
    # A raised threshold makes an ordinary pose singular, and the first bad sample is named.
    measure = singularity_measure(p, r[:13])  # (samples, limbs)
    worst = np.unravel_index(np.argmin(measure), measure.shape)
    threshold = float(measure[worst]) * (1 + 1e-9)
    with pytest.raises(WorkspaceError) as info:
        solve(dataclasses.replace(p, singular_tol=threshold), tc.states_trajectory(r, rd, rdd))
    assert (info.value.limb, info.value.t) == (tc.LIMBS[worst[1]], float(worst[0]))
