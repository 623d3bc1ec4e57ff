"""Folders in the example-parallel-robots format as the collection writes them.

The collection's ``joint_name`` / ``joint_type`` keys turn URDF joints into balls (SPHERICAL),
universal joints (UJOINT_*) or fixed joints; older folders give ``rotule_name`` and
``name_mot`` as substrings, and ``type`` in capitals. The physics check: 5bar_linkage_iso6d
already writes its ball as three hinges about x, y, z with massless links, so the same tree
with one joint marked SPHERICAL (or UJOINT_XY plus the z hinge) is the same mechanism, and
its actuator and joint forces must equal the vendored folder's to round-off. Bad folders
give exit 2 and one error line naming what is at fault.
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tripteron_rps.engines.pinocchio_engine import generic as pg
from tripteron_rps.engines.registry import solve_mechanism
from tripteron_rps.errors import InputError, InputWarning
from tripteron_rps.mechanism import load_mechanism, output_columns
from tripteron_rps.mechanism.description import MODELS_DIR
from tripteron_rps.mechanism.motion import load_motion

DATA = Path(__file__).parent / "data" / "mechanisms"
ISO6D = MODELS_DIR / "5bar_linkage_iso6d"
#: The vendored folder's assembled pose with its ball hinges renamed (the ball's x hinge is
#: 0.715..., its z hinge pi/2; the y hinge 0).
_POSE = {"free1": -0.164191614848235, "mot1": 0.13926749888851, "mot2": 0.245181257016168,
         "free2": -0.10091244355048}


def _drop(root, tag, name):
    root.remove(next(e for e in root.findall(tag) if e.get("name") == name))


def _one_joint_ball(tmp_path, yaml_keys, universal=False):
    """5bar_linkage_iso6d with its three-hinge ball written as the collection writes it.

    ``universal``: the x and y hinges as one UJOINT_XY joint ``ball`` (the z hinge kept);
    otherwise the three hinges as one joint ``ball`` (to be made SPHERICAL).
    """
    folder = tmp_path / "five_bar"
    folder.mkdir()
    root = ET.fromstring((ISO6D / "robot.urdf").read_text())
    joints = {e.get("name"): e for e in root.findall("joint")}
    rev0 = joints["part_4_part_6_rev0"]
    rev0.set("name", "ball")
    _drop(root, "joint", "part_4_part_6_rev1")
    _drop(root, "link", "part_4_int1_1")
    if universal:  # ball: part_4 -> part_4_int2_1, then rev2 as it is
        rev0.find("child").set("link", "part_4_int2_1")
    else:
        rev0.find("child").set("link", "part_6")
        _drop(root, "joint", "part_4_part_6_rev2")
        _drop(root, "link", "part_4_int2_1")
    (folder / "robot.urdf").write_text(ET.tostring(root, encoding="unicode"))
    (folder / "robot.yaml").write_text(
        "closed_loop: [['closedloop6D_1B', 'closedloop6D_1A']]\n" + yaml_keys
        + "name: 5bar_linkage_iso6d\n")
    return folder


def _forces(mech):
    traj = load_motion(DATA / "5bar_linkage_iso6d.toml", mech)
    table = pg.solve(mech, traj)
    return dict(zip(output_columns(mech), table.T, strict=True))


def _same_physics(folder, renamed):
    mine = _forces(load_mechanism(folder))
    ref = _forces(load_mechanism(ISO6D))
    scale = max(1.0, max(np.abs(ref[f"act_{j}"]).max() for j in ("mot1", "mot2")))
    for col, ref_col in renamed.items():
        # the same tree and closures, closed to NEWTON_TOL: round-off of the force solve
        assert np.abs(mine[col] - ref[ref_col]).max() <= 1e-10 * scale, col


SPHERE = {"ball_rev0": 0.715832747995399, "ball_rev2": 1.57079632679489}


def _ic(extra):
    return "initial_configuration:\n" + "".join(f"  {k}: {v}\n" for k, v in
                                                {**_POSE, **extra}.items())


def test_spherical_joint_is_the_three_hinge_ball(tmp_path):
    folder = _one_joint_ball(tmp_path, "type: ['6d']\nname_mot: ['mot2', 'mot1']\n"
                             "joint_name: ['ball']\njoint_type: ['SPHERICAL']\n" + _ic(SPHERE))
    mech = load_mechanism(folder)
    assert [j for j in mech.joint_names if j.startswith("ball")] == [
        "ball_rev0", "ball_rev1", "ball_rev2"]
    assert [tuple(mech.joint(f"ball_rev{k}").axis) for k in range(3)] == [
        (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    renamed = {f"act_{j}": f"act_{j}" for j in ("mot1", "mot2")}
    renamed.update({f"{a}_{c}": f"{b}_{c}" for a, b in
                    (("free1", "free1"), ("ball_rev0", "part_4_part_6_rev0"),
                     ("ball_rev2", "part_4_part_6_rev2")) for c in ("fx", "fy", "fz", "mx")})
    _same_physics(folder, renamed)
    # and MuJoCo's engine on the rewritten tree (massless hinge links merged) agrees
    traj = load_motion(DATA / "5bar_linkage_iso6d.toml", mech)
    cols = output_columns(mech)
    pin_table = solve_mechanism(mech, traj, model="pinocchio")[cols].to_numpy(dtype=float)
    mj_table = solve_mechanism(mech, traj, model="mujoco")[cols].to_numpy(dtype=float)
    # both engines: the same rigid-body physics closed to NEWTON_TOL, round-off apart
    assert np.abs(pin_table - mj_table).max() <= 1e-10 * max(1.0, np.abs(pin_table).max())


def test_older_folder_keys_rotule_name_and_name_mot_substring(tmp_path):
    """``rotule_name`` makes every joint containing it a ball, a string ``name_mot`` actuates
    every moving joint containing it (URDF order), ``Lidmot`` is not needed, ``6D`` = 6d."""
    folder = _one_joint_ball(tmp_path, "type: ['6D']\nname_mot: mot\nrotule_name: ball\n"
                             "Lidmot: [1, 2]\nLidvmot: [1, 2]\n" + _ic(SPHERE))
    mech = load_mechanism(folder)
    assert mech.actuated == ("mot1", "mot2") and mech.closures[0].kind == "6d"
    _same_physics(folder, {"act_mot1": "act_mot1", "act_mot2": "act_mot2"})


def test_universal_joint_is_two_hinges(tmp_path):
    folder = _one_joint_ball(tmp_path, "type: ['6d']\nname_mot: ['mot2', 'mot1']\n"
                             "joint_name: ['ball']\njoint_type: ['UJOINT_XY']\n"
                             + _ic({"ball_X": 0.715832747995399,
                                    "part_4_part_6_rev2": 1.57079632679489}), universal=True)
    mech = load_mechanism(folder)
    assert mech.joint("ball_X").child == "ball_int" and mech.joint("ball_Y").parent == "ball_int"
    _same_physics(folder, {"act_mot1": "act_mot1", "act_mot2": "act_mot2",
                           "ball_X_fx": "part_4_part_6_rev0_fx"})


def test_fixed_joint_type_welds_the_joint(tmp_path):
    folder = tmp_path / "m"
    shutil.copytree(MODELS_DIR / "5bar_linkage_iso3d", folder)
    with open(folder / "robot.yaml", "a") as f:
        f.write("joint_name: [free2]\njoint_type: [FIXED]\n")
    text = (folder / "robot.yaml").read_text().replace("  free2: 0.00316182736933879\n", "")
    (folder / "robot.yaml").write_text(text)
    mech = load_mechanism(folder)
    assert "free2" not in mech.joint_names and "mot1" in mech.joint_names


def _bad(tmp_path, urdf_edit=None, yaml_text=None):
    folder = tmp_path / "bad"
    shutil.copytree(MODELS_DIR / "5bar_linkage_iso6d", folder)
    if urdf_edit is not None:
        path = folder / "robot.urdf"
        path.write_text(urdf_edit(path.read_text()))
    if yaml_text is not None:
        (folder / "robot.yaml").write_text(yaml_text)
    return folder


_BASE = "closed_loop: [['closedloop6D_1B', 'closedloop6D_1A']]\ntype: ['6d']\n"


@pytest.mark.parametrize(("urdf_edit", "yaml_text", "expected"), [
    (lambda u: u.replace('<link name="part_4_int2_1"', '<link name="part_4_int1_1"'), None,
     "URDF link name(s) used twice: part_4_int1_1"),
    (lambda u: u.replace('joint name="free2"', 'joint name="free1"'), None,
     "URDF joint name(s) used twice: free1"),
    (None, _BASE + "name_mot: [mot1, mot2]\njoint_name: [free1, free2]\n"
     "joint_type: [SPHERICAL]\n", "'joint_type' must list one kind per joint_name (2 names"),
    (None, _BASE + "name_mot: [mot1, mot2]\njoint_name: [free1]\njoint_type: [BALL]\n",
     "joint 'free1' has kind 'BALL' (kinds: SPHERICAL"),
    (lambda u: u.replace("part_4_int2_1", "free1_rev1"), _BASE + "name_mot: [mot1, mot2]\n"
     "joint_name: [free1]\njoint_type: [SPHERICAL]\n", "makes a joint or link 'free1_rev1'"),
    (None, _BASE + "name_mot: [mot1, free1]\njoint_name: [free1]\njoint_type: [SPHERICAL]\n",
     "'name_mot': 'free1' is a SPHERICAL joint (joint_type), written as the hinges free1_rev0"),
    (None, _BASE + "name_mot: motor\n", "'name_mot': no moving joint's name contains 'motor'"),
    (None, "closed_loop: [[closedloop6D_1B, closedloop6D_1A]]\ntype: ['6D', '3D']\n"
     "name_mot: [mot1, mot2]\n", "'type' must list one kind per closure: 2 kinds for 1"),
    (None, _BASE.replace("6d", "7D") + "name_mot: [mot1, mot2]\n", "has kind '7D'"),
])
def test_collection_format_errors_are_one_line(run_cli, tmp_path, urdf_edit, yaml_text,
                                               expected):
    folder = _bad(tmp_path, urdf_edit, yaml_text)
    status, _, err = run_cli("check", folder)
    assert status == 2 and err.startswith("error: ") and err.count("\n") == 1, err
    assert expected in err and "Traceback" not in err
    with pytest.raises(InputError, match="used twice|joint_|name_mot|'type'"):
        load_mechanism(folder)


def test_check_puts_idle_directions_on_one_line(run_cli, tmp_path):
    """cassie_like without its locks: two rod spins, one error line naming both and the locks
    that resolve them."""
    folder = tmp_path / "cassie"
    shutil.copytree(MODELS_DIR / "cassie_like", folder)
    yaml = folder / "robot.yaml"
    yaml.write_text("\n".join(line for line in yaml.read_text().splitlines()
                              if not line.startswith("locked_joints")) + "\n")
    status, _, err = run_cli("check", folder)
    assert status == 2 and err.count("\n") == 1
    assert "2 idle direction(s)" in err and "idle direction 2 moves" in err
    assert "add locked_joints: [" in err


def test_check_names_dependent_actuators(run_cli, tmp_path):
    """5bar_linkage_iso3d actuated at three joints: mobility 2, so the three forces are not
    unique; the error line names them and the mobility."""
    folder = tmp_path / "three"
    shutil.copytree(MODELS_DIR / "5bar_linkage_iso3d", folder)
    yaml = folder / "robot.yaml"
    yaml.write_text(yaml.read_text().replace("name_mot: ['mot2', 'mot1']",
                                             "name_mot: ['mot2', 'mot1', 'free1']"))
    status, _, err = run_cli("check", folder)
    assert status == 2 and err.count("\n") == 1
    assert "dependent actuators: the forces of " in err and "mobility 2" in err
    assert "free1" in err.split("the forces of ")[1].split(" are not unique")[0]


def test_stale_joint_name_entry_is_a_warning(tmp_path):
    """A `joint_name` entry naming no joint of the URDF (stale yaml of the collection, whose own
    loader skips it) is one warning, and the folder loads as if the entry were absent."""
    folder = _bad(tmp_path, None, _BASE + "name_mot: [mot1, mot2]\njoint_name: [free9]\n"
                  "joint_type: [SPHERICAL]\n")
    with pytest.warns(InputWarning, match="'joint_name': 'free9' is not a joint of the tree"):
        mech = load_mechanism(folder)
    plain = _bad(tmp_path / "plain", None, _BASE + "name_mot: [mot1, mot2]\n")
    assert [j.name for j in mech.joints] == [j.name for j in load_mechanism(plain).joints]
