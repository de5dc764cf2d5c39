"""Rotations and rigid transforms: the one home of optcal's conventions.

Every function has a numpy form (batched over leading axes) and, where the symbolic model
needs it, a CasADi form of the same name with ``_ca`` appended. Conventions:

- ``rot_x(a)``, ``rot_y(a)``, ``rot_z(a)``: right-handed rotations by ``a`` rad;
- ``rpy_matrix([r, p, y]) = Rz(y) Ry(p) Rx(r)`` (URDF/ROS; ``base.rpy`` and plate
  placements), ``rotation_to_rpy`` its inverse;
- ``euler_xyz_matrix([rx, ry, rz]) = Rx(rx) Ry(ry) Rz(rz)`` (intrinsic x-y'-z'', scipy's
  ``"XYZ"``; the orientation columns of 6D point rows, in degrees there),
  ``rotation_to_euler_xyz`` its inverse; ``quaternion_matrix([w, x, y, z])``;
- ``pose_matrix(xyz, rpy)``: the 4x4 homogeneous transform ``Trans(xyz) R(rpy)``;
- ``skew(v) w = v x w``;
- ``cayley(v)``: the rotation of the quaternion ``(1, v/2) / |.|`` (smooth, ``R(0) = I``,
  ``dR/dv (0) = [v]x``): the small-rotation parameter of unknown poses in the fits;
- ``kabsch(source, target)``: the rigid motion (no scale) ``target ~ R source + t``;
- ``frame_from_axis(tool_axis, direction, spin)``: the flange orientations that point the
  stylus along a world direction, turned by a spin about it.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

# --------------------------------------------------------------------- elementary rotations


def _rotation(a, i: int, j: int) -> np.ndarray:
    """(..., 3, 3) rotation in the (i, j) plane by a (rad)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    k = 3 - i - j
    R[..., k, k] = 1.0
    R[..., i, i], R[..., i, j], R[..., j, i], R[..., j, j] = c, -s, s, c
    return R


def rot_x(a) -> np.ndarray:
    """Rotation about x by a (rad): (..., 3, 3) for a of shape (...)."""
    return _rotation(a, 1, 2)


def rot_y(a) -> np.ndarray:
    """Rotation about y by a (rad)."""
    return _rotation(a, 2, 0)


def rot_z(a) -> np.ndarray:
    """Rotation about z by a (rad)."""
    return _rotation(a, 0, 1)


def rot_x_ca(a, v):
    """Rx(a) v for a CasADi 3-vector v."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])


def rot_y_ca(a, v):
    """Ry(a) v for a CasADi 3-vector v."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2])


def rot_z_ca(a, v):
    """Rz(a) v for a CasADi 3-vector v."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


# --------------------------------------------------------------------- rpy and poses
def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(y) Ry(p) Rx(r) for rpy = (r, p, y) rad (URDF convention), (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def rpy_apply_ca(rpy, v):
    """Rz(y) Ry(p) Rx(r) v, CasADi."""
    return rot_z_ca(rpy[2], rot_y_ca(rpy[1], rot_x_ca(rpy[0], v)))


def rotation_to_rpy(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad with ``R = Rz(yaw) Ry(pitch) Rx(roll)``; accurate near
    pitch = +-90 deg (roll is taken from the remaining rotation)."""
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        yaw = math.atan2(R[1, 0], R[0, 0])
    rest = (rot_z(yaw) @ rot_y(pitch)).T @ R  # = Rx(roll)
    roll = math.atan2(rest[2, 1], rest[1, 1])
    return roll, pitch, yaw


def pose_matrix(xyz, rpy) -> np.ndarray:
    """4x4 homogeneous transform from a position (mm) and rpy (rad)."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


def homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 4, 4) transforms from rotations (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking the unit vector a to the unit vector b (a half
    turn about an axis perpendicular to a when b = -a)."""
    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    v = np.cross(a, b)
    s, c = float(np.linalg.norm(v)), float(a @ b)
    if s < 1e-15:
        if c > 0:
            return np.eye(3)
        perp = _perpendicular(a)
        return 2.0 * np.outer(perp, perp) - np.eye(3)
    K = skew(v / s)
    angle = math.atan2(s, c)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector a."""
    perp = np.cross(a, [1.0, 0.0, 0.0])
    if np.linalg.norm(perp) < 1e-6:
        perp = np.cross(a, [0.0, 1.0, 0.0])
    return perp / np.linalg.norm(perp)


# --------------------------------------------------------------------- skew, Cayley
def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) of vectors (..., 3): ``skew(v) w = v x w``."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def cayley(v: np.ndarray) -> np.ndarray:
    """R(v) (..., 3, 3) of the quaternion (1, v/2) / |.| for v (..., 3)."""
    u = np.asarray(v, dtype=float) / 2.0
    K = skew(u)
    scale = 2.0 / (1.0 + np.einsum("...i,...i->...", u, u))
    return np.eye(3) + scale[..., None, None] * (K + K @ K)


def cayley_ca(v):
    """R(v) of ``cayley`` as a CasADi 3 x 3 expression."""
    u = v / 2
    K = ca.vertcat(ca.horzcat(0, -u[2], u[1]), ca.horzcat(u[2], 0, -u[0]),
                   ca.horzcat(-u[1], u[0], 0))
    return ca.SX.eye(3) + 2 * (K + K @ K) / (1 + ca.sumsqr(u))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (numpy.cross without its axis handling)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def cayley_apply(v: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R(v) b`` (N, 3) and its Jacobian ``d (R(v) b) / d v`` (N, 3, 3) for v (N, 3) or (3,)
    and b (N, 3).

    With u = v/2 and s = 1 + |u|^2: ``R b = b + 2 f / s``, ``f = u x b + u x (u x b)``.
    """
    b = np.asarray(b, dtype=float)
    u = np.broadcast_to(np.asarray(v, dtype=float) / 2.0, b.shape)
    ub = np.einsum("ni,ni->n", u, b)
    uu = np.einsum("ni,ni->n", u, u)
    s = 1.0 + uu
    f = _cross(u, b) + u * ub[:, None] - b * uu[:, None]
    out = b + 2.0 * f / s[:, None]
    df = (-skew(b) + u[:, :, None] * b[:, None, :] - 2.0 * b[:, :, None] * u[:, None, :])
    df[:, [0, 1, 2], [0, 1, 2]] += ub[:, None]
    J = 2.0 * df / s[:, None, None] - 4.0 * f[:, :, None] * u[:, None, :] / (s * s)[:, None,
                                                                                     None]
    return out, 0.5 * J


# --------------------------------------------------------------------- rigid fit
def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3) proper rotation and t (3,) minimising ``sum |R source_i + t - target_i|^2``
    (Kabsch / Umeyama without scale; SVD of the centred cross-covariance, det R = +1).

    With fewer than 3 non-collinear points the rotation is one of those that fit."""
    source = np.asarray(source, dtype=float)
    target = np.asarray(target, dtype=float)
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    H = (source - cs).T @ (target - ct)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, ct - R @ cs


def rigid_motion_basis(points: np.ndarray) -> np.ndarray:
    """The Jacobian (N, 3, 6) of points (N, 3) under a small rigid motion of the world about
    their centroid: ``[I, -skew(p - centroid)]`` (translation, then rotation vector)."""
    points = np.asarray(points, dtype=float)
    w = points - points.mean(axis=0)
    return np.concatenate([np.broadcast_to(np.eye(3), (len(points), 3, 3)), -skew(w)],
                          axis=2)


# --------------------------------------------------------------------- stylus frames
def frame_from_axis(tool_axis: np.ndarray, direction: np.ndarray, spin: np.ndarray
                    ) -> np.ndarray:
    """Flange orientations (N, 3, 3) that point ``tool_axis`` (flange frame) along the unit
    world ``direction`` (N, 3), turned by ``spin`` (N,) rad about that direction.

    At spin 0 the frame is a half turn taking the tool axis to its opposite followed by the
    shortest rotation from there to ``direction`` (never degenerate for directions within a
    cone about the opposite of the tool axis, where probing stylus directions lie), or the
    shortest rotation from the tool axis itself for directions nearer to it.
    """
    a = np.asarray(tool_axis, dtype=float) / np.linalg.norm(tool_axis)
    d = np.atleast_2d(np.asarray(direction, dtype=float))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    perp = _perpendicular(a)
    flip = 2.0 * np.outer(perp, perp) - np.eye(3)
    out = np.empty((len(d), 3, 3))
    near_minus_a = d @ -a > -0.5
    for start, R0, mask in ((-a, flip, near_minus_a), (a, np.eye(3), ~near_minus_a)):
        rows = np.flatnonzero(mask)
        if rows.size == 0:
            continue
        V = skew(np.cross(start, d[rows]))
        c = d[rows] @ start
        out[rows] = (np.eye(3) + V + (V @ V) / (1.0 + c)[:, None, None]) @ R0
    S = skew(d)
    sp = np.broadcast_to(np.asarray(spin, dtype=float), (len(d),))[:, None, None]
    R_spin = np.eye(3) + np.sin(sp) * S + (1.0 - np.cos(sp)) * (S @ S)
    return R_spin @ out


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vectors (N, 3) (axis times angle, rad, angle in [0, pi]) of rotations
    (N, 3, 3): the logarithm of SO(3), accurate near 0 and near pi."""
    R = np.asarray(R, dtype=float)
    axial = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0],
                            R[:, 1, 0] - R[:, 0, 1]], axis=1)  # sin(angle) * axis
    s = np.linalg.norm(axial, axis=1)
    c = np.clip((np.einsum("nii->n", R) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arctan2(s, c)
    small = s < 1e-12
    out = axial * np.where(small, 1.0, angle / np.where(small, 1.0, s))[:, None]
    near_pi = c < -0.99  # sin(angle) loses the axis: take it from the symmetric part
    for k in np.flatnonzero(near_pi):
        # (R + R^T) / 2 = c I + (1 - c) u u^T
        uu = (0.5 * (R[k] + R[k].T) - c[k] * np.eye(3)) / (1.0 - c[k])
        j = int(np.argmax(np.diag(uu)))
        axis = uu[:, j] / np.sqrt(max(uu[j, j], 1e-300))
        if axis @ axial[k] < 0:
            axis = -axis
        out[k] = axis * angle[k]
    return out


def angular_jacobian(rot: np.ndarray, drot: np.ndarray) -> np.ndarray:
    """World angular-velocity Jacobian (N, 3, n) from rotations R (N, 3, 3) and their joint
    derivatives dR/dq (N, 3, 3, n): the axial vector of ``dR/dq_k R^T``."""
    S = np.einsum("nijk,nlj->nilk", drot, rot)
    return 0.5 * np.stack([S[:, 2, 1] - S[:, 1, 2], S[:, 0, 2] - S[:, 2, 0],
                           S[:, 1, 0] - S[:, 0, 1]], axis=1)


def euler_xyz_matrix(angles) -> np.ndarray:
    """(..., 3, 3) ``Rx(rx) Ry(ry) Rz(rz)`` of angles (..., 3) rad: intrinsic x-y'-z''."""
    angles = np.asarray(angles, dtype=float)
    return rot_x(angles[..., 0]) @ rot_y(angles[..., 1]) @ rot_z(angles[..., 2])


def rotation_to_euler_xyz(R: np.ndarray) -> np.ndarray:
    """The angles (..., 3) rad with ``euler_xyz_matrix(angles) = R`` (..., 3, 3); ry in
    [-pi/2, pi/2]."""
    R = np.asarray(R, dtype=float)
    ry = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    rx = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    rz = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.stack([rx, ry, rz], axis=-1)


def quaternion_matrix(wxyz) -> np.ndarray:
    """(..., 3, 3) rotation of unit quaternions (..., 4) ``(w, x, y, z)``."""
    w, x, y, z = np.moveaxis(np.asarray(wxyz, dtype=float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
