"""The kinematic tree of a URDF text: moving joints, fixed-joint bodies (no geometry read)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError

#: Tree joint types that move (one coordinate each); ``fixed`` joints are merged into bodies.
MOVING_TYPES = ("revolute", "continuous", "prismatic")


def _frozen(array):
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class JointSpec:
    """A moving joint of the tree (one coordinate).

    Attributes:
        name: URDF joint name.
        type: ``"revolute"``, ``"continuous"`` or ``"prismatic"``.
        parent: Parent link name.
        child: Child link name.
        axis: Unit joint axis in the joint frame, shape (3,).
        origin: Pose of the joint frame in the parent link's frame, (4, 4) [m].
    """

    name: str
    type: str
    parent: str
    child: str
    axis: np.ndarray
    origin: np.ndarray


def _transform(origin_element):
    """The (4, 4) pose of a URDF ``<origin xyz rpy>`` element (None: identity)."""
    pose = np.eye(4)
    if origin_element is None:
        return pose
    xyz = [float(v) for v in origin_element.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in origin_element.get("rpy", "0 0 0").split()]
    if len(xyz) != 3 or len(rpy) != 3:
        raise ValueError("origin xyz and rpy need 3 numbers each")
    pose[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: R = Rz(y) Ry(p) Rx(r)
    pose[:3, 3] = xyz
    return pose


class Tree:
    """Links and joints of a URDF text (no geometry read)."""

    def __init__(self, text, file):
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise InputError(f"malformed URDF: {exc}", file=file) from None
        if root.tag != "robot":
            raise InputError("not a URDF: the root element is not <robot>", file=file)
        self.links = [e.get("name") for e in root.findall("link")]
        for kind, names in (("link", self.links),
                            ("joint", [e.get("name") for e in root.findall("joint")])):
            if None in names:
                raise InputError(f"a URDF {kind} has no name", file=file)
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise InputError(f"URDF {kind} name(s) used twice: {', '.join(twice)} (every "
                                 f"{kind} needs its own name)", file=file)
        self.parent_joint = {}
        self.joint_child = {}
        self.moving = []
        for e in root.findall("joint"):
            name, kind = e.get("name"), e.get("type")
            parent, child = e.find("parent"), e.find("child")
            if parent is None or child is None:
                raise InputError(f"URDF joint '{name}' needs <parent> and <child>", file=file)
            parent, child = parent.get("link"), child.get("link")
            for link in (parent, child):
                if link not in self.links:
                    raise InputError(f"URDF joint '{name}' names unknown link '{link}'",
                                     file=file)
            if child in self.parent_joint:
                raise InputError(f"URDF link '{child}' has two parent joints", file=file)
            if e.find("mimic") is not None:
                raise InputError(f"URDF joint '{name}': mimic joints are not supported "
                                 "(write the coupling as a closure)", file=file)
            try:
                origin = _transform(e.find("origin"))
                axis_e = e.find("axis")
                axis = np.array([float(v) for v in (axis_e.get("xyz", "1 0 0") if axis_e
                                                    is not None else "1 0 0").split()])
            except ValueError as exc:
                raise InputError(f"URDF joint '{name}': {exc}", file=file) from None
            self.parent_joint[child] = (name, kind, parent, origin)
            self.joint_child[name] = child
            if kind in MOVING_TYPES:
                norm = np.linalg.norm(axis) if axis.shape == (3,) else 0.0
                if not norm > 0.0:
                    raise InputError(f"URDF joint '{name}' has no axis", file=file)
                self.moving.append(JointSpec(name, kind, parent, child, _frozen(axis / norm),
                                             _frozen(origin)))
            elif kind != "fixed":
                raise InputError(f"URDF joint '{name}' has type '{kind}': only revolute, "
                                 "continuous, prismatic and fixed joints are supported (the "
                                 "base is welded to the world)", file=file)
        roots = [link for link in self.links if link not in self.parent_joint]
        if len(roots) != 1:
            raise InputError(f"the URDF must be one tree with one root link, found roots "
                             f"{roots}", file=file)
        self.root = roots[0]

    def body_of(self, frame):
        """(body link, (4, 4) pose of `frame` in it) for a link or joint name, else None."""
        link = self.joint_child.get(frame, frame if frame in self.links else None)
        if link is None:
            return None
        pose = np.eye(4)
        while link in self.parent_joint and self.parent_joint[link][1] == "fixed":
            _, _, parent, origin = self.parent_joint[link]
            pose = origin @ pose
            link = parent
        return link, pose
