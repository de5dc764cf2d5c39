"""One simulated calibration of a study: draw a true robot, touch, identify, score.

A trial is a pure function of the study (``StudySpec``), the arm (the plan, or an
alternative way of touching) and the trial index k: its random generators come from
``numpy.random.SeedSequence(seed).spawn(trials)[k]`` and its children, never from the
engine, the worker or the order in which trials run. Trial k of every arm draws the same
true robot (child 0); the touches get child 1, spawned once more per arm. Every trial is
scored at the same configurations, drawn once per study from the seed itself
(``score_rng``) on the nominal robot. The dense algebra runs on one BLAS thread, one trial at
a time per process, and the CasADi functions on the path the study chose (compiled to C or
CasADi's virtual machine, ``optcal.model.compiled``), so every engine computes the same bits.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
import threading
import warnings
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM
from optcal.exceptions import OptcalError
from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.simulate import ErrorPreset

DEFAULT_EVAL_COUNT = 300  # configurations per region of the score (optcal evaluate's default)
MAX_JOINT_DECIMALS = 12  # readings rounded to at most this many decimals
Plan = dict[tuple[str, str], np.ndarray]  # (placement, hole) -> (K, n) nominal joints, rad/mm


class EngineMismatch(RuntimeError):
    """A worker cannot compute what the study's own process computes (not a trial's fault:
    the engine reports it, it is never recorded as a failed trial)."""


# --------------------------------------------------------------------- ways of touching
@dataclass(frozen=True)
class PlannedTouches:
    """Touch at a plan's joint values (the nominal flange orientations they give)."""

    plan: Plan


@dataclass(frozen=True)
class OneBranch:
    """Random stylus orientations within the tilt cone, ``touches`` per hole, all on the
    arm branch of one reference configuration per placement (in a study: the nominal's,
    solved once, ``optcal.study.batch_sim.BranchLayout``; ``simulated_trial``:
    ``simulate_touches`` without a plan, the true robot's)."""

    touches: int
    placements: tuple[str, ...]


@dataclass(frozen=True)
class RandomPlans:
    """A new random plan per trial: ``counts[key]`` distinct candidates per hole drawn
    uniformly from ``pool[key]`` (M, n), feasible nominal joint values at stylus directions
    uniform on the tilt cap, on every arm branch (the planner's random baseline plans)."""

    pool: Plan
    counts: dict[tuple[str, str], int]


Touching = PlannedTouches | OneBranch | RandomPlans


@dataclass(frozen=True)
class Arm:
    """One way of touching, studied over every trial: ``name`` is its JSON key (``plan``,
    ``against``), ``label`` how it is printed, ``file`` the plan file it came from."""

    name: str
    label: str
    touching: Touching
    file: str | None = None
    plate: Plate | None = None  # another plate than the study's (a candidate plate)


@dataclass(frozen=True)
class StudySettings:
    """What every trial simulates (file units: mm, deg).

    preset, error_scale : size of the true robot's parameter errors (``perturb_robot``).
    seat_noise_mm : 1-sigma displacement of the seated sphere centre, mm per axis.
    joint_noise : 1-sigma joint reading noise, deg (revolute) or mm (prismatic).
    joint_decimals : readings rounded to this many decimals in the robot file's units
        (None: not rounded).
    eval_count : configurations per region of the score.
    """

    preset: ErrorPreset = ErrorPreset.INDUSTRIAL
    error_scale: float = 1.0
    seat_noise_mm: float = SEAT_NOISE_MM
    joint_noise: float = JOINT_NOISE
    joint_decimals: int | None = None
    eval_count: int = DEFAULT_EVAL_COUNT

    def __post_init__(self):
        """The checks every study's settings pass, from the command line or from Python."""
        if not isinstance(self.preset, ErrorPreset):
            try:
                object.__setattr__(self, "preset", ErrorPreset(str(self.preset)))
            except ValueError:
                allowed = ", ".join(p.value for p in ErrorPreset)
                raise OptcalError(f"the error preset must be one of {allowed}, got "
                                  f"{self.preset!r}") from None
        for what, value in (("the error scale", self.error_scale),
                            ("the seat noise (mm)", self.seat_noise_mm),
                            ("the joint noise", self.joint_noise)):
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
                    not (math.isfinite(value) and value >= 0):
                raise OptcalError(f"{what} must be a finite number >= 0, got {value!r}")
        if self.joint_decimals is not None and not _whole(self.joint_decimals, 0,
                                                          MAX_JOINT_DECIMALS):
            raise OptcalError(f"the joint decimals must be a whole number 0.."
                              f"{MAX_JOINT_DECIMALS}, got {self.joint_decimals!r}")
        if not _whole(self.eval_count, 3):
            raise OptcalError(f"the configurations per region (eval_count) must be an integer "
                              f">= 3, got {self.eval_count!r}")

    def to_dict(self) -> dict:
        return {"preset": self.preset.value, "error_scale": self.error_scale,
                "seat_noise_mm": self.seat_noise_mm, "joint_noise": self.joint_noise,
                "joint_decimals": self.joint_decimals, "eval_count": self.eval_count}


def _whole(value, low: int, high: int | None = None) -> bool:
    """``value`` is an integer (not a bool) in [low, high]."""
    return not isinstance(value, bool) and isinstance(value, numbers.Integral) and \
        low <= value and (high is None or value <= high)


@dataclass(frozen=True)
class StudySpec:
    """Everything a worker needs to run any trial of a study (picklable).

    ``jit``: whether the CasADi functions run compiled to C (``optcal.model.compiled``); fixed by
    the process that builds the study and imposed on every worker. ``cache_dir``: the
    compile cache the workers use (None: their own default). ``region_q`` (S, n): the
    nominal's configurations of the region where the robot must be accurate (internal
    units; None: no region figure), ``region`` its description for STUDY.json. ``score``:
    per arm, the configuration sets every trial is scored at (``workspace``, ``plate``,
    ``region``; drawn once per study on the nominal, ``optcal.alignment.scoring_sample``).
    ``layouts``: per arm, the touches laid out once (``PlannedLayout`` of a plan,
    ``BranchLayout`` of the one-branch touches; None for the arms drawn anew per trial).
    """

    robot: Robot
    plate: Plate
    arms: tuple[Arm, ...]
    settings: StudySettings
    seed: int
    jit: bool
    cache_dir: str | None = None
    region_q: np.ndarray | None = field(default=None, compare=False)
    region: dict | None = None
    score: tuple[dict[str, np.ndarray], ...] = field(default=(), compare=False)
    layouts: tuple = field(default=(), compare=False)

    def run(self, task: Task) -> TrialOutcome:
        """One trial (what the engines call): ``run_task``."""
        return run_task(self, task)

    def plate_of(self, arm: int) -> Plate:
        """The plate arm ``arm`` touches."""
        return self.arms[arm].plate or self.plate


@dataclass(frozen=True)
class TrialOutcome:
    """The figures of trial ``k`` of arm ``arm`` (mm), or why it failed (``error``)."""

    arm: int
    k: int
    workspace_rms: float | None = None
    plate_rms: float | None = None
    spacing_mean: float | None = None
    region_rms: float | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class Task:
    """Trial ``k`` of arm ``arm``."""

    arm: int
    k: int


# --------------------------------------------------------------------- seeds
def trial_rng(seed: int, k: int, part: int, arm: int | None = None) -> np.random.Generator:
    """The generator of one part of trial k: ``SeedSequence(seed).spawn(trials)[k]
    .spawn(3)[part]`` (0: the true robot, 1: the touches; 2 is no longer drawn from), the touches'
    spawned once more per arm (``.spawn(arms)[arm]``)."""
    key = (k, part) if arm is None else (k, part, arm)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def score_rng(seed: int) -> np.random.Generator:
    """The generator of a study's scoring configurations: ``SeedSequence(seed)`` itself
    (its trials' generators are its spawned children)."""
    return np.random.default_rng(np.random.SeedSequence(seed))


def most_common_count(plan: Plan) -> int:
    """The number of touches most holes of a plan have."""
    return Counter(len(np.atleast_2d(q)) for q in plan.values()).most_common(1)[0][0]


# --------------------------------------------------------------------- one trial
_ONE_AT_A_TIME = threading.Lock()  # compiled functions and BLAS limits are per process


def run_task(spec: StudySpec, task: Task) -> TrialOutcome:
    """Run one trial (any engine calls this). Errors of the trial itself (OptcalError:
    unreachable touches, a failed fit) are recorded in the outcome; a worker that cannot
    reproduce the study's code path raises EngineMismatch."""
    with _ONE_AT_A_TIME:
        _undo_fixed_malloc_thresholds()
        _impose_code_path(spec)
        with _one_thread(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                return _trial(spec, task)
            except OptcalError as exc:
                return TrialOutcome(task.arm, task.k, error=" ".join(str(exc).split()))


_PROBED = False  # this process compiled the probe function (the compiled path works)
_CONTROLLER: tuple[int, object] | None = None  # (modules loaded, ThreadpoolController)


def _one_thread():
    """Every thread pool (BLAS, OpenMP) of this process limited to one thread; the pools are
    looked up once, again only when modules were imported since (reading them costs some
    4 ms, more than a fifth of a trial)."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    if _CONTROLLER is None or _CONTROLLER[0] != len(sys.modules):
        _CONTROLLER = (len(sys.modules), ThreadpoolController())
    return _CONTROLLER[1].limit(limits=1)


_ALLOCATOR_SET = False
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's largest dynamic mmap threshold (64-bit), bytes


def _undo_fixed_malloc_thresholds() -> None:
    """Give this process glibc's allocation thresholds back when its environment fixed
    them (a Dask nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which also
    freezes the mmap threshold at 128 KiB: every array above that is then mapped and
    unmapped again, a trial about 20 % slower). Done once per process; elsewhere nothing."""
    global _ALLOCATOR_SET
    if _ALLOCATOR_SET:
        return
    _ALLOCATOR_SET = True
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # pragma: no cover - not glibc
        return
    m_trim_threshold, m_mmap_threshold = -1, -3  # glibc's mallopt parameters
    libc.mallopt(m_mmap_threshold, MMAP_THRESHOLD)
    libc.mallopt(m_trim_threshold, 2 * MMAP_THRESHOLD)


def _impose_code_path(spec: StudySpec) -> None:
    """Set this process's CasADi path to the study's (compiled to C or not); with the
    compiled path, check once that this process can compile and load a function."""
    global _PROBED
    from optcal.model import compiled

    os.environ["OPTCAL_JIT"] = "1" if spec.jit else "0"
    if spec.cache_dir is not None:
        os.environ["OPTCAL_CACHE_DIR"] = spec.cache_dir
    if not spec.jit or _PROBED:
        return
    import casadi as ca

    x = ca.SX.sym("x", 2)
    if compiled.compiler() is None or compiled.compiled(
            ca.Function("optcal_study_probe", [x], [2.0 * x])) is None:
        raise EngineMismatch("the study runs its CasADi functions compiled to C but this "
                             "worker cannot compile them (no C compiler, or the compile "
                             f"cache {compiled.cache_dir()} is not writable); install gcc "
                             "there, or run the study with OPTCAL_JIT=0")
    _PROBED = True


def _trial(spec: StudySpec, task: Task) -> TrialOutcome:
    from optcal.alignment import position_errors
    from optcal.hole_spacing import spacing_figures
    from optcal.identify import identify
    from optcal.simulate import perturb_robot

    s = spec.settings
    nominal, plate = spec.robot, spec.plate_of(task.arm)
    truth = perturb_robot(nominal, trial_rng(spec.seed, task.k, 0), s.preset, s.error_scale)
    layout = spec.layouts[task.arm] if spec.layouts else None
    meas = study_touches(nominal, truth, plate, spec.arms[task.arm].touching, s,
                         trial_rng(spec.seed, task.k, 1, task.arm), layout)
    result = identify(nominal, meas, plate, validation=False)
    spacing = spacing_figures(result.robot, meas, plate).third.mean
    errors = position_errors(truth, result.robot, spec.score[task.arm])
    return TrialOutcome(task.arm, task.k, workspace_rms=errors["workspace"],
                        plate_rms=errors["plate"],
                        spacing_mean=None if spacing is None else float(spacing),
                        region_rms=errors.get("region"))


def study_touches(nominal: Robot, truth: Robot, plate: Plate, touching: Touching,
                  settings: StudySettings, rng: np.random.Generator, layout=None):
    """The Measurements of one study trial: planned touches (a plan, or a random plan drawn
    from its pool) simulated all at once (``optcal.study.batch_sim``; ``layout`` the plan's
    ``PlannedLayout`` when it is laid out already), falling back to ``recorded_touches``
    when a touch needs more than one inverse kinematics from its planned joints; the
    one-branch touches likewise from the placements' reference configurations
    (``BranchLayout``)."""
    from optcal.study.batch_sim import (
        BranchLayout,
        PlannedLayout,
        branch_readings,
        planned_readings,
    )

    s = settings
    match touching:
        case PlannedTouches(plan=plan):
            layout = PlannedLayout.of(nominal, plate, plan) if layout is None else layout
            q = planned_readings(truth, layout, s.seat_noise_mm, s.joint_noise,
                                 s.joint_decimals, rng)
        case RandomPlans(pool=pool, counts=counts):
            plan = {key: rows[np.sort(rng.choice(len(rows), counts[key], replace=False))]
                    for key, rows in pool.items()}
            touching, layout = PlannedTouches(plan), PlannedLayout.of(nominal, plate, plan)
            q = planned_readings(truth, layout, s.seat_noise_mm, s.joint_noise,
                                 s.joint_decimals, rng)
        case OneBranch(touches=touches, placements=placements):
            layout = BranchLayout.of(nominal, plate, touches, placements) if layout is None \
                else layout
            q = branch_readings(truth, plate, layout, s.seat_noise_mm, s.joint_noise,
                                s.joint_decimals, rng)
        case _:
            raise TypeError(f"unknown way of touching {touching!r}")
    if q is None:
        return recorded_touches(nominal, truth, plate, touching, settings, rng)
    from optcal.files.measurements import read_back_readings

    return read_back_readings(nominal, layout.placement, layout.hole, layout.touch, q, plate,
                              file="<simulated touches>")


@dataclass(frozen=True)
class SimulatedTrial:
    """One simulated calibration: the true robot, the readings it recorded (as
    ``optcal identify`` reads them), the identification's result and the calibrated model's
    RMS 3-D position error (mm, after the best rigid alignment) on each set of scoring
    configurations, by name."""

    truth: Robot
    meas: object  # optcal.files.measurements.Measurements
    result: object  # optcal.identify.result.IdentificationResult
    errors: dict[str, float]


def simulated_trial(nominal: Robot, truth: Robot, plate: Plate, touching: Touching,
                    settings: StudySettings, rng: np.random.Generator,
                    score: dict[str, np.ndarray], *, use_pattern: bool = True,
                    validation: bool = False) -> SimulatedTrial:
    """Simulate what ``truth`` records touching as ``touching`` says (``recorded_touches``),
    calibrate ``nominal`` from it (``optcal.identify.identify``, with the plate pattern
    unless ``use_pattern`` is False; the hole-spacing validation with ``validation``) and
    score the calibrated model against the truth at each configuration set of ``score``
    ({name: (S, n) joint values, internal units}): the one simulated trial of plan
    confirmation, studies, benchmarks and tests."""
    from optcal.alignment import position_error
    from optcal.identify import identify

    meas = recorded_touches(nominal, truth, plate, touching, settings, rng)
    result = identify(nominal, meas, plate if use_pattern else None, validation=validation)
    errors = {name: position_error(truth, result.robot, q) for name, q in score.items()}
    return SimulatedTrial(truth, meas, result, errors)


def recorded_touches(nominal: Robot, truth: Robot, plate: Plate, touching: Touching,
                     settings: StudySettings, rng: np.random.Generator):
    """The Measurements the true robot records touching as ``touching`` says: simulated
    readings (rounded to ``joint_decimals``) written as a measurement table and parsed
    back, exactly what ``optcal simulate`` then ``optcal identify`` would read."""
    from optcal.simulate import simulate_touches

    s = settings
    match touching:
        case PlannedTouches(plan=plan):
            exp = simulate_touches(truth, plate, rng, placements=_placements_of(plan, plate),
                                   seat_noise=s.seat_noise_mm, joint_noise=s.joint_noise,
                                   joint_decimals=s.joint_decimals, plan=plan,
                                   nominal=nominal)
        case RandomPlans(pool=pool, counts=counts):
            plan = {key: rows[np.sort(rng.choice(len(rows), counts[key], replace=False))]
                    for key, rows in pool.items()}
            exp = simulate_touches(truth, plate, rng, placements=_placements_of(plan, plate),
                                   seat_noise=s.seat_noise_mm, joint_noise=s.joint_noise,
                                   joint_decimals=s.joint_decimals, plan=plan,
                                   nominal=nominal)
        case OneBranch(touches=touches, placements=placements):
            exp = simulate_touches(truth, plate, rng, touches=touches,
                                   placements=list(placements), seat_noise=s.seat_noise_mm,
                                   joint_noise=s.joint_noise,
                                   joint_decimals=s.joint_decimals)
        case _:
            raise TypeError(f"unknown way of touching {touching!r}")
    return read_back(nominal, plate, exp)


def read_back(nominal: Robot, plate: Plate, exp):
    """The Measurements of a simulated experiment (``optcal.simulate.Experiment``) as
    ``optcal identify`` reads them (``optcal.files.measurements.read_back_readings``)."""
    from optcal.files.measurements import read_back_readings

    return read_back_readings(nominal, exp.placement, exp.hole, exp.touch, exp.q_recorded,
                              plate, file="<simulated touches>")


def _placements_of(plan: Plan, plate: Plate) -> list[str]:
    return [p for p in plate.placements if any(key[0] == p for key in plan)]
