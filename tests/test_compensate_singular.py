"""Compensation at and near singular configurations, and on a UR whose calibration breaks
the geometry that closed-form inverse kinematics needs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from optcal.compensate import base_frame_parameters, compensate
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot, save_robot
from tests.conftest import robot_path, run_cli
from tests.ipa_tools import JOINTS, NOMINAL, calibrate_ur10

HOME_DEG = (-180.0, -90.0, 0.0, -90.0, 0.0, 0.0)  # arm upright, wrist axes 4 and 6 aligned


def base_positions(robot, q):
    """Sphere centres (N, 3) mm in the robot's own base frame."""
    return model_for(robot).position(q, base_frame_parameters(robot))


@pytest.fixture(scope="module")
def ur10(tmp_path_factory):
    """(calibrated UR10 file, nominal file): calibrated from 300 rows of IPA's series B."""
    return calibrate_ur10(tmp_path_factory.mktemp("ur10")), NOMINAL


def _home_file(path, rows=(HOME_DEG,)):
    pd.DataFrame(list(rows), columns=list(JOINTS)).to_csv(path, index=False)
    return path


def test_the_home_pose_is_compensated_exactly(ur10, tmp_path):
    cal_file, nominal_file = ur10
    out = tmp_path / "out.csv"
    done = run_cli("compensate", cal_file, nominal_file, _home_file(tmp_path / "home.csv"),
                   "--out", out)
    assert done.returncode == 0, done.stderr
    cal, nominal = load_robot(cal_file), load_robot(nominal_file)
    q_target = np.radians([HOME_DEG])
    q_cmd = np.radians(pd.read_csv(out)[list(JOINTS)].to_numpy())
    target = base_positions(nominal, q_target)
    assert np.linalg.norm(base_positions(cal, q_target) - target) > 10.0  # 15 mm uncompensated
    assert np.linalg.norm(base_positions(cal, q_cmd) - target) < 1e-6
    # a correction near the targets (the wrist swings at the singularity), not +-360 deg
    assert np.degrees(np.abs(q_cmd - q_target)).max() < 30.0


def test_a_path_through_the_singularity_has_no_jumps(ur10):
    cal, nominal = (load_robot(f) for f in ur10)
    home = np.radians(HOME_DEG)
    s = np.linspace(-1.0, 1.0, 81)[:, None]
    for direction in ((0, 0, 0, 0, 4, 0), (0, 0, 3, 0, 0, 0), (2, 1, -3, 2, 4, 3)):
        q_target = home + np.radians(direction) * s
        result = compensate(cal, nominal, q_target)
        assert result.ok.all()
        gap = np.linalg.norm(base_positions(cal, result.q) - base_positions(nominal, q_target),
                             axis=1)
        assert gap.max() < 1e-6
        step = np.degrees(np.abs(np.diff(result.q, axis=0))).max(axis=1)
        target_step = np.degrees(np.abs(np.diff(q_target, axis=0))).max(axis=1)
        assert step.max() < 5.0 * target_step.max() + 0.05, (direction, step.max())


def test_an_unreachable_home_pose_gets_the_closest_point(ur10, tmp_path):
    cal_file, nominal_file = ur10
    cal = load_robot(cal_file)
    # wrist_2 held within 2 deg of the target: the exact point needs a 24 deg swing
    box = math.radians(2.0)
    joints = tuple(replace(j, limits=(-box, box)) if k == 4 else j
                   for k, j in enumerate(cal.joints))
    narrow = replace(cal, joints=joints)
    save_robot(narrow, tmp_path / "narrow.yaml")
    home = _home_file(tmp_path / "home.csv")
    out = tmp_path / "out.csv"
    done = run_cli("compensate", tmp_path / "narrow.yaml", nominal_file, home, "--out", out)
    assert done.returncode == 2
    assert "closest" in done.stderr and "line 2" in done.stderr
    done = run_cli("compensate", tmp_path / "narrow.yaml", nominal_file, home, "--out", out,
                   "--keep-failed")
    assert done.returncode == 0, done.stderr
    assert "warning" in done.stderr and "mm left" in done.stderr
    table = pd.read_csv(out)
    q_cmd = np.radians(table[list(JOINTS)].to_numpy())
    q_target = np.radians([HOME_DEG])
    assert np.degrees(np.abs(q_cmd - q_target)).max() < 30.0  # no joint at +-360
    target = base_positions(load_robot(nominal_file), q_target)
    left = np.linalg.norm(base_positions(narrow, q_cmd) - target)
    assert table["compensated"].tolist() == [0]
    assert table["compensation_error_mm"][0] == pytest.approx(left, abs=1e-9)
    assert 0.01 < left < 0.9 * np.linalg.norm(base_positions(narrow, q_target) - target)


def _ur_structured(robot):
    """The UR5 with calibrated lengths that closed-form UR inverse kinematics can use: the
    link lengths and offsets of the UR parametrisation (a2, a3, d1, d4, d5, d6) changed."""
    changes = {0: ("d", 0.7), 2: ("a", -0.9), 3: ("a", 0.6), 4: ("d", -0.4), 5: ("d", 0.5)}
    joints = list(robot.joints)
    for k, (key, delta) in changes.items():
        joints[k] = replace(joints[k], **{key: getattr(joints[k], key) + delta})
    joints[3] = replace(joints[3], d=joints[3].d + 0.3)
    return replace(robot, joints=tuple(joints))


def _wrist_broken(robot):
    """The same robot with what closed-form UR inverse kinematics cannot represent: the
    wrist axes no longer meeting their neighbours as the UR's do (offsets along the common
    normals of the wrist rows, a5 and a6), the parallel axes tilted (alpha4, beta3)."""
    joints = list(robot.joints)
    for k, (da, dalpha) in {3: (0.0, math.radians(0.04)), 4: (0.8, math.radians(0.05)),
                            5: (-0.5, math.radians(-0.04))}.items():
        joints[k] = replace(joints[k], a=joints[k].a + da, alpha=joints[k].alpha + dalpha)
    joints[2] = replace(joints[2], beta=math.radians(0.03))
    return replace(robot, joints=tuple(joints))


def test_compensate_is_exact_where_closed_form_ik_does_not_apply():
    nominal = load_robot(robot_path("ur5"))
    representable = _ur_structured(nominal)
    calibrated = _wrist_broken(representable)
    assert abs(calibrated.joints[4].a) > 0.5 and abs(calibrated.joints[5].a) > 0.4
    rng = np.random.default_rng(3)
    q_target = rng.uniform(-math.pi, math.pi, (60, 6)) * np.array([1, 0.5, 0.8, 1, 1, 1])
    target = base_positions(nominal, q_target)
    result = compensate(calibrated, nominal, q_target)
    assert result.ok.all()
    assert np.linalg.norm(base_positions(calibrated, result.q) - target, axis=1).max() < 1e-6
    # the best a closed-form solver can do: solve exactly on the UR-structured part of the
    # calibration (stand-in: compensate on it); on the calibrated robot those joints miss
    closed_form = compensate(representable, nominal, q_target)
    assert closed_form.ok.all()
    miss = np.linalg.norm(base_positions(calibrated, closed_form.q) - target, axis=1)
    assert miss.mean() > 0.3
