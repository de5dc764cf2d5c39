"""Touches of holes, each hole's point unknown: ``c_i = nu_g`` (3 unknowns per hole and
placement), the calibration without the plate pattern."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.observations.base import Observation, group_means

PRISMATIC_REFERENCE_MM = 1.0  # a prismatic joint moving this much within a hole: a length ref
MIN_ORIENTATION_SPREAD_DEG = 0.5  # a hole touched within this of one orientation: no info


def orientation_spread(R: np.ndarray) -> float:
    """The largest angle (deg) between the first and any other of the rotations (k, 3, 3)."""
    if len(R) < 2:
        return 0.0
    cos = (np.einsum("ij,kij->k", R[0], R[1:]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max())


@dataclass(frozen=True)
class HolePoints(Observation):
    """Touches of holes, each hole's point unknown (``hole`` (N,) the hole ids)."""

    kind: ClassVar[str] = "hole points"
    holdout_unit: ClassVar[str] = "hole"
    n_local: ClassVar[int] = 3
    identity_nuisance: ClassVar[bool] = True
    length_reference: ClassVar[bool] = False
    min_rows: ClassVar[int] = 2

    hole: np.ndarray = None  # type: ignore[assignment]
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "hole")

    @classmethod
    def of(cls, placement, hole, positions: np.ndarray) -> HolePoints:
        """The observation of touches with their placement and hole ids (N,), start points
        the mean of each hole's nominal positions (N, 3)."""
        placement = np.asarray(placement, dtype=object)
        hole = np.asarray(hole, dtype=object)
        keys = list(dict.fromkeys(zip(placement.tolist(), hole.tolist(), strict=True)))
        index = {k: g for g, k in enumerate(keys)}
        group = np.array([index[k] for k in zip(placement.tolist(), hole.tolist(),
                                                strict=True)], dtype=int)
        start = group_means(np.asarray(positions, dtype=float), group, len(keys))
        return cls(group=group, labels=tuple(f"{p}/{h}" for p, h in keys),
                   placement=placement, nuisance0=start, local=np.zeros((len(group), 0)),
                   hole=hole)

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None
                ) -> HolePoints:
        return cls.of(placement, hole, positions)

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The touches, when there is no plate pattern."""
        return np.asarray(meas.is_hole, dtype=bool) & (plate is None)

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        """The touches of holes touched at least twice and at more than one orientation
        (``MIN_ORIENTATION_SPREAD_DEG`` apart): the others carry no information."""
        from optcal.model.kinematics import model_for

        claimed = np.zeros(len(meas), dtype=bool)
        claimed[rows] = True
        keep, dropped = [], []
        flange = model_for(robot).pose(meas.q, robot.parameters())[:, :3, :3]
        for placement, hole, idx in meas.groups():
            idx = np.asarray(idx)[claimed[idx]]
            spread = orientation_spread(flange[idx])
            if len(idx) < 2:
                dropped.append({"placement": placement, "hole": hole,
                                "reason": f"touched {'once' if len(idx) == 1 else 'never'}"})
            elif spread < MIN_ORIENTATION_SPREAD_DEG:
                dropped.append({"placement": placement, "hole": hole,
                                "reason": f"touched at one orientation only (the touches "
                                          f"differ by {spread:.2g} deg)"})
            else:
                keep += idx.tolist()
        keep = np.array(sorted(keep), dtype=int)
        if not keep.size:
            return keep, None, dropped
        return keep, cls.of(meas.placement[keep], meas.hole[keep], positions[keep]), dropped

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        return np.asarray(nuisance, dtype=float).reshape(-1, 3)[self.group]

    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.eye(3), (len(self), 3, 3))

    def target_ca(self, nu, a):
        return nu

    def directions(self, targets: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.eye(3), (len(self), 3, 3))

    def eliminate(self, J: np.ndarray, targets: np.ndarray) -> np.ndarray:
        J = np.asarray(J, dtype=float)
        return J - group_means(J, self.group, self.n_groups)[self.group]

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """A prismatic joint moving by more than PRISMATIC_REFERENCE_MM within the touches
        of one hole is a length reference."""
        prismatic = np.flatnonzero(~robot.revolute_mask)
        if prismatic.size == 0 or len(q) == 0:
            return False
        for g in np.unique(self.group):
            rows = self.group == g
            if rows.sum() > 1 and np.any(np.ptp(q[rows][:, prismatic], axis=0)
                                         > PRISMATIC_REFERENCE_MM):
                return True
        return False

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        positions = np.asarray(positions, dtype=float)
        if fit_rows is None:
            return group_means(positions, self.group, self.n_groups)[self.group]
        fit_rows = np.asarray(fit_rows, dtype=bool)
        count = np.bincount(self.group[fit_rows], minlength=self.n_groups)
        sums = np.zeros((self.n_groups, 3))
        np.add.at(sums, self.group[fit_rows], positions[fit_rows])
        with np.errstate(invalid="ignore", divide="ignore"):
            return (sums / count[:, None])[self.group]

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        points = np.asarray(nuisance, dtype=float).reshape(-1, 3)
        out = {}
        for g in np.unique(self.group[self.placement == self.placement[k]]):
            rows = np.flatnonzero(self.group == g)
            out[str(self.hole[rows[0]])] = points[g]
        return out

    # ----------------------------------------------------------------- live check
    @classmethod
    def live_coarse(cls, plate, placement: str, holes: list[str], centres: np.ndarray
                    ) -> tuple[np.ndarray, list[list[int]], Callable[[np.ndarray], dict]]:
        """Each touch's sphere centre against the other touches of its hole; a hole's point
        the median of its touches."""
        groups = [[k for k, h in enumerate(holes) if h == hole] for hole in dict.fromkeys(holes)]

        def points(reference: np.ndarray) -> dict[str, np.ndarray]:
            return {holes[g[0]]: np.median(centres[g], axis=0) for g in groups}

        return np.asarray(centres, dtype=float), groups, points

    @classmethod
    def live_fit_rows(cls, plate, holes: list[str], min_touches: int) -> list[int]:
        """Enough once every hole touched has two touches (or ``min_touches`` in all); the
        holes touched once are left out."""
        per_hole = {h: holes.count(h) for h in dict.fromkeys(holes)}
        enough = len(holes) >= min_touches or (
            len(holes) >= 3 and all(n >= 2 for n in per_hole.values()))
        return [k for k, h in enumerate(holes) if per_hole[h] >= 2] if enough else []

    @classmethod
    def live_points(cls, plate, holes: list[str], centres: np.ndarray, keep: np.ndarray
                    ) -> dict[str, np.ndarray]:
        """Each hole's point: the median of its touches ``keep`` (of all where none is
        kept), which one bad touch among three does not move."""
        points = {}
        for hole in dict.fromkeys(holes):
            mine = np.array([k for k, h in enumerate(holes) if h == hole])
            use = mine[keep[mine]] if keep[mine].any() else mine
            points[hole] = np.median(centres[use], axis=0)
        return points

    @classmethod
    def live_judged_alone(cls, touches_of_hole: int, first: bool) -> bool:
        """A hole touched twice cannot tell which touch is off: only the later one is
        judged."""
        return not (touches_of_hole == 2 and first)
