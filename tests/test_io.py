"""TOML arm files."""

import numpy as np
import pytest

import flexarm
from flexarm.model.io import arm_from_dict, arm_to_toml, load_arm, save_arm
from conftest import three_link_arm


def test_round_trip(tmp_path):
    arm = three_link_arm(gravity=[0.0, -9.81], damping_ratio=0.01, boundary="carried").replace(
        rotor_inertia=[1e-4, 2e-5, 0.0], gear_ratio=[100.0, -50.0, 1.0])
    path = tmp_path / "arm.toml"
    save_arm(arm, path)
    back = load_arm(path)
    assert back.links == arm.links and back.modes == arm.modes and back.gravity == arm.gravity
    assert back.hub_inertia == arm.hub_inertia and back.mode_boundary == "carried"
    assert back.rotor_inertia == arm.rotor_inertia and back.gear_ratio == arm.gear_ratio
    x = np.linspace(-0.3, 0.4, arm.n_coordinates)
    np.testing.assert_array_equal(back.mass_matrix(x), arm.mass_matrix(x))


def test_shipped_case_file_equals_builtin():
    from importlib.resources import files
    arm = load_arm(files("flexarm.model") / "data" / "liu2018.toml")
    assert arm.links == flexarm.cases.liu2018().links


@pytest.mark.parametrize(
    "text, field",
    [
        ("[[link]]\nlength = 1\ndensity = 1\nrigidity = 1\ncolour = 3\n", "colour"),
        ("[arm]\nmodez = 2\n[[link]]\nlength = 1\ndensity = 1\nrigidity = 1\n", "modez"),
        ("[[link]]\nlength = 1\ndensity = 1\n", "rigidity"),
        ("[[link]]\nlength = -1\ndensity = 1\nrigidity = 1\n", "length"),
        ("[arm]\nmodes = 2\n", "link"),
        ("[[link]]\nlength = 1\ndensity = 1\nrigidity = 1\n[arm]\ndamping_ratio = 2\n", "damping_ratio"),
        ("[arm]\ngear_ratio = [0.0]\n[[link]]\nlength = 1\ndensity = 1\nrigidity = 1\n", "gear_ratio"),
        ("[arm]\nrotor_inertia = [-1.0]\n[[link]]\nlength = 1\ndensity = 1\nrigidity = 1\n", "rotor_inertia"),
        ("[[link\n", "TOML"),
    ],
)
def test_invalid_files(tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=field):
        load_arm(path)


def test_unknown_top_level():
    with pytest.raises(ValueError, match="joint"):
        arm_from_dict({"joint": {}, "link": [{"length": 1, "density": 1, "rigidity": 1}]})
    assert "[[link]]" in arm_to_toml(flexarm.cases.liu2018())
