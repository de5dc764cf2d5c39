"""The figures of a study: distributions per arm, STUDY.json, the printed tables (mm)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from optcal.study.trial import (
    Arm,
    OneBranch,
    PlannedTouches,
    RandomPlans,
    StudySpec,
    TrialOutcome,
)

FIGURES = ("workspace_rms", "plate_rms", "spacing_mean")
REGION_FIGURE = "region_rms"  # with a region (optcal study --region)
POSITION_FIGURES = ("workspace_rms", "plate_rms", REGION_FIGURE)  # the predicted ones
FIGURE_LABELS = {"workspace_rms": "workspace RMS", "plate_rms": "plate-region RMS",
                 "spacing_mean": "hole spacing (3rd touch), mean",
                 REGION_FIGURE: "region RMS"}
STATS = ("median", "p10", "p90", "mean")
CONFIDENCE = 0.95  # of the paired differences' intervals


def paired_difference(a_values, b_values) -> dict:
    """The mean paired difference b - a (mm) over the trials both completed, with its
    two-sided 95 % Student-t confidence interval: ``{"trials", "mean", "sd", "ci95",
    "width"}`` (the interval infinite below 2 pairs, None with none)."""
    from scipy.stats import t as student

    d = np.array([b - a for a, b in zip(a_values, b_values, strict=True)
                  if a is not None and b is not None], dtype=float)
    if d.size == 0:
        return {"trials": 0, "mean": None, "sd": None, "ci95": [None, None], "width": None}
    mean = float(d.mean())
    sd = float(d.std(ddof=1)) if d.size > 1 else math.inf
    half = float(student.ppf(0.5 + CONFIDENCE / 2, d.size - 1)) * sd / math.sqrt(d.size) \
        if d.size > 1 else math.inf
    return {"trials": int(d.size), "mean": mean, "sd": sd,
            "ci95": [mean - half, mean + half], "width": 2.0 * half}


def mean_interval(values) -> dict:
    """The mean of one arm's figure with its 95 % Student-t interval (as
    ``paired_difference`` against zero)."""
    return paired_difference([0.0] * len(values), values)


def distribution(values) -> dict[str, float | None]:
    """median, 10th and 90th percentiles (linear interpolation) and mean of ``values``
    (None entries left out; all None when nothing is left)."""
    x = np.array([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return dict.fromkeys(STATS)
    p10, median, p90 = np.percentile(x, [10.0, 50.0, 90.0])
    return {"median": float(median), "p10": float(p10), "p90": float(p90),
            "mean": float(x.mean())}


def kind_of(arm: Arm) -> str:
    """plan | random | one-branch."""
    match arm.touching:
        case PlannedTouches():
            return "plan"
        case RandomPlans():
            return "random"
        case OneBranch():
            return "one-branch"
    raise TypeError(f"unknown way of touching {arm.touching!r}")


def touch_count(arm: Arm, plate) -> int:
    """Touches per trial of an arm."""
    match arm.touching:
        case PlannedTouches(plan=plan):
            return int(sum(len(np.atleast_2d(q)) for q in plan.values()))
        case RandomPlans(counts=counts):
            return int(sum(counts.values()))
        case OneBranch(touches=touches, placements=placements):
            return touches * len(plate.hole_ids) * len(placements)
    raise TypeError(f"unknown way of touching {arm.touching!r}")


@dataclass(frozen=True)
class StudyResult:
    """The outcomes of every trial (sorted by arm, then trial) and the predictions.

    ``predicted`` maps an arm's name to the planner's prediction for it (or None).
    """

    spec: StudySpec
    trials: int
    outcomes: tuple[TrialOutcome, ...]
    predicted: Mapping[str, dict | None] = field(default_factory=dict)
    until: dict | None = None  # {"width_mm", "met"} of a study run until an interval

    @property
    def figures(self) -> tuple[str, ...]:
        """The figures of this study: FIGURES, and the region's with a region."""
        return FIGURES + ((REGION_FIGURE,) if self.spec.region_q is not None else ())

    def of_arm(self, arm: int) -> list[TrialOutcome]:
        """The outcomes of arm ``arm``, trial 0 first."""
        return [o for o in self.outcomes if o.arm == arm]

    def values(self, arm: int, figure: str) -> list[float | None]:
        """Per trial, one figure (mm; None for a failed trial)."""
        return [getattr(o, figure) for o in self.of_arm(arm)]

    def block(self, arm: int) -> dict:
        """The JSON block of one arm: the distributions, failures and per-trial values."""
        a = self.spec.arms[arm]
        out = self.of_arm(arm)
        doc = {"kind": kind_of(a), "label": a.label, "file": a.file,
               "touches": touch_count(a, self.spec.plate),
               "completed": sum(o.ok for o in out),
               "failed": [{"trial": o.k, "reason": o.error} for o in out if not o.ok]}
        if a.plate is not None:  # a candidate plate (--compare PLATE.yaml:PLAN.csv)
            doc["plate"] = a.plate.name
        for name in self.figures:
            doc[name] = distribution(self.values(arm, name))
        doc["values"] = {name: self.values(arm, name) for name in self.figures}
        return doc

    def to_dict(self) -> dict:
        """STUDY.json: engine independent, mm; a non-finite number
        (a singular prediction) is None."""
        s = self.spec
        doc = {"trials": self.trials, "seed": s.seed,
               "settings": {"robot": s.robot.name, "plate": s.plate.name,
                            **s.settings.to_dict(),
                            **({} if s.region is None else {"region": s.region})},
               "plan": self.block(0), "predicted": self.predicted.get(s.arms[0].name)}
        for k, arm in enumerate(s.arms[1:], start=1):
            doc[arm.name] = {**self.block(k), "predicted": self.predicted.get(arm.name)}
        if len(s.arms) > 1:
            doc["pairs"] = self.pairs()
        if self.until is not None:
            doc["until"] = self.until
        return _finite_or_none(doc)

    @property
    def paired_figures(self) -> tuple[str, ...]:
        """The position figures compared pair by pair."""
        return tuple(f for f in self.figures if f in POSITION_FIGURES)

    def pairs(self) -> list[dict]:
        """Every pair of arms (a before b), per position figure the paired difference
        b - a over the same true robots (``paired_difference``), mm."""
        arms = self.spec.arms
        out = []
        for i in range(len(arms)):
            for j in range(i + 1, len(arms)):
                doc = {"a": arms[i].name, "b": arms[j].name, "a_label": arms[i].label,
                       "b_label": arms[j].label}
                for figure in self.paired_figures:
                    doc[figure] = paired_difference(self.values(i, figure),
                                                    self.values(j, figure))
                out.append(doc)
        return out

    def widest_interval(self) -> float:
        """The widest 95 % interval (mm) of the pairs' differences, or with one arm of its
        figures' means: what ``--until`` narrows."""
        if len(self.spec.arms) > 1:
            return max(p[f]["width"] if p[f]["width"] is not None else math.inf
                       for p in self.pairs() for f in self.paired_figures)
        widths = [mean_interval([v for v in self.values(0, f) if v is not None])["width"]
                  for f in self.paired_figures]
        return max(math.inf if w is None else w for w in widths)

    def table(self) -> str:
        """The distributions of every arm, then predicted against confirmed."""
        s = self.spec
        st = s.settings
        rounding = "" if st.joint_decimals is None else \
            f", readings to {st.joint_decimals} decimals"
        lines = [f"{self.trials} simulated calibrations per arm, seed {s.seed}: errors "
                 f"'{st.preset.value}' x {st.error_scale:g}, seat noise {st.seat_noise_mm:g} "
                 f"mm, joint noise {st.joint_noise:g} deg{rounding}",
                 f"{'error after calibration (mm)':<34}{'median':>10}{'p10':>10}{'p90':>10}"
                 f"{'mean':>10}"]
        for k, arm in enumerate(s.arms):
            block = self.block(k)
            failed = f", {len(block['failed'])} failed" if block["failed"] else ""
            lines.append(f"{arm.label} ({block['touches']} touches, "
                         f"{block['completed']} trials{failed})")
            for name in self.figures:
                d = block[name]
                lines.append(f"  {FIGURE_LABELS[name]:<32}"
                             + "".join(f"{_num(d[k]):>10}" for k in STATS))
        if len(s.arms) > 1:
            first, second = self.block(0), self.block(1)
            ratios = [f"{FIGURE_LABELS[f].split(' RMS')[0]} "
                      f"{_ratio(first[f]['median'], second[f]['median'])}"
                      for f in self.figures if f in POSITION_FIGURES]
            lines.append(f"{s.arms[0].label} / {s.arms[1].label}, medians: "
                         + ", ".join(ratios))
        if len(s.arms) > 1:
            lines.append(f"paired differences (b - a, the same true robots; mean and "
                         f"{CONFIDENCE:.0%} interval, mm):")
            for p in self.pairs():
                figures = ", ".join(
                    f"{FIGURE_LABELS[f].split(' RMS')[0]} {_signed(p[f]['mean'])} "
                    f"[{_signed(p[f]['ci95'][0])}, {_signed(p[f]['ci95'][1])}]"
                    for f in self.paired_figures)
                count = p[self.paired_figures[0]]["trials"]
                lines.append(f"  {p['b_label']} - {p['a_label']} ({count} pairs): {figures}")
        if self.until is not None:
            met = "met" if self.until["met"] else "NOT met (--trials reached)"
            lines.append(f"until every interval is narrower than {self.until['width_mm']:g} "
                         f"mm: {met} at {self.trials} trials per arm")
        for k in range(len(s.arms)):
            lines += self.comparison(k)
        return "\n".join(lines)

    def comparison(self, arm: int) -> list[str]:
        """Predicted against confirmed (median and mean) for one arm, if predicted."""
        a = self.spec.arms[arm]
        pred = self.predicted.get(a.name)
        if not pred:
            return []
        block = self.block(arm)
        lines = [f"predicted vs confirmed, {a.label} (mm):",
                 f"  {'':<28}{'predicted':>11}{'confirmed':>11}{'ratio':>8}"]
        for name in [f for f in self.figures if f in POSITION_FIGURES and pred.get(f)]:
            for stat in ("median", "mean"):
                p, c = pred[name][stat], block[name][stat]
                lines.append(f"  {FIGURE_LABELS[name] + ', ' + stat:<28}{_num(p):>11}"
                             f"{_num(c):>11}{_ratio(c, p):>8}")
        return lines


def _finite_or_none(obj):
    """The document with every non-finite float replaced by None (JSON has no inf)."""
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _signed(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.4f}"


def _num(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.4f}"


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or not b or not math.isfinite(a / b):
        return "-"
    return f"{a / b:.3f}"
