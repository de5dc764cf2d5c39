"""ur_robot_driver's calibration file (ur_description's ``kinematics:``) to and from a robot.

ur_description builds the arm as a chain of six joint origins, each
``Trans(x, y, z) Rz(yaw) Ry(pitch) Rx(roll)`` (m, rad) followed by the joint's rotation q about
its z axis; tool0 is the frame after wrist_3's rotation. ``tcp: {x, y, z}`` (m) is the tool
point in tool0. ``kinematics.hash`` (read by ur_description, compared by the driver with the
controller's own calibration checksum) is ``optcal_`` and a digest of the entries: the driver
reports that it differs from the controller's, as it should for a calibration made elsewhere.
The parent frame of the first origin is the robot file's world (its base
transform is folded into ``shoulder``).

An MDH row ``Rx(alpha) Tx(a) Rz(theta + q) Tz(d) Ry(beta)`` equals
``[Rx(alpha) Tx(a) Rz(theta) Tz(d)] Rz(q) [Ry(beta)]`` (Rz(q) commutes with Tz(d)): the bracket
before Rz(q) is the joint's origin, the one after it is carried into the next joint's origin
(the last row's into the tool point, expressed in tool0).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import yaml

from optcal.exceptions import DataError, ModelError
from optcal.model.robot import Robot
from optcal.model.transforms import pose_matrix, rot_x, rot_y, rot_z, rotation_to_rpy

ENTRIES = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
               "wrist_2_joint", "wrist_3_joint")
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")
MM_PER_M = 1000.0


def _h(R: np.ndarray, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def ur_origins(robot: Robot) -> tuple[list[np.ndarray], np.ndarray]:
    """The six joint origins (4x4, mm) and the tool point in tool0 (mm) of a 6R robot.

    Raises ModelError for a robot that is not six revolute joints."""
    if robot.n_joints != 6 or not all(j.is_revolute for j in robot.joints):
        raise ModelError(f"robot {robot.name!r} is not a 6-axis UR chain (joints "
                         f"{robot.joint_kinds()}, need six revolute joints)")
    carried = pose_matrix(robot.base_xyz, robot.base_rpy)
    origins = []
    for j in robot.joints:
        A = _h(rot_x(j.alpha)) @ _h(np.eye(3), (j.a, 0.0, 0.0)) @ _h(rot_z(j.theta)) \
            @ _h(np.eye(3), (0.0, 0.0, j.d))
        origins.append(carried @ A)
        carried = _h(rot_y(j.beta))
    return origins, carried[:3, :3] @ np.asarray(robot.tool_xyz, dtype=float)


def calibration_document(robot: Robot) -> dict:
    """The calibration file's content (m, rad) of a 6R robot's geometry."""
    origins, tcp = ur_origins(robot)
    kinematics = {}
    for name, T in zip(ENTRIES, origins, strict=True):
        xyz = T[:3, 3] / MM_PER_M
        rpy = rotation_to_rpy(T[:3, :3])
        kinematics[name] = dict(zip(KEYS, (float(v) + 0.0 for v in (*xyz, *rpy)), strict=True))
    digest = hashlib.sha256(repr(kinematics).encode()).hexdigest()[:16]
    kinematics["hash"] = f"optcal_{digest}"
    return {"kinematics": kinematics,
            "tcp": dict(zip("xyz", (float(v) / MM_PER_M + 0.0 for v in tcp), strict=True))}


def calibration_to_yaml(doc: dict) -> str:
    """The calibration file's text (floats written exactly)."""
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


def _number(file: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        raise DataError(file, f"{value!r} is not a finite number", key=key)
    return float(value)


def load_calibration(path: str | Path) -> tuple[list[np.ndarray], np.ndarray | None]:
    """The six joint origins (4x4, mm) and the ``tcp:`` point (mm, or None) of a file."""
    return parse_calibration(Path(path).read_text(encoding="utf-8"), str(path))


def parse_calibration(text: str, file: str = "<calibration>"
                      ) -> tuple[list[np.ndarray], np.ndarray | None]:
    """``load_calibration`` of a calibration file's text."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DataError(file, f"not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("kinematics"), dict):
        raise DataError(file, "no 'kinematics:' mapping", key="kinematics")
    kin = doc["kinematics"]
    origins = []
    for name in ENTRIES:
        entry = kin.get(name)
        if not isinstance(entry, dict):
            raise DataError(file, "missing (need x, y, z, roll, pitch, yaw)",
                            key=f"kinematics.{name}")
        v = [_number(file, f"kinematics.{name}.{k}", entry.get(k)) for k in KEYS]
        origins.append(pose_matrix(np.array(v[:3]) * MM_PER_M, v[3:]))
    tcp = None
    if "tcp" in doc:
        t = doc["tcp"]
        if not isinstance(t, dict):
            raise DataError(file, "need {x, y, z} in m", key="tcp")
        tcp = np.array([_number(file, f"tcp.{k}", t.get(k)) for k in "xyz"]) * MM_PER_M
    return origins, tcp


def origin_chain_positions(origins, tcp, q: np.ndarray) -> np.ndarray:
    """Tool points (N, 3) mm of an origin chain (origins then Rz(q_i)) for q (N, 6) rad."""
    out = []
    for qk in np.atleast_2d(q):
        T = np.eye(4)
        for O, qi in zip(origins, qk, strict=True):
            T = T @ O @ _h(rot_z(qi))
        out.append(T[:3, :3] @ tcp + T[:3, 3])
    return np.array(out)


def calibration_urdf(origins, tcp) -> str:
    """A URDF of the origin chain (m): base_link, the six joints, tool0 and a fixed ``tcp``."""
    def fmt(values) -> str:
        return " ".join(repr(float(v)) for v in values)

    links = ["base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
             "wrist_2_link", "wrist_3_link"]
    lines = ['<?xml version="1.0"?>', '<robot name="ur_calibration">']
    lines += [f'  <link name="{name}"/>' for name in links + ["tool0", "tcp"]]
    for i, (name, O) in enumerate(zip(JOINT_NAMES, origins, strict=True)):
        lines += [f'  <joint name="{name}" type="revolute">',
                  f'    <parent link="{links[i]}"/><child link="{links[i + 1]}"/>',
                  f'    <origin xyz="{fmt(O[:3, 3] / MM_PER_M)}" '
                  f'rpy="{fmt(rotation_to_rpy(O[:3, :3]))}"/>',
                  '    <axis xyz="0 0 1"/>',
                  f'    <limit lower="{-2 * math.pi!r}" upper="{2 * math.pi!r}" effort="1" '
                  'velocity="1"/>',
                  '  </joint>']
    lines += ['  <joint name="flange_tool0" type="fixed"><parent link="wrist_3_link"/>'
              '<child link="tool0"/></joint>',
              '  <joint name="tool0_tcp" type="fixed"><parent link="tool0"/>'
              f'<child link="tcp"/><origin xyz="{fmt(np.asarray(tcp) / MM_PER_M)}"/></joint>',
              '</robot>', '']
    return "\n".join(lines)


def robot_from_calibration(path: str | Path, tcp_mm=None, name: str | None = None
                           ) -> tuple[Robot, float]:
    """The MDH robot of a calibration file (the tool point from ``tcp_mm``, else the file's
    ``tcp:``, else tool0) and the largest FK disagreement (mm) with the file's chain."""
    import tempfile

    from optcal.files.urdf import load_urdf_chain, robot_from_chain
    from optcal.model.kinematics import sphere_positions
    from optcal.simulate import random_configurations

    origins, tcp = load_calibration(path)
    if tcp_mm is not None:
        tcp = np.asarray(tcp_mm, dtype=float)
    elif tcp is None:
        tcp = np.zeros(3)
    with tempfile.TemporaryDirectory() as folder:
        probe = Path(folder) / f"{Path(path).stem}.urdf"
        probe.write_text(calibration_urdf(origins, tcp), encoding="utf-8")
        chain = load_urdf_chain(probe, "base_link", "tcp")
        robot = robot_from_chain(chain, name or Path(path).stem)
    q = random_configurations(robot, 200, np.random.default_rng(0))
    error = float(np.max(np.linalg.norm(
        sphere_positions(robot, q) - origin_chain_positions(origins, tcp, q), axis=1)))
    return robot, error
