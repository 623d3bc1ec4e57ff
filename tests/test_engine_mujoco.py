"""The MuJoCo engine: its MJCF models and its closed-loop inverse dynamics.

What is checked, and why the tolerances are what they are:

* The MJCF files in models/<mech>/generated/ are what `mjcf.py` builds from the yaml (current);
  every model compiles and steps without a MuJoCo warning.
* Masses, inertias about the points and axes the yaml states them in, and joint placements of
  the compiled MuJoCo model equal the yaml to `PLACEMENT` (1e-12, in kg, kg m^2, m or unit
  vectors): the numbers pass through rpy strings, quaternions and MuJoCo's eigen-decomposition
  of the inertia, each exact to a few ulp.
* Closure residual of the engine's Newton <= `CLOSURE` (1e-12 m), the engines' bound.
* MuJoCo's own bookkeeping closes: with the multipliers in `efc_force`, `cfrc_int` projected on
  each tree joint's axis is the actuator force (actuated) or zero (passive), and the hinge
  joints carry no moment about their axes; Newton's and Euler's laws hold for the EE and the
  platform with the output wrenches. Round-off tier `FORCE_ROUNDOFF` (1e-10 N, N m).
* Agreement with the analytical models on every trajectory of validate/trajectories/: RMSE
  <= 1e-10 and max abs <= 1e-9 per column group (the round-off gate), and with Pinocchio.
* The over-constrained Tripteron: J_c 12 rows of rank 9 (3 redundant rotations), actuator and
  joint forces equal to the modified mechanism's, moments stationary along the self-stress
  directions (minimum norm).
"""

from __future__ import annotations

import glob
from pathlib import Path

import mujoco
import numpy as np
import pytest
from reference import mujoco_sample as ms

from tripteron_rps.columns import COLUMNS, column_groups
from tripteron_rps.engines import modelgen
from tripteron_rps.engines.mujoco_engine import build as mjcf
from tripteron_rps.engines.mujoco_engine import forward as mf
from tripteron_rps.engines.mujoco_engine import inverse as mj
from tripteron_rps.errors import WorkspaceError
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import Trajectory, load_trajectory

ROOT = Path(__file__).resolve().parent.parent
TRAJECTORIES = ROOT / "validate" / "trajectories"

PLACEMENT = 1e-12  # [kg, kg m^2, m]: parameters through rpy / quaternion round-off
CLOSURE = 1e-12  # [m]: the engines' closure bound
FORCE_ROUNDOFF = 1e-10  # [N, N m]: identities of one engine, round-off tier
GATE_RMSE, GATE_MAX = 1e-10, 1e-9  # [N, N m]: round-off agreement gates (validate/gates.toml)
VARIANTS = [("tripteron", "modified"), ("tripteron", "original"), ("rps", "modified")]
TRAJ_FILES = sorted(p for p in glob.glob(str(TRAJECTORIES / "*.toml"))  # the papers' only
                    if Path(p).name.split("_")[0] in ("tripteron", "rps"))


@pytest.fixture(scope="module")
def params():
    return {m: load_params(m) for m in ("tripteron", "rps")}


def _home(params, mech, variant):
    built = mjcf.build(params[mech], variant)
    m = built.spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return built, m, d


def _inertia_about(m, d, bodies, point, axes):
    """Total mass and inertia of `bodies` about `point`, in the columns of `axes`."""
    total, inertia = 0.0, np.zeros((3, 3))
    for name in bodies:
        b = m.body(name).id
        rot = d.ximat[b].reshape(3, 3)
        r = d.xipos[b] - point
        mass = m.body_mass[b]
        inertia += rot @ np.diag(m.body_inertia[b]) @ rot.T + mass * (r @ r * np.eye(3)
                                                                      - np.outer(r, r))
        total += mass
    return total, axes.T @ inertia @ axes


@pytest.mark.parametrize("mech,variant", VARIANTS)
def test_generated_mjcf_current(params, mech, variant):
    """models/<mech>/generated/<name>.xml is what mjcf.py builds from the yaml (make models)."""
    name = next(n for n, mv in mjcf.MJCF_FILES.items() if mv == (mech, variant))
    text = modelgen.generated_path(name).read_text()
    assert text == mjcf.mjcf_text(params[mech], variant), f"{name} is stale: run make models"


@pytest.mark.parametrize("mech,variant", VARIANTS)
def test_model_steps_without_warning(params, mech, variant):
    """From the home keyframe, 0.4 s under gravity: no MuJoCo warning, closures held.

    With the MJCF's stiff equalities (mjcf.SOLREF, SOLIMP) and RK4 the falling, unactuated
    mechanism keeps its closures to ~1e-6 (m; weld rows 0.5 sin(angle/2)); 1e-4 is the bound.
    """
    _, m, d = _home(params, mech, variant)
    for _ in range(400):
        mujoco.mj_step(m, d)
    warnings = [mujoco.mjtWarning(i).name for i in range(mujoco.mjtWarning.mjNWARNING)
                if d.warning[i].number]
    assert not warnings, f"{mech}/{variant}: {warnings}"
    assert np.abs(d.efc_pos[:d.ne]).max() < 1e-4, f"{mech}/{variant}: closures drifted apart"


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_tripteron_inertias_and_placements(params, variant):
    """Tripteron model vs tripteron.yaml at the home keyframe (its geometry)."""
    p = params["tripteron"]
    built, m, d = _home(params, "tripteron", variant)
    r = d.site_xpos[m.site("ee_reference").id]
    np.testing.assert_allclose(r, mjcf.TRIPTERON_HOME, atol=PLACEMENT)
    for limb in p.limbs:
        e, n = limb.axis, limb.name
        r1 = d.site_xpos[m.site(f"pu_{n}_c").id]
        elbow = d.site_xpos[m.site(f"ul_{n}_c").id]
        ee_joint = d.site_xpos[m.site(f"le_{n}_c").id]
        p_i = (r - limb.b) @ e
        assert abs(d.qpos[m.joint(f"rail_{n}").qposadr[0]] - p_i) < PLACEMENT, n
        np.testing.assert_allclose(r1, limb.b + p_i * e, atol=PLACEMENT, err_msg=n)
        np.testing.assert_allclose(ee_joint, r - limb.c, atol=PLACEMENT, err_msg=n)
        assert abs(np.linalg.norm(elbow - r1) - p.upper.length) < PLACEMENT, n
        assert abs(np.linalg.norm(ee_joint - elbow) - p.lower.length) < PLACEMENT, n
        for j in (f"rail_{n}", f"pu_{n}", f"ul_{n}"):
            np.testing.assert_allclose(d.xaxis[m.joint(j).id], e, atol=PLACEMENT, err_msg=j)
        # slider: CoM at R1, diagonal inertia in world axes
        mass, inertia = _inertia_about(m, d, [f"slider_{n}"], r1, np.eye(3))
        assert abs(mass - p.slider_mass) < PLACEMENT
        np.testing.assert_allclose(inertia, np.diag(p.slider_inertia), atol=PLACEMENT)
        for link, a, b, lp in (("upper", r1, elbow, p.upper), ("lower", elbow, ee_joint, p.lower)):
            axis = (b - a) / np.linalg.norm(b - a)
            axes = np.column_stack([axis, e, np.cross(axis, e)])
            com = a + lp.com_ratio * (b - a)
            mass, inertia = _inertia_about(m, d, [f"{link}_{n}"], com, axes)
            assert abs(mass - lp.mass) < PLACEMENT, (link, n)
            np.testing.assert_allclose(d.xipos[m.body(f"{link}_{n}").id], com, atol=PLACEMENT)
            np.testing.assert_allclose(inertia, np.diag(lp.inertia_com), atol=PLACEMENT,
                                       err_msg=f"{link}_{n}")
    ee_parts = [m.body(b).name for b in range(m.nbody) if m.body(b).name.startswith("end_eff")]
    mass, inertia = _inertia_about(m, d, ee_parts, r, np.eye(3))
    assert abs(mass - p.ee_mass) < PLACEMENT
    np.testing.assert_allclose(inertia, np.diag(p.ee_inertia), atol=PLACEMENT)
    ex, ey, ez = (limb.axis for limb in p.limbs)
    ee_axes = {"modified": {"le_x_1": ex, "le_x_2": ey, "le_z": ez},
               "original": {"le_x": ex, "le_y": ey, "le_z": ez}}[variant]
    for j, axis in ee_axes.items():
        np.testing.assert_allclose(d.xaxis[m.joint(j).id], axis, atol=PLACEMENT, err_msg=j)
    assert len(built.wrenches) == 9


def test_rps_inertias_and_placements(params):
    """3-RPS model vs rps.yaml at the level home pose (the yaml's points)."""
    p = params["rps"]
    _, m, d = _home(params, "rps", "modified")
    centroid = d.xpos[m.body("platform").id]
    h = np.sqrt(p.home_leg_length**2 - (p.base_radius - p.platform_radius) ** 2)
    np.testing.assert_allclose(centroid, [0.0, 0.0, h], atol=PLACEMENT)
    np.testing.assert_allclose(d.xmat[m.body("platform").id].reshape(3, 3), np.eye(3),
                               atol=PLACEMENT)
    for k in range(3):
        leg = str(k + 1)
        a_k, t_k = p.base_points[k], p.revolute_axes[k]
        b_k = centroid + p.platform_points[k]
        x_k = (b_k - a_k) / p.home_leg_length
        n_k = np.cross(t_k, x_k)
        np.testing.assert_allclose(d.xanchor[m.joint(f"rl_{leg}").id], a_k, atol=PLACEMENT)
        np.testing.assert_allclose(d.xaxis[m.joint(f"rl_{leg}").id], t_k, atol=PLACEMENT)
        np.testing.assert_allclose(d.xaxis[m.joint(f"pu_{leg}").id], x_k, atol=PLACEMENT)
        np.testing.assert_allclose(d.site_xpos[m.site(f"sp_{leg}_c").id], b_k, atol=PLACEMENT)
        np.testing.assert_allclose(d.site_xpos[m.site(f"sp_{leg}_a").id], b_k, atol=PLACEMENT)
        lower_end = b_k - p.upper.length * x_k  # the upper rod's lower end
        np.testing.assert_allclose(d.site_xpos[m.site(f"pu_{leg}_c").id], lower_end,
                                   atol=PLACEMENT)
        mass, inertia = _inertia_about(m, d, [f"lower_{leg}"], a_k,
                                       np.column_stack([x_k, n_k, t_k]))
        assert abs(mass - p.lower.mass) < PLACEMENT
        np.testing.assert_allclose(inertia, np.diag(p.lower.inertia_given), atol=PLACEMENT)
        mass, inertia = _inertia_about(m, d, [f"upper_{leg}"], lower_end,
                                       np.column_stack([t_k, n_k, x_k]))
        assert abs(mass - p.upper.mass) < PLACEMENT
        np.testing.assert_allclose(inertia, np.diag(p.upper.inertia_given), atol=PLACEMENT)
    ball1 = centroid + p.platform_points[0]
    x_in = (centroid - ball1) / np.linalg.norm(centroid - ball1)
    mass, inertia = _inertia_about(m, d, ["platform"], ball1,
                                   np.column_stack([x_in, np.cross([0, 0, 1.0], x_in),
                                                    [0, 0, 1.0]]))
    assert abs(mass - p.platform_mass) < PLACEMENT
    np.testing.assert_allclose(inertia, np.diag(p.platform_inertia_ball1), atol=PLACEMENT)


def _sample0(p, variant, traj):
    """Engine state at sample 0 with the multipliers written: (engine, tau, lam, report)."""
    from tripteron_rps.engines import actuation

    e = mj.engine_for(p, traj, variant)
    a, ad, add = e.inputs(traj)
    res = e.start(traj, a[0])
    qd, qdd, tau_tree = ms.rates(e, res.jac, ad[0], add[0])
    tau, lam, report = actuation.solve_actuation(e.selection, res.jac, tau_tree)
    ms.load_state(e, res.q, qd, qdd)
    ms.raw_wrenches(e, lam)
    return e, tau, lam, report, res


CASES = [(p, v) for p in TRAJ_FILES for v in ("modified", "original")
         if v == "modified" or "tripteron" in Path(p).stem]


@pytest.mark.parametrize("path,variant", CASES, ids=lambda x: Path(x).stem)
def test_efc_force_and_cfrc_int_bookkeeping(params, path, variant):
    """With lambda in efc_force, cfrc_int projected on each dof is S tau (0 when passive).

    This checks the sign and scale of every equality type's rows (connect: the force on
    site1's body; weld: 0.5 * torquescale-scaled rotation rows) as `mj_rnePostConstraint`
    turns them into body forces, and the closure residual of the Newton solve.
    """
    traj = load_trajectory(path)
    e, tau, lam, report, res = _sample0(params[traj.mechanism], variant, traj)
    m, d = e.m, e.d
    proj = np.array([d.cdof[k] @ d.cfrc_int[m.dof_bodyid[k]] for k in range(m.nv)])
    np.testing.assert_allclose(proj, e.selection @ tau, atol=FORCE_ROUNDOFF, err_msg=path)
    # the batched rate completion of `solve` equals closed_loop.complete_rates per sample
    one = Trajectory.from_arrays(traj.mechanism, traj.t[:1], traj.q[:1], traj.qd[:1],
                                 traj.qdd[:1], gravity=traj.gravity)
    kin = e.kinematics(one)
    single = ms.rates(e, res.jac, *(x[0] for x in e.inputs(traj)[1:]))
    for batched, per_sample in zip((kin["qd"][0], kin["qdd"][0], kin["tau_tree"][0]), single,
                                   strict=True):
        np.testing.assert_allclose(batched, per_sample, atol=1e-12, err_msg=path)
    assert res.residual_max <= CLOSURE, path
    assert report.residual <= FORCE_ROUNDOFF, path


@pytest.fixture(scope="module")
def solved(params):
    """MuJoCo tables and reports of every trajectory, both Tripteron variants."""
    out = {}
    for path in TRAJ_FILES:
        traj = load_trajectory(path)
        variants = ["modified", "original"] if traj.mechanism == "tripteron" else ["modified"]
        for variant in variants:
            out[Path(path).stem, variant] = (traj, *mj.solve_with_report(
                params[traj.mechanism], traj, variant))
    return out


@pytest.mark.parametrize("path", TRAJ_FILES, ids=lambda p: Path(p).stem)
def test_agreement_with_analytical_model(params, solved, path):
    """Round-off gate: every column group, RMSE <= 1e-10 and max abs <= 1e-9 (N, N m, m)."""
    from tripteron_rps import rps, tripteron

    traj, table, rep = solved[Path(path).stem, "modified"]
    ref = (tripteron if traj.mechanism == "tripteron" else rps).solve(params[traj.mechanism],
                                                                      traj)
    cols = COLUMNS[traj.mechanism]
    for group, names in column_groups(traj.mechanism).items():
        idx = [cols.index(c) for c in names]
        diff = table[:, idx] - ref[:, idx]
        rmse, worst = np.sqrt(np.mean(diff**2)), np.abs(diff).max()
        assert rmse <= GATE_RMSE and worst <= GATE_MAX, (path, group, rmse, worst)
    assert rep["residual"].max() <= CLOSURE, path
    np.testing.assert_array_equal(rep["rank"], 12)


def _wrench(table, mech, name):
    cols = COLUMNS[mech]
    i = cols.index(f"{name}_fx")
    return table[:, i:i + 3], table[:, i + 3:i + 6]


@pytest.mark.parametrize("path", [p for p in TRAJ_FILES if "tripteron" in p],
                         ids=lambda p: Path(p).stem)
@pytest.mark.parametrize("variant", ["modified", "original"])
def test_tripteron_end_effector_newton_euler(params, solved, path, variant):
    """The EE (mass m, CoM r, never turning) under the three le wrenches and gravity.

    Newton: sum f_i - m g k = m r''; Euler about r: sum (m_i + (r - c_i - r) x f_i) = 0, with
    r, r'' the trajectory's (exact); and the EE position column equals the input r.
    """
    p = params["tripteron"]
    traj, table, _ = solved[Path(path).stem, variant]
    g = traj.effective_gravity(p)
    force, moment = np.zeros((len(traj), 3)), np.zeros((len(traj), 3))
    for limb in p.limbs:
        f, mo = _wrench(table, "tripteron", f"le_{limb.name}")
        force += f
        moment += mo + np.cross(-limb.c, f)
    np.testing.assert_allclose(force - [0, 0, p.ee_mass * g], p.ee_mass * traj.qdd,
                               atol=FORCE_ROUNDOFF)
    np.testing.assert_allclose(moment, 0.0, atol=FORCE_ROUNDOFF)
    np.testing.assert_allclose(table[:, 1:4], traj.q, atol=CLOSURE)


@pytest.mark.parametrize("path", [p for p in TRAJ_FILES if "tripteron" in p],
                         ids=lambda p: Path(p).stem)
def test_tripteron_joints_free_axes(params, solved, path):
    """Moments a joint cannot carry: hinges about their rail axes; le_x (universal) along i
    and along the EE's j; le_y (spherical) all; zero to round-off."""
    p = params["tripteron"]
    _, table, _ = solved[Path(path).stem, "modified"]
    for limb in p.limbs:
        for j in ("pu", "ul", "le"):
            _, mo = _wrench(table, "tripteron", f"{j}_{limb.name}")
            assert np.abs(mo @ limb.axis).max() <= FORCE_ROUNDOFF, (path, j, limb.name)
    _, mo = _wrench(table, "tripteron", "le_x")
    assert np.abs(mo[:, :2]).max() <= FORCE_ROUNDOFF, path  # only along k = i x j
    _, mo = _wrench(table, "tripteron", "le_y")
    assert np.abs(mo).max() <= FORCE_ROUNDOFF, path


@pytest.mark.parametrize("path", [p for p in TRAJ_FILES if "rps" in p],
                         ids=lambda p: Path(p).stem)
def test_rps_joints_free_axes(params, solved, path):
    """3-RPS: rl carries no moment about its revolute axis t_k; the prismatic pu's force along
    the leg axis is act_k; the balls sp carry no moment."""
    p = params["rps"]
    traj, table, _ = solved[Path(path).stem, "modified"]
    cols = COLUMNS["rps"]
    pose = table[:, cols.index("px"):cols.index("e3") + 1]
    from tripteron_rps.geometry.spatial import quat_to_rot

    rot = quat_to_rot(pose[:, 3:])
    for k in range(3):
        leg = str(k + 1)
        b_k = pose[:, :3] + np.einsum("nij,j->ni", rot, p.platform_points[k])
        x_k = (b_k - p.base_points[k]) / traj.q[:, k:k + 1]
        np.testing.assert_allclose(np.linalg.norm(b_k - p.base_points[k], axis=1), traj.q[:, k],
                                   atol=CLOSURE)
        _, mo = _wrench(table, "rps", f"rl_{leg}")
        assert np.abs(mo @ p.revolute_axes[k]).max() <= FORCE_ROUNDOFF, (path, leg)
        f, _ = _wrench(table, "rps", f"pu_{leg}")
        np.testing.assert_allclose(np.einsum("ni,ni->n", f, x_k),
                                   table[:, cols.index(f"act_{leg}")], atol=FORCE_ROUNDOFF)
        _, mo = _wrench(table, "rps", f"sp_{leg}")
        assert np.abs(mo).max() == 0.0, (path, leg)


@pytest.mark.parametrize("path", [p for p in TRAJ_FILES if "tripteron" in p],
                         ids=lambda p: Path(p).stem)
def test_tripteron_original_variant(params, solved, path):
    """Over-constrained Tripteron: 3 redundant rotations, unique forces, minimum-norm moments.

    J_c (12 rows: three site welds... here two welds and the x hinge in the tree) has rank
    9 = 12 - 3; act_* and every joint force equal the modified mechanism's; the moments are
    stationary (gradient zero) along each self-stress direction of the least squares.
    """
    p = params["tripteron"]
    traj, table_o, rep = solved[Path(path).stem, "original"]
    _, table_m, _ = solved[Path(path).stem, "modified"]
    cols = COLUMNS["tripteron"]
    forces = [i for i, c in enumerate(cols) if c.startswith("act") or c[-2:] in ("fx", "fy", "fz")]
    np.testing.assert_allclose(table_o[:, forces], table_m[:, forces], atol=1e-9)
    np.testing.assert_array_equal(rep["rank"], 12)  # [S J_c^T] is 12 x 15: 3 null directions
    e, tau, lam, report, res = _sample0(p, "original", traj)
    assert np.linalg.matrix_rank(res.jac, tol=1e-10) == 9 and res.jac.shape[0] == 12
    null = report.nullspace[e.act.size:]
    assert null.shape[1] == 3 and np.abs(report.nullspace[:e.act.size]).max() < 1e-12
    # moments of the table at sample 0 are orthogonal to each self-stress moment change
    ms.load_state(e, res.q, *ms.rates(e, res.jac, *(x[0] for x in e.inputs(traj)[1:]))[:2])
    base_c, com = ms.raw_wrenches(e, lam)
    centre = e.d.site_xpos[e.centre][None]
    base = e.assemble(base_c[None].copy(), com[None].copy(), centre, lam[None])[0]
    moments = table_o[0, 7:].reshape(9, 6)[:, 3:]
    for k in range(3):
        cfrc, com = ms.raw_wrenches(e, lam + null[:, k])
        delta = e.assemble(cfrc[None].copy(), com[None].copy(), centre,
                           (lam + null[:, k])[None])[0] - base
        assert np.abs(delta[:, :3]).max() < FORCE_ROUNDOFF  # self-stress: no joint force
        assert abs(np.sum(delta[:, 3:] * moments)) < FORCE_ROUNDOFF, (path, k)


def test_single_sample_equals_batch_row(params, solved):
    """A one-sample trajectory gives the same row as the batch (warm start only speeds up)."""
    traj, table, _ = solved["tripteron_tilted_circle", "modified"]
    i = 437
    one = Trajectory.from_arrays("tripteron", traj.t[i:i + 1], traj.q[i:i + 1],
                                 traj.qd[i:i + 1], traj.qdd[i:i + 1])
    np.testing.assert_allclose(mj.solve(params["tripteron"], one)[0], table[i],
                               atol=FORCE_ROUNDOFF)
    traj, table, _ = solved["rps_smooth", "modified"]
    one = Trajectory.from_arrays("rps", traj.t[i - 300:i - 299], traj.q[i - 300:i - 299],
                                 traj.qd[i - 300:i - 299], traj.qdd[i - 300:i - 299])
    np.testing.assert_allclose(mj.solve(params["rps"], one)[0], table[i - 300],
                               atol=FORCE_ROUNDOFF)


def test_workspace_errors(params):
    """Unreachable Tripteron pose and an over-long 3-RPS leg: WorkspaceError naming t, limb."""
    t = np.array([0.0, 0.1, 0.2])
    q = np.array([[0.7, 0.4, 0.2], [0.7, 0.4, 0.2], [0.7, 2.0, 0.2]])
    traj = Trajectory.from_arrays("tripteron", t, q, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(WorkspaceError) as err:
        mj.solve(params["tripteron"], traj)
    assert err.value.t == pytest.approx(0.2) and err.value.limb in ("x", "y", "z")
    q = np.full((3, 3), 0.3)
    q[1, 1] = 0.37  # > L_lower + L_upper = 0.36 m
    traj = Trajectory.from_arrays("rps", t, q, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(WorkspaceError) as err:
        mj.solve(params["rps"], traj)
    assert err.value.t == pytest.approx(0.1) and err.value.limb == "2"


def _eq71(t):
    """Paper eq. (71) (validate/trajectories/tripteron_paper_eq71.toml) with exact rates."""
    w = np.array([4.0, 2.0, 2.0])
    q = np.array([0.7, 0.4, 0.2]) + 0.1 * np.sin(np.outer(t, w))
    qd = 0.1 * w * np.cos(np.outer(t, w))
    qdd = -0.1 * w**2 * np.sin(np.outer(t, w))
    return Trajectory.from_arrays("tripteron", t, q, qd, qdd)


def _smooth(t):
    """validate/trajectories/rps_smooth.toml: d_k = 0.3 + 0.03 sin(2 pi t + phi_k)."""
    arg = 2 * np.pi * t[:, None] + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    return Trajectory.from_arrays("rps", t, 0.3 + 0.03 * np.sin(arg),
                                  0.03 * 2 * np.pi * np.cos(arg),
                                  -0.03 * (2 * np.pi) ** 2 * np.sin(arg))


def _act(params, traj):
    from tripteron_rps import rps, tripteron

    table = (tripteron if traj.mechanism == "tripteron" else rps).solve(params, traj)
    cols = COLUMNS[traj.mechanism]
    return table[:, [i for i, c in enumerate(cols) if c.startswith("act_")]]


def _actuated_qdd(params, traj):
    if traj.mechanism == "tripteron":
        return traj.qdd @ np.array([limb.axis for limb in params.limbs]).T
    return traj.qdd


@pytest.mark.parametrize("make", [_eq71, _smooth], ids=["eq71", "rps_smooth"])
def test_forward_accelerations(params, make):
    """The analytical actuator forces through MuJoCo's forward dynamics give back the motion.

    ``kkt`` (hard constraints, MuJoCo's M, h, J_c, Jdot_c qd): round-off times the constrained
    mass matrix's conditioning, 1e-8 m/s^2 (harness tier forward_exact). ``mujoco``
    (`mj_forward`, soft equalities at impedance 0.9999): the leak of the soft constraint,
    measured 3e-2 m/s^2 RMS (Tripteron), 6e-4 (3-RPS); bound 0.1 RMS, 0.5 max (tier
    forward_soft).
    """
    traj = make(np.linspace(0.0, 1.0, 41))
    p = params[traj.mechanism]
    act, expected = _act(p, traj), _actuated_qdd(p, traj)
    exact = mf.forward_accelerations(p, traj, act, method="kkt")
    np.testing.assert_allclose(exact, expected, atol=1e-8)
    soft = mf.forward_accelerations(p, traj, act) - expected
    assert np.sqrt(np.mean(soft**2)) <= 0.1 and np.abs(soft).max() <= 0.5


def test_simulate_short_horizon(params):
    """RK4 from the exact initial state under the analytical forces, 0.3 s of eq. (71).

    ``kkt``: RK4 at 0.1 ms sub-steps on an exact model, drift ~1e-12 m (bound 1e-9 m).
    ``mujoco``: the soft closures leak (violation ~2e-6), seeding ~1.6e-7 m at 0.3 s; bound
    1e-6 m. (Longer horizons amplify either seed: the force-driven mechanism is unstable
    in open loop, errors doubling about every 0.3 s on eq. (71).)
    """
    p = params["tripteron"]
    h = 1e-3  # [s] the RK4 step of the coarse grid
    fine = _eq71(np.arange(601) * h / 2)
    act = _act(p, fine)
    for method, bound in (("kkt", 1e-9), ("mujoco", 1e-6)):
        pos = mf.simulate(p, fine, act, method=method)
        assert pos.shape == (301, 3)
        drift = np.linalg.norm(pos - fine.q[::2], axis=1).max()
        assert drift <= bound, (method, drift)


@pytest.mark.parametrize("path,variant", CASES, ids=lambda x: Path(x).stem)
def test_agreement_with_pinocchio(params, solved, path, variant):
    """MuJoCo vs Pinocchio (an independent tree, closures and inverse dynamics), round-off gate.

    Every column group (the original variant's minimum-norm moments included: both engines
    minimise the same norm), RMSE <= 1e-10 and max abs <= 1e-9. The Tripteron files are
    taken at every 4th sample to keep the test short (Pinocchio ~0.3 ms per sample).
    """
    from tripteron_rps.engines.pinocchio_engine import inverse as pinocchio

    traj, table, _ = solved[Path(path).stem, variant]
    step = 4 if traj.mechanism == "tripteron" else 1
    sub = Trajectory.from_arrays(traj.mechanism, traj.t[::step], traj.q[::step],
                                 traj.qd[::step], traj.qdd[::step], gravity=traj.gravity)
    ref = pinocchio.solve(params[traj.mechanism], sub, variant)
    table = table[::step]
    cols = COLUMNS[traj.mechanism]
    for group, names in column_groups(traj.mechanism).items():
        idx = [cols.index(c) for c in names]
        diff = table[:, idx] - ref[:, idx]
        rmse, worst = np.sqrt(np.mean(diff**2)), np.abs(diff).max()
        assert rmse <= GATE_RMSE and worst <= GATE_MAX, (path, variant, group, rmse, worst)


def test_plain_mj_inverse_is_not_the_closed_loop_inverse(params, solved):
    """An engine fact: `mj_inverse` at a closed, consistent state leaves the loops
    unloaded (equality forces ~0) and the passive joints loaded, so the engine projects the
    tree's M qdd + h instead. Checked on eq. (71) sample 500."""
    traj, table, _ = solved["tripteron_paper_eq71", "modified"]
    e = mj.engine(params["tripteron"])
    kin = e.kinematics(Trajectory.from_arrays("tripteron", traj.t[500:501], traj.q[500:501],
                                              traj.qd[500:501], traj.qdd[500:501]))
    d = mujoco.MjData(e.m)
    d.qpos[:], d.qvel[:], d.qacc[:] = kin["q"][0], kin["qd"][0], kin["qdd"][0]
    mujoco.mj_inverse(e.m, d)
    assert np.abs(d.efc_force[:d.ne]).max() < 1e-3  # loop forces about zero [N]
    assert np.abs(d.qfrc_inverse[e.passive]).max() > 1.0  # passive joints "actuated" [N m]
    assert np.abs(d.qfrc_inverse[e.act] - table[500, 4:7]).max() > 1.0
