"""export-ur-calibration and import-ur-calibration: ur_robot_driver's calibration file.

The file's forward kinematics are computed here from the file alone, as ur_description
composes it: each joint's origin ``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)``, then the
joint's rotation about z; tool0 is the frame after wrist_3; the tool point is ``tcp:``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot, robot_from_dict, robot_to_dict
from tests.conftest import REPO, robot_path, run_cli

IPA = REPO / "datasets" / "ipa_ur10"
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
ENTRIES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic: y rotates z into x
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def file_fk(path, q: np.ndarray) -> np.ndarray:
    """Tool points (N, 3) mm of a calibration file for joint values q (N, 6) rad."""
    doc = yaml.safe_load(path.read_text())
    kin, tcp = doc["kinematics"], doc["tcp"]
    out = []
    for qk in q:
        R, t = np.eye(3), np.zeros(3)
        for name, qi in zip(ENTRIES, qk, strict=True):
            e = kin[name]
            t = t + R @ np.array([e["x"], e["y"], e["z"]])
            R = R @ _rot(2, e["yaw"]) @ _rot(1, e["pitch"]) @ _rot(0, e["roll"]) @ _rot(2, qi)
        out.append((t + R @ np.array([tcp["x"], tcp["y"], tcp["z"]])) * 1000.0)
    return np.array(out)


def _q(count: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-math.pi, math.pi, (count, 6))


@pytest.fixture(scope="module")
def ur10_calibrated(tmp_path_factory):
    """The UR10 calibrated from 300 rows of IPA's series B (joints in rad, points in mm)."""
    from tests.ipa_tools import calibrate_ur10

    return calibrate_ur10(tmp_path_factory.mktemp("ur10"))


def _export(robot_file, out):
    done = run_cli("export-ur-calibration", robot_file, "--out", out)
    assert done.returncode == 0, done.stderr
    return done


def test_calibrated_ur10_file_fk_matches_model(ur10_calibrated, tmp_path):
    robot = load_robot(ur10_calibrated)
    nominal = load_robot(IPA / "ur10.yaml")
    assert np.abs(robot.parameters() - nominal.parameters()).max() > 1e-3  # calibrated
    out = tmp_path / "calib.yaml"
    _export(ur10_calibrated, out)
    q = _q(500)
    error = np.linalg.norm(file_fk(out, q) - sphere_positions(robot, q), axis=1)
    assert error.max() < 1e-6
    assert yaml.safe_load(out.read_text())["kinematics"]["hash"].startswith("optcal_")


def _perturbed_with_beta(tmp_path):
    """industrial6r (beta on row 2) with every angle and length perturbed, a tilted base and
    an off-axis tool; a non-zero beta on the last row too."""
    rng = np.random.default_rng(3)
    doc = yaml.safe_load(robot_path("industrial6r").read_text())
    for row in doc["joints"]:
        for key in ("alpha", "theta"):
            row[key] = float(row[key]) + float(rng.normal(0, 0.5))
        for key in ("a", "d"):
            row[key] = float(row[key]) + float(rng.normal(0, 1.0))
    doc["joints"][1]["beta"] = 0.4
    doc["joints"][5]["beta"] = -0.7
    doc["base"] = {"xyz": [100.0, -50.0, 20.0], "rpy": [3.0, -5.0, 40.0]}
    doc["tool"] = {"xyz": [12.0, -7.0, 150.0], "axis": [0.0, 0.0, 1.0]}
    path = tmp_path / "perturbed.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_beta_and_base_file_fk_matches_model(tmp_path):
    path = _perturbed_with_beta(tmp_path)
    out = tmp_path / "calib.yaml"
    _export(path, out)
    q = _q(500, seed=1)
    error = np.linalg.norm(file_fk(out, q) - sphere_positions(load_robot(path), q), axis=1)
    assert error.max() < 1e-6


@pytest.mark.parametrize("source", ["ipa", "beta"])
def test_round_trip_import_export(source, ur10_calibrated, tmp_path):
    path = ur10_calibrated if source == "ipa" else _perturbed_with_beta(tmp_path)
    calib, back, again = (tmp_path / n for n in ("c.yaml", "r.yaml", "c2.yaml"))
    _export(path, calib)
    done = run_cli("import-ur-calibration", calib, "--out", back)
    assert done.returncode == 0, done.stderr
    imported = load_robot(back)
    assert imported.joint_names == JOINTS
    q = _q(300, seed=2)
    original = load_robot(path)
    assert np.abs(sphere_positions(imported, q) - sphere_positions(original, q)).max() < 1e-9
    # import then export reproduces the file's kinematics
    _export(back, again)
    assert np.abs(file_fk(again, q) - file_fk(calib, q)).max() < 1e-9


def test_import_tcp_option_and_default(tmp_path):
    calib, back = tmp_path / "c.yaml", tmp_path / "r.yaml"
    _export(robot_path("ur5"), calib)
    done = run_cli("import-ur-calibration", calib, "--out", back, "--tcp", "10,20,30")
    assert done.returncode == 0, done.stderr
    doc = yaml.safe_load(calib.read_text())
    doc["tcp"] = {"x": 0.01, "y": 0.02, "z": 0.03}
    calib.write_text(yaml.safe_dump(doc))
    q = _q(100)
    assert np.abs(sphere_positions(load_robot(back), q) - file_fk(calib, q)).max() < 1e-9


def test_refuses_a_five_axis_robot(tmp_path):
    done = run_cli("export-ur-calibration", robot_path("paper-p5r"), "--out",
                   tmp_path / "c.yaml")
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1
    assert "6-axis" in done.stderr
    assert not (tmp_path / "c.yaml").exists()


def test_import_refuses_a_missing_entry(tmp_path):
    calib = tmp_path / "c.yaml"
    _export(robot_path("ur5"), calib)
    doc = yaml.safe_load(calib.read_text())
    del doc["kinematics"]["wrist_2"]
    calib.write_text(yaml.safe_dump(doc))
    done = run_cli("import-ur-calibration", calib, "--out", tmp_path / "r.yaml")
    assert done.returncode == 2
    assert "kinematics.wrist_2" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_warns_that_joint_terms_are_not_representable(tmp_path):
    robot = load_robot(robot_path("ur5"))
    doc = robot_to_dict(robot)
    doc["joints"][1]["compliance"] = 1e-4
    path = tmp_path / "terms.yaml"
    path.write_text(yaml.safe_dump(doc))
    assert robot_from_dict(doc).has_terms
    done = run_cli("export-ur-calibration", path, "--out", tmp_path / "c.yaml")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr and "joint terms" in done.stderr


# ur_description's config/ur10/default_kinematics.yaml (the UR10's catalogue values)
UR10_DEFAULT = {"kinematics": {
    "shoulder": {"x": 0, "y": 0, "z": 0.1273, "roll": 0, "pitch": 0, "yaw": 0},
    "upper_arm": {"x": 0, "y": 0, "z": 0, "roll": 1.570796327, "pitch": 0, "yaw": 0},
    "forearm": {"x": -0.612, "y": 0, "z": 0, "roll": 0, "pitch": 0, "yaw": 0},
    "wrist_1": {"x": -0.5723, "y": 0, "z": 0.163941, "roll": 0, "pitch": 0, "yaw": 0},
    "wrist_2": {"x": 0, "y": -0.1157, "z": -2.373046667922381e-11, "roll": 1.570796327,
                "pitch": 0, "yaw": 0},
    "wrist_3": {"x": 0, "y": 0.0922, "z": -1.891053610911353e-11, "roll": 1.570796326589793,
                "pitch": 3.141592653589793, "yaw": 3.141592653589793},
    "hash": "calib_17227329492635474227"}}


def test_ur_description_default_ur10_is_the_nominal_ur10(tmp_path):
    """ur_description's own UR10 file and the bundled nominal UR10 are the same arm, both
    ways: its import has the nominal's FK, the nominal's export has its FK."""
    default = tmp_path / "default_kinematics.yaml"
    default.write_text(yaml.safe_dump(UR10_DEFAULT))
    nominal = load_robot(IPA / "ur10.yaml")
    tool = "{},{},{}".format(*nominal.tool_xyz)
    back, calib = tmp_path / "r.yaml", tmp_path / "c.yaml"
    done = run_cli("import-ur-calibration", default, "--out", back, "--tcp", tool)
    assert done.returncode == 0, done.stderr
    q = _q(300)
    assert np.abs(sphere_positions(load_robot(back), q) - sphere_positions(nominal, q)).max() \
        < 1e-5
    _export(IPA / "ur10.yaml", calib)
    doc = yaml.safe_load(calib.read_text())
    doc["tcp"] = {"x": 0.0, "y": 0.0, "z": 0.0}
    calib.write_text(yaml.safe_dump(doc))
    default.write_text(yaml.safe_dump({**UR10_DEFAULT, "tcp": doc["tcp"]}))
    assert np.abs(file_fk(calib, q) - file_fk(default, q)).max() < 1e-5
