"""Parameter files: every entry loads with its unit, nonsense is rejected with a clear error."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from tripteron_rps import InputError, load_params
from tripteron_rps.params import param_file


def test_tripteron_values_match_the_paper_table():
    p = load_params("tripteron")
    assert [limb.name for limb in p.limbs] == ["x", "y", "z"]
    np.testing.assert_array_equal(p.limbs[1].b, [1.10, 0.0, 0.063])
    np.testing.assert_array_equal(p.limbs[2].c, [-0.05, -0.05, 0.0])
    assert [limb.elbow_sign for limb in p.limbs] == [1, 1, -1]
    assert (p.upper.length, p.lower.length) == (0.443, 0.392)
    assert (p.upper.mass, p.lower.mass) == (2.0, 1.75)
    assert p.ee_mass == 0.75 and p.slider_mass == 0.5 and p.gravity == 9.81
    with pytest.raises(ValueError):
        p.limbs[0].b[0] = 1.0  # frozen all the way down


def test_rps_derived_inertias_follow_parallel_axis_theorem():
    p = load_params("rps")
    # lower leg: 1.63e-3 about A_k, CoM 0.1 m away -> 1.63e-3 - 0.123 * 0.1**2 about the CoM
    assert p.lower.inertia_transverse == pytest.approx(1.63e-3 - 0.123 * 0.01, abs=1e-18)
    # upper leg: 3.36e-3 about its lower end, CoM 0.16 - 0.08 = 0.08 m above it
    assert p.upper.inertia_transverse == pytest.approx(3.36e-3 - 0.392 * 0.08**2, abs=1e-18)
    # platform: about B_1, 0.1 m from the centroid along x: yy, zz shift by m r^2
    np.testing.assert_allclose(p.platform_inertia_com, [1.28e-3, 1.28e-3, 2.54e-3], atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(p.base_points, axis=1), 0.2, atol=1e-15)
    np.testing.assert_allclose(np.einsum("ij,ij->i", p.revolute_axes, p.base_points), 0, atol=1e-15)
    # home pose: platform level at sqrt(d0^2 - (r_b - r_p)^2) = 0.282843 m
    height = np.sqrt(p.home_leg_length**2 - (p.base_radius - p.platform_radius) ** 2)
    assert height == pytest.approx(0.282843, abs=1e-6)


def test_with_gravity_copies():
    p = load_params("rps")
    assert p.with_gravity(0.0).gravity == 0.0 and p.gravity == 9.81
    with pytest.raises(ValueError):
        p.with_gravity(-1.0)


def _edited(tmp_path, mechanism, edit):
    data = yaml.safe_load(param_file(mechanism).read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("mechanism", "edit", "message"),
    [
        ("tripteron", lambda d: d["upper_link"]["mass"].update(value=-2.0), "mass"),
        ("tripteron", lambda d: d["lower_link"]["length"].update(value=0.0), "length"),
        ("tripteron", lambda d: d["upper_link"]["length"].update(unit="mm"), "'upper_link.length'"),
        ("tripteron", lambda d: d["limbs"]["x"].pop("c"), "missing parameter 'limbs.x.c'"),
        ("tripteron", lambda d: d["limbs"]["y"]["axis"].update(value=[0, 2, 0]), "unit vector"),
        ("rps", lambda d: d["platform"]["mass"].update(value=float("nan")), "platform.mass"),
        ("rps", lambda d: d["gravity"].update(value=-9.81), "gravity"),
        ("rps", lambda d: d["upper_leg"]["com_distance"].update(value=0.5), "com_distance"),
    ],
)
def test_nonsense_is_rejected(tmp_path, mechanism, edit, message):
    path = _edited(tmp_path, mechanism, edit)
    with pytest.raises(InputError) as err:
        load_params(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("mechanism: tripteron\ngravity: [1, \n")
    with pytest.raises(InputError, match="malformed YAML"):
        load_params(bad)
