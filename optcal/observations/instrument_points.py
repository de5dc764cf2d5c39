"""Probe points measured by an external instrument (a laser tracker) in its own frame, one
unknown instrument pose per set-up: ``c_i = R(v_g) R0_g a_i + t_g`` with ``a_i`` the measured
point."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.observations.base import indices_of
from optcal.observations.rigid import RigidPoses


def oriented_setups(meas) -> np.ndarray:
    """(N,) bool: the point rows of the set-ups where some row carries an orientation."""
    oriented = np.asarray(meas.has_orientation, dtype=bool)
    setups = list(set(np.asarray(meas.placement)[oriented].tolist()))
    return np.asarray(meas.is_point, dtype=bool) & np.isin(meas.placement, setups)


@dataclass(frozen=True)
class InstrumentPoints(RigidPoses):
    """Probe points measured by an external instrument in its own frame (``measured`` (N, 3)
    mm), one unknown instrument pose per set-up (placement). A set-up has many points: they
    are held out in folds, the set-up's pose fitted to the others."""

    kind: ClassVar[str] = "instrument points"
    holdout_unit: ClassVar[str] = "set-up"
    folds_within_groups: ClassVar[bool] = True

    @classmethod
    def of(cls, placement, measured: np.ndarray, positions: np.ndarray) -> InstrumentPoints:
        """From the rows' set-up names (N,), measured points (N, 3) and nominal positions
        (N, 3): start poses by Kabsch of the measured onto the nominal points."""
        placement = np.asarray(placement, dtype=object)
        names = list(dict.fromkeys(placement.tolist()))
        group = indices_of(placement, names)
        return cls._fitted(group, names, placement, np.asarray(measured, dtype=float),
                           np.asarray(positions, dtype=float))

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None
                ) -> InstrumentPoints:
        return cls.of(placement, point, positions)

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The rows with a measured point, in set-ups without orientations (those are
        ``InstrumentPoses``)."""
        return np.asarray(meas.is_point, dtype=bool) & ~oriented_setups(meas)

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        return rows, cls.of(meas.placement[rows], meas.point[rows], positions[rows]), []
