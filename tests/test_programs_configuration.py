"""optcal.programs.configuration and poses: arm bits, the controller's choice, notations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.compensate import base_frame_parameters
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.programs import poses
from optcal.programs.configuration import (
    AbbConfiguration,
    KukaStatusTurn,
    Nearest,
    abb_confdata,
    arm_bits,
    choose,
    home,
    kuka_status_turn,
    solution_sets,
)
from optcal.simulate import random_configurations
from tests.conftest import robot_path


def test_arm_bits_of_known_configurations(industrial):
    # zero: lower arm up, upper arm forward (an ABB-like zero): in front, A3 >= phi
    q = np.radians([[0, 0, 0, 0, 30, 0],       # cfx 0
                    [0, 0, -150, 0, 30, 0],    # folded back past the stretched arm
                    [180, 0, 0, 0, -30, 0],    # turned round: the wrist is behind axis 1...
                    [0, -100, 0, 0, 30, 0]])   # ...or leaning back over it
    behind, forward = arm_bits(industrial, q)
    # (the A1 frame turns with axis 1, so turning it round changes nothing)
    assert behind.tolist() == [False, True, False, True]
    assert forward.tolist() == [True, False, True, True]
    status, turn = kuka_status_turn(industrial, q)
    assert status.tolist() == [2, 1, 6, 3]
    assert turn.tolist() == [0, 4, 16, 2]
    cf = abb_confdata(industrial, q)
    assert cf[:, 3].tolist() == [0, 6, 1, 4]
    assert cf[2, :3].tolist() == [2, 0, 0]


def test_the_turn_and_quadrant_of_every_axis():
    robot = load_robot(robot_path("industrial6r"))
    q = np.radians([[-0.5, 10, -20, 91, -1, -181]])
    assert kuka_status_turn(robot, q)[1][0] == 0b110101
    assert abb_confdata(robot, q)[0, :3].tolist() == [-1, 1, -3]


@pytest.mark.parametrize("name", ["industrial6r", "ur5"])
def test_the_controller_rules_recover_the_joints_of_a_pose(name):
    robot = load_robot(robot_path(name))
    rng = np.random.default_rng(11)
    lo, hi = robot.joint_limits()
    # within one turn (+-170 deg), where the signs and quadrants decide
    reach = np.maximum(np.abs(lo), np.abs(hi))
    q = random_configurations(robot, 30, rng) * np.minimum(0.8, np.radians(170) / reach)
    T = model_for(robot).pose(q, base_frame_parameters(robot))
    status, turn = kuka_status_turn(robot, q)
    cf = abb_confdata(robot, q)
    rules = {"kuka": [KukaStatusTurn(int(s), int(t)) for s, t in zip(status, turn, strict=True)],
             "abb": [AbbConfiguration(*map(int, c)) for c in cf],
             "nearest": [Nearest()] * len(q)}
    for kind, rule_list in rules.items():
        if kind == "abb" and name == "ur5":
            continue  # ABB's confdata does not fix the UR5's +-360 deg shoulder
        previous = q + 0.02 if kind == "nearest" else np.tile(home(robot), (len(q), 1))
        sets = solution_sets(robot, T, rule_list)
        for k in range(len(q)):
            got = choose(robot, sets[k], rule_list[k], previous[k])
            assert got is not None, (kind, k)
            assert np.abs(got - q[k]).max() < 1e-7, (kind, k, np.degrees(got - q[k]))


def test_no_solution_with_the_asked_configuration(industrial):
    q = np.radians([[10, 20, 10, 5, 50, -20]])
    T = model_for(industrial).pose(q, base_frame_parameters(industrial))
    sets = solution_sets(industrial, T, [Nearest()])
    # A2 is positive here: no solution has it negative (Turn bit 1) in the same arm branch
    assert choose(industrial, sets[0], KukaStatusTurn(2, 0b000010), home(industrial)) is None
    assert choose(industrial, sets[0], KukaStatusTurn(None, None), home(industrial)) is not None


def test_full_turns_within_the_limits(industrial):
    q = np.radians([[10, 20, 10, 5, 50, 370]])  # A6 limits +-400: 370 and 10 are one pose
    T = model_for(industrial).pose(q, base_frame_parameters(industrial))
    sets = solution_sets(industrial, T, [Nearest()])
    near_turned = choose(industrial, sets[0], Nearest(), q[0] + 0.01)
    near_home = choose(industrial, sets[0], Nearest(), home(industrial))
    assert math.degrees(near_turned[5]) == pytest.approx(370, abs=1e-6)
    assert math.degrees(near_home[5]) == pytest.approx(10, abs=1e-6)


def test_pose_notations_round_trip_and_keep_the_old_representation():
    rng = np.random.default_rng(5)
    for _ in range(50):
        rotvec = rng.normal(size=3)
        position = rng.uniform(-800, 800, size=3)
        T = poses.from_urscript(*(position / 1000), *rotvec)
        pos, rv = poses.to_urscript(T, rotvec)
        assert np.allclose(pos * 1000, position, atol=1e-9)
        assert np.allclose(poses.from_urscript(*pos, *rv), T, atol=1e-12)
        abc = rng.uniform(-179, 179, size=3) * np.array([1, 0.49, 1])
        T = poses.from_krl(*position, *abc)
        _, got = poses.to_krl(T, abc)
        assert np.allclose(got, abc, atol=1e-9)
        # the other Euler solution, and turns: the one nearest to the old angles comes back
        other = np.array([abc[0] + 180, 180 - abc[1], abc[2] + 180])
        _, got = poses.to_krl(T, other + [360, 0, -360])
        assert np.allclose(got, other + [360, 0, -360], atol=1e-9)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        T = poses.from_rapid(*position, *quat)
        _, got = poses.to_rapid(T, quat)
        assert np.allclose(got, quat, atol=1e-12)
        _, got = poses.to_rapid(T, -quat)
        assert np.allclose(got, -quat, atol=1e-12)


def test_krl_euler_angles_at_the_gimbal_lock():
    T = poses.from_krl(100, 0, 0, 30, 90, 10)
    _, abc = poses.to_krl(T, np.array([30.0, 90.0, 10.0]))
    assert np.allclose(poses.from_krl(100, 0, 0, *abc), T, atol=1e-9)
    assert abc[0] == pytest.approx(30)


def test_rapid_quaternion_convention_is_scalar_first():
    T = poses.from_rapid(0, 0, 0, math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4))
    assert np.allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)  # Rz(90)
    T = poses.from_krl(0, 0, 0, 0, 0, 90)  # C is about x
    assert np.allclose(T[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
