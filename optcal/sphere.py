"""The sphere centre as a lean CasADi expression, and its batched Jacobian in numpy.

``sphere_position_expr`` applies the MDH transforms to the tool point from the flange back to
the world, a 3-vector at every step (about a third of the operations of the 4x4 chain of
``optcal.kinematics``, with which it agrees to round-off; tested). ``sphere_jacobian`` maps
it over many configurations and returns numpy arrays without DM copies (``optcal.buffered``).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from optcal.buffered import buffered
from optcal.robot import JointType, Robot


def _rx(a, v):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])


def _ry(a, v):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2])


def _rz(a, v):
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def sphere_position_expr(robot: Robot, q, p):
    """The sphere centre p_world_sphere(q, p) as a CasADi expression, computed by applying the
    MDH transforms to the tool point from the flange back to the world (a 3-vector at every
    step: about a third of the operations of the 4x4 chain of ``optcal.kinematics``, with
    which it agrees to round-off; tested)."""
    return _position(tuple(j.type for j in robot.joints), q, p)


@lru_cache(maxsize=16)
def _jacobian_function(joint_types: tuple[JointType, ...]) -> ca.Function:
    n = len(joint_types)
    q, p = ca.SX.sym("q", n), ca.SX.sym("p", 5 * n + 9)
    pos = _position(joint_types, q, p)
    return ca.Function("sphere_pos_jac", [q, p], [ca.densify(pos),
                                                  ca.densify(ca.jacobian(pos, p))],
                       ["q", "p"], ["pos", "J"])


def _position(joint_types, q, p):
    n = len(joint_types)
    v = p[5 * n:5 * n + 3]
    for i in reversed(range(n)):
        alpha, a, theta, d, beta = (p[5 * i + k] for k in range(5))
        if joint_types[i] is JointType.REVOLUTE:
            theta = theta + q[i]
        else:
            d = d + q[i]
        v = _ry(beta, v)
        v = ca.vertcat(v[0], v[1], v[2] + d)
        v = _rz(theta, v)
        v = ca.vertcat(v[0] + a, v[1], v[2])
        v = _rx(alpha, v)
    xyz, rpy = p[5 * n + 3:5 * n + 6], p[5 * n + 6:5 * n + 9]
    v = _rz(rpy[2], _ry(rpy[1], _rx(rpy[0], v)))
    return v + xyz


def sphere_jacobian(robot: Robot, q: np.ndarray, p: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (N, 3) mm and d pos / d p (N, 3, P) at q (N, n), parameters p (P,)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    fun = _jacobian_function(tuple(j.type for j in robot.joints))
    pos, J = buffered(fun, len(q))(q, np.asarray(p, dtype=float))
    return pos, J.reshape(len(q), len(p), 3).transpose(0, 2, 1)
