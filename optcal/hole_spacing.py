"""The seed paper's validation figure: hole spacing seen through a robot model.

For every placement and every pair of adjacent holes of the plate (``Plate.adjacent_pairs``:
neighbours along a plate axis with no hole between), the sphere centres of both holes are
computed with a robot model from the recorded joint values, in two ways:

- ``third``: from each hole's 3rd touch (the last one when a hole has fewer than 3);
- ``mean``: from all of the hole's touches averaged;

and the figure is ``| |c_a - c_b| - s_ab |`` (mm), s_ab the known spacing of the holes on the
plate (the seated centres are offset equally, so their spacing is the holes'). Touches of a
hole are ordered by their ``touch`` number when every one has a number, else by file order.

``validate`` gives the figures before (nominal robot) and after (calibrated robot) in the
"validation" section of the identification result. Because a fit that used the
plate pattern has seen the spacing, ``leave_one_hole_out`` refits without each hole in turn
(through a callable the caller provides) and evaluates the pairs involving that hole with
the model that never saw it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot


class ValidationWarning(UserWarning):
    """The validation figure could not be computed for some (or all) hole pairs."""


@dataclass(frozen=True)
class Stat:
    """Mean and max of absolute spacing errors, mm (None when there is no pair)."""

    mean: float | None
    max: float | None

    @classmethod
    def of(cls, values) -> Stat:
        values = np.asarray(list(values), dtype=float)
        if values.size == 0:
            return cls(None, None)
        return cls(float(values.mean()), float(values.max()))

    def to_dict(self) -> dict:
        return {"mean": self.mean, "max": self.max}


@dataclass(frozen=True)
class PairSpacing:
    """One adjacent pair of one placement, seen through one robot model (mm)."""

    placement: str
    hole_a: str
    hole_b: str
    spacing_mm: float  # known, from the plate file
    distance_third_mm: float  # between the centres from the 3rd touches
    distance_mean_mm: float  # between the centres from all touches averaged

    @property
    def third_mm(self) -> float:
        """Absolute spacing error of the 3rd-touch centres."""
        return abs(self.distance_third_mm - self.spacing_mm)

    @property
    def mean_mm(self) -> float:
        """Absolute spacing error of the averaged centres."""
        return abs(self.distance_mean_mm - self.spacing_mm)

    @property
    def key(self) -> tuple[str, str, str]:
        return self.placement, self.hole_a, self.hole_b


@dataclass(frozen=True)
class SpacingFigures:
    """The spacing figure of every adjacent pair present in the data, for one robot."""

    pairs: tuple[PairSpacing, ...]
    warnings: tuple[str, ...] = ()

    @property
    def third(self) -> Stat:
        return Stat.of(p.third_mm for p in self.pairs)

    @property
    def mean(self) -> Stat:
        return Stat.of(p.mean_mm for p in self.pairs)


def hole_touch_rows(meas: Measurements) -> dict[tuple[str, str], np.ndarray]:
    """Row indices of each (placement, hole), in touch order (see the module docstring)."""
    out = {}
    for placement, hole, rows in meas.groups():
        touch = meas.touch[rows]
        if np.all(np.isfinite(touch)):
            rows = rows[np.argsort(touch, kind="stable")]
        out[(placement, hole)] = rows
    return out


def hole_centres(robot: Robot, meas: Measurements
                 ) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """Per (placement, hole): the sphere centre (3,) mm of the 3rd touch (the last one when
    there are fewer) and the mean (3,) mm of all touches, with ``robot``."""
    positions = sphere_positions(robot, meas.q) if len(meas) else np.zeros((0, 3))
    out = {}
    for key, rows in hole_touch_rows(meas).items():
        pts = positions[rows]
        out[key] = (pts[min(2, len(pts) - 1)], pts.mean(axis=0))
    return out


def _centres(robot: Robot, meas: Measurements, rows_of: dict
             ) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """``hole_centres`` of the holes ``rows_of`` ({(placement, hole): rows in touch order})
    only."""
    rows = np.concatenate(list(rows_of.values()))
    positions = dict(zip(rows.tolist(), sphere_positions(robot, meas.q[rows]), strict=True))
    return _centres_of(positions, rows_of)


def _centres_of(positions: dict[int, np.ndarray], rows_of: dict
                ) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """The 3rd-touch and mean centres of the holes ``rows_of`` from {row: point}."""
    out = {}
    for key, idx in rows_of.items():
        pts = np.array([positions[i] for i in idx.tolist()])
        out[key] = (pts[min(2, len(pts) - 1)], pts.mean(axis=0))
    return out


def _pairs_in_data(meas: Measurements, plate: Plate, holes: set[tuple[str, str]]
                   ) -> tuple[list[tuple[str, str, str]], list[str]]:
    pairs, notes = [], []
    for placement in dict.fromkeys(pl for pl, _, _ in meas.groups()):  # touch placements
        missing = []
        for a, b in plate.adjacent_pairs():
            if (placement, a) in holes and (placement, b) in holes:
                pairs.append((placement, a, b))
            else:
                missing.append(f"{a}-{b}")
        if missing:
            notes.append(f"placement {placement}: adjacent pair(s) {', '.join(missing)} "
                         "left out of the spacing figure (a hole has no touch)")
    return pairs, notes


def spacing_figures(robot: Robot, meas: Measurements, plate: Plate | None) -> SpacingFigures:
    """The spacing figure of every adjacent pair of holes in the data, seen through ``robot``.

    Without a plate there is no known spacing: no pairs, and a ``ValidationWarning`` (none
    when the data have no touches at all). Pairs with a hole that has no touch in a placement
    are left out, with a warning.
    """
    if not meas.groups():
        return SpacingFigures(pairs=())
    if plate is None:
        note = "no plate file: the hole-spacing figure needs the known hole pattern"
        warnings.warn(note, ValidationWarning, stacklevel=2)
        return SpacingFigures(pairs=(), warnings=(note,))
    centres = hole_centres(robot, meas)
    keys, notes = _pairs_in_data(meas, plate, set(centres))
    if not keys:
        notes.append("no adjacent pair of holes was touched: no spacing figure")
    for note in notes:
        warnings.warn(note, ValidationWarning, stacklevel=2)
    pairs = tuple(_pair(robot_centres=centres, plate=plate, key=k) for k in keys)
    return SpacingFigures(pairs=pairs, warnings=tuple(notes))


def _pair(robot_centres, plate: Plate, key: tuple[str, str, str]) -> PairSpacing:
    placement, a, b = key
    third_a, mean_a = robot_centres[(placement, a)]
    third_b, mean_b = robot_centres[(placement, b)]
    spacing = math.dist(plate.holes[b], plate.holes[a])
    return PairSpacing(placement=placement, hole_a=a, hole_b=b, spacing_mm=spacing,
                       distance_third_mm=math.dist(third_b.tolist(), third_a.tolist()),
                       distance_mean_mm=math.dist(mean_b.tolist(), mean_a.tolist()))


# --------------------------------------------------------------------- leave one hole out
@dataclass(frozen=True)
class HeldOutPair:
    """A pair's spacing figure with the model refitted without ``held_out`` (a hole of the
    pair, in the pair's placement)."""

    held_out: str
    pair: PairSpacing


@dataclass(frozen=True)
class LeaveOneOut:
    """Spacing figures of the pairs involving each held-out hole, each seen through the
    model refitted without that hole. A pair appears once per hole of it that was held out
    (twice when both holes were)."""

    entries: tuple[HeldOutPair, ...]
    refits: int

    @property
    def third(self) -> Stat:
        return Stat.of(e.pair.third_mm for e in self.entries)

    @property
    def mean(self) -> Stat:
        return Stat.of(e.pair.mean_mm for e in self.entries)

    def per_pair(self, key: tuple[str, str, str]) -> tuple[float | None, float | None]:
        """(third, mean) figures of one pair averaged over its held-out folds, mm."""
        index = self.__dict__.get("_by_key")  # immutable: the index is built once
        if index is None:
            index = {}
            for e in self.entries:
                index.setdefault(e.pair.key, []).append(e.pair)
            object.__setattr__(self, "_by_key", index)
        found = index.get(key)
        if not found:
            return None, None
        return (float(np.mean([p.third_mm for p in found])),
                float(np.mean([p.mean_mm for p in found])))


Refit = Callable[[np.ndarray], Robot]
Points = Callable[[list[np.ndarray], list[np.ndarray]], list[np.ndarray]]


def leave_one_hole_out(meas: Measurements, plate: Plate, refit: Refit | None = None,
                       progress: Callable[[int, int], None] | None = None,
                       points: Points | None = None) -> LeaveOneOut:
    """Refit without each hole in turn and evaluate the pairs that involve it.

    Parameters
    ----------
    meas : all touches (the data the full fit used).
    plate : the plate (its adjacent pairs and known spacings).
    refit : ``refit(held) -> Robot``: the calibrated robot identified without the rows
        ``held`` (indices into ``meas``: one hole of one placement), with the same options as
        the full fit. Called once per (placement, hole) that belongs to an adjacent pair
        present in the data.
    progress : optional ``progress(done, total)`` after each refit.
    points : instead of ``refit``, ``points(helds, rows) -> [(k, 3), ...]``: for each held
        set, the sphere centres (mm) of the data rows ``rows[i]`` by the fit without the rows
        ``helds[i]``, all at once (``optcal.identify.holdout.Holdout.points_without_each``).

    Returns
    -------
    LeaveOneOut. The held-out hole's centres are computed from its own touches with the
    refitted model, the partner's likewise (the partner was in the refit's data).
    """
    rows_of = hole_touch_rows(meas)
    keys, _ = _pairs_in_data(meas, plate, set(rows_of))
    targets = list(dict.fromkeys([(pl, h) for pl, a, b in keys for h in (a, b)]))
    pairs_of: dict[tuple[str, str], list] = {}
    for key in keys:
        for h in key[1:]:
            pairs_of.setdefault((key[0], h), []).append(key)
    if (refit is None) == (points is None):
        raise ValueError("give one of refit and points")
    needs = [{(pl, h): rows_of[(pl, h)] for pl, a, b in pairs_of[t] for h in (a, b)}
             for t in targets]
    predicted = None
    if points is not None:
        wanted = [np.concatenate(list(n.values())) for n in needs]
        predicted = points([rows_of[t] for t in targets], wanted)
    entries = []
    for done, (placement, hole) in enumerate(targets, start=1):
        mine, needed = pairs_of[(placement, hole)], needs[done - 1]
        if predicted is None:
            centres = _centres(refit(rows_of[(placement, hole)]), meas, needed)
        else:  # the predicted points come hole after hole, in the order of ``needed``
            parts = np.split(predicted[done - 1],
                             np.cumsum([len(r) for r in needed.values()])[:-1])
            centres = {key: (pts[min(2, len(pts) - 1)], pts.mean(axis=0))
                       for key, pts in zip(needed, parts, strict=True)}
        entries += [HeldOutPair(held_out=hole, pair=_pair(centres, plate, key))
                    for key in mine]
        if progress is not None:
            progress(done, len(targets))
    return LeaveOneOut(entries=tuple(entries), refits=len(targets))


# --------------------------------------------------------------------- before / after
@dataclass(frozen=True)
class Validation:
    """Spacing figures before (nominal) and after (calibrated), and optionally leave-one-out.
    ``to_dict()`` is the "validation" section of the identification result."""

    before: SpacingFigures
    after: SpacingFigures
    leave_one_out: LeaveOneOut | None = None

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(self.before.warnings + self.after.warnings))

    def to_dict(self) -> dict:
        after = {p.key: p for p in self.after.pairs}
        pairs = []
        for p in self.before.pairs:
            q = after[p.key]
            row = {"placement": p.placement, "hole_a": p.hole_a, "hole_b": p.hole_b,
                   "spacing_mm": p.spacing_mm,
                   "before_third_mm": p.third_mm, "after_third_mm": q.third_mm,
                   "before_mean_mm": p.mean_mm, "after_mean_mm": q.mean_mm}
            if self.leave_one_out is not None:
                third, mean = self.leave_one_out.per_pair(p.key)
                row["leave_one_out_third_mm"] = third
                row["leave_one_out_mean_mm"] = mean
            pairs.append(row)
        loo = self.leave_one_out
        summary = {"before_third": self.before.third.to_dict(),
                   "after_third": self.after.third.to_dict(),
                   "before_mean": self.before.mean.to_dict(),
                   "after_mean": self.after.mean.to_dict(),
                   "leave_one_out_after": None if loo is None else loo.third.to_dict(),
                   "leave_one_out_after_mean": None if loo is None else loo.mean.to_dict()}
        return {"pairs": pairs, "summary": summary}

    def table(self) -> str:
        """The per-pair figures as a text table (mm)."""
        lines = [f"{'pl':<4}{'pair':<8}{'spacing':>9}{'before 3rd':>12}{'after 3rd':>11}"
                 f"{'before avg':>12}{'after avg':>11}"]
        for row in self.to_dict()["pairs"]:
            lines.append(f"{row['placement']:<4}{row['hole_a'] + '-' + row['hole_b']:<8}"
                         f"{row['spacing_mm']:>9.3f}{row['before_third_mm']:>12.4f}"
                         f"{row['after_third_mm']:>11.4f}{row['before_mean_mm']:>12.4f}"
                         f"{row['after_mean_mm']:>11.4f}")
        s = self.to_dict()["summary"]
        if self.before.pairs:
            lines.append(f"mean{'':<17}{s['before_third']['mean']:>12.4f}"
                         f"{s['after_third']['mean']:>11.4f}{s['before_mean']['mean']:>12.4f}"
                         f"{s['after_mean']['mean']:>11.4f}")
            lines.append(f"max{'':<18}{s['before_third']['max']:>12.4f}"
                         f"{s['after_third']['max']:>11.4f}{s['before_mean']['max']:>12.4f}"
                         f"{s['after_mean']['max']:>11.4f}")
        if self.leave_one_out is not None and self.leave_one_out.entries:
            t, m = self.leave_one_out.third, self.leave_one_out.mean
            lines.append(f"leave one hole out ({self.leave_one_out.refits} refits): 3rd touch "
                         f"mean {t.mean:.4f} max {t.max:.4f}; averaged mean {m.mean:.4f} "
                         f"max {m.max:.4f}")
        return "\n".join(lines)


def validate(nominal: Robot, calibrated: Robot, meas: Measurements, plate: Plate | None,
             leave_one_out: LeaveOneOut | None = None) -> Validation:
    """Spacing figures before (``nominal``) and after (``calibrated``) on the same touches.

    ``leave_one_out`` (from ``leave_one_hole_out``) is attached as given.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidationWarning)
        before = spacing_figures(nominal, meas, plate)
        after = spacing_figures(calibrated, meas, plate)
    for message, category in dict.fromkeys((str(w.message), w.category) for w in caught):
        warnings.warn(message, category, stacklevel=2)
    return Validation(before=before, after=after, leave_one_out=leave_one_out)
