"""The project's own test mechanisms (models/fourbar_planar, rsur_spatial, rssr_spatial).

Their analytical models are checked without the project's engines: finite differences of the
closed-form kinematics, the power balance, virtual work against Newton-Euler, and a Pinocchio
tree built here from the xacro with the closures solved here (tests/reference/own_mechanism.py).

Tolerances (one place):
- ROUND_OFF = 1e-9 relative to max(1, max |x|), the gate asked of the engines: the models
  compared are exact, so they differ by round-off only: the Gauss-Newton's closure error
  (<= 1e-14 m) and float64 sums, amplified by the conditioning of the loop solves (~10 at
  the four-bar's smallest transmission angle); measured <= 1e-13.
- FD = 1e-7 relative: central differences with step H = 2e-6 have truncation h^2/6 |f'''|
  and round-off ~eps |f| / h ~ 1e-10 |f|; along these trajectories |f'''| <= ~1e4 (the
  swing's 3 Hz harmonic: (6 pi)^3 x 0.2 rad ~ 1.3e3 rad/s^3, times the loads' lever arms), so
  the error is below ~1e-8 relative (measured: <= 6e-9).
"""

from __future__ import annotations

import importlib.util
import pathlib
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from reference.own_mechanism import Reference, load_motion
from scipy.spatial.transform import Rotation

from tripteron_rps import expr
from tripteron_rps.errors import InputError
from tripteron_rps.mechanism import load_mechanism, output_columns
from tripteron_rps.mechanism.motion import load_motion as load_mechanism_motion
from tripteron_rps.xacro_properties import numeric_properties

ROOT = pathlib.Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
TRAJECTORIES = ROOT / "validate" / "trajectories"
ROUND_OFF = 1e-9
FD = 1e-7
H = 2e-6  # [rad] or [s], central-difference step
CASES = {  # mechanism -> (analytic module, trajectories)
    "fourbar_planar": ("fourbar_analytic", ["fourbar_planar_revolution", "fourbar_planar_swing"]),
    "rsur_spatial": ("rsur_analytic", ["rsur_spatial_revolution"]),
    "rssr_spatial": ("rssr_analytic", ["rssr_spatial_revolution"]),
}
SPIN = {"rssr_spatial": yaml.safe_load((MODELS / "rssr_spatial" / "robot.yaml").read_text())[
    "initial_configuration"]["ball_x"]}  # [rad] the lock angle of the RSSR's ball_x
PAIRS = [(m, t) for m, (_, ts) in CASES.items() for t in ts]


def _module(name):
    path = MODELS / name / f"{CASES[name][0]}.py"
    spec = importlib.util.spec_from_file_location(CASES[name][0], path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def reference():
    return {name: Reference(MODELS / name) for name in CASES}


def _mechanism(name):
    spec = yaml.safe_load((MODELS / name / "robot.yaml").read_text())
    return SimpleNamespace(name=name, folder=MODELS / name, gravity=np.array(spec["gravity"]),
                           actuated=tuple(spec["name_mot"]),
                           locked=tuple(spec.get("locked_joints", ())),
                           initial_configuration=spec["initial_configuration"], spec=spec)


def _close(a, b, rel, what):
    scale = max(1.0, float(np.max(np.abs(b))))
    err = float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
    assert err <= rel * scale, f"{what}: max error {err:.3g} > {rel:g} x {scale:.3g}"
    return err / scale


@pytest.mark.parametrize("name", CASES)
def test_mass_properties_physical(name):
    """Every link's inertia about its CoM is positive definite and obeys the triangle rule."""
    module = _module(name)
    P = module.parameters(MODELS / name)
    for link in module.LINKS:
        i = {k: P.get(f"{link}_i{k}", 0.0) for k in ("xx", "yy", "zz", "xy", "xz", "yz")}
        inertia = np.array([[i["xx"], i["xy"], i["xz"]], [i["xy"], i["yy"], i["yz"]],
                            [i["xz"], i["yz"], i["zz"]]])
        principal = np.linalg.eigvalsh(inertia)
        assert principal.min() > 0.0, f"{name}/{link}: inertia not positive definite"
        assert 2.0 * principal.max() <= principal.sum() * (1 + 1e-12), f"{name}/{link}: triangle"
        assert P[f"{link}_mass"] > 0.0


@pytest.mark.parametrize("name", CASES)
def test_initial_configuration_is_assembled(name, reference):
    """The yaml's initial_configuration closes the loop (15 digits, levers < 0.4 m)."""
    ref = reference[name]
    r, _, _ = ref.rows(ref.configuration(ref.spec["initial_configuration"]))
    assert np.linalg.norm(r) < 1e-14, f"{name}: closure residual {np.linalg.norm(r):.3g}"


def _theta_jets(name, module, P, th):
    """The closed-form positions as functions of the crank angle, with their th-jets."""
    if name == "fourbar_planar":
        ang = module.angles(P, th)
        return {k: ang[k] for k in ("coupler", "rocker")}
    jets = module.loop_jets(P, th, *([SPIN[name]] if name in SPIN else []))
    e, y_c, z_c = jets["coupler_axes"]
    return {"B": jets["B"], "phi": jets["phi"], "e": e, "y_c": y_c, "z_c": z_c}


@pytest.mark.parametrize("name", CASES)
def test_kinematics_by_finite_differences(name):
    """Influence coefficients X', X'' equal central differences of X and X' in th."""
    module = _module(name)
    P = module.parameters(MODELS / name)
    th = np.linspace(-np.pi, np.pi, 97)
    mid, plus, minus = (_theta_jets(name, module, P, th + s) for s in (0.0, H, -H))
    for key, (_, x1, x2) in mid.items():
        _close((plus[key][0] - minus[key][0]) / (2 * H), x1, FD, f"{name} {key}'")
        _close((plus[key][1] - minus[key][1]) / (2 * H), x2, FD, f"{name} {key}''")


def _state_at(module, P, expr_motion, t):
    th, thd, thdd = expr_motion(t)
    name = pathlib.Path(module.__file__).parent.name
    return module.link_states(P, th, thd, thdd, *([SPIN[name]] if name in SPIN else []))


def _expr_motion(traj):
    """th(t), thd(t), thdd(t) evaluated at any times, from the TOML's expression."""
    doc = tomllib.loads((TRAJECTORIES / f"{traj}.toml").read_text())
    e = expr.parse(doc["motion"]["crank_pivot"])
    return lambda t: expr.evaluate_with_derivatives(e, np.asarray(t, dtype=float))


def _angular_velocity_fd(R_plus, R_minus):
    """World angular velocity [rad/s] from R(t + h) R(t - h)^T = exp(2 h [w])."""
    rel = np.einsum("nij,nkj->nik", R_plus, R_minus)
    return Rotation.from_matrix(rel).as_rotvec() / (2 * H)


@pytest.mark.parametrize(("name", "traj"), PAIRS)
def test_link_rates_by_finite_differences(name, traj):
    """CoM velocity and acceleration, angular velocity and acceleration vs central differences."""
    module = _module(name)
    P = module.parameters(MODELS / name)
    motion = _expr_motion(traj)
    t = np.linspace(0.0, 1.0, 101)
    mid, plus, minus = (_state_at(module, P, motion, t + s) for s in (0.0, H, -H))
    for link in module.LINKS:
        s, sp, sm = mid[link], plus[link], minus[link]
        _close((sp["p"] - sm["p"]) / (2 * H), s["v"], FD, f"{name}/{traj} {link} v")
        _close((sp["v"] - sm["v"]) / (2 * H), s["a"], FD, f"{name}/{traj} {link} a")
        _close((sp["omega"] - sm["omega"]) / (2 * H), s["alpha"], FD,
               f"{name}/{traj} {link} alpha")
        if "R" in s:
            _close(_angular_velocity_fd(sp["R"], sm["R"]), s["omega"], FD,
                   f"{name}/{traj} {link} omega")
        else:
            _close((sp["angle"] - sm["angle"]) / (2 * H), s["omega"], FD,
                   f"{name}/{traj} {link} omega")


def _energy_and_rate(name, states, g):
    """T + V [J] and its exact rate sum(m v.a + w.I alpha - m g.v) [W] from the link states."""
    energy, rate = 0.0, 0.0
    for s in (states[k] for k in ("crank", "coupler", "rocker")):
        gg = np.asarray(g)[: s["p"].shape[1]]
        if name == "fourbar_planar":
            rot_t, rot_rate = 0.5 * s["I"] * s["omega"] ** 2, s["I"] * s["omega"] * s["alpha"]
        else:
            i_w = np.einsum("nij,nj->ni", s["I"], s["omega"])
            rot_t = 0.5 * np.einsum("ni,ni->n", s["omega"], i_w)
            rot_rate = np.einsum("ni,ni->n", s["omega"],
                                 np.einsum("nij,nj->ni", s["I"], s["alpha"]))
        energy = energy + 0.5 * s["m"] * np.einsum("ni,ni->n", s["v"], s["v"]) + rot_t \
            - s["m"] * s["p"] @ gg
        rate = rate + s["m"] * np.einsum("ni,ni->n", s["v"], s["a"] - gg) + rot_rate
    return energy, rate


@pytest.mark.parametrize(("name", "traj"), PAIRS)
def test_power_balance(name, traj):
    """tau thd = dT/dt + dV/dt: exactly from the link states, and vs differenced energy."""
    module = _module(name)
    P = module.parameters(MODELS / name)
    mech = _mechanism(name)
    motion = _expr_motion(traj)
    t = np.linspace(0.0, 1.0, 201)
    th, thd, _ = motion(t)
    states = _state_at(module, P, motion, t)
    tau = module.torque_virtual_work(states, mech.gravity)
    _, rate = _energy_and_rate(name, states, mech.gravity)
    _close(tau * thd, rate, ROUND_OFF, f"{name}/{traj} power")
    e_plus, _ = _energy_and_rate(name, _state_at(module, P, motion, t + H), mech.gravity)
    e_minus, _ = _energy_and_rate(name, _state_at(module, P, motion, t - H), mech.gravity)
    _close((e_plus - e_minus) / (2 * H), tau * thd, FD, f"{name}/{traj} dE/dt by differences")


@pytest.mark.parametrize(("name", "traj"), PAIRS)
def test_virtual_work_equals_newton_euler(name, traj):
    """The crank torque by virtual work equals the one from Newton-Euler of the links."""
    module = _module(name)
    P = module.parameters(MODELS / name)
    mech = _mechanism(name)
    states = _state_at(module, P, _expr_motion(traj), np.linspace(0.0, 1.0, 201))
    tau = module.torque_virtual_work(states, mech.gravity)
    if name == "fourbar_planar":
        tau_ne = module.newton_euler(states, mech.gravity)["tau"]
    else:
        tau_ne = module.newton_euler(P, states, mech.gravity)["crank_pivot"][1][:, 2]
        rocker_moment = module.newton_euler(P, states, mech.gravity)["rocker_pivot"][1][:, 1]
        _close(rocker_moment, 0.0 * tau, ROUND_OFF, f"{name}/{traj} passive rocker moment")
    _close(tau, tau_ne, ROUND_OFF, f"{name}/{traj} virtual work vs Newton-Euler")


@pytest.mark.parametrize(("name", "traj"), PAIRS)
def test_against_pinocchio_tree(name, traj, reference):
    """Analytic crank torque, loop and joint wrenches equal Pinocchio's rnea on the tree.

    Reference: passive joints from the closures by Gauss-Newton, rates from the closure
    Jacobian and drift, then rnea = S^T tau + J_c^T lambda by least squares (residual at
    round-off: the closures' rows and the actuator span the dynamics), joint wrenches from
    rnea with the closure forces applied as external forces. Compared columns: every one the
    analytic model returns (the four-bar's in-plane ones, every one for the RSUR).
    """
    module, ref, mech = _module(name), reference[name], _mechanism(name)
    motion = load_motion(TRAJECTORIES / f"{traj}.toml", mech.actuated, every=4)
    table = module.solve(mech, motion)
    q0 = ref.configuration(ref.spec["initial_configuration"])
    samples = ref.solve(motion, q0)
    residual = max(s["residual"] / max(1.0, s["b"]) for s in samples)
    assert residual < 1e-12, f"{name}/{traj}: [S J^T] x = rnea inconsistent ({residual:.3g})"
    _close(table["act_crank_pivot"], [s["tau"][0] for s in samples], ROUND_OFF,
           f"{name}/{traj} act_crank_pivot")
    ref_cols = {f"lock_{j}": [s["lock"][k] for s in samples]
                for k, j in enumerate(ref.spec.get("locked_joints", []))}
    for s in samples:
        f, m = ref.loop_wrench(s["q"], s["lam"])
        wrenches = {"loop1": (f, m), **ref.joint_wrenches(s["q"], s["v"], s["a"], s["lam"])}
        for joint, (f, m) in wrenches.items():
            for k, axis in enumerate("xyz"):
                ref_cols.setdefault(f"{joint}_f{axis}", []).append(f[k])
                ref_cols.setdefault(f"{joint}_m{axis}", []).append(m[k])
    compared = [c for c in table.columns if c not in ("t", "act_crank_pivot")]
    assert compared, name
    for group in ("_f", "_m", "lock_"):
        cols = [c for c in compared if group in c]
        scale = max([1.0, *(np.max(np.abs(ref_cols[c])) for c in cols)])
        for c in cols:
            err = np.max(np.abs(table[c].to_numpy() - np.asarray(ref_cols[c])))
            assert err <= ROUND_OFF * scale, f"{name}/{traj} {c}: {err:.3g} (scale {scale:.3g})"


@pytest.mark.parametrize("name", CASES)
def test_yaml_names_match_the_tree(name, reference):
    """name_mot, initial_configuration and analytic refer to the tree and the folder."""
    ref, spec = reference[name], reference[name].spec
    assert set(spec["name_mot"]) <= set(ref.names)
    assert set(spec["initial_configuration"]) <= set(ref.names)
    module_name, function = spec["analytic"].split(":")
    assert module_name == CASES[name][0] and callable(getattr(_module(name), function))


@pytest.mark.parametrize(("name", "traj"), PAIRS)
def test_analytic_through_the_description(name, traj):
    """The yaml loads as a section-9 Mechanism; its `analytic` entry, imported from the folder,
    returns t and act_* plus only valid output columns, at the trajectory's samples."""
    mech = load_mechanism(MODELS / name)
    motion = load_mechanism_motion(TRAJECTORIES / f"{traj}.toml", mech)
    module_name, function = mech.analytic.split(":")
    spec = importlib.util.spec_from_file_location(module_name, mech.folder / f"{module_name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    table = getattr(module, function)(mech, motion)
    columns = output_columns(mech)
    assert set(table.columns) <= set(columns), set(table.columns) - set(columns)
    assert {"t", *(f"act_{j}" for j in mech.actuated)} <= set(table.columns)
    assert np.array_equal(table["t"].to_numpy(), motion.t) and np.isfinite(table.to_numpy()).all()


def test_geometry_claims_of_the_readmes():
    """What the READMEs state: both cranks turn fully; the RSUR's rocker swing, transmission
    angle, U-joint margin and three-hinge ball angles over a revolution (rounded as stated)."""
    th = np.linspace(0.0, 2 * np.pi, 3601)
    four = _module("fourbar_planar")
    P = four.parameters(MODELS / "fourbar_planar")
    lengths = sorted(P[k] for k in ("ground_length", "crank_length", "coupler_length",
                                    "rocker_length"))
    assert lengths[0] + lengths[3] < lengths[1] + lengths[2]  # Grashof
    assert lengths[0] == P["crank_length"]  # crank-rocker
    assert np.all(np.abs(four.angles(P, th)["det"]) > 0.04)  # never folded [m^2]
    rsur = _module("rsur_spatial")
    P = rsur.parameters(MODELS / "rsur_spatial")
    s = rsur.link_states(P, th, 0 * th, 0 * th)
    jets = s["loop"]
    phi = np.degrees(jets["phi"][0])
    assert -17.5 < phi.min() < -17.4 and 34.2 < phi.max() < 34.3
    e = jets["coupler_axes"][0][0]
    B0 = np.array([P["rocker_pivot_x"], P["rocker_pivot_y"], P["rocker_pivot_z"]])
    arm = (jets["B"][0] - B0) / P["rocker_length"]
    assert np.degrees(np.arccos(np.abs(np.einsum("ni,ni->n", e, arm)).max())) > 47.0
    assert np.abs(e[:, 1]).max() <= 0.36 + 1e-12
    rel = np.einsum("nji,njk->nik", s["crank"]["R"], s["coupler"]["R"])
    q = Rotation.from_matrix(rel).as_euler("ZYX")
    assert np.degrees(q[:, 1]).min() > -9.5 and np.degrees(q[:, 1]).max() < -4.5
    assert np.degrees(q[:, 2]).min() > -2.7 and np.degrees(q[:, 2]).max() < 0.3


def test_xacro_properties_reader(tmp_path):
    """Plain numbers are read, expressions skipped; a duplicate or unreadable file is an InputError
    naming the file."""
    good = tmp_path / "good.urdf.xacro"
    good.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">'
                    '<xacro:property name="a" value="0.5"/>'
                    '<xacro:property name="b" value="${2*a}"/></robot>')
    assert numeric_properties(good) == {"a": 0.5}
    twice = tmp_path / "twice.urdf.xacro"
    twice.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">'
                     '<xacro:property name="a" value="1"/><xacro:property name="a" value="2"/>'
                     '</robot>')
    for path in (twice, tmp_path / "missing.urdf.xacro"):
        with pytest.raises(InputError) as info:
            numeric_properties(path)
        assert str(path) in str(info.value)


def test_rssr_model_refuses_a_mechanism_without_its_lock():
    """The RSSR model holds the coupler spin by the lock: without it the motion is undetermined."""
    mech = _mechanism("rssr_spatial")
    mech.locked = ()
    motion = load_motion(TRAJECTORIES / "rssr_spatial_revolution.toml", mech.actuated, every=100)
    with pytest.raises(InputError, match="locked_joints"):
        _module("rssr_spatial").solve(mech, motion)
