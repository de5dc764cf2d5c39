"""The robot: an MDH serial chain with a probe, read from and written to the robot YAML.

Conventions, stated once here:

- lengths in mm; angles in radians inside optcal; the file's angle unit is degrees unless
  ``units: {angle: rad}``;
- row i (1-based) of ``joints`` is the transform from frame i-1 to frame i::

      T(i-1, i) = Rx(alpha_i) Tx(a_i) Rz(theta_i [+ q_i]) Tz(d_i [+ q_i]) Ry(beta_i)

- the sphere centre is ``p(q) = T_world_base T(0,1) ... T(n-1,n) [tool_xyz; 1]``;
- ``base.rpy = [r, p, y]`` means ``R = Rz(y) Ry(p) Rx(r)``;
- joint values inside optcal: rad (revolute) and mm (prismatic). ``Robot.to_internal`` and
  ``Robot.to_file_units`` convert from and to the file's units.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from optcal.exceptions import DataError, ModelError
from optcal.files.io_utils import (
    atomic_write_text,
    check_keys,
    dump_yaml,
    exact_angle,
    load_yaml_mapping,
    mapping_value,
    number_value,
    vector_value,
)
from optcal.model.params import TERM_PARAMS, layout_for
from optcal.model.priors import PriorSpec, prior_from_file

ANGLE_UNITS = ("deg", "rad")
ROW_KEYS = ("alpha", "a", "theta", "d", "beta")
ANGLE_KEYS = ("alpha", "theta", "beta")
# every key a robot file may hold, per mapping (any other is an error naming the closest)
FILE_KEYS = ("name", "units", "joints", "tool", "base", "gravity", "prior", "calibration",
             "simulation")  # calibration, simulation: free-form records, not read
JOINT_KEYS = ("name", "type", *ROW_KEYS, "limits", "compliance", "harmonic", "harmonic2",
              "mass", "com")
TOOL_KEYS = ("xyz", "axis", "mass")
BASE_KEYS = ("xyz", "rpy")
UNITS_KEYS = ("length", "angle")
PRIOR_KEYS = ("class", "sigma")


class JointType(enum.Enum):
    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"


@dataclass(frozen=True)
class Joint:
    """One MDH row. Angles in rad, lengths in mm, limits in internal joint units."""

    name: str
    type: JointType
    alpha: float
    a: float
    theta: float
    d: float
    beta: float = 0.0
    beta_declared: bool = False
    limits: tuple[float, float] | None = None
    # joint terms beyond the geometry (revolute joints; optcal.model.joint_terms): the joint reads
    # q but stands at q + compliance * gravity torque + hsin sin q + hcos cos q
    # + h2sin sin 2q + h2cos cos 2q
    compliance: float = 0.0  # rad/Nm
    harmonic: tuple[float, float] = (0.0, 0.0)  # (hsin, hcos), rad
    harmonic2: tuple[float, float] = (0.0, 0.0)  # (h2sin, h2cos), rad: the second harmonic
    # the link it moves (frame i): mass (kg) and centre of mass (frame i, mm), for gravity
    mass: float = 0.0
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def is_revolute(self) -> bool:
        return self.type is JointType.REVOLUTE


@dataclass(frozen=True)
class Robot:
    """A serial robot with a ball probe. Immutable; ``replace`` makes changed copies."""

    name: str
    joints: tuple[Joint, ...]
    tool_xyz: tuple[float, float, float]
    tool_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    base_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad
    angle_unit: str = "deg"  # the unit of the file, used when writing it back
    calibration: dict[str, Any] | None = field(default=None, compare=False)
    prior: PriorSpec | None = None  # the file's prior: section (optcal.model.priors)
    tool_mass: float = 0.0  # kg at the probe point (the payload, for gravity torques)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # m/s^2, in the world frame

    # ----------------------------------------------------------------- basic facts
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def revolute_mask(self) -> np.ndarray:
        return np.array([j.is_revolute for j in self.joints], dtype=bool)

    def joint_kinds(self) -> str:
        """The joint types in order, one letter each: ``PRRRR`` (P prismatic, R revolute)."""
        return "".join("R" if j.is_revolute else "P" for j in self.joints)

    @property
    def has_prismatic(self) -> bool:
        return not bool(np.all(self.revolute_mask))

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits in internal units (rad, mm); +-inf where none."""
        lo = np.array([(-np.inf if j.limits is None else j.limits[0]) for j in self.joints])
        hi = np.array([(np.inf if j.limits is None else j.limits[1]) for j in self.joints])
        return lo, hi

    def tool_axis_unit(self) -> np.ndarray:
        axis = np.asarray(self.tool_axis, dtype=float)
        return axis / np.linalg.norm(axis)

    # ----------------------------------------------------------------- joint units
    def joint_scale(self, angle_unit: str | None = None) -> np.ndarray:
        """Multiply joint values whose revolute ones are in ``angle_unit`` (``deg`` or
        ``rad``; default the robot file's) by this to get internal units."""
        unit = self.angle_unit if angle_unit is None else angle_unit
        if unit not in ANGLE_UNITS:
            raise ModelError(f"the angle unit must be 'deg' or 'rad', got {unit!r}")
        deg = math.pi / 180.0 if unit == "deg" else 1.0
        return np.where(self.revolute_mask, deg, 1.0)

    def to_internal(self, q_file: np.ndarray, angle_unit: str | None = None) -> np.ndarray:
        """Joint values in the file's units (deg or rad, mm; revolute ones in
        ``angle_unit`` when given) to internal (rad, mm)."""
        return np.asarray(q_file, dtype=float) * self.joint_scale(angle_unit)

    def to_file_units(self, q: np.ndarray, angle_unit: str | None = None) -> np.ndarray:
        """Internal joint values (rad, mm) to the file's units (or to ``angle_unit``)."""
        return np.asarray(q, dtype=float) / self.joint_scale(angle_unit)

    @property
    def term_joints(self) -> tuple[int, ...]:
        """The 1-based rows that can carry joint terms: the revolute ones."""
        return tuple(i for i, j in enumerate(self.joints, start=1) if j.is_revolute)

    @property
    def has_terms(self) -> bool:
        """Some joint has a compliance or a harmonic term (``optcal.model.joint_terms``)."""
        return any(j.compliance != 0.0 or j.harmonic != (0.0, 0.0)
                   or j.harmonic2 != (0.0, 0.0) for j in self.joints)

    @property
    def has_inertials(self) -> bool:
        """Some link or the tool has a mass, so gravity torques are known."""
        return self.tool_mass > 0 or any(j.mass > 0 for j in self.joints)

    def without_terms(self) -> Robot:
        """The same robot with its joint terms set to zero (its geometry alone)."""
        return replace(self, joints=tuple(replace(j, compliance=0.0, harmonic=(0.0, 0.0),
                                                  harmonic2=(0.0, 0.0))
                                          for j in self.joints))

    # ----------------------------------------------------------------- parameters
    def layout(self, terms: bool = False):
        """The parameter layout of this robot (``optcal.model.params``), with joint terms or not."""
        return layout_for(self.n_joints, True, self.term_joints if terms else ())

    def parameters(self, include_base: bool = True, terms: bool = False) -> np.ndarray:
        """The parameter vector (see ``optcal.model.params.layout_for``), internal units; with
        ``terms`` the joint terms of ``term_joints`` appended (needs the base)."""
        values = []
        for j in self.joints:
            values += [j.alpha, j.a, j.theta, j.d, j.beta]
        values += list(self.tool_xyz)
        if include_base:
            values += list(self.base_xyz) + list(self.base_rpy)
        if terms:
            if not include_base:
                raise ModelError("a parameter vector with joint terms includes the base")
            rows = [self.joints[i - 1] for i in self.term_joints]
            values += [j.compliance for j in rows] + [j.harmonic[0] for j in rows] \
                + [j.harmonic[1] for j in rows] + [j.harmonic2[0] for j in rows] \
                + [j.harmonic2[1] for j in rows]
        return np.array(values, dtype=float)

    def with_parameters(self, values: np.ndarray) -> Robot:
        """A copy with the parameter vector ``values``: 5n + 3 entries (joints and tool),
        5n + 9 (and the base) or that and the joint terms (``parameters(terms=True)``)."""
        values = np.asarray(values, dtype=float).ravel()
        n = self.n_joints
        layout = self.layout(terms=True)
        sizes = (layout.joint_and_tool.stop, layout.geometric.stop, len(layout))
        if values.size not in sizes:
            raise ModelError(f"parameter vector of size {values.size}, expected one of "
                             f"{', '.join(map(str, sorted(set(sizes))))} for {n} joints")
        joints = []
        for i, j in enumerate(self.joints, start=1):
            al, a, th, d, be = (float(v) for v in values[layout.row(i)])
            joints.append(replace(j, alpha=al, a=a, theta=th, d=d, beta=be))
        if values.size == len(layout):
            for k, i in enumerate(self.term_joints):
                c, hs, hc, h2s, h2c = (float(values[layout.term(key)][k])
                                       for key in TERM_PARAMS)
                joints[i - 1] = replace(joints[i - 1], compliance=c, harmonic=(hs, hc),
                                        harmonic2=(h2s, h2c))
        out = replace(self, joints=tuple(joints),
                      tool_xyz=tuple(float(v) for v in values[layout.tool]))
        if values.size >= layout.geometric.stop:
            out = replace(out, base_xyz=tuple(float(v) for v in values[layout.base_xyz]),
                          base_rpy=tuple(float(v) for v in values[layout.base_rpy]))
        return out


def check_same_joints(robot: Robot, reference: Robot, file: str | None = None,
                      reference_file: str | None = None, what: str = "the nominal robot",
                      names: bool = False) -> None:
    """The one check that two robots have the same joint structure (count and types, in
    order; with ``names`` also the joint names, as a data file's columns need). Otherwise
    DataError naming ``file`` (the robot's file) and the first difference, or ModelError
    for robots that come from no file (``file`` None)."""
    other = f"{what} ({reference_file})" if reference_file else what
    reason = None
    if robot.n_joints != reference.n_joints or robot.joint_kinds() != reference.joint_kinds():
        reason = (f"its joints ({robot.n_joints}: {robot.joint_kinds()}, P prismatic, R "
                  f"revolute) differ from those of {other} ({reference.n_joints}: "
                  f"{reference.joint_kinds()})")
    elif names and robot.joint_names != reference.joint_names:
        reason = (f"its joint names ({', '.join(robot.joint_names)}) differ from those of "
                  f"{other} ({', '.join(reference.joint_names)})")
    if reason is None:
        return
    if file is None:
        raise ModelError(f"robot '{robot.name}': {reason}")
    raise DataError(file, reason, key="joints")


# --------------------------------------------------------------------- reading
def _fail(file: str, key: str, reason: str) -> DataError:
    return DataError(file, reason, key=key)


def joint_from_dict(file: str, i: int, row: Any, to_rad: float) -> Joint:
    """MDH row i (1-based) of the robot file, angles times ``to_rad``; DataError naming the
    key otherwise."""
    where = f"joints[{i}]"
    if not isinstance(row, dict):
        raise _fail(file, where, "each joint must be a mapping")
    check_keys(file, where, row, JOINT_KEYS)
    name = row.get("name", f"j{i}")
    if not isinstance(name, (str, int)) or str(name).strip() == "":
        raise _fail(file, f"{where}.name", f"bad joint name {name!r}")
    kind = row.get("type")
    if kind is None:
        raise _fail(file, f"{where}.type", "missing required key")
    try:
        jtype = JointType(str(kind).strip().lower())
    except ValueError:
        raise _fail(file, f"{where}.type",
                    f"unknown joint type {kind!r} (revolute | prismatic)") from None
    values = {}
    for key in ROW_KEYS:
        if key not in row:
            if key == "beta":
                values[key] = 0.0
                continue
            raise _fail(file, f"{where}.{key}", "missing required key")
        v = number_value(file, f"{where}.{key}", row[key])
        values[key] = v * to_rad if key in ANGLE_KEYS else v
    scale = to_rad if jtype is JointType.REVOLUTE else 1.0
    if "limits" in row and row["limits"] is not None:
        lo, hi = vector_value(file, f"{where}.limits", row["limits"], size=2)
        if not lo < hi:
            raise _fail(file, f"{where}.limits", f"lower limit {lo} is not below {hi}")
        limits = (lo * scale, hi * scale)
    elif jtype is JointType.REVOLUTE:
        limits = (-math.pi, math.pi)
    else:
        limits = None
    extra = _joint_extras(file, where, row, to_rad, jtype)
    return Joint(name=str(name), type=jtype, beta_declared="beta" in row, limits=limits,
                 **values, **extra)


def _joint_extras(file: str, where: str, row: dict, to_rad: float, jtype: JointType
                  ) -> dict:
    """The optional joint terms and inertial data of a joint row: compliance (the file's
    angle unit per N m), harmonic and harmonic2 [sin, cos] (angle unit; first and second
    harmonics), revolute joints only; mass (kg)
    and com [x, y, z] (mm, frame i) of the link the joint moves."""
    out: dict[str, Any] = {}
    for key in ("compliance", "harmonic", "harmonic2"):
        if row.get(key) is not None and jtype is not JointType.REVOLUTE:
            raise _fail(file, f"{where}.{key}", "joint terms are for revolute joints only")
    if row.get("compliance") is not None:
        out["compliance"] = number_value(file, f"{where}.compliance", row["compliance"]) \
            * to_rad
    for key in ("harmonic", "harmonic2"):
        if row.get(key) is not None:
            out[key] = tuple(v * to_rad for v in vector_value(
                file, f"{where}.{key}", row[key], size=2))
    if row.get("mass") is not None:
        mass = number_value(file, f"{where}.mass", row["mass"])
        if mass < 0:
            raise _fail(file, f"{where}.mass", f"must be >= 0, got {mass}")
        out["mass"] = mass
    if row.get("com") is not None:
        out["com"] = vector_value(file, f"{where}.com", row["com"])
    return out


def robot_from_dict(doc: dict, file: str = "<robot>") -> Robot:
    """Build a Robot from the parsed robot YAML; DataError naming the key otherwise."""
    check_keys(file, "", doc, FILE_KEYS)
    units = doc.get("units") or {}
    if not isinstance(units, dict):
        raise _fail(file, "units", "must be a mapping such as {length: mm, angle: deg}")
    check_keys(file, "units", units, UNITS_KEYS)
    length_unit = units.get("length", "mm")
    if length_unit != "mm":
        raise _fail(file, "units.length", f"only 'mm' is accepted, got {length_unit!r}")
    angle_unit = units.get("angle", "deg")
    if angle_unit not in ("deg", "rad"):
        raise _fail(file, "units.angle", f"must be 'deg' or 'rad', got {angle_unit!r}")
    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0

    rows = doc.get("joints")
    if rows is None:
        raise _fail(file, "joints", "missing required key")
    if not isinstance(rows, list) or not rows:
        raise _fail(file, "joints", "must be a non-empty list of joints")
    joints = [joint_from_dict(file, i, row, to_rad) for i, row in enumerate(rows, start=1)]
    for i, j in enumerate(joints, start=1):
        if j.name in {k.name for k in joints[:i - 1]}:
            raise _fail(file, f"joints[{i}].name", f"duplicated joint name '{j.name}'")

    tool = mapping_value(file, "tool", doc.get("tool"), TOOL_KEYS,
                         what="a mapping with xyz and axis")
    if "xyz" not in tool:
        raise _fail(file, "tool.xyz", "missing required key")
    tool_xyz = vector_value(file, "tool.xyz", tool["xyz"])
    tool_axis = vector_value(file, "tool.axis", tool.get("axis", [0, 0, 1]))
    tool_mass = number_value(file, "tool.mass", tool.get("mass", 0.0))
    if tool_mass < 0:
        raise _fail(file, "tool.mass", f"must be >= 0, got {tool_mass}")
    if np.linalg.norm(tool_axis) < 1e-12:
        raise _fail(file, "tool.axis", "must not be the zero vector")
    gravity = vector_value(file, "gravity", doc.get("gravity", [0.0, 0.0, -9.81]))

    base = doc.get("base") or {}
    if not isinstance(base, dict):
        raise _fail(file, "base", "must be a mapping with xyz and rpy")
    check_keys(file, "base", base, BASE_KEYS)
    base_xyz = vector_value(file, "base.xyz", base.get("xyz", [0, 0, 0]))
    base_rpy = tuple(v * to_rad for v in vector_value(file, "base.rpy", base.get("rpy", [0, 0, 0])))
    name = str(doc.get("name", Path(file).stem))
    calibration = doc.get("calibration")
    if isinstance(doc.get("prior"), dict):
        check_keys(file, "prior", doc["prior"], PRIOR_KEYS)
    prior = prior_from_file(doc.get("prior"), file, to_rad)
    return Robot(name=name, joints=tuple(joints), tool_xyz=tool_xyz, tool_axis=tool_axis,
                 base_xyz=base_xyz, base_rpy=base_rpy, angle_unit=angle_unit,
                 calibration=calibration if isinstance(calibration, dict) else None,
                 prior=prior, tool_mass=tool_mass, gravity=gravity)


def load_robot(path: str | Path) -> Robot:
    """Read a robot YAML file. Raises DataError naming the file and the key on bad input."""
    return robot_from_dict(load_yaml_mapping(path, "robot"), file=str(path))


# --------------------------------------------------------------------- writing
def robot_to_dict(robot: Robot, calibration: dict | None = None) -> dict:
    """The robot YAML document, in the robot's own angle unit, every number exact."""
    unit = robot.angle_unit

    def ang(v: float) -> float:
        return exact_angle(v, unit)

    rows = []
    for j in robot.joints:
        row: dict[str, Any] = {"name": j.name, "type": j.type.value,
                               "alpha": ang(j.alpha), "a": float(j.a),
                               "theta": ang(j.theta), "d": float(j.d)}
        if j.beta_declared or j.beta != 0.0:
            row["beta"] = ang(j.beta)
        if j.limits is not None:
            if j.is_revolute:
                row["limits"] = [ang(j.limits[0]), ang(j.limits[1])]
            else:
                row["limits"] = [float(j.limits[0]), float(j.limits[1])]
        if j.compliance != 0.0:
            row["compliance"] = ang(j.compliance)
        if j.harmonic != (0.0, 0.0):
            row["harmonic"] = [ang(v) for v in j.harmonic]
        if j.harmonic2 != (0.0, 0.0):
            row["harmonic2"] = [ang(v) for v in j.harmonic2]
        if j.mass != 0.0:
            row["mass"] = float(j.mass)
            row["com"] = [float(v) for v in j.com]
        rows.append(row)
    doc: dict[str, Any] = {
        "name": robot.name,
        "units": {"length": "mm", "angle": robot.angle_unit},
        "joints": rows,
        "tool": {"xyz": [float(v) for v in robot.tool_xyz],
                 "axis": [float(v) for v in robot.tool_axis]}
        | ({"mass": float(robot.tool_mass)} if robot.tool_mass else {}),
        "base": {"xyz": [float(v) for v in robot.base_xyz],
                 "rpy": [ang(v) for v in robot.base_rpy]},
    }
    if tuple(robot.gravity) != (0.0, 0.0, -9.81):
        doc["gravity"] = [float(v) for v in robot.gravity]
    if robot.prior is not None:
        doc["prior"] = robot.prior.to_file(robot.angle_unit)
    cal = calibration if calibration is not None else robot.calibration
    if cal is not None:
        doc["calibration"] = cal
    return doc


def robot_to_yaml(robot: Robot, calibration: dict | None = None) -> str:
    """YAML text of the robot; floats are written with repr so they round-trip exactly."""
    return dump_yaml(robot_to_dict(robot, calibration))


def save_robot(robot: Robot, path: str | Path, calibration: dict | None = None) -> None:
    """Write the robot YAML atomically (nothing partial on failure)."""
    atomic_write_text(path, robot_to_yaml(robot, calibration))
