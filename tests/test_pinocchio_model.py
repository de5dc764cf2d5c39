"""The Pinocchio model of an MDH robot: structure and units (its agreement with the CasADi
model is in test_kinematics.py)."""

import numpy as np
import pinocchio as pin
import pytest

from optcal.exceptions import ModelError
from optcal.model.pinocchio_model import (
    FLANGE_FRAME,
    SPHERE_FRAME,
    build_pinocchio_model,
    pinocchio_jacobian_q,
    pinocchio_sphere_positions,
    to_pinocchio_q,
)
from optcal.model.robot import load_robot
from tests.conftest import any_robot_path


def test_structure(any_robot):
    model = build_pinocchio_model(any_robot)
    assert model.nq == model.nv == any_robot.n_joints
    assert tuple(model.names)[1:] == any_robot.joint_names
    kinds = [model.joints[i].shortname() for i in range(1, model.njoints)]
    assert kinds == ["JointModelRZ" if j.is_revolute else "JointModelPZ"
                     for j in any_robot.joints]
    for name in (FLANGE_FRAME, SPHERE_FRAME):
        frame = model.frames[model.getFrameId(name)]
        assert frame.type == pin.FrameType.OP_FRAME
        assert frame.parentJoint == any_robot.n_joints


def test_metres_model_scales_lengths_only():
    robot = load_robot(any_robot_path("mixed_prismatic"))
    mm, m = build_pinocchio_model(robot), build_pinocchio_model(robot, unit="m")
    for i in range(1, mm.njoints):
        np.testing.assert_allclose(m.jointPlacements[i].translation * 1e3,
                                   mm.jointPlacements[i].translation, rtol=1e-15)
        np.testing.assert_array_equal(m.jointPlacements[i].rotation,
                                      mm.jointPlacements[i].rotation)
    q = np.array([[0.1, 0.2, 150.0, 0.3, 0.4, 0.5]])
    np.testing.assert_array_equal(to_pinocchio_q(robot, q, "m"), [[0.1, 0.2, 0.15, 0.3, 0.4,
                                                                    0.5]])
    np.testing.assert_allclose(pinocchio_sphere_positions(robot, q, "m"),
                               pinocchio_sphere_positions(robot, q), atol=1e-9)
    np.testing.assert_allclose(pinocchio_jacobian_q(robot, q, "m"),
                               pinocchio_jacobian_q(robot, q), atol=1e-9)


def test_zero_configuration_by_hand():
    """industrial6r at q = 0, worked out from its MDH rows by hand."""
    robot = load_robot(any_robot_path("industrial6r"))
    pos = pinocchio_sphere_positions(robot, np.zeros((1, 6)))[0]
    # d1 = 290 up; row 2 (alpha -90, theta -90) turns x2 upwards: a3 = 270 and a4 = 70 go up
    # (upper arm vertical), then d4 = 302, d6 = 72 and the tool's 110 point forward (+x)
    np.testing.assert_allclose(pos, [302 + 72 + 110, 0, 290 + 270 + 70], atol=1e-9)


def test_bad_unit(industrial):
    with pytest.raises(ModelError, match="unit"):
        build_pinocchio_model(industrial, unit="inch")
