"""The CasADi MDH model against an independent route (Pinocchio) and finite differences."""

import numpy as np
import pytest

from optcal.exceptions import ModelError
from optcal.model.kinematics import NumpyKinematics, model_for, sphere_positions, stylus_directions
from optcal.model.pinocchio_model import pinocchio_evaluate
from optcal.model.robot import load_robot
from optcal.model.transforms import rot_x, rot_y, rot_z
from optcal.simulate import random_configurations
from tests.conftest import any_robot_path

N_CONFIGS = 200


def _perturbed(robot, rng, size=0.05):
    """The robot with every parameter (base included) moved by a random amount."""
    p = robot.parameters()
    return robot.with_parameters(p + rng.normal(scale=size, size=p.size) * np.where(
        np.abs(p) > 10, 20.0, 1.0))


@pytest.mark.parametrize("perturb", [False, True], ids=["nominal", "perturbed"])
def test_casadi_agrees_with_pinocchio(any_robot, perturb):
    rng = np.random.default_rng(2024)
    robot = _perturbed(any_robot, rng) if perturb else any_robot
    q = random_configurations(robot, N_CONFIGS, rng)
    model, p = model_for(robot), robot.parameters()
    ref = pinocchio_evaluate(robot, q)
    assert np.max(np.abs(model.position(q, p) - ref["pos"])) < 1e-9
    assert np.max(np.abs(model.jacobian_q(q, p) - ref["Jq"])) < 1e-9
    assert np.max(np.abs(model.pose(q, p) - ref["flange"])) < 1e-9
    # the positions are not trivially small: the check means something
    assert np.max(np.linalg.norm(ref["pos"], axis=1)) > 100.0


def test_pinocchio_model_in_metres_agrees(any_robot):
    rng = np.random.default_rng(5)
    q = random_configurations(any_robot, 50, rng)
    mm = pinocchio_evaluate(any_robot, q, unit="mm")
    m = pinocchio_evaluate(any_robot, q, unit="m")
    for key in ("pos", "Jq", "flange"):
        assert np.max(np.abs(mm[key] - m[key])) < 1e-9


def _richardson(fun, x, k, h):
    """d fun / d x_k by central differences with Richardson extrapolation (error O(h^4))."""
    def central(step):
        xp, xm = x.copy(), x.copy()
        xp[..., k] += step
        xm[..., k] -= step
        return (fun(xp) - fun(xm)) / (2 * step)
    return (4 * central(h / 2) - central(h)) / 3


def test_parameter_jacobian_matches_finite_differences(any_robot):
    rng = np.random.default_rng(11)
    robot = _perturbed(any_robot, rng)
    q = random_configurations(robot, 20, rng)
    model, p = model_for(robot), robot.parameters()
    J = model.jacobian_p(q, p)
    assert J.shape == (20, 3, 5 * robot.n_joints + 9)
    for k in range(p.size):
        fd = _richardson(lambda pk: model.position(q, pk), p, k, 1e-3)
        assert np.max(np.abs(J[:, :, k] - fd)) < 1e-7, model.layout.names[k]
    # every column moves the sphere somewhere (no dead parameter in the layout)
    assert np.all(np.max(np.abs(J), axis=(0, 1)) > 1e-3)


def test_joint_jacobian_matches_finite_differences(any_robot):
    rng = np.random.default_rng(12)
    q = random_configurations(any_robot, 20, rng)
    model, p = model_for(any_robot), any_robot.parameters()
    J = model.jacobian_q(q, p)
    for k in range(any_robot.n_joints):
        fd = _richardson(lambda qk: model.position(qk, p), q, k, 1e-3)
        assert np.max(np.abs(J[:, :, k] - fd)) < 1e-7


def test_batched_equals_single(any_robot):
    rng = np.random.default_rng(13)
    q = random_configurations(any_robot, 7, rng)
    model, p = model_for(any_robot), any_robot.parameters()
    pos, pose = model.position(q, p), model.pose(q, p)
    jq, jp = model.jacobian_q(q, p), model.jacobian_p(q, p)
    frames = model.frame_origins(q, p)
    everything = model.evaluate_all(q, p)
    for k in range(len(q)):
        np.testing.assert_array_equal(pos[k], np.asarray(model.fk_pos(q[k], p)).ravel())
        np.testing.assert_array_equal(pose[k], np.asarray(model.fk_pose(q[k], p)))
        np.testing.assert_array_equal(jq[k], np.asarray(model.jac_q(q[k], p)))
        np.testing.assert_array_equal(jp[k], np.asarray(model.jac_p(q[k], p)))
        np.testing.assert_array_equal(frames[k], np.asarray(model.frames(q[k], p)).T)
    np.testing.assert_allclose(everything["pos"], pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(everything["rot"], pose[:, :3, :3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(everything["Jq"], jq, rtol=0, atol=1e-12)
    np.testing.assert_allclose(everything["Jp"], jp, rtol=0, atol=1e-12)
    # the last frame origin is the flange, and the sphere is the tool offset from it
    np.testing.assert_allclose(frames[:, -1], pose[:, :3, 3], rtol=0, atol=1e-12)
    tool = np.asarray(any_robot.tool_xyz)
    np.testing.assert_allclose(pos, pose[:, :3, 3] + pose[:, :3, :3] @ tool, atol=1e-9)
    # d rot / d q against finite differences of the pose
    for j in range(any_robot.n_joints):
        fd = _richardson(lambda qk: model.pose(qk, p)[:, :3, :3], q, j, 1e-3)
        assert np.max(np.abs(everything["Jrot_q"][:, :, :, j] - fd)) < 1e-9


def test_models_are_cached_per_joint_structure():
    a = load_robot(any_robot_path("industrial6r"))
    b = load_robot(any_robot_path("ur5"))
    c = load_robot(any_robot_path("paper-p5r"))
    assert model_for(a) is model_for(b)
    assert model_for(a) is not model_for(c)
    assert model_for(a).mapped("fk_pos", 10) is model_for(b).mapped("fk_pos", 10)


def test_sphere_and_stylus_helpers(any_robot):
    rng = np.random.default_rng(14)
    q = random_configurations(any_robot, 30, rng)
    ref = pinocchio_evaluate(any_robot, q)
    np.testing.assert_allclose(sphere_positions(any_robot, q), ref["pos"], rtol=0, atol=1e-9)
    axis = any_robot.tool_axis_unit()
    np.testing.assert_allclose(stylus_directions(any_robot, q), ref["flange"][:, :3, :3] @ axis,
                               rtol=0, atol=1e-12)


def test_wrong_shapes_are_rejected(industrial):
    model, p = model_for(industrial), industrial.parameters()
    with pytest.raises(ModelError, match="columns"):
        model.position(np.zeros((3, 5)), p)
    with pytest.raises(ModelError, match="entries"):
        model.position(np.zeros((3, 6)), p[:-1])


def test_numpy_kinematics_matches_casadi(any_robot, rng):
    p = any_robot.parameters() + 0.01 * rng.normal(size=len(any_robot.parameters()))
    q = random_configurations(any_robot, 50, rng)
    ref = model_for(any_robot).evaluate_all(q, p)
    fast = NumpyKinematics(any_robot).evaluate_all(q, p)
    for key in ("pos", "rot", "Jq", "Jrot_q"):
        assert np.abs(ref[key] - fast[key]).max() < 1e-9
    assert np.abs(model_for(any_robot).frame_origins(q, p) - fast["origins"]).max() < 1e-9
    assert np.abs(NumpyKinematics(any_robot).position(q, p) - ref["pos"]).max() < 1e-9


def test_the_mdh_row_in_numpy_and_casadi(rng):
    import casadi as ca

    from optcal.model.kinematics import mdh_transform, row_transform_ca

    def rotation(R):
        T = np.eye(4)
        T[:3, :3] = R
        return T

    def translation(x, y, z):
        T = np.eye(4)
        T[:3, 3] = (x, y, z)
        return T

    alpha, a, theta, d, beta = values = rng.normal(size=5)
    expected = (rotation(rot_x(alpha)) @ translation(a, 0, 0) @ rotation(rot_z(theta))
                @ translation(0, 0, d) @ rotation(rot_y(beta)))
    T = mdh_transform(*values)
    assert np.allclose(T, expected, atol=1e-14)
    sym = ca.SX.sym("v", 5)
    R_ca, t_ca = row_transform_ca(*[sym[k] for k in range(5)])
    R_num, t_num = (np.asarray(v) for v in ca.Function("f", [sym], [R_ca, t_ca])(values))
    assert np.allclose(R_num, T[:3, :3], atol=1e-14) and np.allclose(t_num.ravel(), T[:3, 3])
