"""optcal.model.transforms: the conventions, numpy against CasADi, Kabsch, stylus frames."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from optcal.model.transforms import (
    angular_jacobian,
    cayley_apply,
    frame_from_axis,
    kabsch,
    pose_matrix,
    rot_x,
    rot_x_ca,
    rot_y,
    rot_y_ca,
    rot_z,
    rot_z_ca,
    rotation_between,
    rotation_to_rpy,
    rotation_vector,
    rpy_apply_ca,
    rpy_matrix,
    skew,
)


def test_numpy_and_casadi_rotations_agree(rng):
    v, a = rng.normal(size=3), 0.7
    x = ca.SX.sym("x", 3)
    for R, R_ca in ((rot_x, rot_x_ca), (rot_y, rot_y_ca), (rot_z, rot_z_ca)):
        f = ca.Function("f", [x], [R_ca(a, x)])
        assert np.allclose(np.asarray(f(v)).ravel(), R(a) @ v, atol=1e-15)
    rpy = rng.normal(size=3)
    f = ca.Function("f", [x], [rpy_apply_ca(rpy, x)])
    assert np.allclose(np.asarray(f(v)).ravel(), rpy_matrix(rpy) @ v, atol=1e-14)


def test_rpy_is_the_urdf_convention_and_round_trips(rng):
    rpy = np.array([0.3, -0.4, 1.2])
    expected = Rotation.from_euler("ZYX", rpy[::-1]).as_matrix()
    assert np.allclose(rpy_matrix(rpy), expected, atol=1e-15)
    assert np.allclose(rotation_to_rpy(rpy_matrix(rpy)), rpy, atol=1e-13)
    near = np.array([0.2, np.pi / 2 - 1e-9, -0.5])  # near the singularity: same rotation
    assert np.allclose(rpy_matrix(rotation_to_rpy(rpy_matrix(near))), rpy_matrix(near),
                       atol=1e-7)
    T = pose_matrix([1, 2, 3], rpy)
    assert np.allclose(T[:3, 3], [1, 2, 3]) and np.allclose(T[:3, :3], rpy_matrix(rpy))


def test_skew_is_the_cross_product(rng):
    v, w = rng.normal(size=(2, 5, 3))
    assert np.allclose(np.einsum("nij,nj->ni", skew(v), w), np.cross(v, w))


def test_cayley_apply_jacobian_matches_finite_differences(rng):
    v, b = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)) * 100
    out, J = cayley_apply(v, b)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (cayley_apply(v + e, b)[0] - cayley_apply(v - e, b)[0]) / (2 * h)
        assert np.abs(fd - J[:, :, k]).max() < 1e-6
    # at v = 0 the derivative is -skew(b): d(R b)/dv = [v]x b / dv
    assert np.allclose(cayley_apply(np.zeros(3), b)[1], -skew(b), atol=1e-12)


def test_kabsch_recovers_a_pose(rng):
    src = rng.normal(size=(6, 3)) * 100
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    R_fit, t_fit = kabsch(src, src @ R.T + [10, 20, 30])
    assert np.allclose(R_fit, R, atol=1e-12) and np.allclose(t_fit, [10, 20, 30], atol=1e-9)
    # a reflection in the data still gives a proper rotation
    mirrored = src * [1, 1, -1]
    assert np.linalg.det(kabsch(src, mirrored)[0]) == pytest.approx(1.0)


def test_frame_from_axis_points_the_tool_axis(rng):
    axis = np.array([0.0, 0.0, 1.0])
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    spin = rng.uniform(0, 2 * np.pi, 50)
    R = frame_from_axis(axis, d, spin)
    assert np.allclose(R @ axis, d, atol=1e-12)
    assert np.allclose(R @ np.transpose(R, (0, 2, 1)), np.eye(3), atol=1e-12)
    # the spin turns the frame about the direction
    R2 = frame_from_axis(axis, d, spin + 0.3)
    rel = R2 @ np.transpose(R, (0, 2, 1))
    assert np.allclose(Rotation.from_matrix(rel).as_rotvec(), 0.3 * d, atol=1e-10)


def test_rotation_between_and_the_angular_jacobian(rng):
    a, b = rng.normal(size=(2, 3))
    R = rotation_between(a, b)
    assert np.allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    assert np.allclose(rotation_between(a, -a) @ a, -a, atol=1e-12)
    # the angular Jacobian of R(q) = Rz(q0) Rx(q1): axes z and Rz(q0) x
    q = np.array([0.4, -0.2])
    Rq = rot_z(q[0]) @ rot_x(q[1])
    h = 1e-6
    dR = np.stack([(rot_z(q[0] + h) @ rot_x(q[1]) - rot_z(q[0] - h) @ rot_x(q[1])) / (2 * h),
                   (rot_z(q[0]) @ rot_x(q[1] + h) - rot_z(q[0]) @ rot_x(q[1] - h)) / (2 * h)],
                  axis=-1)
    W = angular_jacobian(Rq[None], dR[None])[0]
    assert np.allclose(W[:, 0], [0, 0, 1], atol=1e-8)
    assert np.allclose(W[:, 1], rot_z(q[0]) @ [1, 0, 0], atol=1e-8)


def test_rotation_vector_is_the_log_map(rng):
    vecs = rng.normal(size=(200, 3))
    vecs *= (rng.uniform(0, np.pi, 200) / np.linalg.norm(vecs, axis=1))[:, None]
    vecs[:3] = [[0, 0, 0], [1e-9, 0, 0], [0, np.pi - 1e-7, 0]]  # zero, tiny, near a half turn
    R = Rotation.from_rotvec(vecs).as_matrix()
    out = rotation_vector(R)
    assert np.allclose(Rotation.from_rotvec(out).as_matrix(), R, atol=1e-9)
    assert np.allclose(out[3:], vecs[3:], atol=1e-9)
    assert np.linalg.norm(out, axis=1).max() <= np.pi + 1e-12
