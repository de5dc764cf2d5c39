"""Touches of the plate's holes with the known hole pattern, one unknown plate pose per
placement: ``c_i = R(v_g) R0_g a_i + t_g`` with ``a_i`` the seated sphere centre of the touch's
hole in the plate frame."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.exceptions import DataError
from optcal.model.transforms import kabsch
from optcal.observations.base import group_means, indices_of
from optcal.observations.rigid import RigidPoses


def check_plate(meas, rows: np.ndarray, plate) -> None:
    """DataError for a placement or hole of the rows ``rows`` of ``meas`` not in ``plate``."""
    for name in sorted(set(meas.placement[rows].tolist())):
        if name not in plate.placements and meas.has_placement:
            raise DataError(meas.file, f"placement '{name}' is not in the plate file (known: "
                            f"{', '.join(plate.placements)})", column="placement")
    for h in sorted(set(meas.hole[rows].tolist())):
        if h not in plate.holes:
            raise DataError(meas.file, f"hole '{h}' is not in the plate file",
                            column="hole")


@dataclass(frozen=True)
class PlatePattern(RigidPoses):
    """Touches of the plate's holes with the known pattern, one unknown plate pose per
    placement. ``hole`` (N,) the hole ids, ``seated`` {hole id: seated centre, plate frame}."""

    kind: ClassVar[str] = "plate pattern"
    holdout_unit: ClassVar[str] = "placement"
    uses_hole_pattern: ClassVar[bool] = True

    hole: np.ndarray = None  # type: ignore[assignment]
    seated: dict = None  # type: ignore[assignment]
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "hole")

    @classmethod
    def of(cls, placement, hole, plate, positions: np.ndarray) -> PlatePattern:
        """From the touches' placement and hole ids (N,), the ``optcal.files.plate.Plate`` and
        the nominal positions (N, 3): start poses by Kabsch of the seated pattern onto each
        hole's mean nominal position (the plate file's rotation for fewer than 3 holes)."""
        placement = np.asarray(placement, dtype=object)
        hole = np.asarray(hole, dtype=object)
        names = list(dict.fromkeys(placement.tolist()))
        group = indices_of(placement, names)
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        a = np.array([seated[h] for h in hole.tolist()], dtype=float).reshape(-1, 3)
        # one world point per hole: the mean of its touches' nominal positions
        keys = list(zip(placement.tolist(), hole.tolist(), strict=True))
        hole_index = {k: j for j, k in enumerate(dict.fromkeys(keys))}
        hid = np.array([hole_index[k] for k in keys], dtype=int)
        means = group_means(np.asarray(positions, dtype=float), hid, len(hole_index))[hid]

        def plate_rotation(g: int) -> np.ndarray:
            name = names[g]
            if name in plate.placements:
                return plate.placements[name].T_world_plate()[:3, :3]
            return np.eye(3)

        return cls._fitted(group, names, placement, a, means, fallback_R=plate_rotation,
                           hole=hole, seated=seated)

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None
                ) -> PlatePattern:
        return cls.of(placement, hole, plate, positions)

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The touches, when there is a plate pattern."""
        return np.asarray(meas.is_hole, dtype=bool) & (plate is not None)

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        """Every claimed touch (DataError for a placement or hole not in the plate)."""
        check_plate(meas, rows, plate)
        return rows, cls.of(meas.placement[rows], meas.hole[rows], plate, positions[rows]), []

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        R, t = self.pose(nuisance, int(self.group[k]))
        return {h: R @ c + t for h, c in self.seated.items()}

    # ----------------------------------------------------------------- live check
    @classmethod
    def live_coarse(cls, plate, placement: str, holes: list[str], centres: np.ndarray
                    ) -> tuple[np.ndarray, list[list[int]], Callable[[np.ndarray], dict]]:
        """Every touch gives the placement's offset ``c - R s_hole`` (R the plate file's
        placement rotation, s the hole's seated point): all the placement's touches are
        compared."""
        R = plate.placements[placement].T_world_plate()[:3, :3]
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate() @ R.T, strict=True))
        offsets = np.asarray(centres, dtype=float) - np.array([seated[h] for h in holes])

        def points(reference: np.ndarray) -> dict[str, np.ndarray]:
            return {h: point + reference for h, point in seated.items()}

        return offsets, [list(range(len(holes)))], points

    @classmethod
    def live_fit_rows(cls, plate, holes: list[str], min_touches: int) -> list[int]:
        """Every touch, once the placement has ``min_touches`` or every plate hole twice."""
        enough = len(holes) >= min_touches or (
            len(holes) >= 3 and all(holes.count(h) >= 2 for h in plate.hole_ids))
        return list(range(len(holes))) if enough else []

    @classmethod
    def live_points(cls, plate, holes: list[str], centres: np.ndarray, keep: np.ndarray
                    ) -> dict[str, np.ndarray]:
        """The plate's seated points rigidly fitted to the touches ``keep`` (all when fewer
        than three are kept)."""
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        source = np.array([seated[h] for h in holes])
        use = keep if keep.sum() >= 3 else np.ones(len(holes), dtype=bool)
        R, t = kabsch(source[use], centres[use])
        return dict(zip(plate.hole_ids, plate.seated_points_plate() @ R.T + t, strict=True))
