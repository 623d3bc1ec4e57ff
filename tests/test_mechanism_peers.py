"""The generic Pinocchio engine on the four example-parallel-robots peers (section 9).

* Forward check: the actuator forces it returns, fed to Pinocchio's own hard-constraint
  forward dynamics (`constraintDynamics`, its own closure constraints, locked joints removed
  with `buildReducedModel`), give back the trajectory's accelerations.
* Energy balance: only the actuators do work (closure and lock reactions are ideal and locked
  joints do not move), so sum act_j qd_j = d(T + V)/dt.
"""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from tripteron_rps.engines.pinocchio_engine import generic as pg
from tripteron_rps.engines.registry import indeterminate_columns, solve_mechanism
from tripteron_rps.mechanism import load_mechanism, output_columns
from tripteron_rps.mechanism.motion import load_motion
from tripteron_rps.trajectory import Trajectory

DATA = Path(__file__).parent / "data" / "mechanisms"
PEERS = ["5bar_linkage_iso3d", "5bar_linkage_iso6d", "cassie_like", "robot_delta"]


def _constraint_dynamics(pm, q, v, tau):
    """qdd of the unlocked joints from pin.constraintDynamics (hard constraints)."""
    mech, m = pm.mech, pm.model
    lock_ids = [m.getJointId(j) for j in mech.locked]
    rm = pin.buildReducedModel(m, lock_ids, q) if lock_ids else m
    rd = rm.createData()
    keep = np.array([i for i in range(m.nv) if i not in set(pm.locked)], dtype=int)
    cms = []
    for c in mech.closures:
        fa, fb = (rm.frames[rm.getFrameId(f"loop{c.index}_{s}")] for s in "AB")
        kind = pin.ContactType.CONTACT_6D if c.kind == "6d" else pin.ContactType.CONTACT_3D
        cms.append(pin.RigidConstraintModel(kind, rm, fa.parentJoint, fa.placement,
                                            fb.parentJoint, fb.placement,
                                            pin.ReferenceFrame.LOCAL))
    cms = pin.StdVec_RigidConstraintModel(cms)
    cds = pin.StdVec_RigidConstraintData([cm.createData() for cm in cms])
    # proximal parameter from the Delassus spectrum J M^-1 J^T: 1e-2 of its smallest nonzero
    # eigenvalue, so each proximal step contracts the error 100-fold (robot_delta's spectrum
    # spans ten decades; a fixed value would not converge in its stiff directions)
    _, jac = pm.constraints(q)
    jl = jac[:sum(pm.rows)][:, keep]
    mass = pin.crba(rm, rd, q[keep])
    mass = np.triu(mass) + np.triu(mass, 1).T
    ev = np.linalg.eigvalsh(jl @ np.linalg.solve(mass, jl.T))
    mu = 1e-2 * ev[ev > 1e-12 * ev.max()].min()
    prox = pin.ProximalSettings(0.0, 1e-14, mu, 200)
    pin.initConstraintDynamics(rm, rd, cms, cds)
    return pin.constraintDynamics(rm, rd, q[keep], v[keep], (pm.selection @ tau)[keep], cms,
                                  cds, prox), keep


@pytest.mark.parametrize("name", PEERS)
def test_forces_give_back_the_accelerations(name):
    mech = load_mechanism(name)
    traj = load_motion(DATA / f"{name}.toml", mech)
    table, qs, qds, qdds = pg.solve_states(mech, traj)
    cols = output_columns(mech)
    assert table.shape == (len(traj.t), len(cols))
    tau = table[:, [cols.index(f"act_{j}") for j in mech.actuated]]
    pm = pg.PinocchioMechanism(mech)
    for i in range(0, len(traj.t), 10):
        qdd, keep = _constraint_dynamics(pm, qs[i], qds[i], tau[i])
        # proximal accuracy 1e-14 times the Delassus conditioning (measured <= 8e-10 m/s^2,
        # cassie_like at |qdd| = 18 rad/s^2): 1e-8 relative
        assert np.abs(qdd - qdds[i][keep]).max() <= 1e-8 * max(1.0, np.abs(qdds[i]).max())


@pytest.mark.parametrize("name", PEERS)
def test_energy_balance(name):
    mech = load_mechanism(name)
    base = load_motion(DATA / f"{name}.toml", mech)
    h = 2e-4  # s: 5-point stencil, truncation (omega h)^4 / 30 < 1e-12 for omega <= 11 rad/s
    t = 0.2 + h * np.arange(-2, 3)
    # the file's motion near t = 0.2 s, evaluated at the stencil's times (same expressions)
    k = int(np.argmin(np.abs(base.t - 0.2)))
    dt = t - base.t[k]
    q = base.q[k] + base.qd[k] * dt[:, None] + 0.5 * base.qdd[k] * dt[:, None] ** 2
    qd = base.qd[k] + base.qdd[k] * dt[:, None]
    qdd = np.repeat(base.qdd[k][None], t.size, axis=0)
    traj = Trajectory(mech.name, mech.actuated, t, q, qd, qdd)
    table, qs, qds, _ = pg.solve_states(mech, traj)
    cols = output_columns(mech)
    tau = table[:, [cols.index(f"act_{j}") for j in mech.actuated]]
    pm = pg.PinocchioMechanism(mech)
    m, d = pm.model, pm.data
    kin = [pin.computeKineticEnergy(m, d, qs[i], qds[i]) for i in range(t.size)]
    pot = [pin.computePotentialEnergy(m, d, qs[i]) for i in range(t.size)]
    stencil = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / (12 * h)
    dT, dV = stencil @ kin, stencil @ pot
    power = tau[2] @ qd[2]
    scale = max(abs(power), abs(dT), abs(dV))
    # state tolerance: positions closed to NEWTON_TOL move V by |dV/dq| NEWTON_TOL (dV/dq the
    # generalized gravity forces), and E is rounded to eps |E|; the stencil's weights sum to
    # 18 / (12 h); its truncation (omega h)^4 / 30 < 1e-12 relative
    grav = max(np.abs(pin.computeGeneralizedGravity(m, d, qs[i])).sum() for i in range(t.size))
    energy = max(abs(e) for e in kin + pot)
    tol = 1e-9 * scale + 18 / (12 * h) * (pg.NEWTON_TOL * grav + 4 * np.finfo(float).eps
                                          * energy)
    assert abs(power - (dT + dV)) <= tol


def test_redundant_welds_flag_indeterminate_columns():
    """robot_delta: 18 weld rows of rank 9 leave the loop wrenches indeterminate."""
    bad = indeterminate_columns(load_mechanism("robot_delta"))
    assert any(c.startswith("loop1_") for c in bad)
    assert not any(c.startswith("act_") for c in bad)
    assert indeterminate_columns(load_mechanism("cassie_like")) == set()


def test_registry_table_matches_the_engine():
    mech = load_mechanism("5bar_linkage_iso3d")
    full = load_motion(DATA / "5bar_linkage_iso3d.toml", mech)
    traj = Trajectory(mech.name, mech.actuated, full.t[:8], full.q[:8], full.qd[:8],
                      full.qdd[:8])
    table = solve_mechanism(mech, traj, model="pinocchio")
    assert list(table.columns) == output_columns(mech)
    assert np.array_equal(table.to_numpy(), pg.solve(mech, traj))


@pytest.mark.parametrize("name", ["cassie_like", "robot_delta"])
def test_joint_wrenches_along_the_axes_are_the_generalized_forces(name):
    """Each joint wrench (parent on child, world, about the joint origin) projected on its
    axis is the joint's generalized force: act_j if actuated, lock_j if locked, else 0."""
    mech = load_mechanism(name)
    full = load_motion(DATA / f"{name}.toml", mech)
    traj = Trajectory(mech.name, mech.actuated, full.t[:5], full.q[:5], full.qd[:5],
                      full.qdd[:5])
    table, qs, _, _ = pg.solve_states(mech, traj)
    cols = output_columns(mech)
    pm = pg.PinocchioMechanism(mech)
    i = 4
    pin.forwardKinematics(pm.model, pm.data, qs[i])
    scale = np.abs(table[i, [cols.index(f"act_{j}") for j in mech.actuated]]).max()
    for j in mech.joints:
        part = "f" if j.type == "prismatic" else "m"  # force along a slider, else moment
        moment = table[i, [cols.index(f"{j.name}_{part}{c}") for c in "xyz"]]
        axis = pm.data.oMi[pm.model.getJointId(j.name)].rotation @ j.axis
        expected = (table[i, cols.index(f"act_{j.name}")] if j.name in mech.actuated else
                    table[i, cols.index(f"lock_{j.name}")] if j.name in mech.locked else 0.0)
        # round-off of the force solve and the second rnea: 1e-12 of the largest force
        assert moment @ axis == pytest.approx(expected, abs=1e-12 * max(1.0, scale))


@pytest.mark.parametrize("name", ["5bar_linkage_iso6d", "cassie_like"])
def test_lu_fast_path_gives_the_same_table(name):
    """Newton by LU (square regular passive block) or by the minimum-norm SVD step: both
    close to NEWTON_TOL, so the tables agree far below 1e-9 of the largest entry."""
    mech = load_mechanism(name)
    full = load_motion(DATA / f"{name}.toml", mech)
    traj = Trajectory(mech.name, mech.actuated, full.t[:10], full.q[:10], full.qd[:10],
                      full.qdd[:10])
    fast = pg.solve_states(mech, traj, fast=True)[0]
    slow = pg.solve_states(mech, traj, fast=False)[0]
    assert np.abs(fast - slow).max() <= 1e-9 * max(1.0, np.abs(slow).max())
