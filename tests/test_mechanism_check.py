"""Section-9 mechanism folders: loading, `tripteron-rps check`, `solve MECHANISM_FOLDER`.

Bad folders give exit status 2 and `error:` lines naming the key, frame, closure or joints at
fault, never a traceback; good ones a report and exit 0.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tripteron_rps.errors import InputError
from tripteron_rps.mechanism import load_mechanism, output_columns
from tripteron_rps.mechanism.description import MODELS_DIR

DATA = Path(__file__).parent / "data" / "mechanisms"


def _copy(tmp_path, name, edit=None, folder="mech"):
    dst = tmp_path / folder
    shutil.copytree(MODELS_DIR / name, dst)
    if edit is not None:
        yaml = dst / "robot.yaml"
        yaml.write_text(edit(yaml.read_text()))
    return dst


@pytest.mark.parametrize("name", ["5bar_linkage_iso3d", "robot_delta"])
def test_check_reports_a_usable_mechanism(run_cli, name):
    status, out, err = run_cli("check", name)
    assert status == 0, err
    assert "usable" in out and "initial_configuration:" in out
    if name == "robot_delta":  # welds on coaxial revolute pairs: 18 weld rows of rank 9
        assert "constraint rows: 21 (18 closure, 3 lock), rank 12 (9 redundant" in out


def test_check_assembled_snippet_pastes_back(run_cli, tmp_path):
    """The yaml snippet that check prints is an assembled initial_configuration."""
    status, out, _ = run_cli("check", "5bar_linkage_iso3d")
    snippet = out[out.index("initial_configuration:"):out.index("usable")]
    folder = _copy(tmp_path, "5bar_linkage_iso3d",
                   lambda y: y[:y.index("initial_configuration")] + snippet)
    status, out, err = run_cli("check", folder)
    assert status == 0, err
    assert "(Newton from initial_configuration, 0 steps)" in out


@pytest.mark.parametrize("edit, expected", [
    (lambda y: y.replace("closedloop2_B", "closedloop2_X"), "'closedloop2_X'"),
    (lambda y: y + "colour: blue\n", "unknown key 'colour'"),
    (lambda y: y.replace("type: ['6d', '6d']", "type: ['6d']"), "one kind per closure"),
    (lambda y: y.replace("type: ['6d', '6d']", "type: ['6d', 'ball']"), "kind 'ball'"),
    (lambda y: y.replace("'motor_knee'", "'motor_kne'"), "'motor_kne' is not a joint"),
    (lambda y: y.replace("locked_joints: [", "locked_joints: [hip_frame, "),
     "'hip_frame' is a fixed joint"),
])
def test_check_names_bad_keys_and_names(run_cli, tmp_path, edit, expected):
    status, out, err = run_cli("check", _copy(tmp_path, "cassie_like", edit))
    assert status == 2
    assert err.startswith("error: ") and expected in err and "Traceback" not in err
    assert "robot.yaml" in err


def test_check_names_the_closure_that_cannot_close(run_cli, tmp_path):
    folder = _copy(tmp_path, "5bar_linkage_iso3d",
                   lambda y: y.replace("'closedloop3D_1A'", "'part_1'"))
    status, out, err = run_cli("check", folder)
    assert status == 2
    assert "error: " in err and "closure 1 (closedloop3D_1B -> part_1, 3d) cannot be closed" in err


def test_check_names_idle_directions_and_suggests_locks(run_cli, tmp_path):
    """cassie_like without its locks: each rod spins between its two ball joints."""
    folder = _copy(tmp_path, "cassie_like",
                   lambda y: "\n".join(line for line in y.splitlines()
                                       if not line.startswith("locked_joints")) + "\n")
    status, out, err = run_cli("check", folder)
    assert status == 2
    assert "moves tarsus_half_hachil_rode_rev2, tigh_half_hachil_rode_2_rev2" in err
    assert "moves foot_2_half_planta_rode_2_rev2, servo_gauche_half_planta_rode_rev2" in err
    assert "add locked_joints: [" in err


def test_solve_refuses_idle_directions(run_cli, tmp_path):
    folder = _copy(tmp_path, "cassie_like",
                   lambda y: "\n".join(line for line in y.splitlines()
                                       if not line.startswith("locked_joints")) + "\n",
                   folder="cassie_like")
    out = tmp_path / "out.csv"
    status, _, err = run_cli("solve", folder, DATA / "cassie_like.toml", "--out", out)
    assert status == 2 and "idle direction" in err and not out.exists()


def test_solve_folder_outside_the_checkout(run_cli, tmp_path, monkeypatch):
    folder = _copy(tmp_path, "5bar_linkage_iso3d", folder="5bar_linkage_iso3d")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "pin.csv"
    status, _, err = run_cli("solve", "./5bar_linkage_iso3d", DATA / "5bar_linkage_iso3d.toml",
                             "--model", "pinocchio", "--out", out)
    assert status == 0, err
    table = pd.read_csv(out)
    assert list(table.columns) == output_columns(load_mechanism(folder))
    assert np.isfinite(table.to_numpy()).all()


def test_xacro_tree_with_arguments_and_any_root_name(tmp_path):
    """A .urdf.xacro with xacro_args; the root link is not called `world`; no meshes."""
    (tmp_path / "arm.urdf.xacro").write_text("""<?xml version="1.0"?>
<robot name="arm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:arg name="length" default="1.0"/>
  <link name="base"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0"
    izz="1"/></inertial><visual><geometry><mesh filename="missing.stl"/></geometry></visual>
  </link>
  <link name="tip"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 2"/></joint>
  <joint name="tip_frame" type="fixed"><parent link="a"/><child link="tip"/>
    <origin xyz="$(arg length) 0 0"/></joint>
</robot>""")
    (tmp_path / "robot.yaml").write_text("name_mot: [j1]\nurdf: arm.urdf.xacro\n"
                                         "xacro_args: {length: 0.25}\n")
    mech = load_mechanism(tmp_path)
    assert mech.root_link == "base" and mech.joint_names == ("j1",)
    assert np.array_equal(mech.joint("j1").axis, [0.0, 0.0, 1.0])
    assert output_columns(mech)[:3] == ["t", "j1", "act_j1"]
    (tmp_path / "robot.yaml").write_text("name_mot: [j1]\nurdf: arm.urdf.xacro\n"
                                         "xacro_args: {length: 0.25}\n"
                                         "closed_loop: [[tip, base]]\ntype: [3d]\n")
    spec = load_mechanism(tmp_path).closures[0]
    assert (spec.link_a, spec.link_b) == ("a", "base")  # tip hangs on a by a fixed joint
    assert np.allclose(spec.placement_a[:3, 3], [0.25, 0.0, 0.0])


def test_unknown_catalogue_name_lists_the_catalogue():
    with pytest.raises(InputError, match="cassie_like"):
        load_mechanism("no_such_mechanism")


def test_check_finds_an_assembly_to_paste(run_cli, tmp_path):
    """Actuators where the loop cannot close: check names the closure and prints an assembled
    pose from its random-start search, which pasted back makes the folder usable."""
    folder = _copy(tmp_path, "5bar_linkage_iso3d",
                   lambda y: y[:y.index("initial_configuration")]
                   + "initial_configuration: {mot1: -2.5, mot2: 2.5}\n")
    status, out, err = run_cli("check", folder)
    assert status == 2 and "closure 1 (closedloop3D_1B -> closedloop3D_1A, 3d)" in err
    snippet = out[out.index("initial_configuration:"):out.index("not usable")]
    yaml = folder / "robot.yaml"
    text = yaml.read_text()
    yaml.write_text(text[:text.index("initial_configuration")] + snippet)
    status, out, err = run_cli("check", folder)
    assert status == 0, err


def test_serial_arm_without_closures_matches_lagrange(tmp_path):
    """No closure, no passive joint: a continuous joint carrying a slider. Lagrange:
    tau = (I_a + I_b + m r^2) th'' + 2 m r r' th', f = m (r'' - r th'^2), r = s + 0.5 m."""
    from tripteron_rps.engines.registry import solve_mechanism
    from tripteron_rps.trajectory import Trajectory

    (tmp_path / "robot.urdf").write_text("""<robot name="arm"><link name="base"/>
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0"
    izz="1"/></inertial></link>
  <link name="b"><inertial><origin xyz="0.5 0 0"/><mass value="2"/><inertia ixx="1" ixy="0"
    ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j1" type="continuous"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="s1" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="1" effort="1" velocity="1"/></joint></robot>""")
    (tmp_path / "robot.yaml").write_text("name_mot: [j1, s1]\n")
    mech = load_mechanism(tmp_path)
    t = np.linspace(0.0, 1.0, 5)
    q = np.stack([np.sin(t), 0.3 + 0.1 * t**2], axis=1)
    qd = np.stack([np.cos(t), 0.2 * t], axis=1)
    qdd = np.stack([-np.sin(t), np.full_like(t, 0.2)], axis=1)
    table = solve_mechanism(mech, Trajectory(mech.name, mech.actuated, t, q, qd, qdd))
    r, rd = q[:, 1] + 0.5, qd[:, 1]
    tau = (2.0 + 2.0 * r**2) * qdd[:, 0] + 4.0 * r * rd * qd[:, 0]
    force = 2.0 * (qdd[:, 1] - r * qd[:, 0] ** 2)
    assert np.allclose(table.act_j1, tau, rtol=0, atol=1e-13)
    assert np.allclose(table.act_s1, force, rtol=0, atol=1e-13)
