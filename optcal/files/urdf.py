"""URDF in and out (metres and radians in the URDF, mm and rad inside optcal).

Export (``robot_to_urdf``): a link per MDH frame, ``base_link`` -> fixed joint ``base_fixed``
(the base pose) -> ``link0`` -> one ``revolute`` or ``prismatic`` joint per MDH row, named as
in the robot file, whose origin is the row's transform at q = 0 and whose axis is the row's
z axis seen from frame i (``[-sin(beta), 0, cos(beta)]``), so that link i *is* MDH frame i ->
fixed joint ``probe_fixed`` -> ``probe_tip``, whose origin is the sphere centre and whose z
axis is the stylus direction. Limits are the robot file's (prismatic in metres); a prismatic
joint without limits gets +-``UNLIMITED_M`` (read back as no limit). URDF requires effort and
velocity limits, which optcal does not know: they are written as placeholders.

Import (``load_urdf_chain``, then ``robot_from_chain``): Pinocchio loads the URDF; the
serial chain of joints from the ``base`` link to the ``tip`` link is kept (other branches,
e.g. gripper fingers, are ignored; fixed joints in the chain fold into the placements). From
the joint axes (any directions) at q = 0, expressed in the base link's frame, the MDH rows
are built (Craig's common normals; Hayati's beta, with d = 0, where consecutive axes are
within ``PARALLEL_TOL_DEG`` of parallel); frame 0 is the URDF's parent link of joint 1 when
that link's z axis is axis 1 and its origin lies on it, else z along axis 1 and its origin
at the foot of the base link's origin on that axis; where a choice of sign is free, the
joint frame of the URDF decides, so that an exported robot comes back with its own
parameters. ``tool.xyz`` is the tip link's origin and ``tool.axis`` its z axis, in frame n.
``UrdfChain.positions`` gives the tip by Pinocchio, to verify the result.

Inertials (``with_chain_inertials``): each chain joint's ``mass`` and ``com`` (MDH frame i) are
the total mass and centre of mass of every body that moves with it and with no later chain
joint (fixed-attached links, and branches such as gripper fingers at their neutral values);
the robot's ``gravity`` is the URDF's in the base link's frame. ``UrdfChain.gravity_torques``
gives the torques by Pinocchio on the URDF, to verify them. The export writes each link's mass
at its centre of mass (no rotational inertia: optcal needs only gravity).
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from optcal import __version__
from optcal.exceptions import DataError, ModelError
from optcal.model.kinematics import mdh_transform, sphere_positions
from optcal.model.pinocchio_model import gravity_torques
from optcal.model.robot import Joint, JointType, Robot, robot_from_dict, robot_to_dict
from optcal.model.transforms import pose_matrix, rotation_between, rotation_to_rpy
from optcal.simulate import random_configurations

MM_PER_M = 1000.0
UNLIMITED_M = 1000.0  # prismatic limit written for "no limit"; |limit| >= this reads as none
PARALLEL_TOL_DEG = 2.0  # consecutive axes closer to parallel than this get Hayati's beta
EFFORT_PLACEHOLDER = 1000.0
VELOCITY_PLACEHOLDER = 1.0
BASE_LINK, TIP_LINK = "base_link", "probe_tip"
BASE_JOINT, TIP_JOINT = "base_fixed", "probe_fixed"


# --------------------------------------------------------------------- geometry helpers
def _fmt(values) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)  # + 0.0: no "-0.0"


# --------------------------------------------------------------------- export
def robot_to_urdf(robot: Robot) -> str:
    """The robot as URDF text (metres, radians), links ``base_link`` ... ``probe_tip``."""
    links = [BASE_LINK] + [f"link{i}" for i in range(robot.n_joints + 1)] + [TIP_LINK]
    reserved = set(links) | {BASE_JOINT, TIP_JOINT}
    for name in robot.joint_names:
        if name in reserved:
            raise ModelError(f"joint name '{name}' is used by the URDF export for a link or a "
                             "fixed joint; rename the joint")
    root = ET.Element("robot", name=robot.name)
    root.append(ET.Comment(
        f" written by optcal {__version__}: link i is MDH frame i, metres and radians; "
        f"effort ({EFFORT_PLACEHOLDER:g}) and velocity ({VELOCITY_PLACEHOLDER:g}) limits are "
        "placeholders "))

    def link(name: str, mass: float = 0.0, com=(0.0, 0.0, 0.0)) -> None:
        el = ET.SubElement(root, "link", name=name)
        if mass > 0:
            inertial = ET.SubElement(el, "inertial")
            ET.SubElement(inertial, "origin", xyz=_fmt(np.asarray(com) / MM_PER_M),
                          rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=repr(float(mass)))
            ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0",
                          izz="0")

    def joint(name: str, kind: str, parent: str, child: str, T: np.ndarray):
        el = ET.SubElement(root, "joint", name=name, type=kind)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        ET.SubElement(el, "origin", xyz=_fmt(T[:3, 3] / MM_PER_M),
                      rpy=_fmt(rotation_to_rpy(T[:3, :3])))
        return el

    link(BASE_LINK)
    joint(BASE_JOINT, "fixed", BASE_LINK, "link0", pose_matrix(robot.base_xyz, robot.base_rpy))
    link("link0")
    for i, j in enumerate(robot.joints, start=1):
        el = joint(j.name, j.type.value, f"link{i - 1}", f"link{i}",
                   mdh_transform(j.alpha, j.a, j.theta, j.d, j.beta))
        ET.SubElement(el, "axis", xyz=_fmt([-math.sin(j.beta), 0.0, math.cos(j.beta)]))
        if j.limits is not None:
            scale = 1.0 if j.is_revolute else 1.0 / MM_PER_M
            lo, hi = j.limits[0] * scale, j.limits[1] * scale
        else:
            lo, hi = -UNLIMITED_M, UNLIMITED_M
        ET.SubElement(el, "limit", lower=repr(float(lo)), upper=repr(float(hi)),
                      effort=repr(EFFORT_PLACEHOLDER), velocity=repr(VELOCITY_PLACEHOLDER))
        link(f"link{i}", j.mass, j.com)
    T_tip = np.eye(4)
    T_tip[:3, :3] = rotation_between(np.array([0.0, 0.0, 1.0]), robot.tool_axis_unit())
    T_tip[:3, 3] = robot.tool_xyz
    joint(TIP_JOINT, "fixed", f"link{robot.n_joints}", TIP_LINK, T_tip)
    link(TIP_LINK, robot.tool_mass)
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# --------------------------------------------------------------------- loading
@contextlib.contextmanager
def _captured_stderr():
    """Capture what C++ libraries (urdfdom) print on file descriptor 2; yields a list that
    receives the text afterwards."""
    captured: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as sink:
        saved = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            captured.append(sink.read().decode("utf-8", errors="replace"))


def _load_model(path: Path):
    import pinocchio as pin

    if not path.is_file():
        raise DataError(str(path), "URDF file not found")
    try:
        ET.parse(path)
    except ET.ParseError as exc:
        raise DataError(str(path), f"not valid XML ({exc})", line=exc.position[0]) from None
    with _captured_stderr() as messages:
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError):
            model = None
    if model is None:
        detail = [ln.strip() for ln in "".join(messages).splitlines()
                  if ln.strip() and not ln.strip().startswith("at line")]
        reason = detail[0].removeprefix("Error:").strip() if detail else "not a valid URDF"
        raise DataError(str(path), f"not a valid URDF model ({reason})")
    return model


def _body_frame(model, name: str, path: Path, option: str) -> int:
    import pinocchio as pin

    for k, frame in enumerate(model.frames):
        if frame.name == name and frame.type == pin.FrameType.BODY:
            return k
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    raise DataError(str(path), f"{option} {name!r}: no such link (links: {', '.join(links)})")


@dataclass(frozen=True)
class UrdfChain:
    """The serial chain of a URDF between two links, as loaded by Pinocchio.

    ``joint_ids`` index ``model.joints`` from base to tip; joint values for ``positions`` are
    optcal's internal units (rad; mm for prismatic joints, m in the URDF).
    """

    file: str
    model: object  # pinocchio.Model
    base_frame: int
    tip_frame: int
    joint_ids: tuple[int, ...]
    names: tuple[str, ...]
    types: tuple[JointType, ...]
    continuous: tuple[bool, ...]

    def _q(self, q_internal: np.ndarray) -> np.ndarray:
        import pinocchio as pin

        q = pin.neutral(self.model)
        for value, jid, kind in zip(q_internal, self.joint_ids, self.types, strict=True):
            jm = self.model.joints[jid]
            if jm.nq == 2:  # unbounded revolute: (cos, sin)
                q[jm.idx_q:jm.idx_q + 2] = (math.cos(value), math.sin(value))
            else:
                q[jm.idx_q] = value if kind is JointType.REVOLUTE else value / MM_PER_M
        return q

    def tip_poses(self, q: np.ndarray) -> np.ndarray:
        """Tip link poses in the base link's frame, (N, 4, 4) in mm, for internal q (N, n)."""
        import pinocchio as pin

        data = self.model.createData()
        out = []
        for qk in np.atleast_2d(q):
            pin.framesForwardKinematics(self.model, data, self._q(qk))
            T = data.oMf[self.base_frame].actInv(data.oMf[self.tip_frame]).homogeneous
            T[:3, 3] *= MM_PER_M
            out.append(T)
        return np.array(out)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """Tip link origins in the base link's frame, (N, 3) mm, for internal q (N, n)."""
        return self.tip_poses(q)[:, :3, 3]

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """The torques gravity exerts on the chain's joints (N, n) N m (N for prismatic),
        every other joint at its neutral value, for internal q (N, n)."""
        import pinocchio as pin

        data = self.model.createData()
        cols = [self.model.joints[j].idx_v for j in self.joint_ids]
        return np.array([-pin.computeGeneralizedGravity(self.model, data, self._q(qk))[cols]
                         for qk in np.atleast_2d(q)])


def load_urdf_chain(path: str | Path, base: str, tip: str) -> UrdfChain:
    """Load a URDF with Pinocchio and pick the joints from link ``base`` to link ``tip``.

    Raises DataError for a missing or invalid file, unknown links, a tip that does not hang
    from the base, or a joint in the chain that is not a one-axis revolute or prismatic one.
    """
    import pinocchio as pin

    path = Path(path)
    model = _load_model(path)
    base_frame = _body_frame(model, base, path, "--base")
    tip_frame = _body_frame(model, tip, path, "--tip")
    jb, jt = model.frames[base_frame].parentJoint, model.frames[tip_frame].parentJoint
    supports_tip = list(model.supports[jt])
    if jb not in supports_tip:
        raise DataError(str(path), f"link {tip!r} does not hang from link {base!r}")
    chain = supports_tip[supports_tip.index(jb) + 1:]
    if not chain:
        raise DataError(str(path), f"no moving joint between links {base!r} and {tip!r}")
    # the joint frame (JOINT) must lie downstream of the base link: a base link that moves
    # with its parent joint keeps that joint out of the chain, as it should
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    types, continuous = [], []
    for jid in chain:
        jm = model.joints[jid]
        name = model.names[jid]
        if jm.nv != 1:
            raise DataError(str(path), f"joint {name!r} ({jm.shortname()}) is neither revolute "
                            "nor prismatic")
        col = data.J[:, jm.idx_v]
        linear, angular = col[:3], col[3:]
        if abs(np.linalg.norm(angular) - 1.0) < 1e-9:
            origin = data.oMi[jid].translation
            if np.linalg.norm(linear - np.cross(origin, angular)) > 1e-9:
                raise DataError(str(path), f"joint {name!r} is not a pure rotation")
            types.append(JointType.REVOLUTE)
        elif np.linalg.norm(angular) < 1e-12 and abs(np.linalg.norm(linear) - 1.0) < 1e-9:
            types.append(JointType.PRISMATIC)
        else:
            raise DataError(str(path), f"joint {name!r} ({jm.shortname()}) is neither revolute "
                            "nor prismatic")
        continuous.append(jm.nq == 2)
    return UrdfChain(str(path), model, base_frame, tip_frame, tuple(chain),
                     tuple(model.names[j] for j in chain), tuple(types), tuple(continuous))


# --------------------------------------------------------------------- MDH from axes
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(v: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    """The unit part of v perpendicular to the unit ``axis``, None if v is along it."""
    w = v - (v @ axis) * axis
    n = np.linalg.norm(w)
    return None if n < 1e-9 else w / n


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """The angle turning unit a into unit b about ``axis`` (both perpendicular to it)."""
    return math.atan2(float(np.cross(a, b) @ axis), float(a @ b))


def _x_hint(hint: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A unit x axis perpendicular to ``axis``, as close to ``hint`` as possible."""
    for candidate in (hint, np.array([1.0, 0, 0]), np.array([0, 1.0, 0])):
        w = _perp(candidate, axis)
        if w is not None:
            return w
    raise AssertionError("unreachable: x and y cannot both be along one axis")


def mdh_from_axes(u: np.ndarray, c: np.ndarray, hints: np.ndarray, tip: np.ndarray,
                  frame0: np.ndarray | None = None,
                  parallel_tol_deg: float = PARALLEL_TOL_DEG):
    """MDH rows from joint axis lines (any directions), all in the base frame at q = 0.

    Parameters
    ----------
    u : (n, 3) unit axis directions; c : (n, 3) a point of each axis, mm;
    hints : (n, 3) x axes that decide free signs (the URDF's joint frames);
    tip : (4, 4) pose of the tip in the base frame, mm.
    frame0 : (4, 4), optional
        A preferred MDH frame 0 (the URDF's parent link of joint 1), used when its z axis is
        axis 1 and its origin lies on that axis.

    Returns
    -------
    rows : list of (alpha, a, theta, d, beta, beta_declared), rad and mm
    T_base : (4, 4) pose of MDH frame 0 in the base frame
    tool_xyz, tool_axis : the tip origin and z axis in MDH frame n
    """
    n = len(u)
    u = np.array([_unit(v) for v in u])
    cos_tol = math.cos(math.radians(parallel_tol_deg))
    # frame 0: z along axis 1, origin at the foot of the base origin, x near the base x
    o_prev = c[0] + ((-c[0]) @ u[0]) * u[0]
    x_prev = _x_hint(np.array([1.0, 0, 0]), u[0])
    if frame0 is not None:
        origin0 = frame0[:3, 3]
        off_axis = (origin0 - c[0]) - ((origin0 - c[0]) @ u[0]) * u[0]
        if frame0[:3, 2] @ u[0] > 1 - 1e-12 and np.linalg.norm(off_axis) < 1e-9:
            o_prev, x_prev = origin0, _x_hint(frame0[:3, 0], u[0])
    z_prev = u[0]
    T_base = np.eye(4)
    T_base[:3, :3] = np.column_stack([x_prev, np.cross(z_prev, x_prev), z_prev])
    T_base[:3, 3] = o_prev
    landing, a_next = o_prev, 0.0  # where row 1's Rx Tx puts us, and its a
    rows = []
    for i in range(n):
        alpha = math.atan2(float(np.cross(z_prev, u[i]) @ x_prev), float(z_prev @ u[i]))
        a = a_next
        if i + 1 < n and abs(float(u[i] @ u[i + 1])) >= cos_tol:
            # Hayati: origin where the previous normal lands (d = 0), x' towards axis i+1 in
            # the plane perpendicular to it, y perpendicular to axis i and x', beta about y
            origin = landing
            foot = c[i + 1] + ((origin - c[i + 1]) @ u[i + 1]) * u[i + 1]
            v = foot - origin
            if np.linalg.norm(v) > 1e-9:
                x_new = _unit(v)
                if x_new @ hints[i] < 0:
                    x_new = -x_new
            else:
                x_new = _x_hint(hints[i], u[i + 1])
            a_next = float((foot - origin) @ x_new)
            y = _unit(np.cross(u[i], x_new))
            x_i = np.cross(y, u[i])
            beta = math.atan2(-float(x_new @ u[i]), float(x_new @ x_i))
            declared = True
        elif i + 1 < n:
            x_i = _unit(np.cross(u[i], u[i + 1]))
            if x_i @ hints[i] < 0:
                x_i = -x_i
            w = c[i] - c[i + 1]
            b = float(u[i] @ u[i + 1])
            d1, e = float(u[i] @ w), float(u[i + 1] @ w)
            s = (b * e - d1) / (1.0 - b * b)
            t = (e - b * d1) / (1.0 - b * b)
            origin, foot = c[i] + s * u[i], c[i + 1] + t * u[i + 1]
            a_next = float((foot - origin) @ x_i)
            x_new, beta, declared = x_i, 0.0, False
        else:  # the last frame: at the joint's origin, x as the URDF joint frame's
            origin = c[i]
            x_i = _x_hint(hints[i], u[i])
            x_new, beta, declared, foot = x_i, 0.0, False, None
        d = float((origin - landing) @ u[i])
        theta = _signed_angle(x_prev, x_i, u[i])
        rows.append((alpha, a, theta, d, beta, declared))
        z_new = np.cross(x_new, np.cross(u[i], x_i)) if declared else u[i]
        x_prev, z_prev, landing = x_new, _unit(z_new), foot
        o_last = origin
    R_n = np.column_stack([x_prev, np.cross(z_prev, x_prev), z_prev])
    tool_xyz = R_n.T @ (tip[:3, 3] - o_last)
    tool_axis = R_n.T @ tip[:3, 2]
    return rows, T_base, tool_xyz, tool_axis


# --------------------------------------------------------------------- import
def _tidy_angle(x: float) -> float:
    """Snap an angle within 1e-12 deg of a 6-decimal value in degrees to it (readability)."""
    deg = math.degrees(x)
    r = round(deg, 6)
    return (math.radians(r) if abs(deg - r) < 1e-12 else float(x)) + 0.0


def _tidy_length(x: float) -> float:
    """Snap a length within 1e-12 mm of a 9-decimal value to it (metres times 1000)."""
    r = round(x, 9)
    return (r if abs(x - r) < 1e-12 else float(x)) + 0.0


def robot_from_chain(chain: UrdfChain, name: str | None = None) -> Robot:
    """The MDH robot of a URDF chain (angles written in degrees), see the module docstring."""
    import pinocchio as pin

    model = chain.model
    data = model.createData()
    q0 = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q0)
    pin.computeJointJacobians(model, data, q0)
    T_b = data.oMf[chain.base_frame]
    R_b = T_b.rotation
    u, c, hints = [], [], []
    for jid, kind in zip(chain.joint_ids, chain.types, strict=True):
        col = data.J[:, model.joints[jid].idx_v]
        direction = col[3:] if kind is JointType.REVOLUTE else col[:3]
        u.append(R_b.T @ direction)
        T_j = T_b.actInv(data.oMi[jid])
        c.append(T_j.translation * MM_PER_M)
        hints.append(T_j.rotation[:, 0])
    tip = T_b.actInv(data.oMf[chain.tip_frame]).homogeneous
    tip[:3, 3] *= MM_PER_M
    first = model.getFrameId(model.names[chain.joint_ids[0]], pin.FrameType.JOINT)
    frame0 = T_b.actInv(data.oMf[model.frames[first].parentFrame]).homogeneous
    frame0[:3, 3] *= MM_PER_M
    rows, T_base, tool_xyz, tool_axis = mdh_from_axes(np.array(u), np.array(c),
                                                      np.array(hints), tip, frame0)
    joints = []
    for (alpha, a, theta, d, beta, declared), jid, kind, cont in zip(
            rows, chain.joint_ids, chain.types, chain.continuous, strict=True):
        jm = model.joints[jid]
        if cont:
            limits = (-math.pi, math.pi)
        else:
            lo, hi = (float(model.lowerPositionLimit[jm.idx_q]),
                      float(model.upperPositionLimit[jm.idx_q]))
            if kind is JointType.PRISMATIC:
                unlimited = not (math.isfinite(lo) and math.isfinite(hi)) or \
                    (lo <= -UNLIMITED_M and hi >= UNLIMITED_M)
                limits = None if unlimited else (lo * MM_PER_M, hi * MM_PER_M)
            else:
                limits = (lo, hi) if lo < hi else (-math.pi, math.pi)
        joints.append(Joint(name=model.names[jid], type=kind, alpha=_tidy_angle(alpha),
                            a=_tidy_length(a), theta=_tidy_angle(theta), d=_tidy_length(d),
                            beta=_tidy_angle(beta), beta_declared=declared, limits=limits))
    axis = tool_axis / np.linalg.norm(tool_axis)
    robot = Robot(name=name or model.name or Path(chain.file).stem, joints=tuple(joints),
                  tool_xyz=tuple(_tidy_length(v) for v in tool_xyz),
                  tool_axis=tuple(float(v) if abs(v) > 1e-15 else 0.0 for v in axis),
                  base_xyz=tuple(_tidy_length(v) for v in T_base[:3, 3]),
                  base_rpy=tuple(_tidy_angle(v) for v in rotation_to_rpy(T_base[:3, :3])),
                  angle_unit="deg")
    robot = with_chain_inertials(robot, chain)
    # the robot as its YAML file (degrees) reads back, so that what is checked is what is saved
    return robot_from_dict(robot_to_dict(robot), file=chain.file)


def import_check(robot: Robot, chain: UrdfChain, rng: np.random.Generator,
                 count: int = 200) -> float:
    """Largest distance (mm) between the robot's sphere centre (its geometry: a URDF carries
    no joint terms) and the URDF's tip link origin (by Pinocchio) over ``count`` random
    configurations within the joint limits."""
    q = random_configurations(robot, count, rng)
    geometric = robot.without_terms()
    return float(np.max(np.linalg.norm(sphere_positions(geometric, q) - chain.positions(q),
                                       axis=1)))


def same_joints_chain(path: str | Path, chain: UrdfChain) -> UrdfChain:
    """The joints of ``chain`` (by name, from the same base link) in another URDF of the same
    arm, e.g. one with the inertials the first lacks; DataError when one is missing."""
    path = Path(path)
    model = _load_model(path)
    base_frame = _body_frame(model, model.frames[chain.base_frame].name, path, "--base")
    ids = []
    for name in chain.names:
        if not model.existJointName(name):
            raise DataError(str(path), f"no joint {name!r} (the chain's joints are "
                            f"{', '.join(chain.names)})")
        ids.append(model.getJointId(name))
    continuous = tuple(model.joints[j].nq == 2 for j in ids)
    return UrdfChain(str(path), model, base_frame, base_frame, tuple(ids), chain.names,
                     chain.types, continuous)


def with_chain_inertials(robot: Robot, chain: UrdfChain) -> Robot:
    """The robot with the masses and centres of mass of a URDF chain from the same base to
    the same tip (the robot's own, or another URDF of the same arm that has inertials) and
    its gravity; see the module docstring."""
    import pinocchio as pin

    model = chain.model
    if len(chain.joint_ids) != robot.n_joints:
        raise ModelError(f"{chain.file}: {len(chain.joint_ids)} joints between the links, the "
                         f"robot has {robot.n_joints}")
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    pin.updateFramePlacements(model, data)
    T_b = data.oMf[chain.base_frame]
    mass, moment = np.zeros(robot.n_joints), np.zeros((robot.n_joints, 3))
    for j in range(1, model.njoints):
        owners = [k for k, cj in enumerate(chain.joint_ids) if cj in model.supports[j]]
        inertia = model.inertias[j]
        if owners and inertia.mass > 0:
            centre = T_b.actInv(data.oMi[j]).act(inertia.lever) * MM_PER_M
            mass[owners[-1]] += inertia.mass
            moment[owners[-1]] += inertia.mass * centre
    T = pose_matrix(robot.base_xyz, robot.base_rpy)
    joints = []
    for k, jt in enumerate(robot.joints):
        T = T @ mdh_transform(jt.alpha, jt.a, jt.theta, jt.d, jt.beta)
        com = np.zeros(3) if mass[k] == 0 else \
            (np.linalg.inv(T) @ np.append(moment[k] / mass[k], 1.0))[:3]
        joints.append(replace(jt, mass=float(mass[k]),
                              com=tuple(_tidy_length(float(v)) for v in com)))
    gravity = T_b.rotation.T @ np.asarray(model.gravity.linear)
    return replace(robot, joints=tuple(joints),
                   gravity=tuple(float(v) + 0.0 for v in np.round(gravity, 12)))


def gravity_check(robot: Robot, chain: UrdfChain, rng: np.random.Generator,
                  count: int = 100) -> tuple[float, float]:
    """(largest difference, largest magnitude) N m of the gravity torques of the robot and of
    the URDF chain (by Pinocchio) over ``count`` random configurations."""
    q = random_configurations(robot, count, rng)
    ours, theirs = gravity_torques(robot, q), chain.gravity_torques(q)
    return float(np.abs(ours - theirs).max()), float(np.abs(theirs).max())
