"""The papers' tables (docs/columns.md) computed by the generic core on the papers' folders.

`solve_generic(params, traj, model, variant)` maps a papers' trajectory to the section-9
folder's actuated coordinates (`papers.rail_trajectory`, `papers_rps.leg_trajectory`), solves
it with a generic engine (`engines.registry`) and maps the folder's output columns
(`description.output_columns`: actuator forces, tree-joint wrenches parent on child about the
joint origin, loop wrenches C_A's body on C_B's body about C_B's origin, all in world axes) to
the papers' columns (first-named body on the second, world axes, about the joint centre):

* Tripteron: ``act_i`` = ``act_rail_i``; ``pu_i``, ``ul_i`` = the tree joints of the same
  name (slider on upper link about R1_i, upper on lower link about R2_i); ``le_x`` = the tree
  joint ``le_x_1`` (modified: the universal's first hinge, lower link x on its cross link,
  which is massless, so the wrench reaches the end-effector unchanged) or ``le_x``
  (original), about r - c_x; ``le_y`` = ``loop1``, ``le_z`` = ``loop2`` (lower link on the
  end-effector about C_B = r - c_i). X, Y, Z = rail_i + b_i . e_i (the inputs).
* 3-RPS: ``act_k`` = ``act_pu_k``; ``rl_k`` (base on lower leg about A_k) and ``pu_k``
  (lower on upper leg about the upper rod's lower end) the tree joints of the same name;
  ``sp_1`` = ``sp_1_rev0`` (upper leg 1 on the ball's massless links, about the ball centre:
  the ball's wrench on the platform), ``sp_2`` = ``loop1``, ``sp_3`` = ``loop2`` (upper leg k
  on the platform about B_k); d_k = s_k + L_upper; the pose (centroid, quaternion) is the
  forward kinematics of the engine's tree state (`platform_pose`).

The folders are the catalogue's when `params` are the catalogue's parameter files; other
parameters (``--params``) get their folder generated into a temporary directory.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..columns import COLUMNS
from ..engines import modelgen, registry
from ..errors import InputError
from ..geometry import spatial
from ..params import load_params
from . import papers, papers_rps
from .description import effective_gravity, load_mechanism, output_columns
from .urdf_tree import Tree

#: The components of a wrench column group.
_W = ("fx", "fy", "fz", "mx", "my", "mz")


def _folder(params, name, files):
    """The papers' folder `name` for `params`: the catalogue's, or one generated for them."""
    catalogue = load_params(params.mechanism)
    if modelgen.same_params(catalogue.with_gravity(params.gravity), params):
        return load_mechanism(name)
    urdf, yaml_text = files()
    with tempfile.TemporaryDirectory(prefix=f"{name}_") as tmp:  # the Mechanism keeps the text
        (Path(tmp) / "robot.urdf").write_text(urdf)
        (Path(tmp) / "robot.yaml").write_text(yaml_text)
        return load_mechanism(tmp)


def _axis_motion(kind, axis, q):
    """Batched (N, 4, 4) motion of a 1-dof joint with unit `axis` at coordinates q (N,)."""
    out = np.tile(np.eye(4), (len(q), 1, 1))
    if kind == "prismatic":
        out[:, :3, 3] = q[:, None] * axis
        return out
    out[:, :3, :3] = Rotation.from_rotvec(q[:, None] * axis).as_matrix()  # Rodrigues
    return out


def link_poses(mech, link, values):
    """World pose (N, 4, 4) [m] of `link` from the tree state: dict joint -> (N,) [rad, m]."""
    tree = Tree(mech.urdf_text, mech.urdf_path)
    chain = []
    while link in tree.parent_joint:
        name, kind, parent, origin = tree.parent_joint[link]
        chain.append((name, kind, origin))
        link = parent
    n = len(next(iter(values.values())))
    pose = np.tile(np.eye(4), (n, 1, 1))
    for name, kind, origin in reversed(chain):
        pose = pose @ origin
        if kind != "fixed":
            pose = pose @ _axis_motion(kind, mech.joint(name).axis, values[name])
    return pose


def platform_pose(params, mech, values):
    """3-RPS platform centroid (N, 3) [m] and quaternion (N, 4) from the folder's tree state."""
    rot_l, b1 = papers_rps.platform_frame(params)
    pose = link_poses(mech, "platform", values)
    rot = pose[:, :3, :3] @ rot_l.T  # the centroid frame's axes in the world
    centroid = pose[:, :3, 3] - rot @ b1
    return centroid, spatial.rot_to_quat(rot)


def _states(model, mech, traj):
    """(table (N, n_cols), joint name -> q (N,)) of a generic engine, with the tree state."""
    from ..engines.mujoco_engine import generic as mujoco_generic
    from ..engines.pinocchio_engine import generic as pinocchio_generic

    g = effective_gravity(mech, traj.gravity)
    names = (pinocchio_generic.PinocchioMechanism(mech, g) if model == "pinocchio"
             else mujoco_generic.engine(mech, g)).coord_names
    table, q = registry.solve_states(mech, traj, model)
    return table, dict(zip(names, q.T, strict=True))


def _wrench(gen, prefix):
    return [gen[f"{prefix}_{c}"] for c in _W]


def _tripteron(params, traj, model, variant):
    mech = _folder(params, papers.FOLDERS[variant],
                   lambda: papers.tripteron_files(params, variant))
    rails = dataclasses.replace(papers.rail_trajectory(params, traj, variant),
                                gravity=traj.effective_gravity(params))
    gen = registry.solve_mechanism(mech, rails, model)
    le_x = "le_x_1" if variant == "modified" else "le_x"
    source = {"pu": {i: f"pu_{i}" for i in "xyz"}, "ul": {i: f"ul_{i}" for i in "xyz"},
              "le": {"x": le_x, "y": "loop1", "z": "loop2"}}
    cols = [traj.t, *traj.q.T, *(gen[f"act_rail_{i}"] for i in "xyz")]
    for joint in ("pu", "ul", "le"):
        for limb in "xyz":
            cols += _wrench(gen, source[joint][limb])
    return np.column_stack(cols)


def _rps(params, traj, model):
    mech = _folder(params, papers_rps.FOLDER, lambda: papers_rps.rps_files(params))
    legs = dataclasses.replace(papers_rps.leg_trajectory(params, traj),
                               gravity=traj.effective_gravity(params))
    if legs.q.shape[1] != len(mech.actuated):
        raise InputError("the 3-RPS trajectory needs three leg lengths", file=traj.source or None)
    table, values = _states(model, mech, legs)
    gen = dict(zip(output_columns(mech), table.T, strict=True))
    centroid, quat = platform_pose(params, mech, values)
    source = {"rl": {k: f"rl_{k}" for k in "123"}, "pu": {k: f"pu_{k}" for k in "123"},
              "sp": {"1": "sp_1_rev0", "2": "loop1", "3": "loop2"}}
    cols = [traj.t, *traj.q.T, *centroid.T, *quat.T, *(gen[f"act_pu_{k}"] for k in "123")]
    for joint in ("rl", "pu", "sp"):
        for leg in "123":
            cols += _wrench(gen, source[joint][leg])
    return np.column_stack(cols)


def solve_generic(params, traj, model="pinocchio", variant="modified"):
    """The papers' table of a trajectory computed by a generic engine on the papers' folder.

    Args:
        params: `TripteronParams` or `RpsParams`.
        traj: The papers' trajectory (X, Y, Z or d_1..d_3) of the same mechanism.
        model: A generic engine, ``"pinocchio"`` or ``"mujoco"``.
        variant: Tripteron ``"modified"`` or ``"original"``.

    Returns:
        Array (N, len(COLUMNS[mechanism])) in the papers' column order (docs/columns.md).
    """
    if model not in registry.engine_names():
        raise InputError(f"core 'generic' needs an engine model "
                         f"({', '.join(registry.engine_names())}), not {model!r}")
    if params.mechanism == "tripteron":
        out = _tripteron(params, traj, model, variant)
    else:
        out = _rps(params, traj, model)
    assert out.shape[1] == len(COLUMNS[params.mechanism])
    return out
