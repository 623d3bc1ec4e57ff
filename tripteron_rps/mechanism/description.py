"""A mechanism folder (docs/mechanisms.md) read into one frozen `Mechanism`.

The folder holds ``robot.yaml`` (the closures, actuated joints and this project's optional
keys) and the tree (``robot.urdf`` or a ``.urdf.xacro`` expanded with ``xacro_args``). Every
name the yaml uses is checked against the tree; every problem is an `InputError` naming the
file, the key and the name at fault. Visual and collision geometry is never read, so absent
mesh files are not an error. The URDF root link is welded to the world, whatever its name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from .. import params
from ..errors import InputError
from ..files import load_yaml_with_lines, read_text
from . import collection
from .urdf_tree import MOVING_TYPES, JointSpec, Tree, _frozen  # noqa: F401  (MOVING_TYPES re-exported)

#: The catalogue, ``models/<name>/robot.yaml``: the installed package data or the checkout's.
MODELS_DIR = params.MODELS_DIR

#: Closure kinds (section 9): frames C_A, C_B with ``3d`` origins coincide, ``6d`` frames
#: coincide, ``revolute`` origins coincide and z axes aligned, ``universal`` origins coincide
#: and x_A normal to y_B.
KINDS = ("3d", "6d", "revolute", "universal")
#: The wrench components of every joint, loop and lock column group (section 9).
WRENCH = ("fx", "fy", "fz", "mx", "my", "mz")

_COLLECTION_KEYS = ("closed_loop", "type", "name_mot", "joint_name", "joint_type",
                    "rotule_name", *collection.IGNORED_KEYS)
_PROJECT_KEYS = ("name", "description", "urdf", "xacro_args", "gravity",
                 "initial_configuration", "locked_joints", "analytic")


@dataclass(frozen=True)
class ClosureSpec:
    """A loop closure between frame C_A and frame C_B (A first-named in the yaml).

    Attributes:
        index: 1-based position in the yaml (column prefix ``loop<index>_``).
        kind: ``"3d"``, ``"6d"``, ``"revolute"`` or ``"universal"``.
        frame_a: The yaml name of C_A (a URDF link, or a joint: its child link's frame).
        frame_b: The yaml name of C_B.
        link_a: The body that carries C_A: the root link or the child link of a moving joint
            (links attached by fixed joints are part of their parent's body, as in both
            engines).
        link_b: The body that carries C_B.
        placement_a: Pose of C_A in link_a's frame, (4, 4) [m] (identity when C_A is the
            body's own frame); read-only.
        placement_b: Pose of C_B in link_b's frame, (4, 4) [m]; read-only.
    """

    index: int
    kind: str
    frame_a: str
    frame_b: str
    link_a: str
    link_b: str
    placement_a: np.ndarray
    placement_b: np.ndarray


@dataclass(frozen=True)
class Mechanism:
    """A mechanism of section 9: a tree, its closures, actuators and locks.

    Attributes:
        name: The yaml ``name``, default the folder's name.
        folder: Absolute path of the folder.
        description: Free text (yaml ``description``), default empty.
        urdf_path: The tree file as given (``robot.urdf`` or a ``.urdf.xacro``).
        urdf_text: The URDF XML (xacro expanded with ``xacro_args``).
        closures: The closures in yaml order.
        actuated: ``name_mot``: actuated joints, in trajectory-column order.
        locked: ``locked_joints``: passive joints held at their initial value.
        gravity: Gravity in the root link's (= world) frame, shape (3,) [m/s^2].
        initial_configuration: Joint name -> assembly guess [rad or m]; other joints 0.
        analytic: ``"module:function"`` of the researcher's own model, or None.
        joints: The moving joints of the tree, in URDF order.
        root_link: The URDF root link (welded to the world).
        yaml_path: The description file, for error messages.
    """

    name: str
    folder: Path
    description: str
    urdf_path: Path
    urdf_text: str
    closures: tuple[ClosureSpec, ...]
    actuated: tuple[str, ...]
    locked: tuple[str, ...]
    gravity: np.ndarray
    initial_configuration: Mapping[str, float]
    analytic: str | None
    joints: tuple[JointSpec, ...]
    root_link: str
    yaml_path: Path

    @property
    def joint_names(self):
        """Names of the moving tree joints, URDF order."""
        return tuple(j.name for j in self.joints)

    def joint(self, name):
        """The `JointSpec` called `name`."""
        return self.joints[self.joint_names.index(name)]


def output_columns(mech):
    """The output columns of section 9, in order.

    ``t``, the actuated positions, ``act_<j>``, ``<joint>_{fx..mz}`` for every moving tree
    joint (URDF order), ``loop<k>_{fx..mz}``, ``lock_<j>``.
    """
    cols = ["t", *mech.actuated, *(f"act_{j}" for j in mech.actuated)]
    cols += [f"{j.name}_{c}" for j in mech.joints for c in WRENCH]
    cols += [f"loop{c.index}_{w}" for c in mech.closures for w in WRENCH]
    cols += [f"lock_{j}" for j in mech.locked]
    return cols


def effective_gravity(mech, magnitude=None):
    """Gravity vector [m/s^2]: the mechanism's, scaled to a trajectory's `magnitude` if set.

    A zero mechanism gravity with a magnitude given points along -z of the root link.
    """
    g = np.array(mech.gravity, dtype=float)
    if magnitude is None:
        return g
    norm = np.linalg.norm(g)
    return g * (magnitude / norm) if norm > 0 else np.array([0.0, 0.0, -float(magnitude)])


MAX_URDF_BYTES = 64 * 2**20  # [bytes] largest URDF read (a 42-dof leg is ~100 kB)


def read_yaml(path):
    """Read a yaml mapping safely; returns ``(data, line_of_key)`` (1-based top-level lines)."""
    data, lines = load_yaml_with_lines(path)
    if not isinstance(data, dict):
        raise InputError("must be a yaml mapping (closed_loop, type, name_mot, ...)", file=path)
    return data, lines


def _names(value, key, path, line):
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise InputError(f"'{key}' must be a list of names", file=path, line=line)
    if len(set(value)) != len(value):
        raise InputError(f"'{key}' names a joint twice", file=path, line=line)
    return tuple(value)


def _urdf_text(folder, data, path, lines):
    urdf = data.get("urdf", "robot.urdf")
    if not isinstance(urdf, str):
        raise InputError("'urdf' must be a file name", file=path, line=lines.get("urdf"))
    urdf_path = folder / urdf
    args = data.get("xacro_args", {}) or {}
    if not isinstance(args, dict):
        raise InputError("'xacro_args' must be a mapping", file=path, line=lines.get("xacro_args"))
    if not urdf_path.is_file():
        raise InputError(f"tree file '{urdf}' not found", file=path, line=lines.get("urdf"))
    if urdf_path.name.endswith(".xacro"):
        import xacro  # only for xacro trees

        read_text(urdf_path, MAX_URDF_BYTES)  # a regular, readable file of bounded size
        try:
            doc = xacro.process_file(str(urdf_path),
                                     mappings={str(k): str(v) for k, v in args.items()})
        except Exception as exc:  # xacro raises bare Exceptions / XacroException
            raise InputError(f"xacro failed: {exc}", file=urdf_path) from None
        return urdf_path, doc.toprettyxml(indent="  ")
    if args:
        raise InputError("'xacro_args' given but the tree is not a .xacro file", file=path,
                         line=lines.get("xacro_args"))
    return urdf_path, read_text(urdf_path, MAX_URDF_BYTES)


def _resolve_folder(path_or_name, relative_to):
    text = str(path_or_name)
    is_name = "/" not in text and "\\" not in text and not text.startswith(".")
    if is_name and (MODELS_DIR / text / "robot.yaml").is_file():
        return MODELS_DIR / text
    folder = Path(text)
    if not folder.is_absolute():
        folder = (Path(relative_to) if relative_to is not None else Path.cwd()) / folder
    folder = folder.resolve()
    if folder.is_file() and folder.name == "robot.yaml":
        folder = folder.parent
    if not (folder / "robot.yaml").is_file():
        known = sorted(p.parent.name for p in MODELS_DIR.glob("*/robot.yaml"))
        raise InputError(f"no mechanism '{text}': neither a folder with robot.yaml nor a "
                         f"catalogue name ({', '.join(known)})", file=folder)
    return folder


def _float(value, what, path, line):
    try:
        x = float(value)
    except (TypeError, ValueError):
        x = math.nan
    if isinstance(value, bool) or not math.isfinite(x):
        raise InputError(f"{what} must be a finite number, got {value!r}", file=path, line=line)
    return x


def load_mechanism(path_or_name, *, relative_to=None):
    """Load a mechanism folder (section 9) into a frozen `Mechanism`.

    Args:
        path_or_name: A catalogue name (``models/<name>/robot.yaml``) or a folder path (or
            its ``robot.yaml``).
        relative_to: Folder a relative path is relative to (default: the current directory).

    Returns:
        Mechanism.

    Raises:
        InputError: naming the file, the key and the name at fault: unknown keys, unknown
            frames or joints, bad kinds, lengths that disagree, a malformed tree.
    """
    folder = _resolve_folder(path_or_name, relative_to)
    path = folder / "robot.yaml"
    data, lines = read_yaml(path)
    for key in data:
        if key not in _COLLECTION_KEYS + _PROJECT_KEYS:
            raise InputError(f"unknown key '{key}' (known: "
                             f"{', '.join(_COLLECTION_KEYS + _PROJECT_KEYS)})",
                             file=path, line=lines.get(key))
    urdf_path, urdf_text = _urdf_text(folder, data, path, lines)
    kinds = collection.rotule_joints(data, collection.joint_names_of(urdf_text), path, lines)
    kinds.update(collection.replacements(data, path, lines))
    urdf_text = collection.replace_joints(urdf_text, kinds, urdf_path, path,
                                          lines.get("joint_name", lines.get("rotule_name")))
    tree = Tree(urdf_text, urdf_path)
    moving = {j.name: j for j in tree.moving}

    def joint_list(key):
        names = _names(data.get(key, []) or [], key, path, lines.get(key))
        for n in names:
            _not_replaced(n, kinds, key, path, lines)
            if n not in moving:
                what = "a fixed joint" if n in tree.joint_child else "not a joint of the tree"
                raise InputError(f"'{key}': '{n}' is {what} (moving joints: "
                                 f"{', '.join(moving)})", file=path, line=lines.get(key))
        return names

    if "name_mot" not in data:
        raise InputError("missing key 'name_mot' (the actuated joints)", file=path)
    if isinstance(data["name_mot"], str):  # older collection folders: a part of the names
        part = data["name_mot"]
        data["name_mot"] = [n for n in moving if part and part in n]
        if not data["name_mot"]:
            raise InputError(f"'name_mot': no moving joint's name contains '{part}' (give the "
                             f"list of actuated joints, moving joints: {', '.join(moving)})",
                             file=path, line=lines.get("name_mot"))
    actuated = joint_list("name_mot")
    if not actuated:
        raise InputError("'name_mot' is empty: name the actuated joints", file=path,
                         line=lines.get("name_mot"))
    locked = joint_list("locked_joints")
    both = sorted(set(actuated) & set(locked))
    if both:
        raise InputError(f"'locked_joints': {both[0]} is actuated (in name_mot)", file=path,
                         line=lines.get("locked_joints"))
    closures = _closures(data, tree, path, lines)

    ic = data.get("initial_configuration", {}) or {}
    if not isinstance(ic, dict):
        raise InputError("'initial_configuration' must map joint names to values", file=path,
                         line=lines.get("initial_configuration"))
    init = {}
    for key, value in ic.items():
        _not_replaced(key, kinds, "initial_configuration", path, lines)
        if key not in moving:
            raise InputError(f"'initial_configuration': '{key}' is not a moving joint of the "
                             "tree", file=path, line=lines.get("initial_configuration"))
        init[key] = _float(value, f"initial_configuration '{key}'", path,
                           lines.get("initial_configuration"))
    gravity = data.get("gravity", [0.0, 0.0, -9.81])
    if not isinstance(gravity, list | tuple) or len(gravity) != 3:
        raise InputError("'gravity' must be 3 numbers [m/s^2]", file=path,
                         line=lines.get("gravity"))
    gravity = [_float(g, "'gravity'", path, lines.get("gravity")) for g in gravity]
    name = data.get("name", folder.name)
    description = data.get("description", "")
    analytic = data.get("analytic")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise InputError(f"'{key}' must be a string", file=path, line=lines.get(key))
    if analytic is not None and (not isinstance(analytic, str) or analytic.count(":") != 1):
        raise InputError("'analytic' must be 'module:function'", file=path,
                         line=lines.get("analytic"))
    return Mechanism(name=name, folder=folder, description=description, urdf_path=urdf_path,
                     urdf_text=urdf_text, closures=closures, actuated=actuated, locked=locked,
                     gravity=_frozen(gravity), initial_configuration=MappingProxyType(init),
                     analytic=analytic, joints=tuple(tree.moving), root_link=tree.root,
                     yaml_path=path)


def _not_replaced(name, kinds, key, path, lines):
    """InputError when `key` names a joint that joint_type wrote as hinges."""
    if kinds.get(name, "FIXED") != "FIXED":
        new = ", ".join(name + s for _, s in collection.JOINT_TYPES[kinds[name]])
        raise InputError(f"'{key}': '{name}' is a {kinds[name]} joint (joint_type), written as "
                         f"the hinges {new}: name one of those", file=path,
                         line=lines.get(key))


def _closures(data, tree, path, lines):
    pairs = data.get("closed_loop", []) or []
    line = lines.get("closed_loop")
    if not isinstance(pairs, list | tuple):
        raise InputError("'closed_loop' must be a list of [frame_A, frame_B] pairs", file=path,
                         line=line)
    kinds = data.get("type", ["6d"] * len(pairs))
    if not isinstance(kinds, list | tuple) or len(kinds) != len(pairs):
        given = f"{len(kinds)} kinds" if isinstance(kinds, list | tuple) else repr(kinds)
        raise InputError(f"'type' must list one kind per closure: {given} for {len(pairs)} "
                         "closure(s) in closed_loop", file=path, line=lines.get("type"))
    out = []
    for k, (pair, kind) in enumerate(zip(pairs, kinds, strict=True), start=1):
        if isinstance(kind, str) and kind.lower() in KINDS:
            kind = kind.lower()  # the collection writes 6D and 6d alike
        if kind not in KINDS:
            raise InputError(f"'type': closure {k} has kind {kind!r} (kinds: "
                             f"{', '.join(KINDS)})", file=path, line=lines.get("type"))
        if (not isinstance(pair, list | tuple) or len(pair) != 2
                or not all(isinstance(f, str) for f in pair)):
            raise InputError(f"'closed_loop': closure {k} must be a pair [frame_A, frame_B]",
                             file=path, line=line)
        bodies = []
        for frame in pair:
            body = tree.body_of(frame)
            if body is None:
                raise InputError(f"'closed_loop': closure {k} names frame '{frame}', which is "
                                 "neither a link nor a joint of the tree", file=path, line=line)
            bodies.append(body)
        (link_a, pose_a), (link_b, pose_b) = bodies
        if link_a == link_b:
            raise InputError(f"'closed_loop': closure {k} joins '{pair[0]}' and '{pair[1]}', "
                             f"both on body '{link_a}'", file=path, line=line)
        out.append(ClosureSpec(k, kind, pair[0], pair[1], link_a, link_b, _frozen(pose_a),
                               _frozen(pose_b)))
    return tuple(out)
