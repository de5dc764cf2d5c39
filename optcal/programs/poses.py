"""The three languages' notations of a TCP pose, to and from 4x4 matrices (mm).

- URScript ``p[x, y, z, rx, ry, rz]``: metres, and a rotation vector (axis times angle, rad).
- KRL ``{X, Y, Z, A, B, C}``: mm, and ZYX Euler angles in degrees, ``R = Rz(A) Ry(B) Rx(C)``.
- RAPID ``[[x, y, z], [q1, q2, q3, q4]]``: mm, and a unit quaternion, scalar first.

Going back from a matrix, each keeps the representation nearest to the one the program had
(the Euler solution and turns nearest to the old angles, the quaternion's sign, the rotation
vector's angle beyond pi), so that a compensated pose reads like the old one.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from optcal.model.transforms import homogeneous, pose_matrix


def from_urscript(x: float, y: float, z: float, rx: float, ry: float, rz: float
                  ) -> np.ndarray:
    return homogeneous(Rotation.from_rotvec([rx, ry, rz]).as_matrix(),
                  1000.0 * np.array([x, y, z]))


def to_urscript(T: np.ndarray, old_rotvec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position m, rotation vector rad), the rotation vector nearest to ``old_rotvec``."""
    r = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    angle = np.linalg.norm(r)
    options = [r]
    if angle > 1e-12:
        options.append(r * (angle - 2 * math.pi) / angle)  # the same rotation, the long way
    best = min(options, key=lambda v: float(np.sum((v - old_rotvec) ** 2)))
    return np.asarray(T[:3, 3]) / 1000.0, best


def from_krl(X: float, Y: float, Z: float, A: float, B: float, C: float) -> np.ndarray:
    R = Rotation.from_euler("ZYX", [A, B, C], degrees=True).as_matrix()
    return homogeneous(R, np.array([X, Y, Z]))


def to_krl(T: np.ndarray, old_abc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position mm, [A, B, C] deg), the Euler solution nearest to ``old_abc``."""
    R = np.asarray(T[:3, :3])
    B = math.degrees(math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0])))
    A = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    C = math.degrees(math.atan2(R[2, 1], R[2, 2]))
    if abs(abs(B) - 90.0) < 1e-6:  # gimbal lock: keep the old A, put the rest in C
        A = float(old_abc[0])
        C = _gimbal_c(R, A, B)
    candidates = [np.array([A, B, C]), np.array([A + 180.0, 180.0 - B, C + 180.0])]
    old = np.asarray(old_abc, dtype=float)
    best = None
    for cand in candidates:
        cand = old + (cand - old + 180.0) % 360.0 - 180.0  # turns nearest to the old angles
        if best is None or np.sum((cand - old) ** 2) < np.sum((best - old) ** 2):
            best = cand
    return np.asarray(T[:3, 3], dtype=float), best


def _gimbal_c(R: np.ndarray, A: float, B: float) -> float:
    """C for a given A at B = +-90 deg (where only A - C or A + C is defined)."""
    Rz = Rotation.from_euler("Z", A, degrees=True).as_matrix()
    Ry = Rotation.from_euler("Y", B, degrees=True).as_matrix()
    Rx = (Rz @ Ry).T @ R
    return math.degrees(math.atan2(Rx[2, 1], Rx[2, 2]))


def from_rapid(x: float, y: float, z: float, q1: float, q2: float, q3: float, q4: float
               ) -> np.ndarray:
    quat = np.array([q2, q3, q4, q1])  # scipy: scalar last
    norm = np.linalg.norm(quat)
    if not norm > 0:
        raise ValueError("the quaternion is zero")
    return homogeneous(Rotation.from_quat(quat / norm).as_matrix(), np.array([x, y, z]))


def to_rapid(T: np.ndarray, old_quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position mm, [q1, q2, q3, q4]) with the sign of ``old_quat``."""
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    quat = np.array([w, x, y, z])
    if float(np.dot(quat, old_quat)) < 0:
        quat = -quat
    return np.asarray(T[:3, 3], dtype=float), quat


def frame_matrix(xyz_mm, rpy_deg) -> np.ndarray:
    """``Trans(xyz) Rz(y) Ry(p) Rx(r)`` (the robot file's base convention), 4x4, rpy in deg."""
    return pose_matrix(np.asarray(xyz_mm, dtype=float), np.radians(np.asarray(rpy_deg,
                                                                               dtype=float)))
