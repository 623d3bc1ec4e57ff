"""A section-9 `Mechanism` as MuJoCo models: the bare tree with closure sites (and equalities).

The tree is `urdf_mjcf.mjspec_from_urdf` of the mechanism's URDF text: every URDF link a body
with its name and frame (``fusestatic`` off), no limits, damping, armature, friction or
contacts, the root link welded to the world at the identity. Massless moving links (the
inner links of a ball written as three hinges) get the joints below them
(`urdf_mjcf.merge_massless_chains`, exact); their own MuJoCo frames then differ from the
URDF ones, so every joint origin is read from its anchor (`joint_origins`).

Each closure k gets two sites, ``loop<k>_a`` on ``link_a`` and ``loop<k>_b`` on ``link_b``,
at the frames C_A and C_B. The inverse-dynamics model (`MjMechanism.model`) has no
equality: its closure rows are the shared core's (`tripteron_rps.closed_loop`, from the
site poses and ``mj_jacSite``), the same rows as every engine. `forward_model` adds MuJoCo's own
equalities for forward dynamics: ``connect`` (3d), ``weld`` of the two sites (6d; the site
frames coincide when closed, so the relative pose is the identity whatever the signs of the
site quaternions), two ``connect`` points along z (revolute: origins coincide and z aligned,
exactly), and a ``joint`` equality per lock. A universal closure has no MuJoCo equality:
`forward_model` refuses it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from tripteron_rps.engines.mujoco_engine.urdf_mjcf import merge_massless_chains, mjspec_from_urdf
from tripteron_rps.errors import InputError

#: Equality solver parameters of `forward_model`: time constant [s], damping ratio; the
#: stiffest impedance MuJoCo allows (d = 0.9999: constraint-space leakage (1 - d) / d).
SOLREF = (0.002, 1.0)
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: Distance of the second connect point of a revolute closure along z [m] (any length works).
REVOLUTE_ARM = 0.1


def _quat(rot):
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z])


@dataclass
class MjMechanism:
    """A compiled mechanism and the index arrays the engine needs (MuJoCo dof order).

    Attributes:
        mech: The description.
        spec: The tree spec with the closure sites (no equalities).
        model: Its compiled `MjModel` (``opt.gravity`` = the gravity it was built for).
        sites: Site ids, C_A sites of all closures first, then the C_B sites, shape (2k,).
        site_body: Their bodies, shape (2k,).
        act: Dofs of the actuated joints (``name_mot`` order).
        locked: Dofs of the locked joints (``locked_joints`` order).
        free: The other dofs (passive and locked), sorted.
        selection: S, shape (nv, n_act).
        coord_names: Joint name of every dof.
        prismatic: Dofs of the prismatic joints.
        q_init: The initial configuration as qpos (nq,) [rad or m].
        joint_ids: MuJoCo joint id of every moving tree joint (URDF order).
        child_body: Body of each tree joint's child link (URDF order).
        slide: True for prismatic tree joints (URDF order).
        merged: Links whose MuJoCo frames moved (massless links that received joints).
    """

    mech: object
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    sites: np.ndarray
    site_body: np.ndarray
    act: np.ndarray
    locked: np.ndarray
    free: np.ndarray
    selection: np.ndarray
    coord_names: list
    prismatic: np.ndarray
    q_init: np.ndarray
    joint_ids: np.ndarray
    child_body: np.ndarray
    slide: np.ndarray
    merged: list


def _spec(mech):
    """Tree spec with merged massless chains and the closure sites."""
    keep = frozenset(n for c in mech.closures for n in (c.link_a, c.link_b))
    try:
        spec = mjspec_from_urdf(mech.urdf_text)
        merged = merge_massless_chains(spec, keep)
    except InputError as exc:
        raise exc.located(file=mech.urdf_path) from None
    for c in mech.closures:
        for side, link, pose in (("a", c.link_a, c.placement_a), ("b", c.link_b, c.placement_b)):
            spec.body(link).add_site(name=f"loop{c.index}_{side}", pos=pose[:3, 3],
                                     quat=_quat(pose[:3, :3]))
    return spec, merged


def build(mech, gravity):
    """The `MjMechanism` of a description under `gravity` (world axes, (3,) [m/s^2]).

    Raises:
        InputError: A massless moving link cannot be merged, or MuJoCo rejects the tree
            (e.g. a moving body whose weld group has no mass).
    """
    spec, merged = _spec(mech)
    spec.option.gravity = np.asarray(gravity, dtype=float)
    try:
        m = spec.compile()
    except ValueError as exc:
        raise InputError(f"MuJoCo rejects the tree: {exc}", file=mech.urdf_path) from None
    if m.nq != m.nv or m.nv != len(mech.joints):
        raise InputError("MuJoCo's joints differ from the URDF's moving joints",
                         file=mech.urdf_path)
    sites = np.array([m.site(f"loop{c.index}_{s}").id for s in "ab" for c in mech.closures],
                     dtype=int)
    dof = {m.joint(j).name: int(m.jnt_dofadr[j]) for j in range(m.njnt)}
    act = np.array([dof[n] for n in mech.actuated], dtype=int)
    selection = np.zeros((m.nv, act.size))
    selection[act, np.arange(act.size)] = 1.0
    q_init = np.zeros(m.nq)
    for name, value in mech.initial_configuration.items():
        q_init[m.jnt_qposadr[m.joint(name).id]] = value
    coord_names = [m.joint(m.dof_jntid[i]).name for i in range(m.nv)]
    return MjMechanism(
        mech=mech, spec=spec, model=m, sites=sites, site_body=m.site_bodyid[sites].copy(),
        act=act, locked=np.array([dof[n] for n in mech.locked], dtype=int),
        free=np.setdiff1d(np.arange(m.nv), act), selection=selection,
        coord_names=coord_names,
        prismatic=np.array([dof[j.name] for j in mech.joints if j.type == "prismatic"],
                           dtype=int),
        q_init=q_init, joint_ids=np.array([m.joint(j.name).id for j in mech.joints], dtype=int),
        child_body=np.array([m.body(j.child).id for j in mech.joints], dtype=int),
        slide=np.array([j.type == "prismatic" for j in mech.joints], dtype=bool),
        merged=merged)


def joint_origins(mm, d):
    """World origins of the tree joints' frames (URDF order) at the state in `d`, (n, 3) [m].

    A hinge's frame origin is its anchor ``xanchor``; a slide's anchor is the origin at
    q = 0, moved by ``xaxis * q`` (its child frame translates along the axis).
    """
    m = mm.model
    out = d.xanchor[mm.joint_ids].copy()
    if mm.slide.any():
        ids = mm.joint_ids[mm.slide]
        out[mm.slide] += d.xaxis[ids] * d.qpos[m.jnt_qposadr[ids]][:, None]
    return out


def forward_model(mm):
    """The tree with MuJoCo equalities for the closures and locks (module docstring).

    Locks hold the joint at the initial configuration's value (``polycoef[0]``).

    Raises:
        InputError: A universal closure (MuJoCo has no equality for it).
    """
    spec = mm.spec.copy()
    spec.option.jacobian = mujoco.mjtJacobian.mjJAC_DENSE  # efc_J as a dense (nefc, nv)
    eq, obj = mujoco.mjtEq, mujoco.mjtObj.mjOBJ_SITE
    for c in mm.mech.closures:
        a, b = f"loop{c.index}_a", f"loop{c.index}_b"
        if c.kind == "universal":
            raise InputError(f"closure {c.index} ({c.frame_a}, {c.frame_b}): a universal "
                             "closure has no MuJoCo equality", file=mm.mech.yaml_path)
        if c.kind == "6d":
            spec.add_equality(type=eq.mjEQ_WELD, objtype=obj, name1=b, name2=a,
                              solref=SOLREF, solimp=SOLIMP)
            continue
        spec.add_equality(type=eq.mjEQ_CONNECT, objtype=obj, name1=b, name2=a,
                          solref=SOLREF, solimp=SOLIMP)
        if c.kind == "revolute":
            for side, link, pose in (("a", c.link_a, c.placement_a),
                                     ("b", c.link_b, c.placement_b)):
                spec.body(link).add_site(name=f"loop{c.index}_{side}z",
                                         pos=pose[:3, 3] + REVOLUTE_ARM * pose[:3, 2])
            spec.add_equality(type=eq.mjEQ_CONNECT, objtype=obj, name1=f"{b}z",
                              name2=f"{a}z", solref=SOLREF, solimp=SOLIMP)
    for name in mm.mech.locked:
        value = float(mm.mech.initial_configuration.get(name, 0.0))
        spec.add_equality(type=eq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT, name1=name,
                          data=[value] + [0.0] * 11, solref=SOLREF, solimp=SOLIMP)
    return spec.compile()
