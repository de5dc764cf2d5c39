"""Socket recordings (the layout of MUKCa's open data) to a measurement file and a plate file.

The layout: ``DIR/<placement>/hole_<id>.csv``, one configuration per row, the joint values
only (comma-separated, no header, ``--angle-unit`` rad by default); every other file
(``hole_<id>_pose.csv``, ``comments.txt``, ...) is ignored, and so is a folder without a
``hole_<id>.csv``. Ids are integers; the holes are taken in numeric order.

The plate written beside the data has its holes on its x axis, ``spacing`` mm apart in that
order (hole k at ``[k * spacing, 0, 0]``). The sockets are spherical: the ball's centre is
the socket's centre whatever the arm's orientation, so only the hole pattern matters. The
probe entries of the plate file (``SOCKET_PROBE``) are placeholders that the plate loader
accepts; their seat height is one constant offset along the plate's z axis, the same for
every hole, which each placement's unknown pose absorbs. The placements are rough ones from
the nominal model: the mean sphere centre of each hole by forward kinematics, the plate's x
axis from the first hole towards the last, its z axis as close to world +z as that allows.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from optcal.exceptions import DataError
from optcal.files.measurements import measurements_frame
from optcal.files.plate import Placement, Plate, plate_to_yaml
from optcal.files.tabular import parse_number
from optcal.model.robot import Robot

HOLE_FILE = re.compile(r"hole_(\d+)\.csv")
DEFAULT_SPACING_MM = 50.0
# Placeholder probe geometry (mm, deg): any the plate loader accepts would do (see above).
SOCKET_PROBE = {"sphere_diameter": 10.0, "hole_diameter": 2.0, "max_tilt": 45.0}
PLATE_COMMENT = (
    "# Written by optcal import-sockets. Spherical sockets: the ball's centre is the socket's\n"
    "# centre whatever the orientation, so only the hole pattern matters. The probe entries\n"
    "# are placeholders (their seat height is one offset along the plate's z, absorbed by\n"
    "# each placement's pose); the placements are rough ones from the nominal model.\n")


class AngleUnit(enum.Enum):
    RAD = "rad"
    DEG = "deg"

    def to_rad(self) -> float:
        """Multiply a revolute joint value in this unit by this to get radians."""
        match self:
            case AngleUnit.RAD:
                return 1.0
            case AngleUnit.DEG:
                return math.pi / 180.0


@dataclass(frozen=True)
class SocketFile:
    """One ``hole_<id>.csv``: its placement, hole id and joint values (internal units)."""

    path: Path
    placement: str
    hole: str
    q: np.ndarray  # (N, n) rad / mm
    lines: np.ndarray  # 1-based file line of each row


@dataclass(frozen=True)
class SocketImport:
    """The recordings as a measurement table (robot file units) and the plate they imply."""

    files: tuple[SocketFile, ...]
    table: pd.DataFrame
    plate: Plate

    @property
    def q(self) -> np.ndarray:
        """Every configuration (internal units), in table order."""
        return np.concatenate([f.q for f in self.files])

    def outside_limits(self, robot: Robot) -> int:
        """How many configurations have a joint value outside the robot's limits (a hint
        of joint values in the wrong unit)."""
        lo, hi = robot.joint_limits()
        q = self.q
        return int(np.sum(np.any((q < lo - 1e-9) | (q > hi + 1e-9), axis=1)))

    def plate_yaml(self) -> str:
        """The plate file's text, with a comment on what its probe entries mean."""
        return PLATE_COMMENT + plate_to_yaml(self.plate)


def read_socket_file(path: Path, robot: Robot, placement: str, hole: str,
                     unit: AngleUnit = AngleUnit.RAD) -> SocketFile:
    """Read one socket file: ``robot.n_joints`` numbers per non-blank line, no header.

    Revolute joint values are in ``unit``, prismatic ones in mm. Raises DataError naming
    the file and line for a wrong number of values, a non-numeric or non-finite value, or a
    file without rows."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(str(path), f"cannot read the socket file ({exc})") from None
    n = robot.n_joints
    rows, lines = [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip():
            continue
        cells = [c.strip() for c in raw.split(",")]
        if len(cells) != n:
            raise DataError(str(path), f"{len(cells)} values, the robot has {n} joints",
                            line=number)
        values = []
        for k, cell in enumerate(cells, start=1):
            try:
                value = parse_number(cell)
            except ValueError:
                raise DataError(str(path), f"value {k} ({cell!r}) is not a number",
                                line=number) from None
            if not math.isfinite(value):
                raise DataError(str(path), f"value {k} ({cell!r}) is not a finite number",
                                line=number)
            values.append(value)
        rows.append(values)
        lines.append(number)
    if not rows:
        raise DataError(str(path), "no configurations in the socket file", line=1)
    scale = np.where(robot.revolute_mask, unit.to_rad(), 1.0)
    return SocketFile(path, placement, hole, np.array(rows) * scale, np.array(lines))


def socket_files(directory: str | Path) -> list[tuple[str, str, Path]]:
    """(placement, hole id, path) of every ``<placement>/hole_<id>.csv`` under
    ``directory``: placements in name order, holes in numeric order. DataError when the
    folder is missing or holds no placement folder with a hole file."""
    root = Path(directory)
    if not root.is_dir():
        raise DataError(str(root), "socket recordings folder not found")
    found = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        holes = []
        for path in folder.iterdir():
            match = HOLE_FILE.fullmatch(path.name)
            if match and path.is_file():
                holes.append((int(match.group(1)), path))
        for number, path in sorted(holes):
            found.append((folder.name, str(number), path))
    if not found:
        hint = ""
        if any(HOLE_FILE.fullmatch(p.name) for p in root.iterdir()):
            hint = "; this folder holds hole files itself: give the folder above it"
        raise DataError(str(root), "no placement folders with hole_<id>.csv files "
                        f"(expected DIR/<placement>/hole_<id>.csv){hint}")
    return found


def _plate_axes(first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Rotation (world from plate): x from ``first`` towards ``last`` (world x when they
    coincide), z as close to world +z as x allows."""
    x = last - first
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    if np.linalg.norm(z) < 1e-9:  # x vertical: any z perpendicular to it
        z = np.array([1.0, 0.0, 0.0]) - x[0] * x
    z = z / np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def rough_placement(robot: Robot, name: str, holes: dict[str, tuple[float, float, float]],
                    seat_height: float, files: list[SocketFile]) -> Placement:
    """A placement from the nominal model: the plate frame through the mean sphere centres
    (forward kinematics of ``robot``) of the holes of ``files`` (one placement's)."""
    from optcal.model.kinematics import sphere_positions
    from optcal.model.transforms import rotation_to_rpy

    centres = np.array([sphere_positions(robot, f.q).mean(axis=0) for f in files])
    R = _plate_axes(centres[0], centres[-1])
    seated = np.array([holes[f.hole] for f in files]) + np.array([0.0, 0.0, seat_height])
    xyz = np.mean(centres - seated @ R.T, axis=0)
    rpy = tuple(0.0 if abs(v) < 1e-12 else float(v) for v in rotation_to_rpy(R))
    return Placement(name, tuple(float(v) for v in xyz), rpy)


def import_sockets(directory: str | Path, robot: Robot, spacing: float = DEFAULT_SPACING_MM,
                   angle_unit: AngleUnit | str = AngleUnit.RAD) -> SocketImport:
    """Read ``DIR/<placement>/hole_<id>.csv`` recordings (see the module docstring).

    Parameters
    ----------
    directory : the folder of placement folders.
    robot : the nominal robot (its joint count, file units and forward kinematics).
    spacing : distance between neighbouring holes on the plate's x axis, mm.
    angle_unit : unit of the revolute joint values in the files (``rad`` or ``deg``).

    Returns
    -------
    SocketImport with the measurement table (``placement, hole, touch`` and one column per
    joint in the robot file's units; ``touch`` counts from 1 within each hole) and the plate.
    """
    unit = AngleUnit(angle_unit) if not isinstance(angle_unit, AngleUnit) else angle_unit
    if not (math.isfinite(spacing) and spacing > 0):
        raise DataError(None, f"the hole spacing must be a positive length, got {spacing}")
    files = tuple(read_socket_file(path, robot, placement, hole, unit)
                  for placement, hole, path in socket_files(directory))
    ids = sorted({f.hole for f in files}, key=int)
    holes = {h: (k * float(spacing), 0.0, 0.0) for k, h in enumerate(ids)}
    R, r = SOCKET_PROBE["sphere_diameter"] / 2.0, SOCKET_PROBE["hole_diameter"] / 2.0
    placements = {}
    for name in dict.fromkeys(f.placement for f in files):
        mine = [f for f in files if f.placement == name]
        placements[name] = rough_placement(robot, name, holes, math.sqrt(R * R - r * r), mine)
    plate = Plate(name=Path(directory).resolve().name or "sockets", holes=holes,
                  sphere_diameter=SOCKET_PROBE["sphere_diameter"],
                  hole_diameter=SOCKET_PROBE["hole_diameter"],
                  max_tilt=math.radians(SOCKET_PROBE["max_tilt"]), placements=placements)
    q = np.concatenate([f.q for f in files])
    placement = np.concatenate([[f.placement] * len(f.q) for f in files])
    hole = np.concatenate([[f.hole] * len(f.q) for f in files])
    touch = np.concatenate([np.arange(1, len(f.q) + 1) for f in files])
    table = measurements_frame(robot, placement, hole, touch, q)
    return SocketImport(files, table, plate)
