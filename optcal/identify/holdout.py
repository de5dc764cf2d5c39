"""Validation on data a fit did not see: the fit without some rows (``Downdates``: one
linearised step from the full fit's solution, exact for the linearised problem), and what it
predicts for the rows it left out.

- ``Holdout.refit(held)``: the calibrated robot without the data rows ``held``;
  ``Holdout.points_without(held, rows)``: the probe points of data rows predicted by that
  fit, linearised about the full fit (exact for the linearised problem), for
  leave-one-hole-out of the hole spacing (``optcal.hole_spacing.leave_one_hole_out``);
- ``Holdout.points()``: the rows of the observations held out in folds within their groups
  (instrument points) dealt into folds, each fold predicted by the fit without it (the
  groups' nuisance fitted to the other rows' predicted points, the model fixed);
- ``Holdout.placements()``: leave-one-placement-out: each placement (plate placement or
  instrument set-up) predicted by the fit without it, against the nominal model predicting
  it the same way: whether the calibration holds away from where it was fitted.
"""

from __future__ import annotations

import numpy as np

from optcal.identify.downdate import Downdates
from optcal.identify.outcome import FitOutcome
from optcal.identify.problem import IdentificationProblem
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot

POINT_FOLDS = 5


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.asarray(values) ** 2))) if np.size(values) else 0.0


class Holdout:
    """Held-out predictions of one fit (its problem and outcome)."""

    def __init__(self, problem: IdentificationProblem, outcome: FitOutcome):
        self.problem, self.outcome = problem, outcome
        self.used = outcome.weights > 0
        self.downdates = Downdates(problem, outcome)
        self._row_index = np.full(len(problem.meas), -1)  # data row -> problem row
        self._row_index[problem.rows] = np.arange(problem.n_touches)

    def parameters_without(self, held: np.ndarray) -> np.ndarray:
        """The full parameter vector (P,) of the fit without the rows ``held`` (bool)."""
        x = self.outcome.x.copy()
        x[:self.problem.n_free] = self.downdates.without(held)
        return self.problem.parameters_of(x)

    def _held(self, held_rows: np.ndarray) -> np.ndarray:
        """The problem rows (bool) of the data rows ``held_rows``."""
        held = np.zeros(self.problem.n_touches, dtype=bool)
        index = self._row_index[np.asarray(held_rows, dtype=int)]
        held[index[index >= 0]] = True
        return held

    def refit(self, held_rows: np.ndarray) -> Robot:
        """The calibrated robot without the data rows ``held_rows`` (indices into the
        problem's measurements)."""
        return self.problem.robot.with_parameters(self.parameters_without(
            self._held(held_rows)))

    def points_without_each(self, helds: list[np.ndarray], rows: list[np.ndarray]
                            ) -> list[np.ndarray]:
        """``points_without`` for many (held rows, rows) at once, the downdates batched
        (``Downdates.without_each``)."""
        index = [self._row_index[np.asarray(r, dtype=int)] for r in rows]
        held_index = [self._row_index[np.asarray(h, dtype=int)] for h in helds]
        if any(np.any(i < 0) for i in index + held_index):
            return [self.points_without(h, r) for h, r in zip(helds, rows, strict=True)]
        steps = self.downdates.without_each(held_index) - self.outcome.x[:self.problem.n_free]
        every = np.concatenate(index)
        owner = np.repeat(np.arange(len(index)), [len(i) for i in index])
        moved = self.downdates.points[every] + np.einsum(
            "nkm,nm->nk", self.downdates.Jx[every], steps[owner])
        return np.split(moved, np.cumsum([len(i) for i in index])[:-1])

    def points_without(self, held_rows: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Probe points (k, 3) mm of the data rows ``rows`` by the fit without the data rows
        ``held_rows``: the full fit's points plus their Jacobian times the downdate's step
        (the linearised problem's exact answer); rows the fit did not use by the refit
        robot's forward kinematics."""
        rows = np.asarray(rows, dtype=int)
        index = self._row_index[rows]
        if np.any(index < 0):
            return sphere_positions(self.refit(held_rows), self.problem.meas.q[rows])
        step = self.downdates.without(self._held(held_rows)) \
            - self.outcome.x[:self.problem.n_free]
        return self.downdates.points[index] + self.downdates.Jx[index] @ step

    def predicted_residuals(self, positions: np.ndarray) -> np.ndarray:
        """Distances (N,) mm of the used rows' probe points ``positions`` (N, 3; any model,
        row by row) from the targets of their groups' nuisance fitted to them (the model
        fixed); NaN on the rows the fit did not use."""
        problem = self.problem
        out = np.full(problem.n_touches, np.nan)
        for o, s in zip(problem.observations, problem.observations.spans, strict=True):
            mine = np.flatnonzero(self.used[s])
            if mine.size:
                pos = positions[s][mine]
                out[s.start + mine] = np.linalg.norm(pos - o.subset(mine).fitted_targets(pos),
                                                     axis=1)
        return out

    def points(self, folds: int = POINT_FOLDS) -> dict | None:
        """The residuals (mm) of the rows held out in folds within their groups (instrument
        points, ``Observation.folds_within_groups``) when each is predicted by a fit that did
        not see it: the used rows of every group dealt into ``folds`` folds in turn (so a
        set-up keeps most of its points for its pose), each fold held out once; the held-out
        rows predicted with their group's nuisance fitted to the other rows."""
        problem = self.problem
        parts = [(o, s) for o, s in zip(problem.observations, problem.observations.spans,
                                        strict=True) if o.folds_within_groups]
        rows = np.concatenate([np.arange(s.start, s.stop)[self.used[s]] for _, s in parts]
                              or [np.zeros(0, int)])
        if rows.size < 2 * folds:
            return None
        fold = np.full(problem.n_touches, -1)
        fold[rows] = np.arange(rows.size) % folds
        held_norm, fold_rms = [], []
        for k in range(folds):
            start = len(held_norm)
            pos = problem.probe_points(self.parameters_without(fold == k))
            for o, s in parts:
                f = fold[s]
                predicted = o.fitted_targets(pos[s], (f >= 0) & (f != k))
                held = (f == k) & np.all(np.isfinite(predicted), axis=1) & o.position_rows()
                held_norm.append(np.linalg.norm(pos[s][held] - predicted[held], axis=1))
            held_in_fold = np.concatenate(held_norm[start:] or [np.zeros(0)])
            if held_in_fold.size:
                fold_rms.append(_rms(held_in_fold))
        held_norm = np.concatenate(held_norm)
        rows = rows[problem.observations.position_rows()[rows]]  # not an orientation's rows
        in_sample = np.linalg.norm(problem.residuals(self.outcome.x)[rows], axis=1)
        return {"folds": folds, "points": int(held_norm.size), "rms_mm": _rms(held_norm),
                "max_mm": float(held_norm.max()), "in_sample_rms_mm": _rms(in_sample),
                "fold_rms_mm": fold_rms}

    def placements(self) -> dict | None:
        """Leave-one-placement-out (None with fewer than 2 placements): per placement, the
        RMS distance (mm) of its rows from their targets predicted by the fit without it,
        by the nominal and by the full fit (each with the placement's nuisance fitted to the
        model's points)."""
        problem = self.problem
        placement = problem.meas.placement[problem.rows]
        names = list(dict.fromkeys(placement[self.used].tolist()))
        if len(names) < 2:
            return None
        masks = [placement == name for name in names]
        held_out = np.empty((problem.n_touches, 3))
        for rows in masks:  # each placement predicted by the fit without it
            held_out[rows] = problem.probe_points(self.parameters_without(rows), rows)
        residuals = {"held_out": self.predicted_residuals(held_out),
                     "nominal": self.predicted_residuals(problem.probe_points(problem.p0)),
                     "fitted": self.predicted_residuals(self.downdates.points)}
        rows_out = []
        for name, rows in zip(names, masks, strict=True):
            used = rows & self.used
            rows_out.append({"placement": str(name), "rows": int(used.sum())}
                            | {f"{k}_rms_mm": _rms(v[used]) for k, v in residuals.items()})
        held = np.array([r["held_out_rms_mm"] for r in rows_out])
        nominal = np.array([r["nominal_rms_mm"] for r in rows_out])
        return {"placements": rows_out, "held_out_rms_mm": float(held.mean()),
                "nominal_rms_mm": float(nominal.mean()),
                "worse_than_nominal": [r["placement"] for r in rows_out
                                       if r["held_out_rms_mm"] >= r["nominal_rms_mm"]]}
