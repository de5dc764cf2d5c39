"""The face id of each row of a measurement or plan file: a plane touch names a face in its
``plane`` column (an id compared as text, like hole ids) and leaves ``hole`` empty."""

from __future__ import annotations

import math

import numpy as np

from optcal.files.plate import hole_id


def plane_ids(meas) -> np.ndarray:
    """Each row's face id (N,) as text, "" on the other rows, of an
    ``optcal.files.measurements.Measurements``: its ``plane`` when the loader reads one,
    else the file's ``plane`` column (``meas.table``)."""
    plane = getattr(meas, "plane", None)
    if plane is None:
        table = meas.table
        if "plane" not in table.columns:
            return np.full(len(meas), "", dtype=object)
        plane = table["plane"].tolist()
    return np.array([_face_id(v) for v in plane], dtype=object)


def _face_id(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return hole_id(value) if str(value).strip() else ""
