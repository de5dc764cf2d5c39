"""The one MDH kinematics of optcal: CasADi (symbolic, differentiated) and numpy (batched).

Row i (1-based) of a robot is ``T(i-1, i) = Rx(alpha) Tx(a) Rz(theta) Tz(d) Ry(beta)``, with
the joint value q_i added to theta (revolute) or to d (prismatic); as a rotation and a
translation ``R_i = Rx(alpha) Rz(theta) Ry(beta)``, ``t_i = Rx(alpha) [a, 0, d]``. The base is
``T_world_base = Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``, the sphere centre
``p(q) = T_world_base T(0,1) ... T(n-1,n) [tool_xyz; 1]``. Every numeric parameter is an input
``p`` (layout ``optcal.model.params.layout_for(n)``), so one model serves every robot of a joint
structure (the nominal, the true and the calibrated robot alike).

- ``row_values`` is the one place where a joint value enters its row;
- ``sphere_position_ca`` applies the rows to the tool point from the flange back to the world
  (a 3-vector at every step); ``flange_chain_ca`` composes rotations and translations from the
  world to the flange (poses, frame origins); both use ``row_transform_ca``;
- ``KinematicModel`` holds the named, mapped CasADi functions of a joint structure;
- ``NumpyKinematics`` is the same chain in plain numpy with the geometric joint Jacobian, for
  thousands of configurations at once (inverse kinematics in bulk);
- ``SphereJacobian`` evaluates the sphere centre and its Jacobian w.r.t. every parameter for
  many configurations, compiled to C when a compiler is available (``optcal.model.compiled``).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from optcal.exceptions import ModelError
from optcal.model.buffered import buffered
from optcal.model.compiled import compiled_for
from optcal.model.joint_terms import effective_joints, split_parameters, term_basis, term_columns
from optcal.model.params import ParameterLayout, layout_for
from optcal.model.robot import JointType, Robot
from optcal.model.transforms import (
    rot_x,
    rot_x_ca,
    rot_y,
    rot_y_ca,
    rot_z,
    rot_z_ca,
    rpy_apply_ca,
    rpy_matrix,
    skew,
)

# --------------------------------------------------------------------- one row


def row_values(joint_type: JointType, row, q):
    """(alpha, a, theta, d, beta) of a row with its joint value q added (numpy or CasADi)."""
    alpha, a, theta, d, beta = (row[k] for k in range(5))
    match joint_type:
        case JointType.REVOLUTE:
            return alpha, a, theta + q, d, beta
        case JointType.PRISMATIC:
            return alpha, a, theta, d + q, beta
    raise ModelError(f"unknown joint type {joint_type!r}")


def row_transform(alpha, a, theta, d, beta) -> tuple[np.ndarray, np.ndarray]:
    """R (..., 3, 3) and t (..., 3) of ``Rx(alpha) Tx(a) Rz(theta) Tz(d) Ry(beta)``."""
    Rx = rot_x(alpha)
    R = Rx @ rot_z(theta) @ rot_y(beta)
    shape = np.broadcast(np.asarray(alpha), np.asarray(a), np.asarray(d)).shape
    v = np.zeros(shape + (3,))
    v[..., 0], v[..., 2] = a, d
    return R, np.einsum("...ij,...j->...i", np.broadcast_to(Rx, shape + (3, 3)), v)


def mdh_transform(alpha, a, theta, d, beta) -> np.ndarray:
    """The 4x4 transform of one MDH row (joint value included in theta or d)."""
    R, t = row_transform(alpha, a, theta, d, beta)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def row_transform_ca(alpha, a, theta, d, beta):
    """The rotation (3 x 3) and translation (3) of one row, CasADi."""
    e = [ca.DM([1, 0, 0]), ca.DM([0, 1, 0]), ca.DM([0, 0, 1])]
    cols = [rot_x_ca(alpha, rot_z_ca(theta, rot_y_ca(beta, v))) for v in e]
    return ca.horzcat(*cols), rot_x_ca(alpha, ca.vertcat(a, 0, d))


# --------------------------------------------------------------------- the chain, CasADi
def sphere_position_ca(joint_types: tuple[JointType, ...], q, p):
    """The sphere centre p_world_sphere(q, p) as a CasADi expression: the rows applied to the
    tool point from the flange back to the world, a 3-vector at every step."""
    layout = layout_for(len(joint_types))
    v = p[layout.tool]
    for i in reversed(range(len(joint_types))):
        alpha, a, theta, d, beta = row_values(joint_types[i], p[layout.row(i + 1)], q[i])
        v = rot_x_ca(alpha, rot_z_ca(theta, rot_y_ca(beta, v)) + ca.vertcat(a, 0, d))
    return rpy_apply_ca(p[layout.base_rpy], v) + p[layout.base_xyz]


def flange_chain_ca(joint_types: tuple[JointType, ...], q, p):
    """(R_world_flange (3 x 3), t_world_flange (3), origins of frames 0..n (3 x (n+1)))."""
    layout = layout_for(len(joint_types))
    e = [ca.DM([1, 0, 0]), ca.DM([0, 1, 0]), ca.DM([0, 0, 1])]
    R = ca.horzcat(*[rpy_apply_ca(p[layout.base_rpy], v) for v in e])
    t = p[layout.base_xyz]
    origins = [t]
    for i, jtype in enumerate(joint_types):
        R_row, t_row = row_transform_ca(*row_values(jtype, p[layout.row(i + 1)], q[i]))
        t = t + R @ t_row
        R = R @ R_row
        origins.append(t)
    return R, t, ca.horzcat(*origins)


# --------------------------------------------------------------------- named functions
class KinematicModel:
    """Named CasADi functions of one joint structure, and batched numpy wrappers.

    Functions (single configuration; ``q`` (n,), ``p`` (P,)):
      ``fk_pos(q, p) -> pos`` sphere centre, world, mm;
      ``fk_pose(q, p) -> T`` 4x4 flange pose T_world_flange (frame n);
      ``frames(q, p) -> origins`` 3x(n+1) origins of frames 0..n in the world;
      ``jac_q(q, p) -> J`` d pos / d q (3 x n); ``jac_p(q, p) -> J`` d pos / d p (3 x P);
      ``sphere_jac_t(q, p) -> pos, JT`` pos and (d pos / d p)^T, dense (compiled by
      ``SphereJacobian``).
    """

    def __init__(self, joint_types: tuple[JointType, ...]):
        self.joint_types = tuple(joint_types)
        n = len(self.joint_types)
        self.n = n
        self.layout: ParameterLayout = layout_for(n, include_base=True)
        self.n_params = len(self.layout)
        q = ca.SX.sym("q", n)
        p = ca.SX.sym("p", self.n_params)
        pos = sphere_position_ca(self.joint_types, q, p)
        R, t, origins = flange_chain_ca(self.joint_types, q, p)
        T = ca.vertcat(ca.horzcat(R, t), ca.DM([[0, 0, 0, 1]]))
        rot = ca.reshape(R, 9, 1)  # flange rotation, column-major
        jac_q, jac_p, jac_rot_q = ca.jacobian(pos, q), ca.jacobian(pos, p), ca.jacobian(rot, q)
        self.fk_pos = _function("fk_pos", [q, p], [pos], ["q", "p"], ["pos"])
        self.fk_pose = _function("fk_pose", [q, p], [T], ["q", "p"], ["T"])
        self.frames = _function("frames", [q, p], [origins], ["q", "p"], ["origins"])
        self.jac_q = _function("jac_q", [q, p], [jac_q], ["q", "p"], ["J"])
        self.jac_p = _function("jac_p", [q, p], [jac_p], ["q", "p"], ["J"])
        # Position, flange rotation and the Jacobians in one pass; fk_joint (no parameter
        # Jacobian) is what inverse kinematics needs.
        self.fk_all = _function("fk_all", [q, p], [pos, rot, jac_q, jac_p, jac_rot_q],
                                ["q", "p"], ["pos", "rot", "Jq", "Jp", "Jrot_q"])
        self.fk_joint = _function("fk_joint", [q, p], [pos, rot, jac_q, jac_rot_q],
                                  ["q", "p"], ["pos", "rot", "Jq", "Jrot_q"])
        self.sphere_jac_t = ca.Function(
            "sphere_jac_t_" + "".join("r" if j is JointType.REVOLUTE else "p"
                                      for j in self.joint_types),
            [q, p], [ca.densify(pos), ca.densify(jac_p.T)], ["q", "p"], ["pos", "JT"])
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

    def check(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q as (N, n) and p as (P,) float arrays; ModelError on a wrong shape."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.asarray(p, dtype=float).ravel()
        if q.ndim != 2 or q.shape[1] != self.n:
            raise ModelError(f"joint values must have {self.n} columns, got shape {q.shape}")
        if p.size != self.n_params:
            raise ModelError(f"the parameter vector must have {self.n_params} entries, got "
                             f"{p.size}")
        return q, p

    # ----------------------------------------------------------------- batched numpy API
    def position(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Sphere centres in the world, (N, 3) mm, for q of shape (N, n) (compiled to C
        when a compiler is available, like ``SphereJacobian``)."""
        q, p = self.check(q, p)
        fast = compiled_for(self.fk_pos, shared=(1,))
        if fast is not None:
            return fast(q, p)[0]
        return buffered(self.fk_pos, len(q))(q, p)[0]

    def pose(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Flange poses T_world_flange, (N, 4, 4)."""
        q, p = self.check(q, p)
        out = np.asarray(self.mapped("fk_pose", len(q))(q.T, p))
        return out.reshape(4, len(q), 4).transpose(1, 0, 2)

    def frame_origins(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Origins of frames 0..n in the world, (N, n+1, 3) mm."""
        q, p = self.check(q, p)
        out = np.asarray(self.mapped("frames", len(q))(q.T, p))
        return out.reshape(3, len(q), self.n + 1).transpose(1, 2, 0)

    def jacobian_q(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d pos / d q, (N, 3, n) (mm/rad, mm/mm)."""
        q, p = self.check(q, p)
        out = np.asarray(self.mapped("jac_q", len(q))(q.T, p))
        return out.reshape(3, len(q), self.n).transpose(1, 0, 2)

    def jacobian_p(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """d pos / d p, (N, 3, P) (mm/rad, mm/mm)."""
        return SphereJacobian.of(self)(q, p)[1]

    def evaluate_all(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Position (N,3), flange rotation (N,3,3), d pos/d q (N,3,n), d pos/d p (N,3,P),
        d rot/d q (N,3,3,n) in one mapped call."""
        q, p = self.check(q, p)
        N = len(q)
        pos, rot, jq, jp, jr = (np.asarray(v) for v in self.mapped("fk_all", N)(q.T, p))
        out = self._joint_outputs(N, pos, rot, jq, jr)
        out["Jp"] = jp.reshape(3, N, self.n_params).transpose(1, 0, 2)
        return out

    def evaluate_joint(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """As ``evaluate_all`` without the parameter Jacobian (cheaper, for IK; compiled to
        C when a compiler is available, like ``position``)."""
        q, p = self.check(q, p)
        N = len(q)
        fast = compiled_for(self._fk_joint_dense(), shared=(1,))
        if fast is not None:  # rows of column-major storage
            pos, rot, jq, jr = fast(q, p)
            n = self.n
            return {"pos": pos, "rot": rot.reshape(N, 3, 3).transpose(0, 2, 1),
                    "Jq": jq.reshape(N, n, 3).transpose(0, 2, 1),
                    "Jrot_q": jr.reshape(N, n, 9).transpose(0, 2, 1).reshape(N, 3, 3, n)
                    .transpose(0, 2, 1, 3)}
        pos, rot, jq, jr = (np.asarray(v) for v in self.mapped("fk_joint", N)(q.T, p))
        return self._joint_outputs(N, pos, rot, jq, jr)

    def _fk_joint_dense(self) -> ca.Function:
        """``fk_joint`` with dense outputs (what ``compiled_for`` takes), built once."""
        fun = self.__dict__.get("_fk_joint_dense_fun")
        if fun is None:
            q, p = ca.SX.sym("q", self.n), ca.SX.sym("p", self.n_params)
            fun = ca.Function("fk_joint_dense", [q, p],
                              [ca.densify(v) for v in self.fk_joint(q, p)], ["q", "p"],
                              ["pos", "rot", "Jq", "Jrot_q"])
            self.__dict__["_fk_joint_dense_fun"] = fun
        return fun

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


# --------------------------------------------------------------------- sphere Jacobian
class SphereJacobian:
    """Sphere centres (N, 3) mm and d pos / d p (N, 3, P) for many configurations at once:
    the model's ``sphere_jac_t`` compiled to C (one library per joint structure, the
    parameters an input, ``optcal.model.compiled``) or, without a compiler, mapped in CasADi's
    virtual machine (``optcal.model.buffered``)."""

    def __init__(self, model: KinematicModel):
        self.model = model
        self.fun = model.sphere_jac_t
        self.fast = compiled_for(self.fun, shared=(1,))

    @property
    def compiled(self) -> bool:
        return self.fast is not None

    _BY_MODEL: dict[int, SphereJacobian] = {}

    @classmethod
    def of(cls, model: KinematicModel) -> SphereJacobian:
        hit = cls._BY_MODEL.get(id(model))
        if hit is None or hit.model is not model:
            hit = cls(model)
            cls._BY_MODEL[id(model)] = hit
        return hit

    def __call__(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, p = self.model.check(q, p)
        N, P = len(q), self.model.n_params
        if self.fast is not None:
            pos, JT = self.fast(q, p)
        else:
            pos, JT = buffered(self.fun, N)(q, p)
        return pos, JT.reshape(N, 3, P)


def sphere_jacobian(robot: Robot, q: np.ndarray, p: np.ndarray | None = None, *,
                    layout: ParameterLayout | None = None, basis: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (N, 3) mm and d pos / d p (N, 3, P) at the read joint values q (N, n),
    parameters p (P,) of ``layout`` (default: the robot's own, geometric).

    A layout with joint terms (``optcal.model.joint_terms``) takes their values from p and adds
    their columns; ``basis`` is ``term_basis(robot, q)`` when already known.
    """
    model = model_for(robot)
    if layout is None or not layout.term_joints:
        return SphereJacobian.of(model)(q, robot.parameters() if p is None else p)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    p = robot.parameters(terms=True) if p is None else p
    geometric, values = split_parameters(layout, p)
    basis = term_basis(robot, q) if basis is None else basis
    q_eff = q.copy()
    q_eff[:, np.asarray(layout.term_joints) - 1] += np.einsum("nkt,kt->nk", basis, values)
    pos, J = SphereJacobian.of(model)(q_eff, geometric)
    return pos, np.concatenate([J, term_columns(layout, J, basis)], axis=2)


def sphere_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Sphere centres in the world, (N, 3) mm, for read joint values q (N, n) (the joints
    standing at ``effective_joints``)."""
    return model_for(robot).position(effective_joints(robot, q), robot.parameters())


def stylus_directions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Unit stylus directions (towards the tip) in the world, (N, 3)."""
    T = model_for(robot).pose(effective_joints(robot, q), robot.parameters())
    return T[:, :3, :3] @ robot.tool_axis_unit()


# --------------------------------------------------------------------- numpy batch form
class NumpyKinematics:
    """The same MDH chain in plain numpy, batched, with the closed-form geometric joint
    Jacobian (tens of times faster than the mapped CasADi functions when only joint
    derivatives are needed); the interface ``optcal.model.ik.solve_ik`` calls."""

    def __init__(self, robot: Robot):
        self.joint_types = tuple(j.type for j in robot.joints)
        self.n = robot.n_joints
        self.layout = layout_for(self.n)
        self.revolute = robot.revolute_mask

    def evaluate_all(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """Sphere centre (N,3), flange rotation (N,3,3), d pos/dq (N,3,n), d R/dq (N,3,3,n)
        and the frame origins 0..n (N,n+1,3) for q (N,n) internal units, p (P,)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.asarray(p, dtype=float).ravel()
        N, n, L = len(q), self.n, self.layout
        roll, pitch, yaw = p[L.base_rpy]
        R = np.broadcast_to(rot_z(yaw) @ rot_y(pitch) @ rot_x(roll), (N, 3, 3)).copy()
        t = np.broadcast_to(p[L.base_xyz], (N, 3)).copy()
        axes, points, origins = np.zeros((N, n, 3)), np.zeros((N, n, 3)), [t.copy()]
        for i in range(n):
            values = row_values(self.joint_types[i], np.broadcast_to(
                p[L.row(i + 1)][:, None], (5, N)), q[:, i])
            alpha, a, theta, d, beta = values
            R_row, t_row = row_transform(alpha, a, theta, d, beta)
            Rx = R @ rot_x(alpha)
            axes[:, i] = Rx[:, :, 2]  # joint i's axis: z of frame i (before Rz, Ry)
            points[:, i] = t + a[:, None] * Rx[:, :, 0]
            t = t + np.einsum("nij,nj->ni", R, t_row)
            R = R @ R_row
            origins.append(t.copy())
        pos = t + R @ p[L.tool]
        Jq = np.where(self.revolute[None, None, :],
                      np.cross(axes, pos[:, None, :] - points).transpose(0, 2, 1),
                      axes.transpose(0, 2, 1))
        Jrot = np.einsum("nkij,njl->nilk", skew(axes), R) * self.revolute[None, None, None]
        return {"pos": pos, "rot": R, "Jq": Jq, "Jrot_q": Jrot,
                "origins": np.stack(origins, axis=1)}

    def evaluate_joint(self, q: np.ndarray, p: np.ndarray) -> dict[str, np.ndarray]:
        """As ``evaluate_all`` (the interface ``optcal.model.ik.solve_ik`` calls)."""
        return self.evaluate_all(q, p)

    def position(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Sphere centres (N, 3) only: the rows applied to the tool point from the flange
        back to the world, as ``sphere_position_ca`` does."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        p = np.asarray(p, dtype=float).ravel()
        L = self.layout
        v = np.broadcast_to(p[L.tool], (len(q), 3)).copy()
        for i in reversed(range(self.n)):
            values = row_values(self.joint_types[i], np.broadcast_to(
                p[L.row(i + 1)][:, None], (5, len(q))), q[:, i])
            R, t = row_transform(*values)
            v = np.einsum("nij,nj->ni", R, v) + t
        return v @ rpy_matrix(p[L.base_rpy]).T + p[L.base_xyz]


OFFSET_UNIT_MM = 1000.0  # the flange-frame step that gives R_world_flange's columns exactly


def row_points(robot: Robot, q: np.ndarray, p: np.ndarray, scale: np.ndarray,
               offset: np.ndarray, *, layout: ParameterLayout | None = None,
               basis: np.ndarray | None = None, jacobian: bool = True
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """What each row's robot side is, (N, 3) mm, and its d / d p (N, 3, P) (None without
    ``jacobian``): ``scale_i p_world_sphere(q_i) + R_world_flange(q_i) offset_i`` with
    ``scale`` (N,) and ``offset`` (N, 3) mm in the flange frame (a point's row: 1 and 0; an
    orientation's: 0 and a lever along a flange axis). The sphere centre is linear in the
    tool point, so the flange's axes are the differences of the centre moved along them."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if jacobian:
        pos, J = sphere_jacobian(robot, q, p, layout=layout, basis=basis)
    else:
        pos, J = _plain_points(robot, q, p, layout, basis), None
    scale = np.asarray(scale, dtype=float)
    offset = np.asarray(offset, dtype=float)
    if np.all(scale == 1.0) and not np.any(offset):
        return pos, J
    tool = (layout or robot.layout()).tool
    moves = []  # (rows, d pos, d J) of each flange axis, from the unscaled centre
    for k in range(3):
        rows = np.flatnonzero(offset[:, k])
        if not rows.size:
            continue
        moved = np.array(p, dtype=float)
        moved[tool.start + k] += OFFSET_UNIT_MM
        sub_basis = None if basis is None else basis[rows]
        w = offset[rows, k] / OFFSET_UNIT_MM
        if jacobian:
            pk, Jk = sphere_jacobian(robot, q[rows], moved, layout=layout, basis=sub_basis)
            Jk -= J[rows]
            Jk *= w[:, None, None]
        else:
            pk, Jk = _plain_points(robot, q[rows], moved, layout, sub_basis), None
        moves.append((rows, (pk - pos[rows]) * w[:, None], Jk))
    pos = pos * scale[:, None]
    if J is not None:
        J *= scale[:, None, None]
    for rows, dp, dJ in moves:
        pos[rows] += dp
        if J is not None:
            J[rows] += dJ
    return pos, J


def _plain_points(robot: Robot, q: np.ndarray, p: np.ndarray, layout, basis) -> np.ndarray:
    if layout is None or not layout.term_joints:
        return model_for(robot).position(q, p)
    geometric, values = split_parameters(layout, p)
    basis = term_basis(robot, q) if basis is None else basis
    q_eff = q.copy()
    q_eff[:, np.asarray(layout.term_joints) - 1] += np.einsum("nkt,kt->nk", basis, values)
    return model_for(robot).position(q_eff, geometric)
