"""Measurement files: one row per touch (shared/INTERFACE.md).

``placement`` (optional, blank repeats the row above), ``hole`` (blank repeats the row above),
``touch`` (optional), one column per joint (robot joint names, or q1..qn), in the robot file's
joint units. Bad input raises DataError naming the file, the 1-based line (header = line 1)
and the column.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from optcal.exceptions import DataError
from optcal.plate import Plate, hole_id
from optcal.robot import Robot

DEFAULT_PLACEMENT = "A"


@dataclass(frozen=True)
class Measurements:
    """Touches read from a measurement file.

    ``q`` is in internal units (rad, mm), shape (N, n). ``placement`` and ``hole`` are text
    ids per touch (blanks filled). ``lines`` are the 1-based file lines of the rows.
    ``table`` keeps every column of the file as text, for writing it back unchanged.
    """

    file: str
    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    q: np.ndarray
    lines: np.ndarray
    table: pd.DataFrame
    joint_columns: tuple[str, ...]
    has_placement: bool

    def __len__(self) -> int:
        return len(self.q)

    def groups(self) -> list[tuple[str, str, np.ndarray]]:
        """(placement, hole, row indices) for each touched hole, in order of appearance."""
        seen: dict[tuple[str, str], list[int]] = {}
        for k, key in enumerate(zip(self.placement, self.hole, strict=True)):
            seen.setdefault(key, []).append(k)
        return [(pl, h, np.array(idx)) for (pl, h), idx in seen.items()]

    def placements(self) -> list[str]:
        return list(dict.fromkeys(self.placement.tolist()))

    def subset(self, rows: np.ndarray) -> Measurements:
        rows = np.asarray(rows)
        return Measurements(self.file, self.placement[rows], self.hole[rows], self.touch[rows],
                            self.q[rows], self.lines[rows],
                            self.table.iloc[rows].reset_index(drop=True), self.joint_columns,
                            self.has_placement)


def _joint_columns(header: list[str], robot: Robot, file: str) -> tuple[str, ...]:
    names = robot.joint_names
    if all(n in header for n in names):
        return names
    alt = tuple(f"q{i}" for i in range(1, robot.n_joints + 1))
    if all(n in header for n in alt):
        return alt
    missing = [n for n in names if n not in header]
    raise DataError(file, f"missing joint column '{missing[0]}' (expected {', '.join(names)} "
                    f"or {', '.join(alt)})", line=1, column=missing[0])


def _read_header(text: str, file: str) -> list[str]:
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(file, "the measurement file is empty", line=1) from None
    except csv.Error as exc:
        raise DataError(file, f"not a valid CSV header ({exc})", line=1) from None
    header = [h.strip() for h in header]
    if not any(header):
        raise DataError(file, "the first line must be a header", line=1)
    seen: set[str] = set()
    for h in header:
        if h == "":
            continue
        if h in seen:
            raise DataError(file, "duplicated column", line=1, column=h)
        seen.add(h)
    return header


_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?", re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(inf|infinity|nan)", re.ASCII | re.IGNORECASE)


def parse_number(text: str) -> float:
    """A decimal number as written in a CSV cell (no ``_``, hex or non-ASCII digits).

    Raises ValueError for anything else; ``nan``/``inf`` (and overflowing numbers) parse to
    non-finite floats, which callers reject with their own message."""
    if _NUMBER.fullmatch(text) or _NON_FINITE.fullmatch(text):
        return float(text)
    raise ValueError(text)


def _records(text: str, file: str, width: int) -> tuple[list[list[str]], list[int]]:
    """Data records after the header, each with the 1-based file line it starts on (quoted
    cells may span lines; fully blank lines are dropped without shifting the count)."""
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    rows: list[list[str]] = []
    lines: list[int] = []
    previous = 0
    try:
        for record in reader:
            start, previous = previous + 1, reader.line_num
            if start == 1:
                continue  # the header
            if all(cell.strip() == "" for cell in record):
                continue
            if len(record) > width:
                if any(cell.strip() for cell in record[width:]):
                    raise DataError(file, f"{len(record)} fields, the header has {width}",
                                    line=start)
                record = record[:width]
            rows.append(record + [""] * (width - len(record)))
            lines.append(start)
    except csv.Error as exc:
        raise DataError(file, f"not a valid CSV table ({exc})", line=previous + 1) from None
    return rows, lines


def parse_measurements(text: str, robot: Robot, file: str = "<data>",
                       plate: Plate | None = None) -> Measurements:
    """Parse measurement CSV text. Raises DataError on bad input."""
    if not text.strip():
        raise DataError(file, "the measurement file is empty", line=1)
    header = _read_header(text, file)
    joint_cols = _joint_columns(header, robot, file)
    if "hole" not in header:
        raise DataError(file, "missing column 'hole'", line=1, column="hole")
    rows, line_list = _records(text, file, len(header))
    if not rows:
        raise DataError(file, "no data rows after the header", line=2)
    table = pd.DataFrame(rows, columns=header, dtype=str)
    lines = np.array(line_list, dtype=int)

    q_file = np.empty((len(table), robot.n_joints))
    positions = [header.index(col) for col in joint_cols]
    for k, row in enumerate(rows):  # row by row, so the first bad line is the one reported
        for j, (col, at) in enumerate(zip(joint_cols, positions, strict=True)):
            text_cell = row[at].strip()
            if text_cell == "":
                raise DataError(file, "empty joint value", line=int(lines[k]), column=col)
            try:
                value = parse_number(text_cell)
            except ValueError:
                raise DataError(file, f"{text_cell!r} is not a number",
                                line=int(lines[k]), column=col) from None
            if not math.isfinite(value):
                raise DataError(file, f"{text_cell!r} is not a finite number",
                                line=int(lines[k]), column=col)
            q_file[k, j] = value

    has_placement = "placement" in header
    placement = _fill_down(table["placement"].tolist() if has_placement else None,
                           len(table), lines, file, "placement", DEFAULT_PLACEMENT)
    holes = [hole_id(h) if str(h).strip() != "" else "" for h in table["hole"].tolist()]
    hole = []
    previous_placement = None
    for k, h in enumerate(holes):
        new_placement = placement[k] != previous_placement
        previous_placement = placement[k]
        if h == "":
            if k == 0 or new_placement:
                raise DataError(file, "blank hole on the first row of a placement",
                                line=int(lines[k]), column="hole")
            h = hole[-1]
        hole.append(h)
    if plate is not None:
        for k, h in enumerate(hole):
            if h not in plate.holes:
                raise DataError(file, f"hole {h!r} is not in the plate file",
                                line=int(lines[k]), column="hole")
    touch = np.full(len(table), np.nan)
    if "touch" in header:
        for k, cell in enumerate(table["touch"].tolist()):
            try:
                touch[k] = parse_number(str(cell).strip()) if str(cell).strip() else np.nan
            except ValueError:
                raise DataError(file, f"{str(cell)!r} is not a touch number",
                                line=int(lines[k]), column="touch") from None
    return Measurements(file=file, placement=np.array(placement, dtype=object),
                        hole=np.array(hole, dtype=object), touch=touch,
                        q=robot.to_internal(q_file), lines=lines, table=table,
                        joint_columns=joint_cols, has_placement=has_placement)


def _fill_down(cells, count, lines, file, column, default):
    if cells is None:
        return [default] * count
    out = []
    for cell in cells:
        text = str(cell).strip()
        if text == "":
            text = out[-1] if out else default
        out.append(text)
    return out


def load_measurements(path: str | Path, robot: Robot, plate: Plate | None = None
                      ) -> Measurements:
    """Read a measurement CSV. Raises DataError naming file, line and column."""
    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), "measurement file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(str(path), f"cannot read the measurement file ({exc})") from None
    return parse_measurements(text, robot, file=str(path), plate=plate)


def measurements_frame(robot: Robot, placement, hole, touch, q: np.ndarray,
                       extra: dict[str, np.ndarray] | None = None) -> pd.DataFrame:
    """A measurement table (file units) from internal joint values q (N, n)."""
    q_file = robot.to_file_units(np.atleast_2d(q))
    data: dict[str, object] = {"placement": list(placement), "hole": list(hole),
                               "touch": [int(t) for t in touch]}
    for j, name in enumerate(robot.joint_names):
        data[name] = q_file[:, j]
    for key, values in (extra or {}).items():
        data[key] = values
    return pd.DataFrame(data)


def write_table(frame: pd.DataFrame, path: str | Path) -> None:
    """Write a CSV atomically; floats are written so that they read back exactly."""
    from optcal.io_utils import atomic_write_text

    atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))
