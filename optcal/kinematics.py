"""Symbolic CasADi forward kinematics of an MDH robot, built once per joint structure.

The model depends only on the joint types; every numeric parameter (alpha, a, theta, d, beta
of each row, tool xyz, base xyz/rpy) is a symbolic input ``p`` (layout of
``optcal.params.layout_for(n)``), so one model serves the nominal, the true and the calibrated
robot. Jacobians come from CasADi's automatic differentiation. Every evaluation takes many
configurations at once (``q`` of shape (N, n), internal units rad/mm) through mapped functions.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from optcal.params import ParameterLayout, layout_for
from optcal.robot import JointType, Robot


def _rot_x(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0, 0), ca.horzcat(0, c, -s, 0),
                      ca.horzcat(0, s, c, 0), ca.horzcat(0, 0, 0, 1))


def _rot_y(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s, 0), ca.horzcat(0, 1, 0, 0),
                      ca.horzcat(-s, 0, c, 0), ca.horzcat(0, 0, 0, 1))


def _rot_z(a):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0, 0), ca.horzcat(s, c, 0, 0),
                      ca.horzcat(0, 0, 1, 0), ca.horzcat(0, 0, 0, 1))


def _trans(x, y, z):
    return ca.vertcat(ca.horzcat(1, 0, 0, x), ca.horzcat(0, 1, 0, y),
                      ca.horzcat(0, 0, 1, z), ca.horzcat(0, 0, 0, 1))


def mdh_transform(alpha, a, theta, d, beta):
    """T(i-1, i) = Rx(alpha) Tx(a) Rz(theta) Tz(d) Ry(beta), symbolic (joint value included)."""
    return _rot_x(alpha) @ _trans(a, 0, 0) @ _rot_z(theta) @ _trans(0, 0, d) @ _rot_y(beta)


def base_transform(xyz, rpy):
    """T_world_base = Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll), symbolic."""
    return _trans(xyz[0], xyz[1], xyz[2]) @ _rot_z(rpy[2]) @ _rot_y(rpy[1]) @ _rot_x(rpy[0])


class KinematicModel:
    """Named CasADi functions of one joint structure, and batched numpy wrappers.

    Functions (single configuration; ``q`` (n,), ``p`` (P,)):
      ``fk_pos(q, p) -> pos`` sphere centre, world, mm;
      ``fk_pose(q, p) -> T`` 4x4 flange pose T_world_flange (frame n);
      ``frames(q, p) -> origins`` 3x(n+1) origins of frames 0..n in the world;
      ``jac_q(q, p) -> J`` d pos / d q (3 x n); ``jac_p(q, p) -> J`` d pos / d p (3 x P).
    """

    def __init__(self, joint_types: tuple[JointType, ...]):
        self.joint_types = tuple(joint_types)
        n = len(self.joint_types)
        self.n = n
        self.layout: ParameterLayout = layout_for(n, include_base=True)
        self.n_params = len(self.layout)
        q = ca.SX.sym("q", n)
        p = ca.SX.sym("p", self.n_params)
        T = base_transform(p[5 * n + 3:5 * n + 6], p[5 * n + 6:5 * n + 9])
        origins = [T[0:3, 3]]
        for i, jtype in enumerate(self.joint_types):
            alpha, a, theta, d, beta = (p[5 * i + k] for k in range(5))
            if jtype is JointType.REVOLUTE:
                theta = theta + q[i]
            else:
                d = d + q[i]
            T = T @ mdh_transform(alpha, a, theta, d, beta)
            origins.append(T[0:3, 3])
        tool = p[5 * n:5 * n + 3]
        pos = T[0:3, 0:3] @ tool + T[0:3, 3]
        rot = ca.reshape(T[0:3, 0:3], 9, 1)  # flange rotation, column-major
        jac_q, jac_rot_q = ca.jacobian(pos, q), ca.jacobian(rot, q)
        self.fk_pos = _function("fk_pos", [q, p], [pos], ["q", "p"], ["pos"])
        self.fk_pose = _function("fk_pose", [q, p], [T], ["q", "p"], ["T"])
        self.frames = _function("frames", [q, p], [ca.horzcat(*origins)], ["q", "p"],
                                ["origins"])
        self.jac_q = _function("jac_q", [q, p], [jac_q], ["q", "p"], ["J"])
        self.jac_p = _function("jac_p", [q, p], [ca.jacobian(pos, p)], ["q", "p"], ["J"])
        # Position, flange rotation and the Jacobians in one pass; fk_joint (no parameter
        # Jacobian) is what inverse kinematics needs.
        self.fk_all = _function(
            "fk_all", [q, p], [pos, rot, jac_q, ca.jacobian(pos, p), jac_rot_q],
            ["q", "p"], ["pos", "rot", "Jq", "Jp", "Jrot_q"])
        self.fk_joint = _function("fk_joint", [q, p], [pos, rot, jac_q, jac_rot_q],
                                  ["q", "p"], ["pos", "rot", "Jq", "Jrot_q"])
        self.q_sym, self.p_sym, self.pos_sym, self.T_sym = q, p, pos, T
        self._maps: dict[tuple[str, int], ca.Function] = {}

    # ----------------------------------------------------------------- mapping
    def mapped(self, name: str, count: int) -> ca.Function:
        """``getattr(self, name)`` mapped over ``count`` configurations (built once)."""
        key = (name, count)
        fun = self._maps.get(key)
        if fun is None:
            if len(self._maps) > 64:
                self._maps.clear()
            fun = getattr(self, name).map(count)
            self._maps[key] = fun
        return fun

    def _check(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.asarray(p, dtype=float).ravel()
        if q.shape[1] != self.n:
            raise ValueError(f"q must have {self.n} columns, got shape {q.shape}")
        if p.size != self.n_params:
            raise ValueError(f"p must have {self.n_params} entries, got {p.size}")
        return q, p

    # ----------------------------------------------------------------- batched numpy API
    def position(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Sphere centres in the world, (N, 3) mm, for q of shape (N, n)."""
        q, p = self._check(q, p)
        out = self.mapped("fk_pos", len(q))(q.T, p)
        return np.asarray(out).T.reshape(len(q), 3)

    def pose(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Flange poses T_world_flange, (N, 4, 4)."""
        q, p = self._check(q, p)
        out = np.asarray(self.mapped("fk_pose", len(q))(q.T, p))
        return out.reshape(4, len(q), 4).transpose(1, 0, 2)

    def frame_origins(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Origins of frames 0..n in the world, (N, n+1, 3) mm."""
        q, p = self._check(q, p)
        out = np.asarray(self.mapped("frames", len(q))(q.T, p))
        return out.reshape(3, len(q), self.n + 1).transpose(1, 2, 0)

    def jacobian_q(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d pos / d q, (N, 3, n) (mm/rad, mm/mm)."""
        q, p = self._check(q, p)
        out = np.asarray(self.mapped("jac_q", len(q))(q.T, p))
        return out.reshape(3, len(q), self.n).transpose(1, 0, 2)

    def jacobian_p(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d pos / d p, (N, 3, P) (mm/rad, mm/mm)."""
        q, p = self._check(q, p)
        out = np.asarray(self.mapped("jac_p", len(q))(q.T, p))
        return out.reshape(3, len(q), self.n_params).transpose(1, 0, 2)

    def evaluate_all(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Position (N,3), flange rotation (N,3,3), d pos/d q (N,3,n), d pos/d p (N,3,P),
        d rot/d q (N,3,3,n) in one mapped call."""
        q, p = self._check(q, p)
        N = len(q)
        pos, rot, jq, jp, jr = (np.asarray(v) for v in self.mapped("fk_all", N)(q.T, p))
        out = self._joint_outputs(N, pos, rot, jq, jr)
        out["Jp"] = jp.reshape(3, N, self.n_params).transpose(1, 0, 2)
        return out

    def evaluate_joint(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """As ``evaluate_all`` without the parameter Jacobian (cheaper, for IK)."""
        q, p = self._check(q, p)
        N = len(q)
        pos, rot, jq, jr = (np.asarray(v) for v in self.mapped("fk_joint", N)(q.T, p))
        return self._joint_outputs(N, pos, rot, jq, jr)

    def _joint_outputs(self, N, pos, rot, jq, jr) -> dict[str, np.ndarray]:
        n = self.n
        rot = rot.reshape(9, N).T.reshape(N, 3, 3).transpose(0, 2, 1)  # column-major
        jr = jr.reshape(9, N, n).transpose(1, 0, 2).reshape(N, 3, 3, n).transpose(0, 2, 1, 3)
        return {"pos": pos.T.reshape(N, 3), "rot": rot,
                "Jq": jq.reshape(3, N, n).transpose(1, 0, 2), "Jrot_q": jr}


def _function(name, inputs, outputs, input_names, output_names) -> ca.Function:
    """A named CasADi Function with common subexpressions eliminated."""
    return ca.Function(name, inputs, ca.cse(outputs), input_names, output_names)


@lru_cache(maxsize=16)
def model_for_types(joint_types: tuple[JointType, ...]) -> KinematicModel:
    """The (cached) kinematic model of a joint structure."""
    return KinematicModel(joint_types)


def model_for(robot: Robot) -> KinematicModel:
    """The kinematic model of a robot's joint structure (built once per structure)."""
    return model_for_types(tuple(j.type for j in robot.joints))


def sphere_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Sphere centres in the world, (N, 3) mm, for internal joint values q (N, n)."""
    return model_for(robot).position(q, robot.parameters())


def stylus_directions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Unit stylus directions (towards the tip) in the world, (N, 3)."""
    T = model_for(robot).pose(q, robot.parameters())
    return T[:, :3, :3] @ robot.tool_axis_unit()
