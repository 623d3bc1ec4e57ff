"""Pinocchio engine: closed-loop kinematics, inverse dynamics and joint wrenches.

Tolerance tiers (round-off of double-precision rigid-body models, values <= ~200 N, <= 1.2 m):
`CLOSURE` 1e-12 m (the engines' bound), `ROUNDOFF` 1e-10 N / N m / W (Newton-Euler and power
balance on the engine's own outputs), `GATE_RMSE` 1e-10 and `GATE_MAX` 1e-9 (agreement between
models, validate/gates.toml), `FD` for central differences (error O(h^2) with h stated in the
test).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from reference import closure_rows as rows
from tripteron_cases import eq71

import tripteron_rps as tr
from tripteron_rps.columns import COLUMNS, column_groups
from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines import modelgen
from tripteron_rps.engines.pinocchio_engine import inverse as engine
from tripteron_rps.engines.pinocchio_engine import system as pin_system
from tripteron_rps.geometry.spatial import quat_to_rot

TRAJECTORIES = Path(__file__).resolve().parent.parent / "validate" / "trajectories"
CLOSURE = 1e-12  # [m]
ROUNDOFF = 1e-10  # [N, N m, W]
GATE_RMSE, GATE_MAX = 1e-10, 1e-9  # [N, N m]
CASES = [(p.stem, v) for p in sorted(TRAJECTORIES.glob("*.toml"))
         if p.stem.split("_")[0] in ("tripteron", "rps")  # the papers' mechanisms only
         for v in (("modified", "original") if p.stem.startswith("tripteron") else ("modified",))]


@functools.cache
def _solve(stem, variant):
    traj = tr.load_trajectory(TRAJECTORIES / f"{stem}.toml")
    params = tr.load_params(traj.mechanism)
    return traj, params, engine.solve_detailed(params, traj, variant)


def _table(stem, variant):
    traj, _, res = _solve(stem, variant)
    return {c: res.table[:, i] for i, c in enumerate(COLUMNS[traj.mechanism])}


def _vec(table, prefix, kind="f"):
    return np.stack([table[f"{prefix}_{kind}{c}"] for c in "xyz"], axis=1)


@pytest.mark.parametrize(("stem", "variant"), CASES)
def test_closure_rates_and_least_squares(stem, variant):
    """Closures <= 1e-12 m, J_c qd = 0, the rnea torques with the multipliers equal S tau, and the
    rank report: full rank except the original Tripteron (3 redundant rotations)."""
    traj, params, res = _solve(stem, variant)
    assert res.closure_residual.max() <= CLOSURE, stem
    assert res.velocity_residual.max() <= CLOSURE, stem
    assert res.tau_residual.max() <= ROUNDOFF and res.lstsq_residual.max() <= ROUNDOFF, stem
    n_rows = sum(c.n_rows for c in modelgen.closures(params, variant))
    nv = res.v.shape[1]
    if variant == "original":
        assert set(res.constraint_rank) == {n_rows - 3} and set(res.rank) == {nv}, stem
        assert res.null_force.max() <= ROUNDOFF, "forces must not depend on the self-stress"
        assert "rank 7 (3 redundant)" in res.summary() and "null space 3" in res.summary()
    else:
        assert set(res.constraint_rank) == {n_rows} and set(res.rank) == {3 + n_rows}, stem
    assert np.isfinite(res.cond).all() and res.cond.max() < 1e3, stem


@pytest.mark.parametrize(("stem", "variant"), CASES)
def test_agrees_with_the_analytical_model(stem, variant):
    """Round-off gate: every column group, RMSE <= 1e-10 and max <= 1e-9 against the analytical
    model (the original Tripteron: act and forces only; its moments are indeterminate)."""
    traj, params, res = _solve(stem, variant)
    module = __import__(f"tripteron_rps.{traj.mechanism}", fromlist=["solve"])
    ref = module.solve(params, traj)
    cols = COLUMNS[traj.mechanism]
    for group, names in column_groups(traj.mechanism).items():
        if variant == "original" and group.endswith("_moment"):
            continue
        idx = [cols.index(c) for c in names]
        diff = res.table[:, idx] - ref[:, idx]
        rmse, worst = np.sqrt(np.mean(diff**2)), np.abs(diff).max()
        assert rmse <= GATE_RMSE and worst <= GATE_MAX, f"{stem} {variant} {group}: {rmse:.2e}"
    np.testing.assert_allclose(res.table[:, 1:4], ref[:, 1:4], atol=CLOSURE, err_msg=stem)


def test_tree_identities_at_engine_states():
    """Pinocchio's tree: nonLinearEffects == rnea(q, qd, 0), rnea == M qdd + h, M = M^T > 0."""
    for stem, variant in (("tripteron_paper_eq71", "modified"), ("rps_smooth", "modified")):
        _, params, res = _solve(stem, variant)
        model = pin_system.pinocchio_system(params, variant).model
        data = model.createData()
        for i in np.linspace(0, len(res.q) - 1, 7).astype(int):
            q, v, a = res.q[i], res.v[i], res.a[i]
            h = pin.nonLinearEffects(model, data, q, v).copy()
            np.testing.assert_allclose(h, pin.rnea(model, data, q, v, 0 * v), atol=ROUNDOFF)
            mass = pin.crba(model, data, q).copy()
            mass = np.triu(mass) + np.triu(mass, 1).T
            np.testing.assert_allclose(pin.rnea(model, data, q, v, a), mass @ a + h,
                                       atol=ROUNDOFF, err_msg=f"{stem} sample {i}")
            assert np.linalg.eigvalsh(mass).min() > 0, stem


def _closure_case():
    """Tripteron frames with every closure kind, at a perturbed (unassembled) configuration."""
    params = tr.load_params("tripteron")
    system = pin_system.pinocchio_system(params, "modified")
    rng = np.random.default_rng(4)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    if np.linalg.det(rot) < 0:
        rot[:, 0] *= -1
    kinds = ["point", "universal", "revolute", "weld"]
    closures = [cl.Closure(k, k, "lower_y", "end_effector", rng.normal(size=3) * 0.1, rot,
                           rng.normal(size=3) * 0.1, rot.T) for k in kinds]
    model = system.model
    ids = []
    for c in closures:
        for body, pos, r in ((c.body_a, c.pos_a, c.rot_a), (c.body_b, c.pos_b, c.rot_b)):
            bf = model.frames[model.getFrameId(body, pin.FrameType.BODY)]
            ids.append(model.addFrame(pin.Frame(f"t_{c.name}_{body}", bf.parentJoint,
                                                bf.placement * pin.SE3(r, pos),
                                                pin.FrameType.OP_FRAME)))
    q = system.q_of(modelgen.tripteron_assembly(params, [0.7, 0.4, 0.2])) + 0.05 * rng.normal(
        size=model.nq)
    return model, closures, ids, q, rng.normal(size=model.nv)


def _eval(model, data, closures, ids, q, v=None):
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    if v is not None:
        pin.forwardKinematics(model, data, q, v, 0 * v)
    frames = []
    for fid in ids:
        o = data.oMf[fid]
        f = rows.FrameKinematics(o.translation.copy(), o.rotation.copy(),
                               pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED))
        if v is not None:
            f.drift = pin.getFrameClassicalAcceleration(model, data, fid,
                                                        pin.LOCAL_WORLD_ALIGNED).vector.copy()
        frames.append(f)
    return frames[0::2], frames[1::2]


def test_closure_jacobian_and_drift_match_finite_differences():
    """closed_loop rows of every kind: J_c qd = dc/dt and J_c' qd = d(J_c qd)/dt at qdd = 0,
    against central differences along q(t) = q + t qd (h = 1e-6: error ~1e-12 + 1e-10 round-off).
    """
    model, closures, ids, q, v = _closure_case()
    data, h, fd_tol = model.createData(), 1e-6, 1e-8
    fa, fb = _eval(model, data, closures, ids, q, v)
    jac, drift = rows.jacobian(closures, fa, fb), rows.drift(closures, fa, fb, v)
    plus = _eval(model, data, closures, ids, pin.integrate(model, q, h * v))
    minus = _eval(model, data, closures, ids, pin.integrate(model, q, -h * v))
    dc = (rows.residual(closures, *plus) - rows.residual(closures, *minus)) / (2 * h)
    np.testing.assert_allclose(jac @ v, dc, atol=fd_tol)
    djv = (rows.jacobian(closures, *plus) @ v - rows.jacobian(closures, *minus) @ v) / (2 * h)
    np.testing.assert_allclose(drift, djv, atol=fd_tol * 10)
    assert [c.n_rows for c in closures] == [3, 4, 5, 6]


@functools.cache
def _model(mechanism, variant):
    return pin_system.pinocchio_system(tr.load_params(mechanism), variant).model


def test_closure_set_equals_the_per_frame_rows():
    """The engine's array fast path (`ClosureSet`, batched drift) computes exactly the rows of
    the finite-difference-checked per-frame functions, on random frames of every kind."""
    rng = np.random.default_rng(7)
    kinds = ["point", "universal", "revolute", "weld", "point"]
    closures = [cl.Closure(f"c{i}", k, "a", "b", np.zeros(3), np.eye(3), np.zeros(3))
                for i, k in enumerate(kinds)]
    k, nv, n = len(kinds), 9, 4
    rots = np.linalg.qr(rng.normal(size=(n, 2, k, 3, 3)))[0]
    rots[..., 0] *= np.sign(np.linalg.det(rots))[..., None]
    pos, jac = rng.normal(size=(n, 2, k, 3)), rng.normal(size=(n, 2, k, 6, nv))
    acc, qd = rng.normal(size=(n, 2, k, 6)), rng.normal(size=(n, nv))
    cs = cl.ClosureSet(closures)
    omega = np.einsum("nskiv,nv->nski", jac[:, :, :, 3:], qd)
    batch = cs.drift_batch(rots[:, 0], acc[:, 0], omega[:, 0], rots[:, 1], acc[:, 1], omega[:, 1])
    for i in range(n):
        fa, fb = ([rows.FrameKinematics(pos[i, s, j], rots[i, s, j], jac[i, s, j], acc[i, s, j])
                   for j in range(k)] for s in (0, 1))
        res, jc = cs.stacked_rows(pos[i].reshape(2 * k, 3), rots[i].reshape(2 * k, 3, 3),
                                  jac[i].reshape(2 * k, 6, nv))
        np.testing.assert_allclose(res, rows.residual(closures, fa, fb), atol=ROUNDOFF)
        np.testing.assert_allclose(jc, rows.jacobian(closures, fa, fb), atol=ROUNDOFF)
        ref = rows.drift(closures, fa, fb, qd[i])
        np.testing.assert_allclose(batch[i], ref, atol=ROUNDOFF)


def _bodies(params, variant, q, v, a):
    """Per body: mass, CoM, CoM velocity and acceleration, omega, alpha, inertia (world)."""
    model = _model(params.mechanism, variant)
    data = model.createData()
    pin.forwardKinematics(model, data, q, v, a)
    out = {}
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        if inertia.mass == 0.0:
            continue
        at_com = pin.SE3(np.eye(3), inertia.lever)
        rot = data.oMi[j].rotation
        vel = pin.getFrameVelocity(model, data, j, at_com, pin.LOCAL_WORLD_ALIGNED)
        acc = pin.getFrameClassicalAcceleration(model, data, j, at_com, pin.LOCAL_WORLD_ALIGNED)
        alpha = pin.getFrameAcceleration(model, data, j, at_com, pin.LOCAL_WORLD_ALIGNED).angular
        body = model.frames[[f.parentJoint == j and f.type == pin.FrameType.BODY
                             for f in model.frames].index(True)].name
        out[body] = dict(m=inertia.mass, c=data.oMi[j].act(inertia.lever), v=vel.linear,
                         a=acc.linear, w=vel.angular, al=alpha,
                         inertia=rot @ inertia.inertia @ rot.T, origin=data.oMi[j].translation)
    return out, model, data


def _residual(body, g, loads):
    """Newton and Euler residuals (about the CoM) of a body under (force, moment, point) loads."""
    force = body["m"] * np.array([0.0, 0.0, -g])
    moment = np.zeros(3)
    for f, m, p in loads:
        force = force + f
        moment = moment + m + np.cross(p - body["c"], f)
    inertia = body["inertia"]
    euler = inertia @ body["al"] + np.cross(body["w"], inertia @ body["w"])
    return force - body["m"] * body["a"], moment - euler


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_tripteron_newton_euler_per_body_and_free_axes(variant):
    """Every link and the end-effector balance the engine's output wrenches (world, about the
    section-5 points) to round-off; the moments a joint cannot carry vanish; the slider's rail
    direction balances act_i (tilted-circle trajectory, every 50th sample)."""
    traj, params, res = _solve("tripteron_tilted_circle", variant)
    table = _table("tripteron_tilted_circle", variant)
    g = params.gravity
    for i in range(0, len(traj), 50):
        bodies, model, data = _bodies(params, variant, res.q[i], res.v[i], res.a[i])
        r = np.array([table[k][i] for k in "XYZ"])
        ee_loads = []
        for limb in params.limbs:
            n, e = limb.name, limb.axis
            w = {j: (_vec(table, f"{j}_{n}")[i], _vec(table, f"{j}_{n}", "m")[i])
                 for j in ("pu", "ul", "le")}
            r1 = data.oMi[model.getJointId(f"pu_{n}")].translation
            r2 = data.oMi[model.getJointId(f"ul_{n}")].translation
            ee_joint = r - limb.c
            checks = {
                f"upper_{n}": [(*w["pu"], r1), (-w["ul"][0], -w["ul"][1], r2)],
                f"lower_{n}": [(*w["ul"], r2), (-w["le"][0], -w["le"][1], ee_joint)],
            }
            for body, loads in checks.items():
                fr, mr = _residual(bodies[body], g, loads)
                assert max(np.abs(fr).max(), np.abs(mr).max()) <= ROUNDOFF, f"{body} t={i}"
            slider = bodies[f"slider_{n}"]
            along = (table[f"act_{n}"][i] * e - w["pu"][0] - slider["m"] * np.array([0, 0, g])
                     - slider["m"] * slider["a"]) @ e
            assert abs(along) <= ROUNDOFF, f"slider_{n} t={i}"
            for j in ("pu", "ul"):
                assert abs(w[j][1] @ e) <= ROUNDOFF, f"{j}_{n} moment about its axis"
            ee_loads.append((*w["le"], ee_joint))
        fr, mr = _residual(bodies["end_effector"], g, ee_loads)
        assert max(np.abs(fr).max(), np.abs(mr).max()) <= ROUNDOFF, f"EE t={i}"
        m_le = {n: _vec(table, f"le_{n}", "m")[i] for n in "xyz"}
        axes = {limb.name: limb.axis for limb in params.limbs}
        if variant == "modified":  # universal (moment along e_x x e_y), spherical, revolute
            free = [(m_le["x"], axes["x"]), (m_le["x"], axes["y"]), (m_le["z"], axes["z"])]
            assert np.abs(m_le["y"]).max() <= ROUNDOFF
        else:
            free = [(m_le[n], axes[n]) for n in "xyz"]
        assert max(abs(m @ ax) for m, ax in free) <= ROUNDOFF, f"EE joint free axes t={i}"


def test_rps_newton_euler_per_body_and_free_axes():
    """3-RPS legs and platform balance the engine's wrenches; rl carries no moment about t_k,
    sp no moment, the prismatic force along the leg equals act_k."""
    traj, params, res = _solve("rps_smooth", "modified")
    table = _table("rps_smooth", "modified")
    g = params.gravity
    for i in range(0, len(traj), 40):
        bodies, model, data = _bodies(params, "modified", res.q[i], res.v[i], res.a[i])
        pos = np.array([table[k][i] for k in ("px", "py", "pz")])
        rot = quat_to_rot(np.array([table[f"e{k}"][i] for k in range(4)]))
        plat_loads = []
        for k in range(3):
            leg = str(k + 1)
            w = {j: (_vec(table, f"{j}_{leg}")[i], _vec(table, f"{j}_{leg}", "m")[i])
                 for j in ("rl", "pu", "sp")}
            a_k, b_k = params.base_points[k], pos + rot @ params.platform_points[k]
            low_end = data.oMi[model.getJointId(f"pu_{leg}")].translation
            x_k = (b_k - a_k) / np.linalg.norm(b_k - a_k)
            checks = {f"lower_{leg}": [(*w["rl"], a_k), (-w["pu"][0], -w["pu"][1], low_end)],
                      f"upper_{leg}": [(*w["pu"], low_end), (-w["sp"][0], -w["sp"][1], b_k)]}
            for body, loads in checks.items():
                fr, mr = _residual(bodies[body], g, loads)
                assert max(np.abs(fr).max(), np.abs(mr).max()) <= ROUNDOFF, f"{body} t={i}"
            assert abs(w["rl"][1] @ params.revolute_axes[k]) <= ROUNDOFF
            assert np.abs(w["sp"][1]).max() <= ROUNDOFF
            assert abs(w["pu"][0] @ x_k - table[f"act_{leg}"][i]) <= ROUNDOFF
            assert abs(np.linalg.norm(b_k - a_k) - table[f"d{leg}"][i]) <= CLOSURE
            plat_loads.append((*w["sp"], b_k))
        fr, mr = _residual(bodies["platform"], g, plat_loads)
        assert max(np.abs(fr).max(), np.abs(mr).max()) <= ROUNDOFF, f"platform t={i}"


@pytest.mark.parametrize("stem", ["tripteron_paper_eq71", "rps_paper_literal_gravity"])
def test_power_balance(stem):
    """sum act_i * (actuated rate) = dE/dt = sum_bodies m a_c.v_c + w.(I al + w x I w) + m g v_cz,
    from the engine's own rates, every 25th sample: <= 1e-10 W (no friction, ideal joints)."""
    traj, params, res = _solve(stem, "modified")
    act = [c for c in COLUMNS[traj.mechanism] if c.startswith("act_")]
    axes = (np.array([limb.axis for limb in params.limbs]) if traj.mechanism == "tripteron"
            else np.eye(3))
    rates = traj.qd @ axes.T
    for i in range(0, len(traj), 25):
        bodies, _, _ = _bodies(params, "modified", res.q[i], res.v[i], res.a[i])
        de_dt = sum(b["m"] * (b["a"] + [0.0, 0.0, params.gravity]) @ b["v"]
                    + b["w"] @ (b["inertia"] @ b["al"] + np.cross(b["w"], b["inertia"] @ b["w"]))
                    for b in bodies.values())
        power = sum(res.table[i, COLUMNS[traj.mechanism].index(c)] * rates[i, k]
                    for k, c in enumerate(act))
        assert abs(power - de_dt) <= ROUNDOFF, f"{stem} sample {i}: {power - de_dt:.2e} W"


def test_rates_match_finite_differences_of_the_closed_configurations():
    """The engine's qd and qdd (constraint Jacobian + drift) equal central differences of its
    Newton-solved q and qd at t0 -+ h, h = 1e-4 s (eq. (71)): error ~h^2 |q'''| ~ 1e-8."""
    h, t0, fd_tol = 1e-4, 0.9, 1e-7
    t = np.array([t0 - h, t0, t0 + h])
    traj = tr.Trajectory.from_arrays("tripteron", t, *eq71(t))
    params = tr.load_params("tripteron")
    res = engine.solve_detailed(params, traj, "modified")
    model = pin_system.pinocchio_system(params, "modified").model
    v_fd = pin.difference(model, res.q[0], res.q[2]) / (2 * h)
    np.testing.assert_allclose(res.v[1], v_fd, atol=fd_tol)
    np.testing.assert_allclose(res.a[1], (res.v[2] - res.v[0]) / (2 * h), atol=fd_tol * 10)


def test_single_sample_equals_the_batch_row():
    """A one-sample call (cold start from the yaml branch) reproduces row k of the warm-started
    batch: the assembly is unique in the branch, so only round-off differs."""
    traj, params, res = _solve("tripteron_paper_eq71", "modified")
    k = 1234
    one = tr.Trajectory.from_arrays("tripteron", traj.t[k:k + 1], traj.q[k:k + 1],
                                    traj.qd[k:k + 1], traj.qdd[k:k + 1])
    np.testing.assert_allclose(engine.solve(params, one), res.table[k:k + 1], atol=ROUNDOFF)


def test_original_variant_forces_unique_moments_minimum_norm():
    """Original Tripteron: act and joint forces equal the modified mechanism's; the modified
    moments are one equilibrium of the original, so the two differ by the three self-stress
    couples only (j through limbs x and z, k through x and y, i through y and z), and the
    original's are orthogonal to them (minimum sum of squared norms)."""
    t_mod, t_org = _table("tripteron_paper_eq71", "modified"), _table("tripteron_paper_eq71",
                                                                      "original")
    for c in COLUMNS["tripteron"]:
        if not c.endswith(("_mx", "_my", "_mz")):
            np.testing.assert_allclose(t_org[c], t_mod[c], atol=GATE_MAX, err_msg=c)
    joints = [f"{j}_{n}" for j in ("pu", "ul", "le") for n in "xyz"]
    m_mod = np.stack([_vec(t_mod, j, "m") for j in joints], axis=1)  # (N, 9, 3)
    m_org = np.stack([_vec(t_org, j, "m") for j in joints], axis=1)
    limb_of = np.array(["xyz".index(j[-1]) for j in joints])
    patterns = []
    for axis, (plus, minus) in ((1, (0, 2)), (2, (0, 1)), (0, (1, 2))):
        p = np.zeros((9, 3))
        p[limb_of == plus, axis], p[limb_of == minus, axis] = 1.0, -1.0
        patterns.append(p.ravel())
    basis = np.array(patterns).T  # (27, 3)
    diff = (m_org - m_mod).reshape(len(m_org), -1)
    coef = np.linalg.lstsq(basis, diff.T, rcond=None)[0]
    np.testing.assert_allclose(basis @ coef, diff.T, atol=GATE_MAX)
    assert np.abs(m_org.reshape(len(m_org), -1) @ basis).max() <= GATE_MAX
    assert np.all((m_org**2).sum(axis=(1, 2)) <= (m_mod**2).sum(axis=(1, 2)) + GATE_MAX)


def test_unreachable_and_singular_poses_name_time_and_limb():
    """Workspace errors (the CLI error format): the first bad sample's time and the limb."""
    t = np.arange(6) * 0.01
    q, qd, qdd = eq71(t)
    q[3:, 1] = 1.1  # [m] Y: the x limb cannot reach (|lambda_x| > u + l), y and z can
    traj = tr.Trajectory.from_arrays("tripteron", t, q, qd, qdd)
    with pytest.raises(tr.WorkspaceError) as exc:
        engine.solve(tr.load_params("tripteron"), traj)
    assert exc.value.t == pytest.approx(t[3]) and exc.value.limb == "x"
    # x limb stretched straight at sample 4: lambda_x = (0, Y - 0.09, Z - 0.063) of length
    # u + l = 0.835 m (elbow angle 0: singular) while y and z stay inside their reach
    q = np.tile([0.7, 0.8, 0.063], (6, 1))
    q[:, 1] = [0.80, 0.85, 0.90, 0.92, 0.925, 0.925]
    straight = tr.Trajectory.from_arrays("tripteron", t, q, 0 * q, 0 * q)
    with pytest.raises(tr.WorkspaceError, match="singular|reach") as exc:
        engine.solve(tr.load_params("tripteron"), straight)
    assert exc.value.t == pytest.approx(t[4]) and exc.value.limb == "x", str(exc.value)
    d = np.full((6, 3), 0.3)
    d[2, 1] = 0.15  # [m] leg 2 shorter than L_upper
    legs = tr.Trajectory.from_arrays("rps", t, d, 0 * d, 0 * d)
    with pytest.raises(tr.WorkspaceError) as exc:
        engine.solve(tr.load_params("rps"), legs)
    assert exc.value.t == pytest.approx(t[2]) and exc.value.limb == "2"
