"""The kinds of observation, in the order their rows come in a calibration: adding a kind is
its module and one entry here."""

from __future__ import annotations

import numpy as np

from optcal.observations.base import Observation
from optcal.observations.hole_points import HolePoints
from optcal.observations.instrument_points import InstrumentPoints
from optcal.observations.instrument_poses import InstrumentPoses
from optcal.observations.plane_touches import PlaneTouches
from optcal.observations.plate_pattern import PlatePattern

KINDS: tuple[type[Observation], ...] = (PlatePattern, HolePoints, InstrumentPoses,
                                        InstrumentPoints, PlaneTouches)


def kind_named(name: str) -> type[Observation]:
    """The kind whose ``kind`` is ``name`` ("hole points", "plate pattern", ...)."""
    for kind in KINDS:
        if kind.kind == name:
            return kind
    raise KeyError(f"no observation kind {name!r} (known: {', '.join(k.kind for k in KINDS)})")


def touch_kind(plate) -> type[Observation]:
    """The kind of the touches of holes that capture records, with ``plate`` (the known
    pattern) or without (None: each hole's point)."""
    return PlatePattern if plate is not None else HolePoints


def observations_of(robot, meas, plate, positions: np.ndarray
                    ) -> tuple[list[tuple[np.ndarray, Observation]], list[dict]]:
    """(rows of ``meas``, observation) of every kind present, and the groups dropped (each
    {placement, hole, reason}); ``positions`` (N, 3) the nominal probe points of the rows."""
    taken = np.zeros(len(meas), dtype=bool)
    out, dropped = [], []
    for kind in KINDS:
        rows = np.flatnonzero(kind.claims(meas, plate) & ~taken)
        if not rows.size:
            continue
        taken[rows] = True
        kept, obs, lost = kind.from_measurements(robot, meas, rows, plate, positions)
        dropped += lost
        if obs is not None:
            out.append((kept, obs))
    return out, dropped
