"""Vectorised numpy forward kinematics of an MDH robot, for inverse kinematics in bulk.

``optcal.kinematics.KinematicModel`` is the reference (CasADi, automatic differentiation);
this is the same MDH chain (``T(i-1,i) = Rx(alpha) Tx(a) Rz(theta [+ q]) Tz(d [+ q]) Ry(beta)``,
``T_world_base = Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``) with the closed-form geometric
joint Jacobian, evaluated for thousands of configurations at once in plain numpy (tens of
times faster than calling the mapped CasADi functions when only joint derivatives are
needed). It offers the ``evaluate_all`` interface that ``optcal.ik.solve_ik`` uses, without
the parameter Jacobian. The tests check it against the CasADi model.
"""

from __future__ import annotations

import numpy as np

from optcal.robot import JointType, Robot


def _rx(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 0, 0] = 1.0
    R[..., 1, 1], R[..., 1, 2], R[..., 2, 1], R[..., 2, 2] = c, -s, s, c
    return R


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 1, 1] = 1.0
    R[..., 0, 0], R[..., 0, 2], R[..., 2, 0], R[..., 2, 2] = c, s, -s, c
    return R


def _rz(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(np.shape(a) + (3, 3))
    R[..., 2, 2] = 1.0
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    return R


def _skew(v: np.ndarray) -> np.ndarray:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


class NumpyKinematics:
    """Batched MDH kinematics of one robot structure (parameters passed per call)."""

    def __init__(self, robot: Robot):
        self.joint_types = tuple(j.type for j in robot.joints)
        self.n = robot.n_joints
        self.revolute = np.array([t is JointType.REVOLUTE for t in self.joint_types])

    def evaluate_all(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Sphere centre (N,3), flange rotation (N,3,3), d pos/dq (N,3,n), d R/dq (N,3,3,n)
        and the frame origins 0..n (N,n+1,3) for q (N,n) internal units, p (5n+9,)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.asarray(p, dtype=float).ravel()
        N, n = q.shape
        base_xyz, rpy = p[5 * n + 3:5 * n + 6], p[5 * n + 6:5 * n + 9]
        R = np.broadcast_to(_rz(rpy[2]) @ _ry(rpy[1]) @ _rx(rpy[0]), (N, 3, 3)).copy()
        t = np.broadcast_to(base_xyz, (N, 3)).copy()
        axes = np.zeros((N, n, 3))
        points = np.zeros((N, n, 3))
        origins = [t.copy()]
        for i in range(n):
            alpha, a, theta, d, beta = p[5 * i:5 * i + 5]
            R = R @ _rx(alpha)
            t = t + a * R[:, :, 0]
            axes[:, i] = R[:, :, 2]
            points[:, i] = t
            if self.revolute[i]:
                R = R @ _rz(theta + q[:, i])
                t = t + d * R[:, :, 2]
            else:
                R = R @ _rz(np.full(N, theta))
                t = t + (d + q[:, i])[:, None] * R[:, :, 2]
            R = R @ _ry(beta)
            origins.append(t.copy())
        tool = p[5 * n:5 * n + 3]
        pos = t + R @ tool
        Jq = np.where(self.revolute[None, None, :],
                      np.cross(axes, pos[:, None, :] - points).transpose(0, 2, 1),
                      axes.transpose(0, 2, 1))
        Jrot = np.einsum("nkij,njl->nilk", _skew(axes), R) * self.revolute[None, None, None]
        return {"pos": pos, "rot": R, "Jq": Jq, "Jrot_q": Jrot,
                "origins": np.stack(origins, axis=1)}

    def evaluate_joint(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """As ``evaluate_all`` (the interface ``optcal.ik.solve_ik`` calls now)."""
        return self.evaluate_all(q, p)
