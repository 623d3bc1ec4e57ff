"""The example-parallel-robots keys that change the tree: ``joint_name`` / ``joint_type``.

The collection's loader replaces the URDF joints named in ``joint_name`` by the kind at the
same position of ``joint_type``, at the joint's own placement (its URDF axis is ignored):

* ``SPHERICAL``: a ball about the joint origin, written here as three hinges ``<J>_rev0``,
  ``<J>_rev1``, ``<J>_rev2`` about the x, y, z axes of the joint frame, with two massless
  links ``<J>_int1``, ``<J>_int2`` between them (the collection's own three-hinge balls; the
  engines need one coordinate per joint). The ball is singular where ``<J>_rev1`` = +-pi/2.
* ``UJOINT_XY`` / ``UJOINT_YZ`` / ``UJOINT_ZX``: a universal joint, two hinges ``<J>_X`` then
  ``<J>_Y`` (resp. ``_Y``/``_Z``, ``_Z``/``_X``) about those axes of the joint frame, with a
  massless link ``<J>_int`` between them (the collection's names).
* ``FIXED``: the joint held at zero (a fixed joint at its URDF origin).

Older folders of the collection name the joints by a substring instead: ``rotule_name``
(every joint whose name contains it is ``SPHERICAL``) and ``name_mot`` as one string (every
moving joint whose name contains it is actuated, URDF order); ``Lidmot`` / ``Lidvmot`` are
Pinocchio indices of those joints and are not needed.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET

from ..errors import InputError, InputWarning

#: joint_type kinds -> hinge axes (joint frame) and the suffixes of the new joints.
JOINT_TYPES = {
    "SPHERICAL": (("1 0 0", "_rev0"), ("0 1 0", "_rev1"), ("0 0 1", "_rev2")),
    "UJOINT_XY": (("1 0 0", "_X"), ("0 1 0", "_Y")),
    "UJOINT_YZ": (("0 1 0", "_Y"), ("0 0 1", "_Z")),
    "UJOINT_ZX": (("0 0 1", "_Z"), ("1 0 0", "_X")),
    "FIXED": (),
}
#: Keys of older collection folders that the engines do not need (indices into Pinocchio's q).
IGNORED_KEYS = ("Lidmot", "Lidvmot")


def _massless_link(name):
    link = ET.Element("link", name=name)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "mass", value="0.0")
    ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
    return link


def _hinge(name, parent, child, axis, origin=None):
    joint = ET.Element("joint", name=name, type="revolute")
    if origin is not None:
        joint.append(origin)
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "axis", xyz=axis)
    ET.SubElement(joint, "limit", effort="1", velocity="20")
    return joint


def replacements(data, path, lines):
    """The yaml's joint replacements as {joint name: kind}, both spellings of the collection.

    Raises:
        InputError: naming the key at fault (lengths, unknown kinds, non-string names).
    """
    out = {}
    names, kinds = data.get("joint_name"), data.get("joint_type")
    if names is not None or kinds is not None:
        line = lines.get("joint_name", lines.get("joint_type"))
        names = [] if names is None else names
        kinds = [] if kinds is None else kinds
        if (not isinstance(names, list) or not isinstance(kinds, list)
                or not all(isinstance(n, str) for n in names)):
            raise InputError("'joint_name' and 'joint_type' must be lists (joint names, kinds)",
                             file=path, line=line)
        if len(names) != len(kinds):
            raise InputError(f"'joint_type' must list one kind per joint_name ({len(names)} "
                             f"names, {len(kinds)} kinds)", file=path,
                             line=lines.get("joint_type", line))
        for name, kind in zip(names, kinds, strict=True):
            if kind not in JOINT_TYPES:
                raise InputError(f"'joint_type': joint '{name}' has kind {kind!r} (kinds: "
                                 f"{', '.join(JOINT_TYPES)})", file=path,
                                 line=lines.get("joint_type", line))
            if name in out:
                raise InputError(f"'joint_name' names joint '{name}' twice", file=path,
                                 line=line)
            out[name] = kind
    return out


def rotule_joints(data, joint_names, path, lines):
    """The joints an older folder's ``rotule_name`` substring makes SPHERICAL."""
    pattern = data.get("rotule_name")
    if pattern is None:
        return {}
    if not isinstance(pattern, str) or not pattern:
        raise InputError("'rotule_name' must be a (part of a) joint name", file=path,
                         line=lines.get("rotule_name"))
    return {n: "SPHERICAL" for n in joint_names if pattern in n}


def joint_names_of(text):
    """Names of the URDF's joints (document order); [] when the text is not XML."""
    try:
        return [e.get("name") for e in ET.fromstring(text).findall("joint")]
    except ET.ParseError:
        return []


def replace_joints(text, kinds, file, yaml_path, line):
    """The URDF text with the joints of `kinds` ({name: kind}) replaced (module docstring).

    Raises:
        InputError: a named joint that is prismatic, or a new name that clashes with one of
            the tree's (a named joint absent from the tree is a warning and is skipped).
    """
    if not kinds:
        return text
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InputError(f"malformed URDF: {exc}", file=file) from None
    joints = {e.get("name"): e for e in root.findall("joint")}
    taken = set(joints) | {e.get("name") for e in root.findall("link")}
    for name, kind in kinds.items():
        e = joints.get(name)
        if e is None:  # the collection's own loader skips such entries: so do we, aloud
            warnings.warn(InputWarning(f"{yaml_path}: 'joint_name': '{name}' is not a joint of "
                                       "the tree; entry ignored"), stacklevel=2)
            continue
        if e.get("type") not in ("revolute", "continuous", "fixed"):
            raise InputError(f"'joint_name': '{name}' is a {e.get('type')} joint; only "
                             f"revolute, continuous or fixed joints can become {kind}",
                             file=yaml_path, line=line)
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            for child in e.findall(tag):
                e.remove(child)
        if kind == "FIXED":
            e.set("type", "fixed")
            continue
        hinges = JOINT_TYPES[kind]
        new_joints = [name + suffix for _, suffix in hinges]
        new_links = ([f"{name}_int{k}" for k in range(1, len(hinges))] if len(hinges) > 2
                     else [f"{name}_int"])
        for new in new_joints + new_links:
            if new in taken:
                raise InputError(f"'joint_name': replacing '{name}' ({kind}) makes a joint or "
                                 f"link '{new}', which the tree already has", file=yaml_path,
                                 line=line)
            taken.add(new)
        parent, child = e.find("parent"), e.find("child")
        if parent is None or child is None:
            continue  # the tree reader names the joint at fault
        parent, child = parent.get("link"), child.get("link")
        origin = e.find("origin")
        chain = [parent, *new_links, child]
        index = list(root).index(e)
        root.remove(e)
        new = [_massless_link(n) for n in new_links]
        for k, (axis, _) in enumerate(hinges):
            new.append(_hinge(new_joints[k], chain[k], chain[k + 1], axis,
                              origin if k == 0 else None))
        for offset, element in enumerate(new):
            root.insert(index + offset, element)
    return ET.tostring(root, encoding="unicode")
