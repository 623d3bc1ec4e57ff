"""URDF (XML text) -> `mujoco.MjSpec` with exactly the rigid-body tree of the URDF.

MuJoCo's URDF import is written for simulation: it fuses static bodies, turns `<limit>`,
`<dynamics>` and `<mimic>` into forces and constraints, and makes geoms out of the meshes.
An inverse-dynamics comparison against Pinocchio's `rnea` needs the bare tree instead: every
URDF link a body with its mass, CoM and inertia as written, every joint a frictionless,
undamped, unlimited joint, and nothing else. What is switched off, and why:

==========================  =====================================================================
URDF / MuJoCo feature       what the converter does (Pinocchio's `buildModelFromXML` has none)
==========================  =====================================================================
`<visual>`, `<collision>`   removed before parsing: no geoms, so no contacts, no mesh files read
                            (with ``meshdir`` the visuals are kept as collision-free geoms)
`fusestatic` (URDF: on)     off: every link stays its own body, so each link's frame and name
                            survive (fusing changes no dynamics, but hides the frames)
`inertiafromgeom`           ``false``: masses and inertias only from `<inertial>` (a link without
                            one is massless, as in Pinocchio)
`balanceinertia`            off: an inertia that violates the triangle inequality is an error,
                            not silently changed
`boundmass`, `boundinertia` 0: no lower bound added to masses or inertias
`settotalmass`              -1 (off): no rescaling of masses
`<limit lower upper>`       ``limited = false``: MuJoCo's limit constraint pushes back whenever a
                            joint is outside its range (at q = 0 the Panda's joint 4 is, and
                            MuJoCo adds about 480 N m); `rnea` has no limits
`<limit effort>`            ``actfrclimited = false`` (it only clamps actuators; there are none)
`<dynamics damping>`        damping 0 (a passive force -b qd in `qfrc_passive`)
`<dynamics friction>`       frictionloss 0 (a dry-friction constraint force)
armature, stiffness         0 (MuJoCo adds armature to the mass matrix; a spring is passive)
`<mimic>`                   removed: MuJoCo makes it a joint equality constraint, Pinocchio's
                            default (``mimic=False``) an independent joint
fluid forces                ``density = viscosity = 0``, ``wind = 0`` (their defaults, set anyway)
`<mujoco>` in the URDF      replaced by the converter's own `<compiler>` settings above
==========================  =====================================================================

Frames: MuJoCo's URDF parser attaches the root link at the world origin with the identity
orientation, as Pinocchio's fixed base does; a link named ``world`` becomes MuJoCo's world
body (and Pinocchio's universe). Gravity stays MuJoCo's default (0, 0, -9.81) m/s^2 in world
axes, the same as Pinocchio's default `model.gravity`.

Quaternions: MuJoCo stores them (w, x, y, z), Pinocchio's `q` of a free flyer holds
(x, y, z, w); with ``floating_base=True`` the free joint is named ``root_joint``, as Pinocchio
names the root joint, and callers convert the order (see `tests/test_conformance.py`).

Writing MJCF: `MjSpec.to_xml` prints numbers with 6 significant digits (a mass of 4.970684 kg is
written 4.97068), so a model read back from its file is not the spec's model. `mjcf_xml` writes
17 significant digits, which reproduce every double exactly.
"""

from __future__ import annotations

import ctypes
import glob
import os
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from tripteron_rps.errors import InputError

#: Name of the free joint added by ``floating_base=True`` (Pinocchio's name for its root joint).
ROOT_JOINT_NAME = "root_joint"

# Compiler settings written into the URDF's <mujoco> extension element: MuJoCo applies
# `fusestatic` while it parses a URDF, so setting it on the spec afterwards is too late.
_COMPILER_ATTRIBUTES = {
    "fusestatic": "false",
    "inertiafromgeom": "false",
    "balanceinertia": "false",
    "boundmass": "0",
    "boundinertia": "0",
    "settotalmass": "-1",
    "angle": "radian",
}


def _strip_urdf(root: ET.Element, keep_visual: bool) -> None:
    """Remove geometry, mimic tags and any `<mujoco>` extension from a parsed URDF, in place."""
    for link in root.iter("link"):
        for tag in ("collision",) if keep_visual else ("collision", "visual"):
            for element in link.findall(tag):
                link.remove(element)
    for joint in root.iter("joint"):
        for element in joint.findall("mimic"):
            joint.remove(element)
    for element in root.findall("mujoco"):
        root.remove(element)


def _bare_tree(spec: mujoco.MjSpec) -> None:
    """Switch off every joint-level force and bound that `rnea` does not have, in place."""
    for joint in spec.joints:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.damping = [0.0, 0.0, 0.0]  # mujoco 4: polynomial damping coefficients
        joint.frictionloss = 0.0
        joint.armature = 0.0
        joint.stiffness = [0.0, 0.0, 0.0]  # mujoco 4: polynomial stiffness coefficients
        joint.springdamper = [0.0, 0.0]
        joint.actgravcomp = False
    for geom in spec.geoms:  # only the kept visuals (meshdir given): no contacts
        geom.contype = 0
        geom.conaffinity = 0
    spec.option.density = 0.0  # [kg/m^3]
    spec.option.viscosity = 0.0  # [Pa s]
    spec.option.wind = [0.0, 0.0, 0.0]  # [m/s]


def _massless(body) -> bool:
    """True when a body has exactly zero mass and inertia (a URDF link with none)."""
    full = np.asarray(body.fullinertia, dtype=float)
    return (body.mass == 0.0 and not np.any(np.asarray(body.inertia))
            and (np.isnan(full[0]) or not np.any(full)))


def _move_joints_up(spec, child, parent) -> None:
    """Move every joint of `child` onto its `parent` body, after the parent's own joints.

    MuJoCo composes a body's joints in order, each about its anchor in the body frame as
    already moved by the previous ones: pose = X_parent * prod_i X(p_i) R(a_i, q_i) X(-p_i)
    (body-frame product of exponentials). The child's joint j (anchor p_j, axis a_j in the
    child frame, child placed at (R_c, t_c) in the parent) is the parent-frame joint with
    anchor R_c p_j + t_c and axis R_c a_j, and the child then rides on the parent with no
    joint of its own: the chain's poses, velocities and hence dynamics are unchanged.
    """
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(child.quat, dtype=float) / np.linalg.norm(child.quat))
    rot = rot.reshape(3, 3)
    moved = [(j.name, j.type, rot @ np.asarray(j.pos) + np.asarray(child.pos),
              rot @ np.asarray(j.axis)) for j in child.joints]
    for joint in list(child.joints):
        spec.delete(joint)
    for name, jtype, pos, axis in moved:
        parent.add_joint(name=name, type=jtype, pos=pos, axis=axis)


def merge_massless_chains(spec: mujoco.MjSpec, keep: frozenset[str] = frozenset()) -> list[str]:
    """Make a spec with massless moving links compile, without changing its dynamics.

    MuJoCo rejects a moving body whose mass and inertia (with its welded children) are zero,
    e.g. the two inner links of a ball joint written as three hinges. Each such link L with
    exactly one child body C has C's joints moved onto L (`_move_joints_up`): C then rides
    on L, so L's weld group carries C's mass, while every link keeps its body, name and
    frame (C's frame is still C's link frame, and the wrench MuJoCo reports on C's subtree
    is still the one across C's URDF joint). Chains are done from the leaves up.

    Args:
        spec: From `mjspec_from_urdf` (modified in place).
        keep: Links whose own frame is used (e.g. closure frames): not merged.

    Returns:
        The names of the links that received joints, in merge order. Their bodies now move
        with their descendants' joints, so their MuJoCo frames are not their URDF link
        frames (they are massless: only the frames differ, never the dynamics); a joint's
        origin is its anchor ``xanchor`` (plus ``xaxis * q`` for a slide).

    Raises:
        InputError: A massless moving link cannot be merged (no child, several children,
            or it carries a frame in `keep`); the message names it. (A massless link with
            one welded child is left alone: MuJoCo accepts its weld group if that has mass.)
    """
    merged = []

    def visit(body):
        for child in list(body.bodies):
            visit(child)
        if body.name == "world" or not list(body.joints) or not _massless(body):
            return
        children = list(body.bodies)
        if len(children) == 1 and not list(children[0].joints) and body.name not in keep:
            return  # a massive welded child: MuJoCo accepts the weld group as it is
        problem = ("carries a closure frame" if body.name in keep else
                   "has no child link" if not children else
                   f"has {len(children)} child links" if len(children) > 1 else None)
        if problem:
            raise InputError(f"massless moving link {body.name!r} {problem}: give it a mass "
                             "and inertia in the URDF")
        _move_joints_up(spec, children[0], body)
        merged.append(body.name)

    visit(spec.worldbody)
    _bare_tree(spec)  # the moved joints are new elements: no limits, damping, ...
    return merged


def mjspec_from_urdf(
    urdf_xml: str,
    *,
    meshdir: str | os.PathLike[str] | None = None,
    floating_base: bool = False,
    merge_massless: bool = False,
    keep: frozenset[str] = frozenset(),
) -> mujoco.MjSpec:
    """Convert a URDF document to a MuJoCo spec holding exactly its rigid-body tree.

    Every URDF link becomes a body of the same name (a link named ``world`` is MuJoCo's world
    body) with the link's `<inertial>` mass [kg], CoM [m] and inertia [kg m^2] unchanged; every
    joint keeps its name, type, axis and placement, with limits, damping, friction, armature
    and mimic coupling removed (module docstring: what and why).

    Args:
        urdf_xml: The URDF document as text (e.g. xacro's output).
        meshdir: None (default) drops all `<visual>` and `<collision>` geometry. A directory
            keeps the `<visual>` elements as collision-free geoms (contype = conaffinity = 0,
            no mass: `inertiafromgeom` is off) for viewing; mesh file names are reduced to
            their base names (`strippath`) and read from this directory when compiled.
        floating_base: Add a free joint named `ROOT_JOINT_NAME` to the root link, as
            Pinocchio's ``buildModelFromXML(xml, pin.JointModelFreeFlyer())`` does. MuJoCo's
            free joint takes qpos (x, y, z, qw, qx, qy, qz), qvel (world-frame linear velocity
            of the body origin [m/s], body-frame angular velocity [rad/s]).
        merge_massless: Move the joints below massless moving links onto them
            (`merge_massless_chains`, exact), so that MuJoCo accepts them.
        keep: With `merge_massless`: links whose frames must stay put (not merged).

    Returns:
        An uncompiled `mujoco.MjSpec`; call `.compile()` for the `MjModel`.

    Raises:
        InputError: The text is not XML, not a URDF, or MuJoCo's parser rejects it.
    """
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as exc:
        raise InputError(f"URDF is not well-formed XML: {exc}") from exc
    if root.tag != "robot":
        raise InputError(f"URDF root element is <{root.tag}>, expected <robot>")
    link_names = [link.get("name") for link in root.iter("link")]

    _strip_urdf(root, keep_visual=meshdir is not None)
    compiler = dict(_COMPILER_ATTRIBUTES)
    compiler["discardvisual"] = "false" if meshdir is not None else "true"
    if meshdir is not None:
        compiler["meshdir"] = os.fspath(meshdir)
        compiler["strippath"] = "true"
    extension = ET.SubElement(root, "mujoco")
    ET.SubElement(extension, "compiler", compiler)

    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as exc:
        raise InputError(f"MuJoCo cannot parse the URDF: {exc}") from exc

    body_names = {body.name for body in spec.bodies} | {"world"}
    missing = [name for name in link_names if name not in body_names]
    if missing:  # fusestatic must have been honoured: one body per link
        raise InputError(f"URDF links lost in the MuJoCo import: {', '.join(missing)}")

    _bare_tree(spec)
    if merge_massless:
        merge_massless_chains(spec, keep)
    if floating_base:
        roots = [body for body in spec.worldbody.bodies]
        if len(roots) != 1 or roots[0].joints:
            raise InputError("floating_base needs exactly one root link fixed to the world")
        roots[0].add_freejoint(name=ROOT_JOINT_NAME)
    return spec


def _xml_precision_setter():
    """MuJoCo's own switch of its XML writer's precision (used by MuJoCo's tests), or None."""
    libraries = glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "*mujoco*.so*"))
    libraries += glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "*mujoco*.dylib"))
    libraries += glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "mujoco*.dll"))
    for path in libraries:
        try:
            library = ctypes.CDLL(path)  # already loaded by the bindings: the same instance
            return library._mjPRIVATE__get_xml_precision, library._mjPRIVATE__set_xml_precision
        except (OSError, AttributeError):
            continue
    return None


def mjcf_xml(spec: mujoco.MjSpec) -> str:
    """MJCF text of a spec with every number at full double precision (17 significant digits).

    Use it instead of `MjSpec.to_xml` (6 significant digits) to write a model file that
    compiles to the same `MjModel` as the spec. Note that MuJoCo writes a body's `<inertial>`
    only when its ``ipos`` was set (an unset ``ipos`` is ``[nan, 0, 0]``).

    Args:
        spec: The model; it is compiled by `to_xml` if it has not been.

    Returns:
        The MJCF document.

    Raises:
        RuntimeError: This MuJoCo build does not export the writer's precision switch.
    """
    switch = _xml_precision_setter()
    if switch is None:
        raise RuntimeError("cannot set MuJoCo's XML precision: MJCF would be written lossy")
    get_precision, set_precision = switch
    set_precision.argtypes = [ctypes.c_int]
    previous = get_precision()
    set_precision(17)
    try:
        return spec.to_xml()
    finally:
        set_precision(previous)
