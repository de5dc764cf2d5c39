"""Checking every recorded touch against the others, so that a bad one is re-touched at once.

Two stages, both recomputed from all readings whenever one arrives (so a bad touch found late
is flagged too, and the flags after a restart are the same as before it):

1. **coarse**, on the nominal model (a few mm off): a touch's sphere centre against the other
   touches of its placement. With the plate, every touch gives the placement's offset
   ``c - R s_hole`` (R the plate file's placement rotation, s the hole's seated point), and a
   touch whose offset is farther from the median of the others' than ``COARSE_TOLERANCE_MM``
   (or ``COARSE_SPREAD`` times the median of those distances, for a robot far off its
   nominal) is flagged; without the plate, the same with the other touches of its hole
   (each kind's ``live_coarse``, ``optcal.observations``).
   This catches a wrong hole, a mistyped reading, a probe far from its seat.
2. **fit**, once a placement has enough touches (every hole twice, or ``FIT_MIN_TOUCHES``): a
   quick identification (``optcal.identify.identify``, method ``lm``, no validation, with
   the plate when there is one) of the placements that have them, then each of their
   touches' sphere centre on the calibrated model against the calibrated hole points (the
   plate pattern rigidly fitted to the placement's touches, or each hole's median). The limit
   is ``OUTLIER_SIGMA`` times the noise (per axis, from the median distance; times sqrt 3
   for a distance), at least ``FLOOR_MM``. Touches beyond it are left out of the fit and of
   the hole points and the fit is made again (a fit of few touches partly absorbs a bad one,
   which then hides itself and drags its neighbours over the limit), so that each is judged
   by a fit that did not use it. A placement that has too few touches for the fit yet is
   judged on the fit's model all the same: the coarse test, then its touches against hole
   points fitted to them alone (at least the fit's limit).

A flagged touch that lies much nearer another hole's point (within ``WRONG_HOLE_RATIO`` of
its distance to its own) was probably recorded under the wrong hole, and its reason says so.

Face touches (the probe resting on a face) are judged apart: once a face has
``FACE_MIN_TOUCHES`` earlier touches at a placement that span a plane (not on one line), a
touch whose sphere centre is farther from their best plane than ``FACE_TOLERANCE_MM`` on the
nominal model (``FACE_FIT_TOLERANCE_MM`` on the quick fit's model of the hole touches, once
there is one), or ``COARSE_SPREAD`` times their RMS distance from it, is flagged: the probe
did not rest on the face, or a reading is wrong.
"""

from __future__ import annotations

import enum
import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.capture.plan import TouchKey, face_of, key_dict
from optcal.exceptions import OptcalError
from optcal.files.plate import Plate
from optcal.model.priors import PriorSpec, ToleranceClass
from optcal.model.robot import Robot
from optcal.observations import touch_kind

COARSE_TOLERANCE_MM = 10.0  # sphere centres on the nominal: industrial arms are 1-3 mm off
COARSE_SPREAD = 4.0  # ... and at least 4 times the median distance (a robot far off its nominal)
FIT_MIN_TOUCHES = 10  # touches of a placement before it enters the quick fit
FLOOR_MM = 0.2  # smallest distance flagged after the quick fit
OUTLIER_SIGMA = 5.0  # as optcal.identify flags outliers
MAX_REFITS = 3
CHI3_MEDIAN = 1.5382  # median of the length of a 3D standard normal vector
WRONG_HOLE_RATIO = 0.2
FACE_MIN_TOUCHES = 3  # earlier touches of a face that define its plane
FACE_TOLERANCE_MM = 5.0  # a touch this far off that plane (nominal sphere centres) is flagged
FACE_FIT_TOLERANCE_MM = 0.5  # ... on the quick fit's model, once there is one
FACE_MIN_SPAN_MM = 2.0  # RMS spread across the earlier touches' line below which no plane


class Stage(enum.Enum):
    """Which model judged a touch."""

    COARSE = "coarse"  # the nominal model, or the quick fit's for a placement not in it
    FIT = "fit"


class FlagKind(enum.Enum):
    BAD_SEAT = "bad_seat"
    WRONG_HOLE = "wrong_hole"
    OFF_PLAN = "off_plan"  # near no planned touch (judged by the capture session)
    OFF_FACE = "off_face"  # off the plane of its face's earlier touches


@dataclass(frozen=True)
class Reading:
    """A recorded touch: its key, plan order and joint values (internal units, rad/mm)."""

    placement: str
    hole: str
    touch: int
    order: int
    q: np.ndarray

    @property
    def key(self) -> TouchKey:
        return (self.placement, self.hole, self.touch)


@dataclass(frozen=True)
class Flag:
    """Why a touch should be re-touched. Distances in mm."""

    key: TouchKey
    kind: FlagKind
    stage: Stage
    distance_mm: float
    limit_mm: float
    better_hole: str | None
    reason: str

    def to_dict(self) -> dict:
        return {**key_dict(self.key), "kind": self.kind.value,
                "stage": self.stage.value, "distance_mm": self.distance_mm,
                "limit_mm": self.limit_mm, "better_hole": self.better_hole,
                "reason": self.reason}


@dataclass(frozen=True)
class CheckReport:
    """Flags by touch, and what the quick fit saw.

    ``fitted`` are the placements judged by the quick fit, ``model`` its calibrated robot
    (None before), ``limit_mm`` its flagging distance, ``note`` why there is no fit yet."""

    flags: dict[TouchKey, Flag]
    fitted: tuple[str, ...]
    model: Robot | None
    limit_mm: float | None
    note: str | None

    def to_dict(self) -> dict:
        return {"fitted_placements": list(self.fitted), "limit_mm": self.limit_mm,
                "note": self.note}


def check_readings(nominal: Robot, plate: Plate | None, readings: list[Reading]
                   ) -> CheckReport:
    """Flag the touches among ``readings`` that are inconsistent with the others: the hole
    touches against each other, each face touch against its face's earlier touches."""
    readings = sorted(readings, key=lambda r: r.order)
    faces = [r for r in readings if face_of(r.hole)]
    report = _check_holes(nominal, plate, [r for r in readings if not face_of(r.hole)])
    if not faces:
        return report
    judged = face_flags(nominal, faces) if report.model is None else \
        face_flags(report.model, faces, FACE_FIT_TOLERANCE_MM, Stage.FIT)
    flags = {**report.flags, **judged}
    order = {r.key: r.order for r in readings}
    return replace(report, flags=dict(sorted(flags.items(), key=lambda f: order[f[0]])))


def face_flags(model: Robot, readings: list[Reading], tolerance_mm: float = FACE_TOLERANCE_MM,
               stage: Stage = Stage.COARSE) -> dict[TouchKey, Flag]:
    """The flags of face touches (``readings`` in plan order): each touch against the best
    plane of its face's earlier unflagged touches at its placement (sphere centres on
    ``model``), once there are ``FACE_MIN_TOUCHES`` of them spanning a plane; flagged
    beyond ``tolerance_mm`` (or ``COARSE_SPREAD`` times their RMS distance from it)."""
    centres = _centres(model, readings)
    flags: dict[TouchKey, Flag] = {}
    earlier: dict[tuple[str, str], list[int]] = {}
    for k, reading in enumerate(readings):
        group = earlier.setdefault((reading.placement, reading.hole), [])
        plane = _best_plane(centres[group]) if len(group) >= FACE_MIN_TOUCHES else None
        if plane is not None:
            normal, point, rms = plane
            distance = abs(float(normal @ (centres[k] - point)))
            limit = max(tolerance_mm, COARSE_SPREAD * rms)
            if distance > limit:
                face = face_of(reading.hole)
                reason = (f"its sphere centre is {_mm(distance)} off the plane the earlier "
                          f"touches of face {face} define (limit {_mm(limit)}): the probe "
                          "did not rest on the face or a reading is wrong (a mistyped "
                          "digit?); rest it on the face and touch again")
                flags[reading.key] = Flag(reading.key, FlagKind.OFF_FACE, stage,
                                          distance, limit, None, reason)
                continue
        group.append(k)
    return flags


def _best_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float] | None:
    """(unit normal, centroid, RMS distance) of the best plane through points (k, 3) mm;
    None when they lie on one line (spread across it under ``FACE_MIN_SPAN_MM``)."""
    centroid = points.mean(axis=0)
    _, s, vt = np.linalg.svd(points - centroid, full_matrices=False)
    if len(s) < 3 or s[1] / math.sqrt(len(points)) < FACE_MIN_SPAN_MM:
        return None
    return vt[2], centroid, float(s[2] / math.sqrt(len(points)))


def _check_holes(nominal: Robot, plate: Plate | None, readings: list[Reading]
                 ) -> CheckReport:
    """The flags of hole touches (in plan order)."""
    flags = _coarse_flags(nominal, plate, readings)
    fit_rows = _fit_rows(plate, readings, flags)
    if not fit_rows:
        return CheckReport(flags, (), None, None, "the quick fit starts once a placement has "
                           f"every hole touched twice or {FIT_MIN_TOUCHES} touches")
    try:
        model, limit, fit_flags = _judge_fitted(nominal, plate, readings, fit_rows)
    except (OptcalError, ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        # the recording goes on with the coarse checks; the page shows why
        return CheckReport(flags, (), None, None, "quick fit failed: "
                           + (" ".join(str(exc).split()) or type(exc).__name__))
    fitted = tuple(dict.fromkeys(readings[k].placement for k in fit_rows))
    flags = dict(fit_flags)  # the fit judges its placements again, the others below
    for name in dict.fromkeys(r.placement for r in readings):
        if name not in fitted:  # on the calibrated model, nearer the truth than the nominal
            rows = [r for r in readings if r.placement == name]
            coarse = _coarse_flags(model, plate, rows)
            flags.update(coarse)
            for key, flag in _judge_on_model(model, plate, rows, set(coarse), limit).items():
                flags.setdefault(key, flag)
    return CheckReport(flags, fitted, model, limit, None)


def _judge_fitted(nominal: Robot, plate: Plate | None, readings: list[Reading],
                  fit_rows: list[int]) -> tuple[Robot, float, dict[TouchKey, Flag]]:
    """The quick fit of ``fit_rows`` and the flags of every touch of its placements.

    The touches beyond the limit are left out and the fit is made again (up to
    ``MAX_REFITS`` times), so that a bad touch, which a fit of few touches partly absorbs,
    neither hides itself nor drags its neighbours over the limit."""
    meas = measurements_of(nominal, readings)
    fitted = set(readings[k].placement for k in fit_rows)
    judged = [r for r in readings if r.placement in fitted]
    # the coarse flags of these placements are not in the fit, nor in the hole points
    left_out = {r.key for r in judged} - {readings[k].key for k in fit_rows}
    for _ in range(MAX_REFITS + 1):
        rows = [k for k in fit_rows if readings[k].key not in left_out]
        model = _quick_fit(nominal, plate, meas.subset(np.array(rows)))
        distances, points, limit, over = _over_limit(model, plate, judged, left_out, FLOOR_MM)
        remaining = sum(readings[k].key not in over | left_out for k in fit_rows)
        if over <= left_out or remaining < len(fit_rows) / 2:
            break  # nothing new beyond the limit (or too much of it: keep this fit)
        left_out |= over
    return model, limit, _fit_flags(model, plate, judged, distances, points, limit)


def _judge_on_model(model: Robot, plate: Plate | None, rows: list[Reading],
                    left_out: set[TouchKey], floor: float) -> dict[TouchKey, Flag]:
    """Flags of a placement that is not in the quick fit yet, judged on the fit's model
    (its hole points fitted to its own touches, left out beyond the limit in turn)."""
    if len(rows) < 3:
        return {}
    left_out = set(left_out)
    for _ in range(MAX_REFITS + 1):
        distances, points, limit, over = _over_limit(model, plate, rows, left_out, floor)
        if over <= left_out or len(rows) - len(over | left_out) < 3:
            break
        left_out |= over
    return _fit_flags(model, plate, rows, distances, points, limit)


def _over_limit(model: Robot, plate: Plate | None, judged: list[Reading],
                left_out: set[TouchKey], floor: float):
    """Distances of the touches from their holes' points on ``model`` (points fitted without
    ``left_out``), the hole points, the limit (``OUTLIER_SIGMA`` times the noise from the
    median distance of the touches used, at least ``floor``) and the touches beyond it."""
    distances, points = _distances(model, plate, judged, left_out)
    used = [d for r, d in zip(judged, distances, strict=True) if r.key not in left_out]
    noise = float(np.median(used)) / CHI3_MEDIAN if used else 0.0
    limit = max(floor, OUTLIER_SIGMA * math.sqrt(3.0) * noise)
    over = {r.key for r, d in zip(judged, distances, strict=True) if d > limit}
    return distances, points, limit, over


def _fit_flags(model: Robot, plate: Plate | None, judged: list[Reading],
               distances: np.ndarray, points: dict, limit: float) -> dict[TouchKey, Flag]:
    flags = {}
    centres = _centres(model, judged)
    for k, reading in enumerate(judged):
        if distances[k] > limit and not _pair_earlier(judged, k, plate):
            flags[reading.key] = _flag(reading, Stage.FIT, centres[k], float(distances[k]),
                                       limit, points[reading.placement])
    return flags


# --------------------------------------------------------------------- coarse stage
def _coarse_flags(model: Robot, plate: Plate | None, readings: list[Reading],
                  placements: set[str] | None = None) -> dict[TouchKey, Flag]:
    """Coarse flags of the touches of ``placements`` (default all) on ``model``."""
    from optcal.model.kinematics import sphere_positions

    if not readings:
        return {}
    centres = sphere_positions(model, np.array([r.q for r in readings]))
    flags: dict[TouchKey, Flag] = {}
    for name in dict.fromkeys(r.placement for r in readings):
        if placements is not None and name not in placements:
            continue
        rows = [k for k, r in enumerate(readings) if r.placement == name]
        mine = [readings[k] for k in rows]
        flags.update(_coarse_placement(plate, mine, centres[rows]))
    return flags


def _coarse_placement(plate: Plate | None, rows: list[Reading], centres: np.ndarray
                      ) -> dict[TouchKey, Flag]:
    """Coarse flags of one placement's touches (``centres`` (N, 3) on the model)."""
    offsets, groups, points_of = touch_kind(plate).live_coarse(
        plate, rows[0].placement, [r.hole for r in rows], centres)
    references = {}
    for group in groups:
        for k in group:
            ref = _reference(offsets, [o for o in group if o != k], later_than=k)
            if ref is not None:
                references[k] = ref
    if not references:
        return {}
    distances = {k: float(np.linalg.norm(offsets[k] - ref)) for k, ref in references.items()}
    limit = max(COARSE_TOLERANCE_MM, COARSE_SPREAD * float(np.median(list(distances.values()))))
    flags = {}
    for k, distance in distances.items():
        if distance > limit:
            flags[rows[k].key] = _flag(rows[k], Stage.COARSE, centres[k], distance, limit,
                                       points_of(references[k]))
    return flags


def _reference(offsets: np.ndarray, others: list[int], later_than: int) -> np.ndarray | None:
    """The median of the other touches' offsets (two or more); with one other, only the
    later of the two is judged against the earlier."""
    if len(others) >= 2:
        return np.median(offsets[others], axis=0)
    if len(others) == 1 and others[0] < later_than:
        return offsets[others[0]]
    return None


# --------------------------------------------------------------------- fit stage
def _fit_rows(plate: Plate | None, readings: list[Reading], flags: dict) -> list[int]:
    """Rows of the placements with enough touches, less the coarse flags (and what the
    touches' kind leaves out of a fit, ``Observation.live_fit_rows``)."""
    kind = touch_kind(plate)
    out = []
    for name in dict.fromkeys(r.placement for r in readings):
        rows = [k for k, r in enumerate(readings) if r.placement == name
                and r.key not in flags]
        out += [rows[j] for j in kind.live_fit_rows(plate, [readings[k].hole for k in rows],
                                                     FIT_MIN_TOUCHES)]
    return out


def _quick_fit(nominal: Robot, plate: Plate | None, meas) -> Robot:
    """The calibrated robot of a quick identification (``lm``, geometry only, a fixed prior,
    no validation; the touches beyond the outlier threshold excluded, not chosen)."""
    from optcal.identify import identify

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(nominal, meas, plate, validation=False, method="lm", terms=(),
                        choose_loss=False, prior_class=_quick_prior_class(nominal)).robot


def _quick_prior_class(nominal: Robot) -> str:
    """The quick fit's prior: the robot file's class, but a fixed one where that is the
    estimated prior (a few touches estimate no scales; the check needs a steady fit)."""
    cls = (nominal.prior or PriorSpec()).tolerance
    return "standard" if cls is ToleranceClass.EVIDENCE else cls.value


def measurements_of(robot: Robot, readings: list[Reading]):
    """An ``optcal.files.measurements.Measurements`` of the readings (through the CSV text, the
    public way in)."""
    from optcal.files.measurements import read_back_readings

    return read_back_readings(robot, [r.placement for r in readings],
                              [r.hole for r in readings], [r.touch for r in readings],
                              np.array([r.q for r in readings]), file="<capture>")


def _centres(model: Robot, readings: list[Reading]) -> np.ndarray:
    from optcal.model.kinematics import sphere_positions

    return sphere_positions(model, np.array([r.q for r in readings]))


def _distances(model: Robot, plate: Plate | None, readings: list[Reading],
               left_out: set[TouchKey]) -> tuple[np.ndarray, dict[str, dict]]:
    """Each touch's distance (mm) from its hole's point on ``model``, and the points of
    every hole by placement (fitted without the touches ``left_out``)."""
    centres = _centres(model, readings)
    distances = np.zeros(len(readings))
    points: dict[str, dict] = {}
    for name in dict.fromkeys(r.placement for r in readings):
        rows = [k for k, r in enumerate(readings) if r.placement == name]
        mine = [readings[k] for k in rows]
        keep = np.array([r.key not in left_out for r in mine])
        points[name] = touch_kind(plate).live_points(plate, [r.hole for r in mine],
                                                     centres[rows], keep)
        for k in rows:
            own = points[name].get(readings[k].hole)
            distances[k] = 0.0 if own is None else float(np.linalg.norm(centres[k] - own))
    return distances, points


def _pair_earlier(rows: list[Reading], k: int, plate: Plate | None) -> bool:
    """Whether touch k cannot be told off from its hole's other touches
    (``Observation.live_judged_alone``)."""
    mine = [r for r in rows if (r.placement, r.hole) == (rows[k].placement, rows[k].hole)]
    return not touch_kind(plate).live_judged_alone(
        len(mine), rows[k].order == min(r.order for r in mine))


# --------------------------------------------------------------------- reasons
def _flag(reading: Reading, stage: Stage, centre: np.ndarray, distance: float, limit: float,
          points: dict[str, np.ndarray]) -> Flag:
    better, better_distance = None, math.inf
    for hole, point in points.items():
        if hole == reading.hole:
            continue
        d = float(np.linalg.norm(centre - point))
        if d < better_distance:
            better, better_distance = hole, d
    if better is not None and better_distance < WRONG_HOLE_RATIO * distance \
            and better_distance <= limit:
        reason = (f"it fits hole {better} ({_mm(better_distance)} off) much better than "
                  f"hole {reading.hole} ({_mm(distance)} off): probably recorded under the "
                  f"wrong hole; seat the probe in hole {reading.hole} and touch again")
        return Flag(reading.key, FlagKind.WRONG_HOLE, stage, distance, limit, better, reason)
    match stage:
        case Stage.COARSE:
            reason = (f"its sphere centre is {_mm(distance)} from where the other touches "
                      f"put hole {reading.hole} (limit {_mm(limit)}): the "
                      "probe was not seated or a reading is wrong (a mistyped digit?); "
                      "touch again")
        case Stage.FIT:
            reason = (f"its sphere centre is {_mm(distance)} from hole {reading.hole} on the "
                      f"quick fit of the touches so far (limit {_mm(limit)}): the probe was "
                      "probably not seated; clean the hole and the sphere and touch again")
    return Flag(reading.key, FlagKind.BAD_SEAT, stage, distance, limit, None, reason)


def _mm(value: float) -> str:
    return f"{value:.2f} mm" if value < 10 else f"{value:.0f} mm"
