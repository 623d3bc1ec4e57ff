"""The generic MuJoCo engine on the four peer mechanisms (vendored in models/), and on the
6d 5-bar with its weld made a revolute or a universal closure (every closure kind).

Physics checked, per mechanism, on its smooth trajectory (tests/data/mechanisms):

* the engine's states close the loops in Pinocchio's own frames (positions, velocities and
  accelerations of the closure frames), so the kinematics is right independently of MuJoCo;
* every output column agrees with an independent Pinocchio reference at those states
  (`reference.closed_loop`: rnea, point and moment-axis rows from Pinocchio's frame
  Jacobians, numpy least squares, rnea with the loop wrenches as external forces) and with
  the generic Pinocchio engine, on every determinate column; the indeterminate columns
  (redundant rows) are the same set;
* MuJoCo's forward dynamics with the engine's actuator forces returns the engine's
  accelerations: exactly (hard KKT with MuJoCo's own equality rows, at rest) and, with soft
  constraints, converging at first order in the regularisation (1 - d) / d;
* the energy balance: the actuator power equals dE/dt of MuJoCo's energy along the motion.

Tolerance tiers (relative to max(1, max |x|) of the compared group):
TOL_AGREE = 1e-9, the section-9 gate of the engines (measured: 1e-15..3e-12; the largest,
cassie_like's 2e-12, comes from Pinocchio's mass matrix, which differs by up to 3e-10 kg m^2
in hip_roll's share from MuJoCo's, itself equal to the direct sum over MuJoCo's bodies);
TOL_KIN = 1e-11 (m, rad, m/s, m/s^2 of the closure frames: Newton tolerance 1e-12 and the
rates' round-off times the passive block's condition number, <= 1e4 here).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from reference.closed_loop import Reference

from tripteron_rps.api import solve
from tripteron_rps.engines import generic
from tripteron_rps.engines.mujoco_engine import generic as mujoco_generic
from tripteron_rps.engines.mujoco_engine import generic_build as mujoco_build
from tripteron_rps.engines.mujoco_engine import generic_forward as forward
from tripteron_rps.engines.pinocchio_engine import generic as pinocchio_generic
from tripteron_rps.engines.registry import solve_mechanism
from tripteron_rps.errors import InputError
from tripteron_rps.mechanism import load_mechanism, output_columns, papers
from tripteron_rps.mechanism.description import MODELS_DIR
from tripteron_rps.mechanism.motion import load_motion
from tripteron_rps.params import load_params
from tripteron_rps.trajectory import load_trajectory

PEERS = ("5bar_linkage_iso3d", "5bar_linkage_iso6d", "cassie_like", "robot_delta")
#: The 6d 5-bar with its weld made a revolute closure (z axes aligned), the spin it frees
#: locked: exercises the revolute rows and MuJoCo's two-connect revolute equality.
REVOLUTE = "5bar_revolute"
#: The same weld made a universal closure (x_A normal to y_B), the two rotations it frees
#: locked: the universal rows (MuJoCo has no universal equality: forward dynamics refuse it).
UNIVERSAL = "5bar_universal"
VARIANTS = {REVOLUTE: ("revolute", "[part_4_part_6_rev2]"),
            UNIVERSAL: ("universal", "[part_4_part_6_rev0, part_4_part_6_rev1]")}
DATA = Path(__file__).parent / "data" / "mechanisms"
TOL_AGREE = 1e-9
TOL_KIN = 1e-11
TOL_KKT = 1e-9  # hard-constraint forward dynamics: a least-squares solve, round-off


def _variant_folder(root, variant):
    """The 6d 5-bar's folder with its closure kind changed and the freed motion locked."""
    kind, locks = VARIANTS[variant]
    src = Path(load_mechanism("5bar_linkage_iso6d").folder)
    folder = root / variant
    folder.mkdir()
    (folder / "robot.urdf").write_text((src / "robot.urdf").read_text())
    text = (src / "robot.yaml").read_text().replace("type: ['6d']", f"type: ['{kind}']")
    (folder / "robot.yaml").write_text(text + f"name: 5bar_linkage_iso6d\nlocked_joints: {locks}\n")
    return folder


@pytest.fixture(scope="module", params=PEERS + tuple(VARIANTS))
def case(request, tmp_path_factory):
    """(mechanism, trajectory, MuJoCo table, states dict) of one peer."""
    if request.param in VARIANTS:
        mech = load_mechanism(_variant_folder(tmp_path_factory.mktemp("mech"), request.param))
    else:
        mech = load_mechanism(request.param)
    traj = load_motion(DATA / f"{mech.name}.toml", mech)
    states = {}
    table = mujoco_generic.engine(mech).run(traj, states=states)
    return mech, traj, table, states


def _relative(a, b):
    return float(np.abs(a - b).max() / max(1.0, np.abs(b).max()))


def test_matches_independent_reference(case):
    """Kinematics closes in Pinocchio's frames; every determinate column matches its forces."""
    mech, traj, table, states = case
    ref = Reference(mech)
    e = mujoco_generic.engine(mech)
    cols = output_columns(mech)
    indeterminate = mujoco_generic.indeterminate_columns(mech)
    for i in range(0, len(traj.t), 5):
        q, qd, qdd = (ref.vector(dict(zip(e.coord_names, states[k][i], strict=True)))
                      for k in ("q", "qd", "qdd"))
        kin = ref.closure_errors(q, qd, qdd)
        scale = max(1.0, np.abs(qd).max(), np.abs(qdd).max())
        assert kin.max() <= TOL_KIN * scale, f"{mech.name} t={traj.t[i]}: {kin}"
        out, ref_indeterminate, _ = ref.solve(q, qd, qdd)
        assert ref_indeterminate == indeterminate, mech.name
        det = [c for c in out if c not in indeterminate]
        want = np.array([out[c] for c in det])
        got = table[i, [cols.index(c) for c in det]]
        assert _relative(got, want) <= TOL_AGREE, f"{mech.name} t={traj.t[i]}"


def test_matches_pinocchio_engine(case):
    """MuJoCo and the generic Pinocchio engine agree on every determinate column.

    On the first 20 samples (0.2 s of motion: the Pinocchio engine solves sample by sample).
    """
    mech, traj, table, _ = case
    n = 20
    traj = dataclasses.replace(traj, t=traj.t[:n], q=traj.q[:n], qd=traj.qd[:n],
                               qdd=traj.qdd[:n])
    table = table[:n]
    pin_table = pinocchio_generic.solve(mech, traj)
    indeterminate = mujoco_generic.indeterminate_columns(mech)
    assert indeterminate == pinocchio_generic.indeterminate_columns(mech), mech.name
    cols = output_columns(mech)
    groups = {"act": [c for c in cols if c.startswith("act_")],
              "joints": [f"{j.name}_{w}" for j in mech.joints for w in "fx fy fz mx my mz".split()],
              "loops": [c for c in cols if c.startswith("loop")],
              "locks": [c for c in cols if c.startswith("lock_")]}
    for group, names in groups.items():
        idx = [cols.index(c) for c in names if c not in indeterminate]
        if idx:
            err = _relative(table[:, idx], pin_table[:, idx])
            assert err <= TOL_AGREE, f"{mech.name} {group}: {err:.3g}"
    assert np.array_equal(table[:, 0], traj.t) and np.array_equal(table[:, 1:3], traj.q[:, :2])


def _at_rest(mech, traj):
    """The first sample with zero velocities (Jdot qd = 0): engine table and states."""
    rest = dataclasses.replace(traj, t=traj.t[:1], q=traj.q[:1], qd=0 * traj.qd[:1],
                               qdd=traj.qdd[:1])
    states = {}
    table = mujoco_generic.engine(mech).run(rest, states=states)
    n = len(mech.actuated)
    return table[0, 1 + n:1 + 2 * n], states["q"][0], states["qdd"][0]


def test_forward_dynamics_returns_the_accelerations(case):
    """MuJoCo's forward dynamics under the engine's actuator forces gives its accelerations.

    Hard (KKT with MuJoCo's weld/connect/joint equality rows, at rest): round-off. Soft
    (`mj_forward`): MuJoCo's regulariser R = (1 - d) / d diag(A) leaves an error of first
    order in (1 - d) / d, so going from d = 0.999 to 0.9999 (MuJoCo's stiffest) divides it by
    ~10 (>= 4 asserted: cassie_like's, 8.7, is not yet asymptotic at 0.999). Its size at
    0.9999 grows with the Delassus matrix's condition number (0.3 relative on cassie_like's
    actuated accelerations, 5e-5 on the 3d 5-bar): a property of MuJoCo's soft model. A
    universal closure has no MuJoCo equality: the forward model refuses it (InputError).
    """
    mech, traj, _, _ = case
    e = mujoco_generic.engine(mech)
    if any(c.kind == "universal" for c in mech.closures):
        with pytest.raises(InputError, match="universal"):
            mujoco_build.forward_model(e.mm)
        return
    act, q, qdd = _at_rest(mech, traj)
    rest = np.zeros(e.m.nv)
    hard = forward.forward_accelerations(e, q, rest, act, method="kkt")
    assert _relative(hard, qdd) <= TOL_KKT, mech.name
    m = mujoco_build.forward_model(e.mm)  # its own copy: impedances changed below
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)  # MuJoCo's own equality residuals vanish at the closed state
    assert np.abs(d.efc_pos).max() <= TOL_KIN, mech.name
    errors = []
    for impedance in (0.999, 0.9999):
        m.eq_solimp[:, :2] = impedance
        d.qpos[:], d.qvel[:] = q, rest
        d.qfrc_applied[:] = e.selection @ act
        mujoco.mj_forward(m, d)
        errors.append(_relative(d.qacc[e.act], qdd[e.act]))
    assert errors[1] <= errors[0] / 4, f"{mech.name}: {errors}"


def test_energy_balance(case):
    """Actuator power = dE/dt (MuJoCo's kinetic + potential energy), central differences.

    The closures and locks do no work (J qd = 0, locked rates 0). Tolerance: the central
    difference's truncation h^2 / 6 |E'''| (E''' from the samples' third differences, times
    2 for its own error) plus round-off.
    """
    mech, traj, table, states = case
    e = mujoco_generic.engine(mech)
    m = e.m
    d = mujoco.MjData(m)
    energy = np.empty(len(traj.t))
    for i in range(len(traj.t)):
        d.qpos[:], d.qvel[:] = states["q"][i], states["qd"][i]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        mujoco.mj_energyPos(m, d)
        mujoco.mj_energyVel(m, d)
        energy[i] = d.energy.sum()
    n = len(mech.actuated)
    power = np.einsum("ij,ij->i", table[:, 1 + n:1 + 2 * n], traj.qd)
    h = np.diff(traj.t)[0]
    rate = (energy[2:] - energy[:-2]) / (2 * h)
    third = np.abs(np.diff(energy, 3)).max() / h**3
    tol = 2 * h**2 / 6 * third + 1e-9 * max(1.0, np.abs(power).max())
    assert np.abs(rate - power[1:-1]).max() <= tol, mech.name


def test_merged_links_keep_their_frames():
    """After merging the ball chains, every unmerged link frame equals Pinocchio's."""
    mech = load_mechanism("cassie_like")
    e = mujoco_generic.engine(mech)
    assert len(e.mm.merged) == 8  # the two inner links of each of the four balls
    ref = Reference(mech)
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, e.m.nv)
    d = mujoco.MjData(e.m)
    d.qpos[:] = q
    mujoco.mj_kinematics(e.m, d)
    pq = ref.vector(dict(zip(e.coord_names, q, strict=True)))
    pin.framesForwardKinematics(ref.model, ref.data, pq)
    for f, frame in enumerate(ref.model.frames):
        if frame.type != pin.BODY or frame.name in e.mm.merged:
            continue
        body = e.m.body(frame.name).id
        pose = ref.data.oMf[f]
        assert np.abs(d.xpos[body] - pose.translation).max() <= 1e-14, frame.name
        assert np.abs(d.xmat[body].reshape(3, 3) - pose.rotation).max() <= 1e-14, frame.name
    origins = mujoco_build.joint_origins(e.mm, d)
    for j, origin in zip(mech.joints, origins, strict=True):
        want = ref.data.oMi[ref.model.getJointId(j.name)].translation
        assert np.abs(origin - want).max() <= 1e-14, j.name


def test_massless_link_with_a_closure_frame_is_refused(tmp_path):
    """A closure frame on a massless ball link: an InputError naming the link."""
    src = Path(load_mechanism("5bar_linkage_iso6d").folder)
    (tmp_path / "robot.urdf").write_text((src / "robot.urdf").read_text())
    (tmp_path / "robot.yaml").write_text(
        "closed_loop: [[closedloop6D_1B, part_4_int2_1]]\ntype: [3d]\nname_mot: [mot2, mot1]\n")
    mech = load_mechanism(tmp_path)
    with pytest.raises(InputError, match="part_4_int2_1"):
        mujoco_generic.engine(mech)


def test_lu_fast_path_equals_the_minimum_norm_path(case):
    """The batched solve with LU steps (square regular passive blocks) and with the
    minimum-norm SVD everywhere (``fast=False``) give the same table: both close every
    sample to Newton's target, so they differ by round-off only."""
    mech, traj, table, _ = case
    short = dataclasses.replace(traj, t=traj.t[:10], q=traj.q[:10], qd=traj.qd[:10],
                                qdd=traj.qdd[:10])
    slow = generic.solve_states(mujoco_generic.engine(mech), short, fast=False)[0]
    det = [i for i, c in enumerate(output_columns(mech))
           if c not in mujoco_generic.indeterminate_columns(mech)]
    assert _relative(table[:10, det], slow[:, det]) <= TOL_AGREE, mech.name


@pytest.mark.parametrize("variant", ["modified", "original"])
def test_tripteron_folder_equals_the_tripteron_engine(variant):
    """The Tripteron's section-9 folder (prismatic rails, 3d and revolute closures) in this
    engine gives the special MuJoCo Tripteron engine's actuator forces and joint wrenches.

    The same tree and closures; 1e-9 N is far above round-off, far below any modelling
    difference (as in tests/test_mechanism_papers.py, which checks the Pinocchio engine).
    """
    params = load_params("tripteron")
    full = load_trajectory(MODELS_DIR.parent / "validate" / "trajectories"
                           / "tripteron_paper_eq71.toml", "tripteron")
    cut = slice(0, 600, 40)
    traj = dataclasses.replace(full, t=full.t[cut], q=full.q[cut], qd=full.qd[cut],
                               qdd=full.qdd[cut])
    ref = solve(params, traj, model="mujoco", variant=variant)
    mech = load_mechanism(papers.FOLDERS[variant])
    gen = solve_mechanism(mech, papers.rail_trajectory(params, traj, variant), model="mujoco")
    for limb in "xyz":
        assert np.abs(ref[f"act_{limb}"] - gen[f"act_rail_{limb}"]).max() <= 1e-9, limb
    indeterminate = mujoco_generic.indeterminate_columns(mech)
    shared = [c for c in ref.columns if c in gen.columns and c != "t"
              and c not in indeterminate and not c.startswith("le_")]
    assert len(shared) >= 3 * 2 * 3 * (2 if variant == "modified" else 1)
    for col in shared:
        assert np.abs(ref[col] - gen[col]).max() <= 1e-9, col
