"""An independent route to the forward kinematics: the MDH robot as a ``pinocchio.Model``.

Each MDH row becomes a fixed placement followed by the joint (about or along z), Hayati's
beta included; whatever of the row comes after the joint goes into the next placement:

- revolute row:  placement ``Rx(alpha) Tx(a) Rz(theta)``, joint about z,
  then ``Tz(d) Ry(beta)`` into the next placement;
- prismatic row: placement ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``, joint along z,
  then ``Ry(beta)`` into the next placement.

The base pose is the first placement. Frames: ``flange`` (MDH frame n) and ``sphere`` (the
probe-sphere centre, flange orientation), both operational frames on the last joint. Each
joint carries its link's mass at its centre of mass (``Joint.mass``, ``Joint.com`` in MDH
frame i; no rotational inertia), the last one also the tool's mass at the sphere centre, and
the model's gravity is the robot's (``gravity_torques``).
Lengths are in mm (default) or in metres (``unit="m"``, prismatic joint values then in m).
The helpers take and return optcal's internal units (rad, mm) whatever the model's unit.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from optcal.exceptions import ModelError
from optcal.model.robot import Robot
from optcal.model.transforms import pose_matrix, rot_x, rot_y, rot_z

Unit = Literal["mm", "m"]
FLANGE_FRAME = "flange"
SPHERE_FRAME = "sphere"


def _rotation(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


def _t(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _scale(unit: Unit) -> float:
    if unit == "mm":
        return 1.0
    if unit == "m":
        return 1e-3
    raise ModelError(f"unit must be 'mm' or 'm', got {unit!r}")


def _se3(T: np.ndarray, scale: float):
    import pinocchio as pin

    return pin.SE3(np.ascontiguousarray(T[:3, :3]), T[:3, 3] * scale)


def _point_mass(mass: float, point: np.ndarray, scale: float):
    """A ``pinocchio.Inertia`` of ``mass`` kg at ``point`` (homogeneous, mm)."""
    import pinocchio as pin

    return pin.Inertia(float(mass), np.asarray(point[:3], dtype=float) * scale, np.zeros((3, 3)))


def build_pinocchio_model(robot: Robot, unit: Unit = "mm"):
    """The robot as a ``pinocchio.Model`` (joints named as in the robot file).

    Parameters
    ----------
    robot : Robot
        The MDH robot (internal units: mm, rad).
    unit : {"mm", "m"}
        Length unit of the model; prismatic joint values are in the same unit.

    Returns
    -------
    pinocchio.Model
        A serial chain of ``JointModelRZ`` / ``JointModelPZ`` joints with the operational
        frames ``flange`` (MDH frame n) and ``sphere`` (at ``tool.xyz`` in frame n).
    """
    import pinocchio as pin

    scale = _scale(unit)
    model = pin.Model()
    model.name = robot.name
    pending = pose_matrix(robot.base_xyz, robot.base_rpy)  # placement not yet used
    parent = 0
    for j in robot.joints:
        T = pending @ _rotation(rot_x(j.alpha)) @ _t(j.a, 0, 0) @ _rotation(rot_z(j.theta))
        if j.is_revolute:
            joint_model = pin.JointModelRZ()
            after = _t(0, 0, j.d) @ _rotation(rot_y(j.beta))
        else:
            T = T @ _t(0, 0, j.d)
            joint_model = pin.JointModelPZ()
            after = _rotation(rot_y(j.beta))
        parent = model.addJoint(parent, joint_model, _se3(T, scale), j.name)
        model.appendBodyToJoint(parent, _point_mass(j.mass, after @ [*j.com, 1.0], scale),
                                pin.SE3.Identity())
        pending = after
    flange = _se3(pending, scale)
    tool = pending @ _t(*robot.tool_xyz)
    model.appendBodyToJoint(parent, _point_mass(robot.tool_mass, tool[:, 3], scale),
                            pin.SE3.Identity())
    model.gravity = pin.Motion(np.asarray(robot.gravity, dtype=float) * scale * 1e3,
                               np.zeros(3))
    model.addFrame(pin.Frame(FLANGE_FRAME, parent, 0, flange, pin.FrameType.OP_FRAME))
    model.addFrame(pin.Frame(SPHERE_FRAME, parent, 0, _se3(tool, scale),
                             pin.FrameType.OP_FRAME))
    return model


def to_pinocchio_q(robot: Robot, q: np.ndarray, unit: Unit = "mm") -> np.ndarray:
    """Internal joint values (rad, mm), (N, n), to the model's (rad, model length unit)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    return q * np.where(robot.revolute_mask, 1.0, _scale(unit))


def pinocchio_evaluate(robot: Robot, q: np.ndarray, unit: Unit = "mm"
                       ) -> dict[str, np.ndarray]:
    """Forward kinematics and joint Jacobian by Pinocchio, one configuration at a time.

    Parameters
    ----------
    robot : Robot
    q : (N, n) array
        Internal joint values (rad, mm).
    unit : {"mm", "m"}
        Unit of the Pinocchio model built internally (the results are in mm either way).

    Returns
    -------
    dict
        ``pos`` (N, 3) sphere centres, mm; ``flange`` (N, 4, 4) T_world_flange, mm;
        ``Jq`` (N, 3, n) d pos / d q in mm/rad (revolute) and mm/mm (prismatic).
    """
    import pinocchio as pin

    scale = _scale(unit)
    model = build_pinocchio_model(robot, unit)
    data = model.createData()
    sphere = model.getFrameId(SPHERE_FRAME)
    flange = model.getFrameId(FLANGE_FRAME)
    qp = to_pinocchio_q(robot, q, unit)
    N, n = qp.shape
    pos = np.empty((N, 3))
    poses = np.empty((N, 4, 4))
    jac = np.empty((N, 3, n))
    # d pos (mm) / d q_pin: revolute columns are in model length per rad, prismatic unitless.
    column_scale = np.where(robot.revolute_mask, 1.0 / scale, 1.0)
    for k in range(N):
        pin.forwardKinematics(model, data, qp[k])
        pin.updateFramePlacements(model, data)
        pos[k] = data.oMf[sphere].translation / scale
        T = data.oMf[flange].homogeneous.copy()
        T[:3, 3] /= scale
        poses[k] = T
        J = pin.computeFrameJacobian(model, data, qp[k], sphere,
                                     pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        jac[k] = J[:3] * column_scale
    return {"pos": pos, "flange": poses, "Jq": jac}


def pinocchio_sphere_positions(robot: Robot, q: np.ndarray, unit: Unit = "mm") -> np.ndarray:
    """Sphere centres in the world by Pinocchio, (N, 3) mm, for internal q (N, n)."""
    return pinocchio_evaluate(robot, q, unit)["pos"]


def pinocchio_jacobian_q(robot: Robot, q: np.ndarray, unit: Unit = "mm") -> np.ndarray:
    """d sphere / d q by Pinocchio, (N, 3, n) in mm/rad and mm/mm, for internal q (N, n)."""
    return pinocchio_evaluate(robot, q, unit)["Jq"]


def gravity_torques(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The torques gravity exerts on the joints (N, n) at q (N, n) internal units, by
    Pinocchio (minus its generalized gravity, the holding torques): N m for revolute joints,
    N for prismatic ones."""
    import pinocchio as pin

    model = build_pinocchio_model(robot, "m")
    data = model.createData()
    qp = to_pinocchio_q(robot, q, "m")
    return -np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in qp]) \
        .reshape(len(qp), robot.n_joints)
