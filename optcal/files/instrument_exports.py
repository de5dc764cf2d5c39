"""Instrument exports (laser tracker, 6D probe, camera) into optcal's measurement format.

An export is a table (``,`` ``;`` or tab, decimal point or comma, ``optcal.files.tabular``)
whose columns a *map* names: ``{measurement column: source column}``, the measurement
columns being ``x,y,z`` (the point), ``rx,ry,rz`` or ``qw,qx,qy,qz`` (the orientation),
``sx,sy,sz``, ``srx,sry,srz`` (1-sigma) and ``placement``; every other mapped name is a joint
column, written under that name in the map's order. The ``ipa`` layout is the map of the IPA
UR10 recordings (``measurement_x`` ..., ``measurement_std_x`` ..., the UR joint names).

Units: the joints in ``angle_unit`` (``rad`` or ``deg``; written in degrees), lengths
(points, their sigmas) in ``length_unit`` (``mm`` or ``m``; written in mm), the Euler angles
and their sigmas in ``rotation_unit`` read in the ``euler`` sequence (scipy's; ``XYZ``:
intrinsic x-y'-z'', R = Rx Ry Rz, optcal's own) and written as optcal's rx,ry,rz (deg).

Rows left out unless ``keep_all``: a stale repeat (the row's measurement, point and
orientation, equal to the previous row's while the joints changed: the instrument did not
update) and a row whose position sigma exceeds ``max_std_mm`` or orientation sigma exceeds
``max_std_deg``. Bad input raises DataError naming the file, the line and the column.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from optcal.exceptions import DataError
from optcal.files.export_layouts import (
    DEFAULT_MAX_STD_DEG,
    DEFAULT_MAX_STD_MM,
    EULER,
    LAYOUTS,
    POINT,
)
from optcal.files.tabular import parse_number, read_table

QUATERNION = ("qw", "qx", "qy", "qz")
SIGMA_XYZ = ("sx", "sy", "sz")
SIGMA_R = ("srx", "sry", "srz")
KNOWN = POINT + EULER + QUATERNION + SIGMA_XYZ + SIGMA_R + ("placement",)

@dataclass(frozen=True)
class Imported:
    """An imported export: ``columns`` (header) and ``rows`` (text cells) of the measurement
    file, and the rows ``left_out`` ({line, reason}) and ``kept_flagged`` (with keep_all)."""

    columns: tuple[str, ...]
    rows: list[list[str]]
    left_out: list[dict] = field(default_factory=list)
    flagged: list[dict] = field(default_factory=list)

    def csv_text(self) -> str:
        return "\n".join(",".join(r) for r in [list(self.columns), *self.rows]) + "\n"


def parse_map(items, file: str = "--map") -> dict[str, str]:
    """``["x=measurement_x", ...]`` as {column: source}; DataError for an item without
    ``=`` or a column given twice."""
    out: dict[str, str] = {}
    for item in items or ():
        column, sep, source = str(item).partition("=")
        column, source = column.strip(), source.strip()
        if not sep or not column or not source:
            raise DataError(None, f"--map takes COLUMN=SOURCE, got {item!r}", key="--map")
        if column in out:
            raise DataError(None, f"--map gives column {column!r} twice", key="--map")
        out[column] = source
    return out


def _number(cell: str, decimal: str, file: str, line: int, column: str) -> float:
    text = cell.strip()
    if text == "":
        raise DataError(file, "empty value", line=line, column=column)
    try:
        value = parse_number(text, decimal)
    except ValueError:
        raise DataError(file, f"{text!r} is not a number", line=line, column=column) from None
    if not math.isfinite(value):
        raise DataError(file, f"{text!r} is not a finite number", line=line, column=column)
    return value


def _text(v: float) -> str:
    return repr(float(v))


def import_points(text: str, file: str = "<export>", *, layout: str | None = None,
                  column_map: dict[str, str] | None = None, angle_unit: str | None = None,
                  length_unit: str | None = None, rotation_unit: str | None = None,
                  euler: str | None = None, placement: str = "T",
                  max_std_mm: float = DEFAULT_MAX_STD_MM,
                  max_std_deg: float = DEFAULT_MAX_STD_DEG, keep_all: bool = False
                  ) -> Imported:
    """The measurement rows of an export (see the module docstring). ``layout`` gives the
    map and units, which ``column_map`` entries and the unit arguments override;
    ``placement`` names the set-up where the map has no placement column."""
    from scipy.spatial.transform import Rotation

    base = LAYOUTS[layout] if layout else {"map": {}, "angle_unit": "deg",
                                           "length_unit": "mm", "rotation_unit": "deg",
                                           "euler": "XYZ"}
    cmap = {**base["map"], **(column_map or {})}
    angle_unit = angle_unit or base["angle_unit"]
    length_unit = length_unit or base["length_unit"]
    rotation_unit = rotation_unit or base["rotation_unit"]
    euler = euler or base["euler"]
    joints = [c for c in cmap if c not in KNOWN]
    if not all(c in cmap for c in POINT):
        lacking = next(c for c in POINT if c not in cmap)
        raise DataError(file, f"no source for column {lacking!r}: give --map {lacking}=SOURCE "
                        "(or --layout)", key="--map")
    if not joints:
        raise DataError(file, "no joint column: give --map JOINT=SOURCE for each joint "
                        "(or --layout)", key="--map")
    groups = [g for g in (EULER, QUATERNION) if any(c in cmap for c in g)]
    if len(groups) > 1:
        raise DataError(file, "map rx,ry,rz or qw,qx,qy,qz, not both", key="--map")
    for g in groups + [g for g in (SIGMA_XYZ, SIGMA_R) if any(c in cmap for c in g)]:
        lacking = [c for c in g if c not in cmap]
        if lacking:
            raise DataError(file, f"{', '.join(g)} go together: no source for "
                            f"{lacking[0]!r}", key="--map")
    sources = set(cmap.values())
    table = read_table(text, file, numeric_columns=sources - {cmap.get("placement")})
    for column, source in cmap.items():
        if source not in table.header:
            raise DataError(file, f"no column {source!r} (mapped to {column})", line=1,
                            column=source)
    if not table.rows:
        raise DataError(file, "no data rows after the header", line=2)
    length = 1000.0 if length_unit == "m" else 1.0
    joint_scale = math.degrees(1.0) if angle_unit == "rad" else 1.0
    rot_scale = math.degrees(1.0) if rotation_unit == "rad" else 1.0
    numeric = [c for c in cmap if c != "placement"]
    at = {c: table.header.index(cmap[c]) for c in cmap}
    values = np.empty((len(table.rows), len(numeric)))
    for k, row in enumerate(table.rows):
        for j, c in enumerate(numeric):
            values[k, j] = _number(row[at[c]], table.dialect.decimal, file, table.lines[k],
                                   cmap[c])
    col = {c: values[:, j] for j, c in enumerate(numeric)}
    point = np.stack([col[c] for c in POINT], axis=1) * length
    q = np.stack([col[c] for c in joints], axis=1) * joint_scale
    out_cols = ["placement", *POINT]
    data = [point]
    measured = [point]
    if EULER in groups:
        raw = np.stack([col[c] for c in EULER], axis=1)
        measured.append(raw)
        try:
            R = Rotation.from_euler(euler, raw * rot_scale, degrees=True).as_matrix()
        except ValueError as exc:
            raise DataError(file, f"--euler {euler!r}: {exc}", key="--euler") from None
        from optcal.model.transforms import rotation_to_euler_xyz

        out_cols += list(EULER)
        data.append(raw * rot_scale if euler == "XYZ" else
                    np.degrees(rotation_to_euler_xyz(R)))
    elif QUATERNION in groups:
        quat = np.stack([col[c] for c in QUATERNION], axis=1)
        measured.append(quat)
        norm = np.linalg.norm(quat, axis=1)
        bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-6)
        if bad.size:
            raise DataError(file, f"the quaternion's length is {norm[bad[0]]:.9g}, not 1",
                            line=table.lines[bad[0]], column=cmap["qw"])
        out_cols += list(QUATERNION)
        data.append(quat / norm[:, None])
    if all(c in cmap for c in SIGMA_XYZ):
        out_cols += list(SIGMA_XYZ)
        data.append(np.stack([col[c] for c in SIGMA_XYZ], axis=1) * length)
    if all(c in cmap for c in SIGMA_R):
        out_cols += list(SIGMA_R)
        data.append(np.stack([col[c] for c in SIGMA_R], axis=1) * rot_scale)
    for c in SIGMA_XYZ + SIGMA_R:
        if c in cmap and np.any(col[c] <= 0):
            k = int(np.flatnonzero(col[c] <= 0)[0])
            raise DataError(file, "a 1-sigma must be positive", line=table.lines[k],
                            column=cmap[c])
    names = [str(r[at["placement"]]).strip() or placement for r in table.rows] \
        if "placement" in cmap else [placement] * len(table.rows)
    reasons = _reasons(np.concatenate(measured, axis=1), q, col, cmap,
                       ((max_std_mm, length, "mm"), (max_std_deg, rot_scale, "deg")))
    rows, left, flagged = [], [], []
    block = np.concatenate(data + [q], axis=1)
    for k in range(len(table.rows)):
        why = reasons.get(k)
        if why:
            entry = {"line": int(table.lines[k]), "reason": why}
            (flagged if keep_all else left).append(entry)
            if not keep_all:
                continue
        rows.append([names[k], *map(_text, block[k])])
    return Imported(tuple(out_cols + joints), rows, left, flagged)


def _reasons(measured: np.ndarray, q: np.ndarray, col: dict, cmap: dict, limits
              ) -> dict[int, str]:
    """{row index: why it is left out}: stale repeats and sigmas above the limits
    (``limits``: (limit, scale to it from the export's unit, unit) for positions, then
    orientations)."""
    out: dict[int, str] = {}
    same = np.all(measured[1:] == measured[:-1], axis=1) & np.any(q[1:] != q[:-1], axis=1)
    for k in np.flatnonzero(same) + 1:
        out[int(k)] = "stale repeat: the measurement equals the previous row's while the " \
                      "joints changed"
    for group, what, (limit, scale, unit) in zip((SIGMA_XYZ, SIGMA_R),
                                                 ("position", "orientation"), limits,
                                                 strict=True):
        if not all(c in cmap for c in group):
            continue
        worst = np.max(np.stack([col[c] for c in group], axis=1), axis=1) * scale
        for k in np.flatnonzero(worst > limit):
            out.setdefault(int(k), f"{what} 1-sigma {worst[k]:.4g} {unit} above the limit "
                           f"{limit:.4g} {unit}")
    return out
