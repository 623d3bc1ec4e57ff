"""A section-9 `Mechanism` as MuJoCo models: the bare tree with closure sites (and equalities).

The tree is `urdf_mjcf.mjspec_from_urdf` of the mechanism's URDF text: every URDF link a body
with its name and frame (``fusestatic`` off), no limits, damping, armature, friction or
contacts, the root link welded to the world at the identity. Massless moving links (the
inner links of a ball written as three hinges) get the joints below them
(`urdf_mjcf.merge_massless_chains`, exact); their own MuJoCo frames then differ from the
URDF ones, so every joint origin is read from its anchor (`joint_origins`).

Each closure k gets two sites, ``loop<k>_a`` on ``link_a`` and ``loop<k>_b`` on ``link_b``,
at the frames C_A and C_B. The inverse-dynamics model (`MjMechanism.model`) has no
equality: its closure rows are the shared core's (`closed_loop.ClosureSet`, from the site
poses and ``mj_jacSite``), the same rows as every engine. `forward_model` adds MuJoCo's own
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

from tripteron_rps.engines import closed_loop as cl
from tripteron_rps.engines.urdf_mjcf import merge_massless_chains, mjspec_from_urdf
from tripteron_rps.errors import InputError

#: Closure kinds of section 9 -> the shared core's row sets.
CORE_KIND = {"3d": "point", "6d": "weld", "revolute": "revolute", "universal": "universal"}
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
    """A compiled mechanism and the index arrays the engine needs.

    Attributes:
        mech: The description.
        spec: The tree spec with the closure sites (no equalities).
        model: Its compiled `MjModel` (gravity = ``mech.gravity``).
        closures: The core's `closed_loop.Closure` per closure (yaml order).
        rows: The core's row set (`closed_loop.ClosureSet`) of the closures.
        sites: Site ids, C_A sites of all closures first, then the C_B sites, shape (2k,).
        site_body: Their bodies, shape (2k,).
        act, lock: Dof indices of the actuated and locked joints (yaml orders).
        fixed: ``act`` then ``lock``: the coordinates the kinematics holds given.
        passive: The other dofs (sorted).
        selection: [S_act S_lock], shape (nv, n_act + n_lock).
        joint_ids: MuJoCo joint id of every moving tree joint (URDF order).
        child_body: Body of each tree joint's child link (URDF order).
        slide: True for prismatic tree joints (URDF order).
        merged: Links whose MuJoCo frames moved (massless links that received joints).
    """

    mech: object
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    closures: list
    rows: cl.ClosureSet
    sites: np.ndarray
    site_body: np.ndarray
    act: np.ndarray
    lock: np.ndarray
    fixed: np.ndarray
    passive: np.ndarray
    selection: np.ndarray
    joint_ids: np.ndarray
    child_body: np.ndarray
    slide: np.ndarray
    merged: list

    def dof(self, name):
        """Dof index of the tree joint `name`."""
        return int(self.model.jnt_dofadr[self.model.joint(name).id])

    def qpos(self, values):
        """The qpos (nq,) of a joint name -> value mapping (others 0) [rad or m]."""
        q = np.zeros(self.model.nq)
        for name, value in values.items():
            q[self.model.jnt_qposadr[self.model.joint(name).id]] = value
        return q


def _spec(mech):
    """Tree spec with merged massless chains and the closure sites."""
    keep = frozenset(n for c in mech.closures for n in (c.link_a, c.link_b))
    try:
        spec = mjspec_from_urdf(mech.urdf_text)
        merged = merge_massless_chains(spec, keep)
    except InputError as exc:
        raise exc.located(file=mech.urdf_path) from None
    spec.option.gravity = np.asarray(mech.gravity, dtype=float)  # [m/s^2], world = root
    for c in mech.closures:
        for side, link, pose in (("a", c.link_a, c.placement_a), ("b", c.link_b, c.placement_b)):
            spec.body(link).add_site(name=f"loop{c.index}_{side}", pos=pose[:3, 3],
                                     quat=_quat(pose[:3, :3]))
    return spec, merged


def build(mech):
    """The `MjMechanism` of a description (compiled once; callers cache it).

    Raises:
        InputError: A massless moving link cannot be merged, or MuJoCo rejects the tree
            (e.g. a moving body whose weld group has no mass).
    """
    spec, merged = _spec(mech)
    try:
        m = spec.compile()
    except ValueError as exc:
        raise InputError(f"MuJoCo rejects the tree: {exc}", file=mech.urdf_path) from None
    closures = [cl.Closure(f"loop{c.index}", CORE_KIND[c.kind], c.link_a, c.link_b,
                           c.placement_a[:3, 3], c.placement_a[:3, :3], c.placement_b[:3, 3],
                           c.placement_b[:3, :3]) for c in mech.closures]
    sites = np.array([m.site(f"loop{c.index}_{s}").id for s in "ab" for c in mech.closures],
                     dtype=int)
    act = np.array([m.jnt_dofadr[m.joint(n).id] for n in mech.actuated], dtype=int)
    lock = np.array([m.jnt_dofadr[m.joint(n).id] for n in mech.locked], dtype=int)
    fixed = np.concatenate([act, lock])
    selection = np.zeros((m.nv, fixed.size))
    selection[fixed, np.arange(fixed.size)] = 1.0
    joint_ids = np.array([m.joint(j.name).id for j in mech.joints], dtype=int)
    return MjMechanism(
        mech=mech, spec=spec, model=m, closures=closures, rows=cl.ClosureSet(closures),
        sites=sites, site_body=m.site_bodyid[sites].copy(), act=act, lock=lock, fixed=fixed,
        passive=np.setdiff1d(np.arange(m.nv), fixed), selection=selection,
        joint_ids=joint_ids, child_body=np.array([m.body(j.child).id for j in mech.joints]),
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
                          data=[value, 0, 0, 0, 0] + [0.0] * 6, solref=SOLREF, solimp=SOLIMP)
    return spec.compile()
