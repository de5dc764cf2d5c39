"""Monte Carlo studies of a calibration plan: many simulated calibrations, scored.

A trial draws a true robot (``optcal.simulate.perturb_robot``), touches at the plan (or at
an alternative: random plans on every arm branch, random orientations on one branch,
another plan, a candidate plate with its plan), identifies with the plate pattern
(``optcal.identify.identify``, without the held-out validation a study does not read) and
scores the calibrated model against the truth after the best rigid alignment
(``optcal.alignment.position_errors``: workspace and plate-region RMS, at configurations
drawn once per study on the nominal, ``scoring_sample``) and by the hole spacing (3rd touch,
mean over the adjacent pairs). The planned touches of a trial are solved in one batched call
(``optcal.study.batch_sim``). ``run_study(spec, trials, engine)`` runs the trials on an
engine (``optcal.study.engines``: serial, local processes, a Dask cluster; with a
checkpoint, ``optcal.study.checkpoint``, a stopped study resumes) and returns a
``StudyResult``, whose ``to_dict()`` (the STUDY.json layout) holds nothing that depends on
the engine: the same seed gives the same file, bit for bit, whatever ran it. Trial k of
every arm calibrates the same true robot, so arms are compared pair by pair
(``StudyResult.pairs``); ``run_until`` adds trials until the intervals are narrow enough.
Lengths in mm.

The planner's prediction of the same figures is not computed here (optcal's library never
imports ``planning``): ``planning.study.predicted_errors`` gives it and ``run_study`` takes
it as ``predicted``.
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping

import numpy as np

from optcal.exceptions import OptcalError
from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.study.engines import Engine, make_engine
from optcal.study.summary import StudyResult, distribution
from optcal.study.trial import (
    Arm,
    OneBranch,
    PlannedTouches,
    RandomPlans,
    StudySettings,
    StudySpec,
    Task,
    TrialOutcome,
    most_common_count,
    run_task,
    score_rng,
    trial_rng,
)

__all__ = ["Arm", "OneBranch", "PlannedTouches", "RandomPlans", "StudyResult",
           "StudySettings", "StudySpec", "Task", "TrialOutcome", "check_seed", "check_trials",
           "distribution", "load_plan", "make_engine", "make_spec",
           "most_common_count", "one_branch", "run_study", "run_until", "run_task", "score_rng",
           "trial_rng"]


def check_seed(seed) -> None:
    """A study's seed is an integer >= 0 (OptcalError otherwise)."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise OptcalError(f"the seed must be an integer >= 0, got {seed!r}")


def check_trials(trials) -> None:
    """A study runs at least one trial per arm (OptcalError otherwise)."""
    if isinstance(trials, bool) or not isinstance(trials, numbers.Integral) or trials < 1:
        raise OptcalError(f"a study needs at least one trial, got {trials!r}")


def make_spec(robot: Robot, plate: Plate, arms, settings: StudySettings | None = None,
              seed: int = 0, region_q=None, region: dict | None = None) -> StudySpec:
    """A StudySpec whose code path (CasADi compiled to C or not) and compile cache are
    those of this process, imposed on every worker; ``region_q`` (S, n) the nominal's
    configurations of the region where the robot must be accurate (internal units), scored
    in every trial after their own best rigid alignment, ``region`` its description. The
    scoring configurations (``optcal.alignment.scoring_sample`` of the nominal, one set
    per plate) and the planned touches' layouts are made here, once per study."""
    from threadpoolctl import threadpool_limits

    from optcal.alignment import scoring_sample
    from optcal.model import compiled

    check_seed(seed)
    settings = StudySettings() if settings is None else settings
    arms = tuple(arms)
    jit = compiled.enabled() and compiled.compiler() is not None
    region_q = None if region_q is None else np.asarray(region_q, dtype=float)
    samples: dict[int, dict] = {}
    score, layouts = [], []
    with threadpool_limits(limits=1):  # the same bits whatever the machine's BLAS threads
        rng = score_rng(seed)
        workspace = None
        for arm in arms:
            arm_plate = arm.plate or plate
            if id(arm_plate) not in samples:
                sample = scoring_sample(robot, arm_plate, settings.eval_count, rng)
                workspace = sample["workspace"] if workspace is None else workspace
                samples[id(arm_plate)] = {**sample, "workspace": workspace}
                if region_q is not None:
                    samples[id(arm_plate)]["region"] = region_q
            score.append(samples[id(arm_plate)])
            layouts.append(_layout(robot, arm_plate, arm.touching))
    return StudySpec(robot=robot, plate=plate, arms=arms, settings=settings, seed=seed,
                     jit=jit, cache_dir=str(compiled.cache_dir()), region_q=region_q,
                     region=region, score=tuple(score), layouts=tuple(layouts))


def _layout(robot: Robot, plate: Plate, touching):
    """The touches of an arm laid out once per study (``optcal.study.batch_sim``), or None
    for the arms drawn anew per trial."""
    from optcal.study.batch_sim import BranchLayout, PlannedLayout

    if isinstance(touching, PlannedTouches):
        return PlannedLayout.of(robot, plate, touching.plan)
    if isinstance(touching, OneBranch):
        return BranchLayout.of(robot, plate, touching.touches, touching.placements)
    return None


def load_plan(path, robot: Robot, plate: Plate) -> tuple[dict, object]:
    """A plan file as ``{(placement, hole): (K, n) internal joint values}`` (what
    ``PlannedTouches`` and ``simulate_touches(plan=...)`` take) and its Measurements.
    Raises DataError for bad rows and for a placement the plate file lacks."""
    from optcal.exceptions import DataError
    from optcal.files.measurements import load_measurements

    planned = load_measurements(path, robot, plate)
    unknown = sorted({pl for pl in planned.placement if pl not in plate.placements})
    if unknown:
        raise DataError(str(path), f"placement '{unknown[0]}' is not in the plate file",
                        column="placement")
    return {(pl, h): planned.q[idx] for pl, h, idx in planned.groups()}, planned


def one_branch(plan: dict, plate: Plate) -> OneBranch:
    """The one-branch alternative of a plan: as many touches per hole as most of its holes
    have, at random orientations on one arm branch per placement, its placements."""
    placements = tuple(p for p in plate.placements if any(k[0] == p for k in plan))
    return OneBranch(most_common_count(plan), placements)


def run_study(spec: StudySpec, trials: int, engine: Engine | None = None, progress=None,
              predicted: Mapping[str, dict | None] | None = None,
              checkpoint=None, known: dict | None = None) -> StudyResult:
    """Run ``trials`` trials of every arm of ``spec`` on ``engine`` (default: local
    processes on every core).

    Parameters
    ----------
    spec : the study (``make_spec``). trials : trials per arm (>= 1).
    engine : ``optcal.study.engines`` engine (``make_engine(workers, scheduler)``).
    progress : optional callable(done, total) as trials complete.
    predicted : the planner's prediction per arm name (``planning.study.predicted_errors``).
    checkpoint : a file (``optcal.study.checkpoint``): the trials it holds are not run
        again, every new outcome is appended to it as it comes.
    known : outcomes already computed, by (arm, k) (not run again; new ones are added).
    """
    from optcal.study.checkpoint import Checkpoint

    check_trials(trials)
    engine = make_engine() if engine is None else engine
    tasks = [Task(arm, k) for arm in range(len(spec.arms)) for k in range(trials)]
    store = None if checkpoint is None else Checkpoint(checkpoint, spec)
    known = {} if known is None else known
    if store is not None:
        known.update(store.load())
    done = {t: known[(t.arm, t.k)] for t in tasks if (t.arm, t.k) in known}
    todo = [t for t in tasks if t not in done]
    report = None if progress is None else \
        (lambda count, _total: progress(len(done) + count, len(tasks)))
    try:
        if todo:
            outcomes = engine.run(spec, todo, report,
                                  None if store is None else (lambda _t, o: store.append(o)))
            done.update(zip(todo, outcomes, strict=True))
            known.update({(t.arm, t.k): o for t, o in zip(todo, outcomes, strict=True)})
    finally:
        if store is not None:
            store.close()
    order = sorted(done.values(), key=lambda o: (o.arm, o.k))
    if [(o.arm, o.k) for o in order] != [(t.arm, t.k) for t in tasks]:
        raise RuntimeError("the engine did not return every trial exactly once")
    return StudyResult(spec=spec, trials=trials, outcomes=tuple(order),
                       predicted=dict(predicted or {}))


FIRST_ROUND = 50  # trials per arm before --until first looks at the intervals


def run_until(spec: StudySpec, width_mm: float, max_trials: int, engine: Engine | None = None,
              progress=None, predicted: Mapping[str, dict | None] | None = None,
              checkpoint=None, first: int = FIRST_ROUND) -> StudyResult:
    """``run_study`` in rounds of ``first``, then twice as many trials per arm, ... (at
    most ``max_trials``) until every 95 % interval (``StudyResult.widest_interval``: the
    pairs' differences, or with one arm its figures' means) is narrower than ``width_mm``.
    The rounds depend only on the seed, so the same seed stops at the same count."""
    import math
    from dataclasses import replace

    check_trials(max_trials)
    if not (isinstance(width_mm, (int, float)) and math.isfinite(width_mm) and width_mm > 0):
        raise OptcalError(f"the interval width must be a number > 0 (mm), got {width_mm!r}")
    engine = make_engine() if engine is None else engine
    known: dict = {}
    trials = min(max(first, 2), max_trials)
    while True:
        report = None if progress is None else \
            (lambda done, _total: progress(done, max_trials * len(spec.arms)))
        result = run_study(spec, trials, engine, report, predicted, checkpoint, known)
        met = result.widest_interval() < width_mm
        if met or trials >= max_trials:
            return replace(result, until={"width_mm": float(width_mm), "met": bool(met)})
        trials = min(2 * trials, max_trials)
