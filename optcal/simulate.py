"""Simulated experiments: a "true" robot and the readings it would record.

The true robot is the nominal one plus Gaussian parameter errors (``ErrorPreset``), or, with
the ``real`` preset (``REAL``, a ``RealPreset``: every size measured on the shared real data,
see its docstring), also joint compliance under gravity, harmonic joint errors and
Student-t seating errors with a tilt-dependent bias (``Seating``). For every
placement and hole, the probe is seated at stylus directions drawn within the plate's tilt
cone (or given by a plan), and inverse kinematics on the TRUE robot puts its sphere centre at
the seated point. The recorded readings get joint noise; the seated point gets seating noise.
``simulate_points`` draws tracker data instead: configurations within the limits, the probe
point measured in an instrument's frame (one unknown pose per set-up), with its noise.
"""

from __future__ import annotations

import enum
import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.defaults import JOINT_NOISE, POINT_NOISE_MM, SEAT_NOISE_MM
from optcal.exceptions import ModelError, PlanningError
from optcal.files.plate import Plate
from optcal.model.ik import solve_ik, wrap_into_limits
from optcal.model.joint_terms import commanded_joints
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.params import layout_for
from optcal.model.robot import Robot
from optcal.model.transforms import frame_from_axis, pose_matrix


class ErrorPreset(enum.Enum):
    """1-sigma parameter errors of the true robot."""

    INDUSTRIAL = "industrial"
    PAPER = "paper"

    @property
    def sigmas(self) -> tuple[float, float, float]:
        """(length mm, angle deg, tool mm)."""
        match self:
            case ErrorPreset.INDUSTRIAL:
                return 0.5, 0.1, 0.5
            case ErrorPreset.PAPER:
                return 3.0, 1.5, 3.0
        raise ModelError(f"unknown error preset {self!r}")


def perturb_robot(robot: Robot, rng: np.random.Generator,
                  preset: ErrorPreset | RealPreset = ErrorPreset.INDUSTRIAL,
                  scale: float = 1.0) -> Robot:
    """A "true" robot: Gaussian errors on alpha, a, theta, d of every row, beta of the rows
    that declare it, and tool xyz, of the preset's size (``sigmas``) times ``scale``. Base
    unchanged."""
    if not (math.isfinite(scale) and scale >= 0):
        raise ModelError(f"error scale must be a finite number >= 0, got {scale}")
    length, angle_deg, tool = (s * scale for s in preset.sigmas)
    angle = math.radians(angle_deg)
    p = robot.parameters(include_base=True)
    layout = layout_for(robot.n_joints)
    for i, joint in enumerate(robot.joints, start=1):
        sigma = np.array([angle, length, angle, length, angle if joint.beta_declared else 0.0])
        p[layout.row(i)] += sigma * rng.normal(size=5)
    p[layout.tool] += tool * rng.normal(size=3)
    return robot.with_parameters(p)


def perturb_terms(robot: Robot, rng: np.random.Generator, compliance: float = 0.0,
                  harmonic: float = 0.0) -> Robot:
    """A true robot with joint terms (``optcal.model.joint_terms``) on every revolute joint:
    Gaussian compliances of 1-sigma ``compliance`` (rad/Nm; the sign a joint sags, so the
    absolute value) and harmonic errors (sin and cos parts) of 1-sigma ``harmonic`` (rad)."""
    for name, value in (("compliance", compliance), ("harmonic", harmonic)):
        if not (math.isfinite(value) and value >= 0):
            raise ModelError(f"the {name} sigma must be a finite number >= 0, got {value}")
    if compliance > 0 and not robot.has_inertials:
        raise ModelError(f"robot '{robot.name}' has no link masses: joint compliance under "
                         "gravity needs mass and com on its joints (optcal import-urdf "
                         "carries a URDF's inertials)")
    joints = list(robot.joints)
    for i in robot.term_joints:
        j = joints[i - 1]
        if compliance > 0:
            j = replace(j, compliance=j.compliance + abs(compliance * rng.normal()))
        if harmonic > 0:
            j = replace(j, harmonic=tuple(v + harmonic * rng.normal() for v in j.harmonic))
        joints[i - 1] = j
    return replace(robot, joints=tuple(joints))


@dataclass(frozen=True)
class RealPreset:
    """A true robot that behaves like the real ones of the shared data (``REAL``): geometric
    errors, joint compliance under gravity, harmonic joint errors, and heavy-tailed seating
    errors with a seating bias that depends on the stylus's tilt.

    Every size was measured with optcal's own fit (``benchmarks/research/real_sizes.py``) on
    the tuning data only, MUKCa ``panda_3`` (six placements, 387 touches) and IPA UR10 series
    B (1,495 tracker points); MUKCa ``panda_6`` and IPA series C are kept out. Each size is
    the RMS of the two robots' figures where both give one:

    - ``sigmas`` (length mm, angle deg, tool mm): the prior scales the default fit (class
      ``evidence``) estimates, panda_3 0.205 mm, 0.156 deg, 1.01 mm; series B 0.552 mm,
      0.038 deg, 9.04 mm (its probe offset is 16 mm off in the robot file);
    - ``compliance`` (deg per kN m, 1-sigma, on every joint): the evidence scale of the
      compliances (``--terms compliance,harmonic``), panda_3 1.03, series B 0.47;
    - ``harmonic`` (deg, 1-sigma of each sin and cos part): likewise, panda_3 0.0121, series B
      0.0278;
    - ``seat_noise`` (mm per axis): panda_3's residual after the fit with those terms,
      1.4826 MAD 0.090 mm (0.116 geometry only);
    - ``seat_tail`` (Student-t degrees of freedom): from the excess kurtosis of series B's
      residual components after the fit with the terms, 0.80 (outliers excluded), by
      ``nu = 4 + 6 / excess``: 11.5; panda_3's residuals show none (-0.04);
    - ``seat_bias`` (mm per unit ``sin`` of the stylus tilt): panda_3's residuals regressed on
      the stylus's lateral direction (relative to its hole's mean) by a 3x3 map: spectral
      norm 0.114 mm, 1.9 % of the residual variance; the simulated map is drawn per
      experiment, Gaussian entries scaled to that norm's size.
    """

    value = "real"
    sigmas: tuple[float, float, float] = (0.42, 0.11, 6.4)
    compliance: float = 0.80
    harmonic: float = 0.021
    seat_noise: float = 0.09
    seat_tail: float = 11.5
    seat_bias: float = 0.11

    def true_robot(self, nominal: Robot, rng: np.random.Generator, scale: float = 1.0
                   ) -> Robot:
        """Geometric errors (``perturb_robot``), then compliances (where the robot file has
        link masses) and harmonic errors (``perturb_terms``), all times ``scale``."""
        truth = perturb_robot(nominal, rng, self, scale)
        compliance = math.radians(self.compliance) / 1e3 * scale if nominal.has_inertials \
            else 0.0
        return perturb_terms(truth, rng, compliance, math.radians(self.harmonic) * scale)

    def seating(self, rng: np.random.Generator, noise: float | None = None) -> Seating:
        """Student-t seating noise (1-sigma ``noise`` mm, default the preset's) and a tilt
        bias map drawn with ``rng``."""
        bias = self.seat_bias / (2.0 * math.sqrt(3.0)) * rng.normal(size=(3, 3))
        return Seating(noise=self.seat_noise if noise is None else float(noise),
                       tail=self.seat_tail, bias=bias)


REAL = RealPreset()


def sample_directions(plate: Plate, placement: str, count: int, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Stylus directions (count, 3), world, uniform on the tilt cap about the plate's -z
    axis, and spins (count,) rad uniform in [0, 2 pi)."""
    R = plate.placements[placement].T_world_plate()[:3, :3]
    cos_tilt = 1.0 - rng.random(count) * (1.0 - math.cos(plate.max_tilt))
    sin_tilt = np.sqrt(np.maximum(0.0, 1.0 - cos_tilt ** 2))
    azimuth = rng.random(count) * 2.0 * math.pi
    d_plate = np.stack([sin_tilt * np.cos(azimuth), sin_tilt * np.sin(azimuth), -cos_tilt], 1)
    spin = rng.random(count) * 2.0 * math.pi
    return d_plate @ R.T, spin


def tilt_of(plate: Plate, placement: str, directions: np.ndarray) -> np.ndarray:
    """Angle (rad) between each world stylus direction (N, 3) and the plate's -z axis."""
    minus_z = -plate.placements[placement].T_world_plate()[:3, 2]
    u = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    return np.arccos(np.clip(u @ minus_z, -1.0, 1.0))


def random_configurations(robot: Robot, count: int, rng: np.random.Generator,
                          prismatic_span: float = 300.0) -> np.ndarray:
    """Uniform random joint values (count, n) within the limits (internal units); a joint
    without limits spans +-pi (revolute) or [0, prismatic_span] mm (prismatic)."""
    lo, hi = robot.joint_limits()
    rev = robot.revolute_mask
    lo = np.where(np.isfinite(lo), lo, np.where(rev, -math.pi, 0.0))
    hi = np.where(np.isfinite(hi), hi, np.where(rev, math.pi, prismatic_span))
    return lo + rng.random((count, robot.n_joints)) * (hi - lo)


def joint_distance(robot: Robot, q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Distance (N,) between configurations, revolute joints in rad, prismatic in m."""
    delta = np.atleast_2d(q) - np.atleast_2d(q_ref)
    weights = np.where(robot.revolute_mask, 1.0, 1e-3)
    return np.linalg.norm(delta * weights, axis=1)


@dataclass(frozen=True)
class ReachResult:
    """Joint values (N, n) reaching seated points, and which problems succeeded."""

    q: np.ndarray
    ok: np.ndarray


def reach(robot: Robot, points: np.ndarray, R_flange: np.ndarray, rng: np.random.Generator,
          q_ref: np.ndarray | None = None, starts: int = 8, tol_mm: float = 1e-7
          ) -> ReachResult:
    """Joint values that put ``robot``'s sphere centre at ``points`` (N, 3) with the flange
    orientations ``R_flange`` (N, 3, 3), within joint limits.

    Each problem starts from ``q_ref`` (when given), then from ``starts`` random
    configurations; among the solutions found the one nearest to ``q_ref`` is kept, so that
    the touches stay on ``q_ref``'s arm branch where they can (without ``q_ref``: the first
    start that reaches it). The random starts of every problem not reached from ``q_ref``
    are solved in one batched call.
    """
    model, p = model_for(robot), robot.parameters()
    lo, hi = robot.joint_limits()
    rev = robot.revolute_mask
    N = len(points)
    best_q = np.zeros((N, robot.n_joints))
    best_dist = np.full(N, np.inf)
    seeds = [] if q_ref is None else [np.repeat(np.atleast_2d(q_ref), N, axis=0)]
    seeds += [random_configurations(robot, N, rng) for _ in range(starts)]
    if q_ref is not None:
        sol = solve_ik(model, p, points, seeds.pop(0), lo, hi, target_rot=R_flange,
                       revolute=rev, tol_pos=1e-10)
        good = (sol.position_error < tol_mm) & (sol.orientation_error < 1e-8) \
            & sol.within_limits
        best_q[good] = wrap_into_limits(sol.q[good], rev, lo, hi)
        best_dist[good] = 0.0  # reached continuously from the reference: its branch
    todo = np.flatnonzero(~np.isfinite(best_dist))
    if todo.size == 0 or not seeds:
        return ReachResult(q=best_q, ok=np.isfinite(best_dist))
    rows = np.tile(todo, len(seeds))  # start k of problem todo[i] at k * todo.size + i
    sol = solve_ik(model, p, points[rows], np.concatenate([s[todo] for s in seeds]), lo, hi,
                   target_rot=R_flange[rows], revolute=rev, tol_pos=1e-10)
    good = (sol.position_error < tol_mm) & (sol.orientation_error < 1e-8) & sol.within_limits
    qs = wrap_into_limits(sol.q, rev, lo, hi)
    dist = np.zeros(len(rows)) if q_ref is None else joint_distance(robot, qs, q_ref)
    for k in range(len(seeds)):  # the nearest, the earliest start of equally near ones
        part = slice(k * todo.size, (k + 1) * todo.size)
        better = good[part] & (dist[part] < best_dist[todo])
        best_q[todo[better]] = qs[part][better]
        best_dist[todo[better]] = dist[part][better]
    return ReachResult(q=best_q, ok=np.isfinite(best_dist))


def reference_configuration(robot: Robot, plate: Plate, placement: str,
                            rng: np.random.Generator, starts: int = 24) -> np.ndarray:
    """A comfortable configuration (n,) seating the probe at the plate's centre, stylus along
    the plate's -z axis tilted slightly: the arm branch a placement's touches keep."""
    seated = plate.seated_points_world(placement)
    centre = seated.mean(axis=0)
    T = plate.placements[placement].T_world_plate()
    direction = T[:3, :3] @ np.array([math.sin(0.2), 0.0, -math.cos(0.2)])
    lo, hi = robot.joint_limits()
    rev = robot.revolute_mask
    spins = np.linspace(0.0, 2.0 * math.pi, starts, endpoint=False)
    R = frame_from_axis(robot.tool_axis_unit(), np.repeat(direction[None], starts, 0), spins)
    result = reach(robot, np.repeat(centre[None], starts, 0), R, rng, starts=4)
    if not result.ok.any():
        raise PlanningError(None, f"the robot '{robot.name}' cannot seat the probe at the "
                            f"centre of placement '{placement}'")
    lo_f = np.where(np.isfinite(lo), lo, np.where(rev, -math.pi, 0.0))
    hi_f = np.where(np.isfinite(hi), hi, np.where(rev, math.pi, 300.0))
    mid, half = 0.5 * (lo_f + hi_f), 0.5 * (hi_f - lo_f)
    margin = np.abs((result.q - mid) / half).max(axis=1)
    margin[~result.ok] = np.inf
    return result.q[int(np.argmin(margin))]


def seat_from_reference(robot: Robot, plate: Plate, placement: str, targets: np.ndarray,
                        q_ref: np.ndarray, rng: np.random.Generator, rounds: int = 4,
                        max_iter: int = 60) -> np.ndarray:
    """Joint values (N, n) seating the sphere centre at ``targets`` (N, 3) with stylus
    directions drawn uniformly in the tilt cone and random spins, by IK from ``q_ref`` only
    (so on its arm branch; quicker than ``reach``). A direction that cannot be reached is
    drawn again, up to ``rounds`` times; rows still unreached are NaN."""
    model, p = model_for(robot), robot.parameters()
    lo, hi = robot.joint_limits()
    axis = robot.tool_axis_unit()
    q = np.full((len(targets), robot.n_joints), np.nan)
    todo = np.arange(len(targets))
    for _ in range(rounds):
        directions, spins = sample_directions(plate, placement, todo.size, rng)
        sol = solve_ik(model, p, targets[todo], np.repeat(q_ref[None], todo.size, 0), lo, hi,
                       target_rot=frame_from_axis(axis, directions, spins),
                       revolute=robot.revolute_mask, max_iter=max_iter, tol_pos=1e-10)
        good = (sol.position_error < 1e-7) & (sol.orientation_error < 1e-8) \
            & sol.within_limits
        q[todo[good]] = sol.q[good]
        todo = todo[~good]
        if todo.size == 0:
            break
    return q


@dataclass(frozen=True)
class Experiment:
    """A simulated data set: per touch placement, hole, touch number, recorded joint values
    (internal units), the stylus direction (world) and the error-free joint values."""

    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    q_recorded: np.ndarray
    q_true: np.ndarray
    directions: np.ndarray
    seated_true: np.ndarray  # (N, 3) the sphere centre the true robot was sent to, mm


@dataclass(frozen=True)
class Seating:
    """How far the seated sphere centre lands from the socket's point: Gaussian noise of 1-sigma
    ``noise`` mm per axis, or (``tail`` = the Student-t degrees of freedom, > 2) Student-t
    noise of that standard deviation; plus a bias of ``bias`` mm per unit of lateral stylus
    tilt (``sin`` of the tilt, toward the tilt's side of the plate's -z axis; or a 3x3 map
    of the lateral tilt vector, world): a ball that does not sit centred when the stylus
    leans."""

    noise: float = SEAT_NOISE_MM
    tail: float | None = None
    bias: float | np.ndarray = 0.0  # mm per unit sin tilt, or a 3x3 map (world) of the tilt

    def draw(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Seating noise (count, 3), mm."""
        if self.tail is None:
            return self.noise * rng.normal(size=(count, 3))
        nu = float(self.tail)
        return self.noise * math.sqrt((nu - 2.0) / nu) * rng.standard_t(nu, size=(count, 3))

    def offset(self, plate: Plate, placement: str, directions: np.ndarray) -> np.ndarray:
        """The seating bias (N, 3), mm, of stylus directions (N, 3) world."""
        bias = np.asarray(self.bias, dtype=float)
        if not bias.any():
            return np.zeros_like(directions)
        n = -plate.placements[placement].T_world_plate()[:3, 2]
        u = directions / np.linalg.norm(directions, axis=1, keepdims=True)
        lateral = u - np.outer(u @ n, n)
        return lateral * bias if bias.ndim == 0 else lateral @ bias.T


def _seating(seat_noise: float | Seating) -> Seating:
    return seat_noise if isinstance(seat_noise, Seating) else Seating(noise=float(seat_noise))


def simulate_touches(true_robot: Robot, plate: Plate, rng: np.random.Generator,
                     touches: int = 5, placements: list[str] | None = None,
                     seat_noise: float | Seating = SEAT_NOISE_MM, joint_noise: float = JOINT_NOISE,
                     plan: dict[tuple[str, str], np.ndarray] | None = None,
                     nominal: Robot | None = None, max_attempts: int = 20,
                     progress=None, joint_decimals: int | None = None) -> Experiment:
    """Make ``true_robot`` touch every hole of every placement ``touches`` times.

    Stages: the placements checked (``_placements``); per hole, the seated targets and the
    stylus orientations with the true robot's inverse kinematics (``_touch_planned``,
    ``_touch_random``); the rows gathered (``_TouchRows``); the joint reading noise and
    rounding (``recorded_joints``).

    Parameters
    ----------
    true_robot : the robot that moves (its sphere centre is seated exactly, then displaced by
        ``seat_noise`` mm, 1 sigma per axis, or as a ``Seating`` says).
    plate : holes and placements; ``placements`` restricts them.
    touches : touches per hole (ignored with a plan: the plan's rows are used).
    joint_noise : 1-sigma reading noise, deg for revolute and mm for prismatic joints.
    plan : planned nominal joint values (K, n) per (placement, hole); each touch reproduces
        the NOMINAL robot's flange orientation at the planned joints, starting from them.
    nominal : the nominal robot (required with ``plan``).
    progress : optional callable(done, total) after each hole.
    joint_decimals : the recorded readings rounded to this many decimals in the robot
        file's units, as a pendant shows them (``quantise_readings``; None: not rounded).
    """
    names = _placements(plate, placements, plan, nominal)
    seating = _seating(seat_noise)
    rows = _TouchRows()
    total = sum(len(plate.hole_ids) for _ in names)
    done = 0
    approximated: list[np.ndarray] = []  # deg, planned touches not reproduced exactly
    for name in names:
        seated = dict(zip(plate.hole_ids, plate.seated_points_world(name), strict=True))
        q_ref = None if plan is not None else reference_configuration(true_robot, plate, name,
                                                                      rng)
        for hole in plate.hole_ids:
            if plan is not None:
                if (name, hole) not in plan:
                    done += 1
                    continue
                q, dirs, target, turned = _touch_planned(
                    true_robot, nominal, plate, name, hole, seated[hole],
                    np.atleast_2d(plan[(name, hole)]), seating, rng)
                if turned is not None:
                    approximated.append(turned)
            else:
                q, dirs, target = _touch_random(true_robot, plate, name, hole, seated[hole],
                                                q_ref, touches, seating, rng, max_attempts)
            rows.add(name, hole, q, dirs, target)
            done += 1
            if progress is not None:
                progress(done, total)
    if not rows.q:
        raise PlanningError(None, "nothing to simulate: the plan has no rows for these "
                            "placements")
    if approximated:
        turned = np.concatenate(approximated)
        warnings.warn(f"{turned.size} planned touch(es) cannot be reproduced at the planned "
                      "flange orientation by the true robot within its joint limits; they "
                      "were touched at the nearest orientation it reaches (turned by up to "
                      f"{turned.max():.2f} deg)", stacklevel=2)
    q_true, q_rec = recorded_joints(true_robot, np.concatenate(rows.q), joint_noise, rng,
                                    joint_decimals)
    return rows.experiment(q_true, q_rec)


def _placements(plate: Plate, placements: list[str] | None, plan, nominal) -> list[str]:
    """The placements to touch (default all), checked against the plate and the plan."""
    names = list(plate.placements) if placements is None else list(placements)
    for name in names:
        if name not in plate.placements:
            raise PlanningError(None, f"placement '{name}' is not in the plate file "
                                f"(known: {', '.join(plate.placements)})")
    if plan is not None and nominal is None:
        raise ModelError("a plan needs the nominal robot to turn its joints into orientations")
    return names


def _touch_planned(robot: Robot, nominal: Robot, plate: Plate, placement: str, hole: str,
                   seated: np.ndarray, q_plan: np.ndarray, seating: Seating,
                   rng: np.random.Generator):
    """(q, directions, targets, turned deg or None) of one hole's planned touches: the
    nominal robot's flange orientation at the planned joints, reached by the true robot
    from them (the nearest reachable orientation where that fails)."""
    R = model_for(nominal).pose(q_plan, nominal.parameters())[:, :3, :3]
    axis = robot.tool_axis_unit()
    target = seated + seating.draw(len(q_plan), rng) \
        + seating.offset(plate, placement, R @ axis)
    result = _reach_from(robot, target, R, q_plan, rng)
    q, dirs, turned = result.q, R @ axis, None
    if not result.ok.all():
        bad = np.flatnonzero(~result.ok)
        q[bad], dirs[bad], turned = _nearest_orientation(
            robot, plate, placement, target[bad], q_plan[bad], R[bad], hole)
    return q, dirs, target, turned


def _touch_random(robot: Robot, plate: Plate, placement: str, hole: str, seated: np.ndarray,
                  q_ref: np.ndarray, touches: int, seating: Seating,
                  rng: np.random.Generator, max_attempts: int):
    """(q, directions, targets) of ``touches`` touches of one hole at stylus directions drawn
    in the tilt cone, on ``q_ref``'s arm branch where it can (``reach``)."""
    target = seated + seating.draw(touches, rng)
    q, dirs, target, missing = _reach_in_cone(
        robot, target, lambda k: sample_directions(plate, placement, k, rng), rng, q_ref,
        max_attempts, offset=lambda d: seating.offset(plate, placement, d))
    if missing.size:
        raise PlanningError(hole, f"placement {placement}: no reachable stylus "
                            f"orientation found in {max_attempts} attempts")
    return q, dirs, target


def _reach_in_cone(robot: Robot, target: np.ndarray, draw, rng: np.random.Generator,
                   q_ref: np.ndarray, max_attempts: int, offset=None):
    """(q, directions, aims, rows still missing) of reaching each target (N, 3) mm at stylus
    directions ``draw(k)`` -> (directions (k, 3), spins (k,)) drawn again for the rows not
    yet reached, up to ``max_attempts`` times, on ``q_ref``'s arm branch where it can
    (``reach``); ``offset(directions)`` (k, 3) mm moves a row's aim with its direction."""
    axis = robot.tool_axis_unit()
    q = np.zeros((len(target), robot.n_joints))
    dirs = np.zeros((len(target), 3))
    aims = np.array(target, dtype=float)
    missing = np.arange(len(target))
    for _ in range(max_attempts):
        d, spin = draw(missing.size)
        aim = aims[missing] + (offset(d) if offset is not None else 0.0)
        result = reach(robot, aim, frame_from_axis(axis, d, spin), rng, q_ref=q_ref, starts=4)
        q[missing[result.ok]] = result.q[result.ok]
        dirs[missing[result.ok]] = d[result.ok]
        aims[missing[result.ok]] = aim[result.ok]
        missing = missing[~result.ok]
        if missing.size == 0:
            break
    return q, dirs, aims, missing


class _TouchRows:
    """The touches gathered hole by hole."""

    def __init__(self):
        self.placement: list[str] = []
        self.hole: list[str] = []
        self.touch: list[int] = []
        self.q: list[np.ndarray] = []
        self.dirs: list[np.ndarray] = []
        self.targets: list[np.ndarray] = []

    def add(self, placement: str, hole: str, q: np.ndarray, dirs: np.ndarray,
            target: np.ndarray) -> None:
        self.placement += [placement] * len(q)
        self.hole += [hole] * len(q)
        self.touch += list(range(1, len(q) + 1))
        self.q.append(q)
        self.dirs.append(dirs)
        self.targets.append(target)

    def experiment(self, q_true: np.ndarray, q_recorded: np.ndarray) -> Experiment:
        return Experiment(placement=np.array(self.placement, dtype=object),
                          hole=np.array(self.hole, dtype=object),
                          touch=np.array(self.touch), q_recorded=q_recorded, q_true=q_true,
                          directions=np.concatenate(self.dirs),
                          seated_true=np.concatenate(self.targets))


def recorded_joints(robot: Robot, q_reached: np.ndarray, joint_noise: float,
                    rng: np.random.Generator, decimals: int | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(true, recorded) joint readings (N, n) of the joint positions inverse kinematics
    found (``q_reached``): the joints read those minus their terms (``commanded_joints``);
    the recorded ones add Gaussian noise of 1-sigma ``joint_noise`` (deg revolute, mm
    prismatic) and are rounded to ``decimals`` (``quantise_readings``)."""
    noise_scale = np.where(robot.revolute_mask, math.radians(joint_noise), joint_noise)
    q_true = commanded_joints(robot, q_reached)
    q_rec = quantise_readings(robot, q_true + noise_scale * rng.normal(size=q_true.shape),
                              decimals)
    return q_true, q_rec


def quantise_readings(robot: Robot, q: np.ndarray, decimals: int | None) -> np.ndarray:
    """Joint readings (N, n), internal units, rounded to ``decimals`` decimals in the robot
    file's units (deg or rad, mm), as a teach pendant shows them; None leaves them as they
    are."""
    if decimals is None:
        return q
    if int(decimals) != decimals or decimals < 0:
        raise ModelError(f"joint decimals must be a whole number >= 0, got {decimals}")
    return robot.to_internal(np.round(robot.to_file_units(q), int(decimals)))


def _nearest_orientation(robot: Robot, plate: Plate, placement: str, target: np.ndarray,
                         q_start: np.ndarray, R: np.ndarray, hole: str
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seat ``target`` (M, 3) by position-only inverse kinematics from the planned joints
    (so the orientation stays as close to the planned ``R`` as the joint limits allow).
    Returns the joints (M, n), stylus directions (M, 3) and how far (deg) each flange
    orientation turned from the planned one; a touch still unreachable, or tilted beyond
    ``max_tilt``, is an error."""
    model, p = model_for(robot), robot.parameters()
    lo, hi = robot.joint_limits()
    sol = solve_ik(model, p, target, q_start, lo, hi, revolute=robot.revolute_mask,
                   tol_pos=1e-10)
    R_new = model.pose(sol.q, p)[:, :3, :3]
    dirs = R_new @ robot.tool_axis_unit()
    ok = (sol.position_error < 1e-7) & sol.within_limits \
        & (tilt_of(plate, placement, dirs) <= plate.max_tilt + 1e-9)
    if not ok.all():
        raise PlanningError(hole, f"placement {placement}: the true robot cannot reach a "
                            "planned touch (nor a nearby orientation within the tilt cone)")
    cos = (np.einsum("nij,nij->n", R, R_new) - 1.0) / 2.0
    return sol.q, dirs, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _reach_from(robot: Robot, target: np.ndarray, R: np.ndarray, q_start: np.ndarray,
                rng: np.random.Generator) -> ReachResult:
    """Reach each target from its own start (a planned configuration) first."""
    model, p = model_for(robot), robot.parameters()
    lo, hi = robot.joint_limits()
    sol = solve_ik(model, p, target, q_start, lo, hi, target_rot=R,
                   revolute=robot.revolute_mask, tol_pos=1e-10)
    ok = (sol.position_error < 1e-7) & (sol.orientation_error < 1e-8) & sol.within_limits
    q = sol.q.copy()
    if not ok.all():
        bad = np.flatnonzero(~ok)
        retry = reach(robot, target[bad], R[bad], rng, starts=8)
        for k, b in enumerate(bad):
            if retry.ok[k]:
                q[b] = retry.q[k]
                ok[b] = True
    return ReachResult(q=q, ok=ok)


# --------------------------------------------------------------------- tracker points
INSTRUMENT_DISTANCE_MM = (2000.0, 4000.0)  # horizontal distance from the robot's base
INSTRUMENT_HEIGHT_MM = (-500.0, 1000.0)    # height above the robot's base
INSTRUMENT_TILT_DEG = 5.0                  # largest roll and pitch of a set-up


@dataclass(frozen=True)
class InstrumentPose:
    """Where an instrument (laser tracker, camera) stands: T_world_instrument from ``xyz``
    (mm) and ``rpy`` (rad, R = Rz(y) Ry(p) Rx(r))."""

    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]

    def matrix(self) -> np.ndarray:
        """T_world_instrument, 4x4."""
        return pose_matrix(self.xyz, self.rpy)


def draw_instrument_poses(rng: np.random.Generator, count: int,
                          centre: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0)
                          ) -> list[InstrumentPose]:
    """``count`` instrument set-ups around ``centre`` (world, mm; the robot's base), by this
    rule: each at a horizontal distance uniform in ``INSTRUMENT_DISTANCE_MM`` (2-4 m) at a
    uniform azimuth, a height uniform in ``INSTRUMENT_HEIGHT_MM`` (-0.5 to +1 m), a uniform
    yaw, and roll and pitch uniform within +-``INSTRUMENT_TILT_DEG`` (5 deg): a tracker on a
    tripod, levelled roughly."""
    if count < 1:
        raise ModelError(f"the number of instrument set-ups must be at least 1, got {count}")
    centre = np.asarray(centre, dtype=float)
    tilt = math.radians(INSTRUMENT_TILT_DEG)
    poses = []
    for _ in range(count):
        distance = rng.uniform(*INSTRUMENT_DISTANCE_MM)
        azimuth = rng.uniform(0.0, 2.0 * math.pi)
        height = rng.uniform(*INSTRUMENT_HEIGHT_MM)
        roll, pitch = rng.uniform(-tilt, tilt, size=2)
        yaw = rng.uniform(-math.pi, math.pi)
        xyz = centre + np.array([distance * math.cos(azimuth), distance * math.sin(azimuth),
                                 height])
        poses.append(InstrumentPose(tuple(float(v) for v in xyz),
                                    (float(roll), float(pitch), float(yaw))))
    return poses


@dataclass(frozen=True)
class PointExperiment:
    """A simulated tracker data set: per row the instrument set-up (``placement``), a
    running number per set-up, the recorded and the error-free joint values (internal
    units), and the measured and the true probe point in the set-up's instrument frame (mm);
    ``instruments`` maps each set-up to T_world_instrument (4x4)."""

    placement: np.ndarray
    touch: np.ndarray
    q_recorded: np.ndarray
    q_true: np.ndarray
    point_measured: np.ndarray
    point_true: np.ndarray
    instruments: dict[str, np.ndarray]


def _instrument_matrices(instruments, rng: np.random.Generator, robot: Robot
                         ) -> dict[str, np.ndarray]:
    if isinstance(instruments, (int, np.integer)):
        poses = draw_instrument_poses(rng, int(instruments), robot.base_xyz)
        return {f"T{k}": p.matrix() for k, p in enumerate(poses, start=1)}
    items = (instruments.items() if isinstance(instruments, dict)
             else ((f"T{k}", T) for k, T in enumerate(instruments, start=1)))
    out = {}
    for name, T in items:
        T = np.asarray(T.matrix() if isinstance(T, InstrumentPose) else T, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)) or \
                np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max() > 1e-9:
            raise ModelError(f"instrument {name}: T_world_instrument must be a finite 4x4 "
                             "rigid transform")
        out[str(name)] = T
    if not out:
        raise ModelError("no instrument set-up given")
    return out


def simulate_points(true_robot: Robot, rng: np.random.Generator, poses: int = 40,
                    instruments=1, noise_mm: float = POINT_NOISE_MM, configurations=None,
                    joint_noise: float = JOINT_NOISE, joint_decimals: int | None = None
                    ) -> PointExperiment:
    """Probe points of ``true_robot`` measured by an external instrument (laser tracker).

    Parameters
    ----------
    true_robot : the robot that moves; its sphere centre is the measured point.
    poses : configurations per instrument set-up (ignored with ``configurations``).
    instruments : the set-ups: a count (poses drawn by ``draw_instrument_poses`` around the
        robot's base, named T1, T2, ...), a list of T_world_instrument (4x4, or
        ``InstrumentPose``; named T1, T2, ...), or a dict name -> T_world_instrument.
    noise_mm : 1-sigma measurement noise of the instrument, mm per axis.
    configurations : joint values (internal units): one (P, n) array used at every set-up,
        or a list with one (P_k, n) array per set-up (a plan); default ``poses`` configurations
        per set-up uniform within the joint limits (``random_configurations``).
    joint_noise : 1-sigma joint reading noise, deg for revolute and mm for prismatic joints.
    joint_decimals : the recorded readings rounded as ``simulate_touches`` does (None: not).

    The measured point is ``T_instrument_world p_true(q_true)`` plus Gaussian noise; the
    recorded joints are ``q_true`` plus Gaussian joint noise.
    """
    for name, value in (("noise_mm", noise_mm), ("joint_noise", joint_noise)):
        if not (math.isfinite(value) and value >= 0):
            raise ModelError(f"{name} must be a finite number >= 0, got {value}")
    matrices = _instrument_matrices(instruments, rng, true_robot)
    n = true_robot.n_joints
    if configurations is None:
        if poses < 1:
            raise ModelError(f"poses must be at least 1, got {poses}")
        per_setup = [random_configurations(true_robot, poses, rng) for _ in matrices]
    elif isinstance(configurations, np.ndarray) and configurations.ndim == 2:
        per_setup = [configurations] * len(matrices)
    else:
        per_setup = [np.atleast_2d(np.asarray(c, dtype=float)) for c in configurations]
        if len(per_setup) != len(matrices):
            raise ModelError(f"{len(per_setup)} configuration sets for {len(matrices)} "
                             "instrument set-ups")
    if any(c.shape[1:] != (n,) or not np.all(np.isfinite(c)) for c in per_setup):
        raise ModelError(f"configurations must be finite arrays of {n} joint values per row")
    q_true = np.concatenate(per_setup).astype(float)
    names = np.array([name for name, c in zip(matrices, per_setup, strict=True)
                      for _ in range(len(c))], dtype=object)
    touch = np.concatenate([np.arange(1, len(c) + 1) for c in per_setup])
    p_world = sphere_positions(true_robot, q_true)
    point_true = np.empty_like(p_world)
    for name, T in matrices.items():
        rows = names == name
        point_true[rows] = (p_world[rows] - T[:3, 3]) @ T[:3, :3]  # R^T (p - t), row-wise
    point_measured = point_true + noise_mm * rng.normal(size=point_true.shape)
    noise_scale = np.where(true_robot.revolute_mask, math.radians(joint_noise), joint_noise)
    q_recorded = quantise_readings(true_robot,
                                   q_true + noise_scale * rng.normal(size=q_true.shape),
                                   joint_decimals)
    return PointExperiment(placement=names, touch=touch, q_recorded=q_recorded, q_true=q_true,
                           point_measured=point_measured, point_true=point_true,
                           instruments=matrices)


# --------------------------------------------------------------------- face touches
FACE_TOUCHES = 12  # default touches per face and placement
FACE_HALF_MM = 100.0  # smallest half-size of the square of a face the simulator touches
FACE_TILT = math.radians(60.0)  # largest stylus tilt from a face's inward normal
BOWL_SHAPE_RMS = math.sqrt(8.0 / 45.0)  # RMS of (u^2 + v^2) - 2/3 over the square [-1, 1]^2


@dataclass(frozen=True)
class FaceExperiment:
    """Simulated plane touches: per touch placement, face id, touch number, recorded and
    error-free joint values (internal units), the stylus direction (world) and the sphere
    centre the true robot rested at (mm)."""

    placement: np.ndarray
    plane: np.ndarray
    touch: np.ndarray
    q_recorded: np.ndarray
    q_true: np.ndarray
    directions: np.ndarray
    centre_true: np.ndarray


def face_extent(plate: Plate, face: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre (3,), in-plane axes (3, 2), half-size mm) of the square of a face the
    simulator touches, plate frame: about the holes' centroid projected onto the face, as
    wide as the hole pattern and at least ``FACE_HALF_MM`` (a plate's face, or the table
    under it, reaches beyond its holes)."""
    f = plate.faces[face]
    n, p0 = np.asarray(f.normal, dtype=float), np.asarray(f.point, dtype=float)
    holes = np.array(list(plate.holes.values()), dtype=float)
    c = holes.mean(axis=0)
    c = c - ((c - p0) @ n) * n
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    axes = np.stack([u, np.cross(n, u)], axis=1)
    spread = (holes - c) @ axes
    half = max(float(np.abs(spread).max()) if spread.size else 0.0, FACE_HALF_MM)
    return c, axes, half


def bowl_height(uv: np.ndarray, half: float, bowl_mm: float) -> np.ndarray:
    """Height (N,) mm along the face's normal of a shallow bowl at in-plane coordinates uv
    (N, 2) of a square face of half-size ``half``: a paraboloid, lowest at the centre, of
    RMS ``bowl_mm`` about its mean over the square."""
    rho = np.sum((np.asarray(uv, dtype=float) / half) ** 2, axis=1)
    return bowl_mm / BOWL_SHAPE_RMS * (rho - 2.0 / 3.0)


def simulate_face_touches(true_robot: Robot, plate: Plate, rng: np.random.Generator,
                          touches: int = FACE_TOUCHES, placements: list[str] | None = None,
                          seat_noise: float | Seating = SEAT_NOISE_MM,
                          joint_noise: float = JOINT_NOISE, bowl_mm: float = 0.0,
                          faces: list[str] | None = None, max_attempts: int = 20,
                          joint_decimals: int | None = None) -> FaceExperiment:
    """Make ``true_robot`` rest its probe ``touches`` times on every face (``faces``,
    default all the plate declares) at every placement, at points spread uniformly over the
    face's square (``face_extent``), stylus directions in the tilt cone about the face's
    inward normal. The sphere centre rests on the face moved out by the sphere's radius,
    plus the bowl (``bowl_height``, ``bowl_mm`` RMS about the best plane, 0: flat) and
    seating noise along the normal only (``seat_noise`` 1-sigma mm, or a ``Seating``'s
    noise; a ball on a flat face has no lateral seat)."""
    names = _placements(plate, placements, None, None)
    faces = list(plate.faces) if faces is None else list(faces)
    if not faces:
        raise PlanningError(None, "the plate file declares no faces to touch")
    for face in faces:
        if face not in plate.faces:
            raise PlanningError(None, f"face '{face}' is not in the plate file")
    seating = _seating(seat_noise)
    placement_col, plane_col, touch_col, qs, dirs_all, centres = [], [], [], [], [], []
    for name in names:
        T = plate.placements[name].T_world_plate()
        q_ref = reference_configuration(true_robot, plate, name, rng)
        for face in faces:
            c, axes, half = face_extent(plate, face)
            m = np.asarray(plate.faces[face].normal, dtype=float)
            uv = rng.uniform(-half, half, size=(touches, 2))
            along = plate.sphere_radius + bowl_height(uv, half, bowl_mm) \
                + seating.draw(touches, rng)[:, 2]
            local = c + uv @ axes.T + along[:, None] * m
            centre = local @ T[:3, :3].T + T[:3, 3]
            n_w = T[:3, :3] @ m
            q, dirs, _, missing = _reach_in_cone(
                true_robot, centre, lambda k, n=-n_w: _cone_directions(n, FACE_TILT, k, rng), rng,
                q_ref, max_attempts)
            if missing.size:
                raise PlanningError(None, f"placement {name}: face {face} cannot be reached "
                                    f"in {max_attempts} attempts")
            placement_col += [name] * touches
            plane_col += [face] * touches
            touch_col += list(range(1, touches + 1))
            qs.append(q)
            dirs_all.append(dirs)
            centres.append(centre)
    q_true, q_rec = recorded_joints(true_robot, np.concatenate(qs), joint_noise, rng,
                                    joint_decimals)
    return FaceExperiment(placement=np.array(placement_col, dtype=object),
                          plane=np.array(plane_col, dtype=object), touch=np.array(touch_col),
                          q_recorded=q_rec, q_true=q_true, directions=np.concatenate(dirs_all),
                          centre_true=np.concatenate(centres))


def simulate_planned_face_touches(true_robot: Robot, nominal: Robot, plate: Plate,
                                  placement, plane, q_plan: np.ndarray,
                                  rng: np.random.Generator,
                                  seat_noise: float | Seating = SEAT_NOISE_MM,
                                  joint_noise: float = JOINT_NOISE, bowl_mm: float = 0.0,
                                  joint_decimals: int | None = None) -> FaceExperiment:
    """Face touches at a plan's joints ``q_plan`` (N, n) (``placement``, ``plane`` (N,) its
    placement and face ids): each rests the true robot's sphere centre where the NOMINAL
    robot's lies at the planned joints, projected onto the face's sphere plane (moved along
    the normal by the bowl, ``bowl_height`` over the face's square, and by the seating
    noise), at the nominal's flange orientation, reached from the planned joints."""
    placement = np.asarray(placement, dtype=object)
    plane = np.asarray(plane, dtype=object)
    q_plan = np.atleast_2d(np.asarray(q_plan, dtype=float))
    seating = _seating(seat_noise)
    pose = model_for(nominal).pose(q_plan, nominal.parameters())
    R = pose[:, :3, :3]
    planned = sphere_positions(nominal, q_plan)
    centre = np.zeros_like(planned)
    for k, (pl, f) in enumerate(zip(placement.tolist(), plane.tolist(), strict=True)):
        n, d = plate.face_plane_world(f, pl)
        centre[k] = planned[k] - (planned[k] @ n - d) * n
        if bowl_mm:
            c, axes, half = face_extent(plate, f)
            T = plate.placements[pl].T_world_plate()
            uv = ((centre[k] - T[:3, 3]) @ T[:3, :3] - c) @ axes
            centre[k] += bowl_height(uv[None], half, bowl_mm)[0] * n
        centre[k] += seating.draw(1, rng)[0, 2] * n
    result = _reach_from(true_robot, centre, R, q_plan, rng)
    q = result.q
    if not result.ok.all():
        raise PlanningError(None, f"{int((~result.ok).sum())} planned face touch(es) cannot "
                            "be reached by the true robot at the planned flange orientation")
    touch = np.zeros(len(q), dtype=int)
    count: dict[tuple, int] = {}
    for k, key in enumerate(zip(placement.tolist(), plane.tolist(), strict=True)):
        count[key] = count.get(key, 0) + 1
        touch[k] = count[key]
    q_true, q_rec = recorded_joints(true_robot, q, joint_noise, rng, joint_decimals)
    return FaceExperiment(placement=placement, plane=plane, touch=touch, q_recorded=q_rec,
                          q_true=q_true, directions=R @ true_robot.tool_axis_unit(),
                          centre_true=centre)


def _cone_directions(axis: np.ndarray, max_tilt: float, count: int, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (count, 3) uniform on the cap of half-angle ``max_tilt`` (rad) about
    the unit ``axis``, and spins (count,) rad."""
    cos_tilt = 1.0 - rng.random(count) * (1.0 - math.cos(max_tilt))
    sin_tilt = np.sqrt(np.maximum(0.0, 1.0 - cos_tilt ** 2))
    azimuth = rng.random(count) * 2.0 * math.pi
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    d = (sin_tilt * np.cos(azimuth))[:, None] * u + (sin_tilt * np.sin(azimuth))[:, None] * v \
        + cos_tilt[:, None] * axis
    return d, rng.random(count) * 2.0 * math.pi
