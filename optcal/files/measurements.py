"""Measurement files: one row per touch or point.

``placement`` (optional, blank repeats the row above), ``hole`` (blank repeats the row above),
``plane`` (optional: a flat face's id on a touch whose hole is empty, a plane touch; blank
plane cells never repeat), ``touch`` (optional), one column per joint (robot joint names, or
q1..qn), in the robot file's joint units unless ``angle_unit`` says otherwise; optionally
``x,y,z``, a point measured by an external instrument (mm, in the instrument's frame; each
placement of point rows is one set-up of the instrument), which may carry the orientation of
the instrument's target frame (``rx,ry,rz`` deg, ``Rx Ry Rz``, or a unit quaternion
``qw,qx,qy,qz``) and 1-sigma columns ``sx,sy,sz`` (mm) and ``srx,sry,srz`` (deg). A row with
x, y, z filled is a point and needs no hole; a row without them is a touch; a placement holds
one kind only. The file
may be written with ``,`` ``;`` or tab between the cells and with decimal commas
(``optcal.files.tabular``). The joint columns are checked against the robot before anything
else (``check_columns``). Bad input raises DataError naming the file, the 1-based line
(header = line 1) and the column.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from optcal.exceptions import DataError
from optcal.files.plate import Plate, hole_id
from optcal.files.tabular import (
    Table,
    decimal_shown,
    parse_column,
    parse_number,
    read_table,
    read_text,
)
from optcal.model.robot import Robot

if TYPE_CHECKING:
    import pandas as pd

DEFAULT_PLACEMENT = "A"
POINT_COLUMNS = ("x", "y", "z")
EULER_COLUMNS = ("rx", "ry", "rz")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
SIGMA_COLUMNS = ("sx", "sy", "sz", "srx", "sry", "srz")
ORIENTATION_COLUMNS = EULER_COLUMNS + QUATERNION_COLUMNS
QUATERNION_TOLERANCE = 1e-6  # |q| within this of 1 is normalised; beyond, an error

__all__ = ["DEFAULT_PLACEMENT", "EULER_COLUMNS", "POINT_COLUMNS", "QUATERNION_COLUMNS",
           "SIGMA_COLUMNS", "Measurements", "angle_unit_hint",
           "check_columns", "joints_in_other_unit", "load_measurements", "make_measurements",
           "measurements_csv", "measurements_frame", "parse_measurements", "parse_number",
           "write_table"]


@dataclass(frozen=True)
class TextCells:
    """A file's cells as text, row by row: ``Measurements.table`` when it is read (pandas is
    imported only when someone asks for the table)."""

    header: tuple[str, ...]
    rows: list[list[str]]

    @property
    def columns(self) -> tuple[str, ...]:
        return self.header

    def frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(self.rows, columns=list(self.header), dtype=str)

    def subset(self, rows: np.ndarray) -> TextCells:
        picked = np.arange(len(self.rows))[np.asarray(rows)]
        return TextCells(self.header, [self.rows[i] for i in picked.tolist()])


@dataclass(frozen=True)
class Measurements:
    """Touches and points read from a measurement file (build one with
    ``make_measurements``).

    ``q`` is in internal units (rad, mm), shape (N, n). ``placement`` and ``hole`` are text
    ids per row (blanks filled; ``hole`` is "" on point rows). ``lines`` are the 1-based file
    lines of the rows. ``table`` keeps every column of the file as text, for writing it back
    unchanged as CSV (the numbers of a decimal-comma file with a decimal point): a pandas
    DataFrame, built from ``cells`` (a DataFrame or ``TextCells``) when first asked for.
    ``point`` (N, 3) is the measured point in the instrument's frame, mm, NaN on touch rows.
    ``angle_unit``: the unit the file's revolute joint values were read in (``deg`` or
    ``rad``), None for the robot file's; joint values written back go in the same unit.
    ``rotation`` (N, 3, 3): the target frame's orientation in the instrument's frame, NaN
    where a row has none; ``sigma`` (N, 6): the rows' 1-sigma of x, y, z (mm) and of the
    orientation (deg, about x, y, z), NaN where not given.
    ``plane`` (N,) the face id of a plane touch, "" on every other row.
    """

    file: str
    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    q: np.ndarray
    lines: np.ndarray
    cells: Any  # pandas.DataFrame or TextCells
    joint_columns: tuple[str, ...]
    has_placement: bool
    point: np.ndarray = field(default=None)  # type: ignore[assignment]  # NaN when None
    angle_unit: str | None = None
    rotation: np.ndarray = field(default=None)  # type: ignore[assignment]  # NaN when None
    sigma: np.ndarray = field(default=None)  # type: ignore[assignment]  # NaN when None
    plane: np.ndarray = field(default=None)  # type: ignore[assignment]  # "" when None

    def __post_init__(self):
        if self.point is None:
            object.__setattr__(self, "point", np.full((len(self.q), 3), np.nan))
        if self.rotation is None:
            object.__setattr__(self, "rotation", np.full((len(self.q), 3, 3), np.nan))
        if self.sigma is None:
            object.__setattr__(self, "sigma", np.full((len(self.q), 6), np.nan))
        if self.plane is None:
            object.__setattr__(self, "plane", np.array([""] * len(self.q), dtype=object))

    def __len__(self) -> int:
        return len(self.q)

    @property
    def table(self) -> pd.DataFrame:
        """Every column of the file as text (a DataFrame, built once)."""
        if not isinstance(self.cells, TextCells):
            return self.cells
        frame = self.__dict__.get("_frame")
        if frame is None:
            frame = self.cells.frame()
            object.__setattr__(self, "_frame", frame)
        return frame

    @property
    def is_point(self) -> np.ndarray:
        """(N,) bool: the row is a point measurement (x, y, z given)."""
        return np.all(np.isfinite(self.point), axis=1)

    @property
    def has_orientation(self) -> np.ndarray:
        """(N,) bool: the row carries the target frame's orientation (a 6D point)."""
        return np.all(np.isfinite(self.rotation), axis=(1, 2))

    @property
    def is_plane(self) -> np.ndarray:
        """(N,) bool: the row is a plane touch (a face id, no hole)."""
        return np.asarray(self.plane, dtype=object) != ""

    @property
    def is_hole(self) -> np.ndarray:
        """(N,) bool: the row is a touch of a hole (neither a point nor a plane touch)."""
        return ~self.is_point & ~self.is_plane

    @property
    def has_point_columns(self) -> bool:
        """The file has the columns x, y and z (whether or not any row fills them)."""
        return all(c in self.cells.columns for c in POINT_COLUMNS)

    def groups(self) -> list[tuple[str, str, np.ndarray]]:
        """(placement, hole, row indices) for each touched hole, in order of appearance
        (touches of holes only)."""
        cached = self.__dict__.get("_groups")  # immutable: computed once
        if cached is None:
            seen: dict[tuple[str, str], list[int]] = {}
            for k in np.flatnonzero(self.is_hole):
                seen.setdefault((self.placement[k], self.hole[k]), []).append(int(k))
            cached = [(pl, h, np.array(idx)) for (pl, h), idx in seen.items()]
            object.__setattr__(self, "_groups", cached)
        return [(pl, h, idx.copy()) for pl, h, idx in cached]

    def placements(self) -> list[str]:
        """Every placement (plate placements and instrument set-ups), in order."""
        return list(dict.fromkeys(self.placement.tolist()))

    def subset(self, rows: np.ndarray) -> Measurements:
        """The rows ``rows`` (indices or a mask), every field carried."""
        rows = np.asarray(rows)
        return replace(self, placement=self.placement[rows], hole=self.hole[rows],
                       touch=self.touch[rows], q=self.q[rows], lines=self.lines[rows],
                       cells=self.cells.subset(rows) if isinstance(self.cells, TextCells)
                       else self.cells.iloc[rows].reset_index(drop=True),
                       point=self.point[rows], rotation=self.rotation[rows],
                       sigma=self.sigma[rows], plane=self.plane[rows])

    def plane_groups(self) -> list[tuple[str, str, np.ndarray]]:
        """(placement, plane id, row indices) for each touched plane, in order of
        appearance."""
        seen: dict[tuple[str, str], list[int]] = {}
        for k in np.flatnonzero(self.is_plane):
            seen.setdefault((self.placement[k], self.plane[k]), []).append(int(k))
        return [(pl, f, np.array(idx)) for (pl, f), idx in seen.items()]


def make_measurements(q: np.ndarray, placement: str | Sequence[str] = DEFAULT_PLACEMENT,
                      hole: Sequence[str] | None = None, *, point: np.ndarray | None = None,
                      touch: Sequence[float] | None = None, lines: Sequence[int] | None = None,
                      table: pd.DataFrame | TextCells | None = None,
                      robot: Robot | None = None,
                      joint_columns: Sequence[str] | None = None, file: str = "<data>",
                      has_placement: bool | None = None, angle_unit: str | None = None,
                      rotation: np.ndarray | None = None, sigma: np.ndarray | None = None,
                      plane: Sequence[str] | None = None) -> Measurements:
    """Measurements from arrays: the one place that builds ``Measurements``.

    Parameters
    ----------
    q : (N, n) joint values, internal units (rad, mm).
    placement : one id for every row, or one per row.
    hole : hole id per row ("" on point rows); default "" everywhere.
    point : (N, 3) measured points in the instrument frame, mm, NaN rows for touches;
        default: every row a touch.
    touch : running number per row (NaN where none); default NaN.
    lines : 1-based file line per row; default 2, 3, ... (the rows of a written file).
    table : the file's columns as text; default built from the arrays (placement, hole,
        touch, the joints in ``robot``'s file units when ``robot`` is given, x, y, z when
        any row is a point), as ``write_table`` would write them.
    joint_columns : default ``robot.joint_names`` (or q1..qn without a robot).
    has_placement : whether the placement was given (default: True unless it is one id).
    angle_unit : the unit of the file's revolute joint values (default the robot file's).
    rotation : (N, 3, 3) target frame orientations in the instrument frame, NaN where none.
    sigma : (N, 6) 1-sigma of x, y, z (mm) and orientation (deg), NaN where not given.
    plane : face id per row of a plane touch ("" elsewhere); default "" everywhere.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    count = len(q)
    if isinstance(placement, str):
        has_placement = False if has_placement is None else has_placement
        placement = [placement] * count
    placement_arr = np.array([str(p) for p in placement], dtype=object)
    hole_arr = np.array([""] * count if hole is None else [str(h) for h in hole], dtype=object)
    plane_arr = np.array([""] * count if plane is None else [str(f) for f in plane],
                         dtype=object)
    point_arr = (np.full((count, 3), np.nan) if point is None
                 else np.asarray(point, dtype=float).reshape(-1, 3))
    touch_arr = np.full(count, np.nan) if touch is None else np.asarray(touch, dtype=float)
    lines_arr = (np.arange(2, count + 2) if lines is None else np.asarray(lines, dtype=int))
    for name, arr in (("placement", placement_arr), ("hole", hole_arr), ("point", point_arr),
                      ("touch", touch_arr), ("lines", lines_arr), ("plane", plane_arr)):
        if len(arr) != count:
            raise DataError(file, f"{name} has {len(arr)} rows, the joint values {count}")
    if robot is not None and q.shape[1] != robot.n_joints:
        raise DataError(file, f"{q.shape[1]} joint values per row, the robot has "
                        f"{robot.n_joints} joints")
    finite = np.isfinite(point_arr)
    partial = np.flatnonzero(finite.any(axis=1) & ~finite.all(axis=1))
    if partial.size:
        raise DataError(file, "a point needs three finite coordinates (x, y, z)",
                        line=int(lines_arr[partial[0]]))
    hole_arr[finite.all(axis=1)] = ""  # points have no hole
    plane_arr[finite.all(axis=1)] = ""  # nor a plane
    if joint_columns is None:
        joint_columns = (robot.joint_names if robot is not None
                         else tuple(f"q{i}" for i in range(1, q.shape[1] + 1)))
    if table is None:
        table = _table_of(q, placement_arr, hole_arr, touch_arr, point_arr, robot, angle_unit,
                          plane_arr)
    return Measurements(file=file, placement=placement_arr, hole=hole_arr, touch=touch_arr,
                        q=q, lines=lines_arr, cells=table, joint_columns=tuple(joint_columns),
                        has_placement=True if has_placement is None else has_placement,
                        point=point_arr, angle_unit=angle_unit, rotation=rotation,
                        sigma=sigma, plane=plane_arr)


def _table_of(q, placement, hole, touch, point, robot, angle_unit, plane=None) -> TextCells:
    def text(values):
        return ["" if not math.isfinite(v) else
                (str(int(v)) if float(v).is_integer() and abs(v) < 2 ** 53 else repr(float(v)))
                for v in values]

    data: dict[str, list[str]] = {"placement": list(placement), "hole": list(hole)}
    if plane is not None and any(plane):
        data["plane"] = list(plane)
    data["touch"] = text(touch)
    if robot is not None:
        q_file = robot.to_file_units(q, angle_unit)
        for j, name in enumerate(robot.joint_names):
            data[name] = [repr(float(v)) for v in q_file[:, j]]
    if np.isfinite(point).any():
        for k, axis in enumerate(POINT_COLUMNS):
            data[axis] = text(point[:, k])
    return TextCells(tuple(data), [list(row) for row in zip(*data.values(), strict=True)])


def _numbered(name: str) -> tuple[str, int] | None:
    """(prefix, number) of a name such as ``j6``, ``A6`` or ``q6``; None otherwise."""
    match = re.fullmatch(r"(\D*?)(\d+)", name)
    return None if match is None else (match.group(1), int(match.group(2)))


def _joint_like(column: str, robot: Robot) -> bool:
    """A column that names a joint of a robot like this one: ``q<k>``, the robot's own
    numbered names continued (``j6`` beside ``j1..j5``), or ``<...>_joint`` beside joints
    named so."""
    numbered = _numbered(column)
    if numbered is not None and numbered[0] == "q":
        return True
    prefixes = {p[0] for p in map(_numbered, robot.joint_names) if p is not None}
    if numbered is not None and numbered[0] in prefixes:
        return True
    return column.endswith("_joint") and all(n.endswith("_joint") for n in robot.joint_names)


def _span(names) -> str:
    names = list(names)
    return f"{names[0]}..{names[-1]}" if len(names) > 3 else ", ".join(names)


def check_columns(header: Sequence[str], robot: Robot, file: str) -> tuple[str, ...]:
    """The joint columns of a measurement file's header for ``robot`` (its joint names, or
    q1..qn): the one check of a data file against the robot, made before any value is
    read. DataError naming the columns when one is missing or when the header holds joint
    columns the robot lacks (the file of another robot)."""
    header = list(header)
    names = robot.joint_names
    alt = tuple(f"q{i}" for i in range(1, robot.n_joints + 1))
    used = next((cols for cols in (names, alt) if all(n in header for n in cols)), None)
    if used is None:
        _missing_joint(header, robot, file)
    extra = [c for c in header if c and c not in used and _joint_like(c, robot)]
    if extra:
        listed = ", ".join(f"'{c}'" for c in extra)
        what = f"joint columns {listed} that" if len(extra) > 1 else "a joint column that"
        raise DataError(file, f"{what} the robot '{robot.name}' ({robot.n_joints} joints: "
                        f"{_span(used)}) lacks: is this the file of another robot?", line=1,
                        column=extra[0])
    return used


def _missing_joint(header: list[str], robot: Robot, file: str) -> None:
    names = robot.joint_names
    alt = tuple(f"q{i}" for i in range(1, robot.n_joints + 1))
    missing = [n for n in names if n not in header]
    for cell in header:  # 'hole;touch;j1' in a ','-separated header: say so
        for separator in (",", ";", "\t"):
            if missing[0] in [part.strip() for part in cell.split(separator)]:
                raise DataError(file, f"the header cell {cell!r} holds the joint column "
                                f"'{missing[0]}' after {separator!r}, a different separator "
                                "from the rest of the header: use one separator", line=1,
                                column=missing[0])
    present = [c for c in header if c in names or c in alt or _joint_like(c, robot)]
    seen = f"; the file has {_span(present)}" if present else ""
    raise DataError(file, f"missing joint column '{missing[0]}' (the robot '{robot.name}' has "
                    f"{robot.n_joints} joints: {', '.join(names)} or {', '.join(alt)}{seen})",
                    line=1, column=missing[0])


def _number_cell(cell: str, decimal: str, file: str, line: int, column: str, what: str
                 ) -> float:
    """A finite number from a cell; DataError naming the line and column otherwise."""
    text = cell.strip()
    if text == "":
        raise DataError(file, f"empty {what}", line=line, column=column)
    try:
        value = parse_number(text, decimal)
    except ValueError:
        raise DataError(file, f"{text!r} is not a number{_number_hint(text, decimal)}",
                        line=line, column=column) from None
    if not math.isfinite(value):
        raise DataError(file, f"{text!r} is not a finite number", line=line, column=column)
    return value


def _number_hint(text: str, decimal: str) -> str:
    if "." in text and "," in text:
        return " (thousands separators are not read)"
    if decimal == "." and decimal_shown(text) == ",":
        return " (a decimal comma needs ';' or tab between the cells)"
    return ""


def _joint_values(table: Table, joint_cols: tuple[str, ...], file: str) -> np.ndarray:
    q_file = np.empty((len(table.rows), len(joint_cols)))
    positions = [table.header.index(col) for col in joint_cols]
    decimal = table.dialect.decimal
    columns = [parse_column([row[at] for row in table.rows], decimal) for at in positions]
    if all(c is not None for c in columns):  # every cell a finite number: one pass
        return np.stack(columns, axis=1) if columns else q_file
    for k, row in enumerate(table.rows):  # row by row, so the first bad line is the one reported
        for j, (col, at) in enumerate(zip(joint_cols, positions, strict=True)):
            q_file[k, j] = _number_cell(row[at], decimal, file, table.lines[k], col,
                                        "joint value")
    return q_file


def _points(table: Table, file: str) -> np.ndarray:
    """(N, 3) x, y, z per row (NaN rows for touches); partial or bad points are errors."""
    point = np.full((len(table.rows), 3), np.nan)
    if not all(c in table.header for c in POINT_COLUMNS):
        return point
    positions = [table.header.index(c) for c in POINT_COLUMNS]
    for k, row in enumerate(table.rows):
        cells = [row[at].strip() for at in positions]
        filled = [c != "" for c in cells]
        if not any(filled):
            continue
        if not all(filled):
            given = [a for a, f in zip(POINT_COLUMNS, filled, strict=True) if f]
            empty = POINT_COLUMNS[filled.index(False)]
            raise DataError(file, f"a point needs x, y and z: {', '.join(given)} given, "
                            f"{empty} empty", line=table.lines[k], column=empty)
        for a, (axis, cell) in enumerate(zip(POINT_COLUMNS, cells, strict=True)):
            point[k, a] = _number_cell(cell, table.dialect.decimal, file, table.lines[k], axis,
                                       "coordinate")
    return point


def _filled_group(table: Table, k: int, columns: tuple[str, ...], file: str
                  ) -> list[float] | None:
    """The numbers of the columns ``columns`` of row k, None when all are empty or absent;
    DataError when only some are filled or one is not a finite number."""
    if not all(c in table.header for c in columns):
        return None
    cells = [table.rows[k][table.header.index(c)].strip() for c in columns]
    filled = [c != "" for c in cells]
    if not any(filled):
        return None
    line = table.lines[k]
    if not all(filled):
        raise DataError(file, f"{', '.join(columns)} go together: {columns[filled.index(False)]}"
                        " is empty", line=line, column=columns[filled.index(False)])
    return [_number_cell(cell, table.dialect.decimal, file, line, name, "value")
            for name, cell in zip(columns, cells, strict=True)]


def _orientations(table: Table, is_point: np.ndarray, file: str
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(rotation (N, 3, 3), sigma (N, 6)) of the rows (NaN where none): ``rx,ry,rz`` (deg,
    ``Rx Ry Rz``) or ``qw,qx,qy,qz`` (normalised when within QUATERNION_TOLERANCE of unit
    length), and the 1-sigma columns (positive; on point rows, the orientation's on rows
    with an orientation)."""
    from optcal.model.transforms import euler_xyz_matrix, quaternion_matrix

    n = len(table.rows)
    rotation = np.full((n, 3, 3), np.nan)
    sigma = np.full((n, 6), np.nan)
    present = [c for c in ORIENTATION_COLUMNS + SIGMA_COLUMNS if c in table.header]
    for c in ORIENTATION_COLUMNS:
        if c in table.header and not all(g in table.header for g in
                                         (EULER_COLUMNS if c in EULER_COLUMNS
                                          else QUATERNION_COLUMNS)):
            group = EULER_COLUMNS if c in EULER_COLUMNS else QUATERNION_COLUMNS
            lacking = next(g for g in group if g not in table.header)
            raise DataError(file, f"column {c!r} needs {', '.join(group)}: {lacking!r} is "
                            "missing", line=1, column=c)
    if not present:
        return rotation, sigma
    for k in range(n):
        line = table.lines[k]
        euler = _filled_group(table, k, EULER_COLUMNS, file)
        quat = _filled_group(table, k, QUATERNION_COLUMNS, file)
        if euler is not None and quat is not None:
            raise DataError(file, "give the orientation once: rx,ry,rz or qw,qx,qy,qz",
                            line=line, column="qw")
        if (euler is not None or quat is not None) and not is_point[k]:
            raise DataError(file, "an orientation needs the point's x, y, z", line=line,
                            column="rx" if euler is not None else "qw")
        if euler is not None:
            rotation[k] = euler_xyz_matrix(np.radians(euler))
        elif quat is not None:
            norm = math.sqrt(sum(v * v for v in quat))
            if abs(norm - 1.0) > QUATERNION_TOLERANCE:
                raise DataError(file, f"the quaternion's length is {norm:.9g}, not 1 (within "
                                f"{QUATERNION_TOLERANCE:g})", line=line, column="qw")
            rotation[k] = quaternion_matrix(np.array(quat) / norm)
        for a, name in enumerate(SIGMA_COLUMNS):
            if name not in table.header:
                continue
            cell = table.rows[k][table.header.index(name)].strip()
            if cell == "":
                continue
            value = _number_cell(cell, table.dialect.decimal, file, line, name, "value")
            if value <= 0:
                raise DataError(file, f"a 1-sigma must be positive, got {cell!r}", line=line,
                                column=name)
            needs = is_point[k] if a < 3 else np.isfinite(rotation[k, 0, 0])
            if not needs:
                raise DataError(file, f"{name} is given on a row without "
                                f"{'a point' if a < 3 else 'an orientation'}", line=line,
                                column=name)
            sigma[k, a] = value
    return rotation, sigma


def _check_one_kind_per_placement(placement: list[str], is_point: np.ndarray,
                                  lines: list[int], file: str) -> None:
    first: dict[str, tuple[bool, int]] = {}
    for k, name in enumerate(placement):
        kind, line = first.setdefault(name, (bool(is_point[k]), lines[k]))
        if kind != bool(is_point[k]):
            what = ("points (x, y, z)", "touches") if kind else ("touches", "points (x, y, z)")
            raise DataError(file, f"placement {name!r} holds {what[0]} (line {line}) and this "
                            f"row has {what[1]}: a placement holds one kind only",
                            line=lines[k], column="x")


def _planes(table: Table, is_point: np.ndarray) -> list[str]:
    """Face id per row ("" where the ``plane`` cell is blank or the row is a point); blank
    cells do not repeat the row above."""
    if "plane" not in table.header:
        return [""] * len(table.rows)
    at = table.header.index("plane")
    return ["" if is_point[k] or row[at].strip() == "" else hole_id(row[at])
            for k, row in enumerate(table.rows)]


def _holes(table: Table, placement: list[str], is_point: np.ndarray, file: str,
           plate: Plate | None, hole_required: bool, plane: list[str]) -> list[str]:
    """Hole id per row: "" on point rows and plane touches, blanks filled down within a
    placement from a touch of a hole (a blank after a plane touch is an error: plane cells
    do not repeat)."""
    lines = table.lines
    if "hole" not in table.header:
        touches = np.flatnonzero(~is_point & (np.asarray(plane, dtype=object) == ""))
        if touches.size and hole_required:
            raise DataError(file, f"missing column 'hole' ({_no_hole_hint(table, is_point)})",
                            line=1, column="hole")
        return [""] * len(table.rows)
    at = table.header.index("hole")
    hole: list[str] = []
    previous_placement = None
    for k, row in enumerate(table.rows):
        new_placement = placement[k] != previous_placement
        previous_placement = placement[k]
        if is_point[k]:
            hole.append("")
            continue
        h = hole_id(row[at]) if row[at].strip() != "" else ""
        if plane[k] != "":
            if h != "":
                raise DataError(file, f"both a hole ({h!r}) and a plane ({plane[k]!r}): a "
                                "touch is of a hole or of a plane", line=lines[k],
                                column="plane")
            hole.append("")
            continue
        if h == "":
            if k == 0 or new_placement:
                raise DataError(file, "blank hole on the first row of a placement",
                                line=lines[k], column="hole")
            if hole[-1] == "":
                raise DataError(file, "blank hole and plane after a plane touch (plane cells "
                                "do not repeat): name the hole or the plane", line=lines[k],
                                column="hole")
            h = hole[-1]
        if plate is not None and h not in plate.holes:
            raise DataError(file, f"hole {h!r} is not in the plate file", line=lines[k],
                            column="hole")
        hole.append(h)
    return hole


def _no_hole_hint(table: Table, is_point: np.ndarray) -> str:
    """Why a row without a hole is not a point, for the missing-hole message."""
    if is_point.any():
        return f"line {table.lines[int(np.flatnonzero(~is_point)[0])]} is a touch: x, y, z empty"
    rule = "a touch needs its hole; a row with x, y, z filled is a point and needs none"
    if all(c in table.header for c in POINT_COLUMNS):
        return rule
    triples = [", ".join(f"'{c[:-1]}{a if c[-1] == 'x' else a.upper()}'" for a in "xyz")
               for c in table.header if _point_like(c, table.header)]
    if triples:
        return (f"{rule}: name the measured point's columns ({' or '.join(triples)}) x, y, z "
                "(mm, the instrument's frame)")
    return f"{rule}: this file has no x, y, z columns"


def _point_like(column: str, header: list[str]) -> bool:
    """``column`` is the x of a triple of coordinate columns other than x, y, z (``X``,
    ``measurement_x``, ``Goal x``; not ``fk_x``, ``axis_x`` or a standard deviation)."""
    prefix, last = column[:-1], column[-1:]
    if last not in ("x", "X") or column in POINT_COLUMNS or (prefix and prefix[-1] not in "_ "):
        return False
    if prefix.lower().startswith(("fk_", "axis_")) or "std" in prefix.lower() or \
            "sigma" in prefix.lower():
        return False
    return all(prefix + (a if last == "x" else a.upper()) in header for a in "yz")


def _touch_numbers(table: Table, file: str) -> np.ndarray:
    touch = np.full(len(table.rows), np.nan)
    if "touch" not in table.header:
        return touch
    at = table.header.index("touch")
    for k, row in enumerate(table.rows):
        cell = row[at].strip()
        try:
            touch[k] = parse_number(cell, table.dialect.decimal) if cell else np.nan
        except ValueError:
            raise DataError(file, f"{row[at]!r} is not a touch number", line=table.lines[k],
                            column="touch") from None
    return touch


def parse_measurements(text: str, robot: Robot, file: str = "<data>",
                       plate: Plate | None = None, *, hole_required: bool = True,
                       angle_unit: str | None = None) -> Measurements:
    """Parse measurement text (``,``, ``;`` or tab separated, decimal point or comma).

    ``hole_required=False``: a file without a ``hole`` column is read too, its touches with
    hole "" (joint targets, ``optcal compensate``, ``optcal fk``). ``angle_unit`` (``deg``
    or ``rad``): the unit of the revolute joint values, when it is not the robot file's.
    Raises DataError on bad input."""
    if not text.strip():
        raise DataError(file, "the measurement file is empty", line=1)
    alt = tuple(f"q{i}" for i in range(1, robot.n_joints + 1))
    numeric = (set(robot.joint_names) | set(alt) | set(POINT_COLUMNS) | {"touch"}
               | set(ORIENTATION_COLUMNS) | set(SIGMA_COLUMNS))
    table = read_table(text, file, numeric_columns=numeric)
    joint_cols = check_columns(table.header, robot, file)
    point = _points(table, file)
    is_point = np.all(np.isfinite(point), axis=1)
    if not table.rows:
        raise DataError(file, "no data rows after the header", line=2)
    rotation, sigma = _orientations(table, is_point, file)
    q_file = _joint_values(table, joint_cols, file)
    has_placement = "placement" in table.header
    placement = _fill_down(table, "placement", DEFAULT_PLACEMENT)
    _check_one_kind_per_placement(placement, is_point, table.lines, file)
    plane = _planes(table, is_point)
    hole = _holes(table, placement, is_point, file, plate, hole_required, plane)
    frame = _plain_numbers(TextCells(tuple(table.header), table.rows), table)
    return make_measurements(robot.to_internal(q_file, angle_unit), placement, hole,
                             point=point, touch=_touch_numbers(table, file), lines=table.lines,
                             table=frame, joint_columns=joint_cols, file=file,
                             has_placement=has_placement, angle_unit=angle_unit,
                             rotation=rotation, sigma=sigma, plane=plane)


def _plain_numbers(cells: TextCells, table: Table) -> TextCells:
    """The numbers of a decimal-comma file (every cell written as one, ids aside) with a
    decimal point, so that the table writes back as a CSV that reads the same numbers."""
    if table.dialect.decimal != ",":
        return cells
    numeric = [k for k, c in enumerate(cells.header) if c not in ("", "placement", "hole", "plane")]
    rows = []
    for row in cells.rows:
        row = list(row)
        for k in numeric:
            if decimal_shown(row[k].strip()) == ",":
                row[k] = row[k].replace(",", ".")
        rows.append(row)
    return TextCells(cells.header, rows)


def _fill_down(table: Table, column: str, default: str) -> list[str]:
    if column not in table.header:
        return [default] * len(table.rows)
    at = table.header.index(column)
    out: list[str] = []
    for row in table.rows:
        text = row[at].strip()
        if text == "":
            text = out[-1] if out else default
        out.append(text)
    return out


def load_measurements(path: str | Path, robot: Robot, plate: Plate | None = None, *,
                      hole_required: bool = True, angle_unit: str | None = None
                      ) -> Measurements:
    """Read a measurement (or plan) file: every command that reads one goes through here
    (see ``parse_measurements``). Raises DataError naming file, line and column."""
    text = read_text(path, "measurement file")
    return parse_measurements(text, robot, file=str(path), plate=plate,
                              hole_required=hole_required, angle_unit=angle_unit)


def joints_in_other_unit(meas: Measurements, robot: Robot) -> list[int]:
    """The revolute joints (0-based) whose values look written in the other angle unit than
    they were read in: read as degrees, values that move by over 0.5 yet stay within +-2 pi
    (radians); read as radians, values beyond +-2 pi (degrees)."""
    if not len(meas):
        return []
    unit = meas.angle_unit or robot.angle_unit
    q_file = robot.to_file_units(meas.q, unit)
    biggest = np.max(np.abs(q_file), axis=0)
    if unit == "deg":
        looks = (biggest <= 2 * math.pi) & (np.ptp(q_file, axis=0) > 0.5)
    else:
        looks = biggest > 2 * math.pi
    return [int(j) for j in np.flatnonzero(looks & robot.revolute_mask)]


def angle_unit_hint(meas: Measurements, robot: Robot) -> str | None:
    """One line when the revolute joint values look written in the other angle unit (all
    of them, or only one, named), None otherwise."""
    unit = meas.angle_unit or robot.angle_unit
    words = {"deg": "degrees", "rad": "radians"}
    other = "rad" if unit == "deg" else "deg"
    looks = joints_in_other_unit(meas, robot)
    revolute = np.flatnonzero(robot.revolute_mask)
    read = "the robot file's unit" if meas.angle_unit is None else "--angle-unit"
    if looks and len(looks) == len(revolute):
        return (f"the joint values look like {words[other]}, read as {words[unit]} ({read}): "
                f"--angle-unit {other} reads them so")
    if len(looks) == 1 and len(revolute) > 1:
        return (f"the values of joint {robot.joint_names[looks[0]]} look like {words[other]}, "
                f"the other joints' like {words[unit]}")
    return None


def measurements_frame(robot: Robot, placement, hole, touch, q: np.ndarray,
                       extra: dict[str, np.ndarray] | None = None, plane=None
                       ) -> pd.DataFrame:
    """A measurement table (file units) from internal joint values q (N, n); a ``plane``
    column when ``plane`` (N,) names a face on any row."""
    import pandas as pd

    q_file = robot.to_file_units(np.atleast_2d(q))
    data: dict[str, object] = {"placement": list(placement), "hole": list(hole)}
    if plane is not None and any(str(f) for f in plane):
        data["plane"] = [str(f) for f in plane]
    data["touch"] = [int(t) for t in touch]
    for j, name in enumerate(robot.joint_names):
        data[name] = q_file[:, j]
    for key, values in (extra or {}).items():
        data[key] = values
    return pd.DataFrame(data)


def read_back_readings(robot: Robot, placement, hole, touch, q: np.ndarray,
                       plate: Plate | None = None, file: str = "<data>", plane=None
                       ) -> Measurements:
    """Joint readings q (N, n, internal units) with their placement, hole, touch (and
    plane) (N,) as ``optcal identify`` reads them: written as a measurement table (file
    units, the text ``optcal simulate`` writes) and parsed back, in memory."""
    return parse_measurements(measurements_csv(robot, placement, hole, touch, q, plane),
                              robot, file=file, plate=plate)


def measurements_csv(robot: Robot, placement, hole, touch, q: np.ndarray, plane=None) -> str:
    """The text ``measurements_frame(...).to_csv(index=False, lineterminator="\\n")``
    writes (floats as numpy's shortest repr, as pandas writes them), made without pandas."""
    import csv
    import io

    values = robot.to_file_units(np.atleast_2d(q))
    q_file = values.astype(str)
    q_file[np.isnan(values)] = ""  # pandas' empty cell for a missing value
    columns = [list(map(str, placement)), list(map(str, hole))]
    header = ["placement", "hole"]
    if plane is not None and any(str(f) for f in plane):
        header.append("plane")
        columns.append([str(f) for f in plane])
    header += ["touch", *robot.joint_names]
    columns.append([str(int(t)) for t in touch])
    columns += [q_file[:, j].tolist() for j in range(q_file.shape[1])]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(zip(*columns, strict=True))
    return out.getvalue()


def write_table(frame: pd.DataFrame, path: str | Path) -> None:
    """Write a CSV atomically; floats are written so that they read back exactly."""
    from optcal.files.io_utils import atomic_write_text

    atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))
