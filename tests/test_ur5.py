"""The bundled UR5 (MDH) against an independent standard-DH implementation of its published
parameters (Universal Robots: d1 = 89.159, a2 = -425, a3 = -392.25, d4 = 109.15, d5 = 94.65,
d6 = 82.3 mm; alpha1 = alpha4 = pi/2, alpha5 = -pi/2)."""

import math

import numpy as np

from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.simulate import random_configurations
from tests.conftest import robot_path

# standard DH rows: (theta offset, d, a, alpha), mm and rad
UR5_STD_DH = (
    (0.0, 89.159, 0.0, math.pi / 2),
    (0.0, 0.0, -425.0, 0.0),
    (0.0, 0.0, -392.25, 0.0),
    (0.0, 109.15, 0.0, math.pi / 2),
    (0.0, 94.65, 0.0, -math.pi / 2),
    (0.0, 82.3, 0.0, 0.0),
)


def _std_dh(theta, d, a, alpha):
    """Standard DH: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def _ur5_std_fk(q, tool_std):
    """Sphere centre and frame-6 pose of the standard-DH UR5 (tool in standard frame 6)."""
    T = np.eye(4)
    for (offset, d, a, alpha), qi in zip(UR5_STD_DH, q, strict=True):
        T = T @ _std_dh(offset + qi, d, a, alpha)
    return T[:3, :3] @ tool_std + T[:3, 3], T


def test_bundled_ur5_matches_standard_dh():
    robot = load_robot(robot_path("ur5"))
    # MDH frame 6 is standard frame 6 before its trailing Tx(a6) Rx(alpha6); that transform
    # (identity for the UR5) goes into the tool, so tool_std = (Tx(a6) Rx(alpha6))^-1 tool_mdh.
    _, _, a6, alpha6 = UR5_STD_DH[-1]
    trailing = _std_dh(0.0, 0.0, a6, alpha6)
    tool_mdh = np.append(robot.tool_xyz, 1.0)
    tool_std = (np.linalg.inv(trailing) @ tool_mdh)[:3]
    np.testing.assert_allclose(trailing, np.eye(4), atol=0)
    rng = np.random.default_rng(55)
    q = random_configurations(robot, 300, rng)
    model, p = model_for(robot), robot.parameters()
    pos, pose = model.position(q, p), model.pose(q, p)
    worst_pos = worst_rot = 0.0
    for k in range(len(q)):
        ref, T_std = _ur5_std_fk(q[k], tool_std)
        worst_pos = max(worst_pos, float(np.max(np.abs(pos[k] - ref))))
        T_mdh6 = T_std @ np.linalg.inv(trailing)
        worst_rot = max(worst_rot, float(np.max(np.abs(pose[k] - T_mdh6))))
    assert worst_pos < 1e-9
    assert worst_rot < 1e-9


def test_ur5_zero_pose_is_the_published_one():
    """At q = 0 the UR5 stretches along -x: flange at x = -(425 + 392.25), y = -(109.15 +
    82.3), z = 89.159 - 94.65 (the published zero configuration)."""
    robot = load_robot(robot_path("ur5"))
    T = model_for(robot).pose(np.zeros((1, 6)), robot.parameters())[0]
    np.testing.assert_allclose(T[:3, 3], [-817.25, -191.45, 89.159 - 94.65], atol=1e-9)
