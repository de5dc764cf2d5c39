"""Candidate touches: feasible (joint values, stylus direction) pairs for every hole.

For every placement and hole, stylus directions are drawn uniformly on the plate's tilt cap
(``optcal.simulate.sample_directions``) with a uniform spin about the stylus, and inverse
kinematics on the NOMINAL robot (``optcal.model.ik.solve_ik``, batched over every hole at once)
seats the sphere centre at the hole's seated point with that flange orientation. These
uniform candidates are the population random baseline plans are drawn from. For the design
only, extra candidates are drawn near the rim of the cap (``CandidateOptions.extra``,
``rim_directions``: informative designs sit near the rim), through the same branches and
filters; ``CandidateSet.uniform`` tells the two apart.

Arm branches: a short discovery pass starts every problem from random configurations; the
solutions found are labelled by the signs of the robot's *branch joints* (the joints whose
value alone makes the arm singular, found numerically once per robot: e.g. the elbow and the
wrist flip of a 6R arm). The main pass then starts every sampled orientation from one
representative of each branch found at that hole, so that each orientation is reached on
every branch the limits allow.

A candidate is kept when it converged (0.01 mm is the target; the solver gets 1e-7 mm), lies
within the joint limits with a margin, is away from singularities (smallest singular value of
the scaled 6 x n joint Jacobian over its largest above a threshold), passes the plate
guard (the stylus, the flange and every MOVING joint frame origin that lies over the plate's
footprint, grown by a margin, is above the plate's surface plane by a clearance; frame origins
that do not move with the joints, fixed to the base, are not judged), and can be driven: its
approach configuration (the sphere centre ``approach_mm`` back along the stylus, the touch's
flange orientation, ``optcal.programs.touches.approach_configurations``) is reachable within
the limits on the touch's arm branch, so that ``optcal program`` accepts every planned touch.
Stylus directions are drawn on the tilt cap shrunk by ``tilt_margin_deg`` (the operator's
orientation error: a touch made that far off the plan stays within ``max_tilt``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize_scalar

from optcal.exceptions import PlanningError
from optcal.files.plate import Plate
from optcal.model.ik import solve_ik, wrap_into_limits
from optcal.model.kinematics import NumpyKinematics, model_for
from optcal.model.robot import Robot
from optcal.model.transforms import angular_jacobian, frame_from_axis, rot_x, rot_z, rpy_matrix
from optcal.programs.touches import MAX_APPROACH_SWING_DEG
from optcal.simulate import random_configurations, sample_directions, tilt_of


@dataclass(frozen=True)
class CandidateOptions:
    """Filters and effort of the candidate search.

    limit_margin_deg / limit_margin_mm : distance kept from every joint limit.
    min_singular_ratio : smallest / largest singular value of the 6 x n joint Jacobian
        (rotation rows times the robot's length scale) below which a candidate is rejected.
    guard_margin_mm : growth of the plate's footprint (hole bounding box) for the guard.
    guard_clearance_mm : height above the plate's surface the guarded points must keep.
    discovery_samples : orientations per hole of the discovery pass.
    discovery_starts : random starts per orientation in the discovery pass.
    max_branches : at most this many branches per hole are started from in the main pass.
    oversample : orientations per hole in the main pass = oversample * count / branches.
    max_rounds : main passes before giving up on a hole with too few candidates.
    extra : candidates per hole drawn IN ADDITION to the ``count`` uniform ones, as a
        multiple of ``count``, from the design sampling: stylus directions near the rim of
        the tilt cap (tilt uniform in angle over the outer ``rim_band_deg``), uniform
        azimuth and spin. Informative designs sit near the rim; random baseline plans are
        drawn from the uniform candidates only (``CandidateSet.uniform``).
    rim_band_deg : width of the rim band of the extra candidates, deg (at most max_tilt).
    approach_mm : a candidate needs a reachable approach this far back along the stylus
        (``optcal program``'s default 20 mm; None or 0: not checked).
    tilt_margin_deg : stylus directions are drawn within ``max_tilt - tilt_margin_deg``.
    """

    limit_margin_deg: float = 5.0
    limit_margin_mm: float = 5.0
    min_singular_ratio: float = 0.02
    guard_margin_mm: float = 30.0
    guard_clearance_mm: float = 5.0
    discovery_samples: int = 24
    discovery_starts: int = 4
    max_branches: int = 8
    oversample: float = 1.6
    max_rounds: int = 4
    extra: float = 0.5
    rim_band_deg: float = 10.0
    approach_mm: float | None = 20.0
    tilt_margin_deg: float = 0.0


@dataclass(frozen=True)
class CandidateSet:
    """Feasible candidate touches of every (placement, hole), flat over all candidates.

    ``groups[g]`` is the (placement, hole) of group g; ``group`` (M,) the group of each
    candidate; ``q`` (M, n) nominal joint values (internal rad / mm); ``direction`` (M, 3)
    unit stylus direction (world, towards the tip); ``tilt`` (M,) rad; ``sphere`` (M, 3)
    sphere centre of the nominal robot (world, mm); ``seated`` (G, 3) the seated points;
    ``branch`` (M,) text label; ``singular_ratio`` (M,) the conditioning figure;
    ``uniform`` (M,) bool: drawn uniformly on the tilt cap with a uniform spin (the
    population random baseline plans come from), False for the extra rim candidates
    (``CandidateOptions.extra``); None means all uniform.
    """

    groups: tuple[tuple[str, str], ...]
    group: np.ndarray
    q: np.ndarray
    direction: np.ndarray
    tilt: np.ndarray
    sphere: np.ndarray
    seated: np.ndarray
    branch: np.ndarray
    singular_ratio: np.ndarray
    branch_joints: tuple[int, ...] = ()
    stats: dict = field(default_factory=dict, compare=False)
    uniform: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.q)

    def members(self, g: int) -> np.ndarray:
        """Indices of the candidates of group ``g``."""
        return np.flatnonzero(self.group == g)

    @property
    def is_uniform(self) -> np.ndarray:
        """(M,) bool: the candidates drawn uniformly on the tilt cap."""
        return np.ones(len(self.q), dtype=bool) if self.uniform is None else self.uniform

    def uniform_members(self, g: int) -> np.ndarray:
        """Indices of the uniformly drawn candidates of group ``g``."""
        return np.flatnonzero((self.group == g) & self.is_uniform)

    @property
    def placement(self) -> np.ndarray:
        return np.array([self.groups[g][0] for g in self.group], dtype=object)

    @property
    def hole(self) -> np.ndarray:
        return np.array([self.groups[g][1] for g in self.group], dtype=object)

    def subset(self, rows: np.ndarray) -> CandidateSet:
        rows = np.asarray(rows, dtype=int)
        return CandidateSet(self.groups, self.group[rows], self.q[rows], self.direction[rows],
                            self.tilt[rows], self.sphere[rows], self.seated,
                            self.branch[rows], self.singular_ratio[rows], self.branch_joints,
                            self.stats, None if self.uniform is None else self.uniform[rows])


# --------------------------------------------------------------------- Jacobians
def singular_ratio(model: NumpyKinematics, p: np.ndarray, q: np.ndarray,
                   length_scale: float) -> np.ndarray:
    """sigma_min / sigma_max (N,) of the 6 x n Jacobian [d pos/dq; L * omega/dq] (mm), with
    prismatic columns times L (L mm of travel weigh as much as 1 rad of turn)."""
    ev = model.evaluate_all(q, p)
    J = np.concatenate([ev["Jq"], length_scale * angular_jacobian(ev["rot"], ev["Jrot_q"])],
                       axis=1)
    J = J * np.where(model.revolute, 1.0, length_scale)  # prismatic columns: L mm ~ 1 rad
    s = np.linalg.svd(J, compute_uv=False)
    return s[:, -1] / np.maximum(s[:, 0], 1e-300) if J.shape[2] >= 6 else \
        s[:, min(J.shape[1], J.shape[2]) - 1] / np.maximum(s[:, 0], 1e-300)


def length_scale(robot: Robot) -> float:
    """mm per rad of the robot (sum of |a|, |d| and |tool|), used to weigh rotations."""
    total = float(np.linalg.norm(robot.tool_xyz))
    for j in robot.joints:
        total += abs(j.a) + abs(j.d)
    return max(total, 1.0)


@lru_cache(maxsize=16)
def _branch_joints_cached(robot: Robot) -> tuple[tuple[int, float], ...]:
    model, p = NumpyKinematics(robot), robot.parameters()
    rng = np.random.default_rng(7)
    L = length_scale(robot)
    q_rand = random_configurations(robot, 12, rng)
    out = []
    for j in np.flatnonzero(robot.revolute_mask):
        if j == 0:
            continue  # the first joint turns the whole arm: never a branch by itself

        def worst(phi: float, j: int = j) -> float:
            q = q_rand.copy()
            q[:, j] = phi
            return float(np.median(singular_ratio(model, p, q, L)))

        grid = np.linspace(-math.pi, 0.0, 37)  # singular at phi and phi + pi alike
        values = [worst(g) for g in grid]
        k = int(np.argmin(values))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = minimize_scalar(worst, bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        if res.fun < 1e-6:
            out.append((int(j), float(res.x)))
    return tuple(out)


def branch_joints(robot: Robot) -> tuple[tuple[int, float], ...]:
    """(joint index, singular value phi) of every revolute joint whose value alone makes the
    arm singular (q_j = phi or phi + pi, whatever the other joints): its sign relative to phi
    (``sin(q_j - phi)``) tells two arm branches apart. Found numerically, once per robot."""
    return _branch_joints_cached(robot)


def shoulder_frame(robot: Robot) -> int | None:
    """Frame index of the wrist centre (frame n-2) whose side of the first joint's axis
    (front ``f`` / back ``b`` along frame 1's x axis) tells the two shoulder branches of a
    revolute base joint apart (an arm reaching a point over its front or over its back);
    None for arms with fewer than 5 joints or a prismatic first joint. On ur5 the
    front/back sign with the elbow and wrist signs separates all 8 inverse-kinematics
    solutions of a pose."""
    if robot.n_joints < 5 or not robot.revolute_mask[0]:
        return None
    return robot.n_joints - 2


def branch_labels(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Text label (N,) of the arm branch of each configuration, e.g. ``"j3+ j5-"``."""
    q = np.atleast_2d(q)
    joints = branch_joints(robot)
    names = robot.joint_names
    parts = [[f"{names[j]}{'+' if s >= 0 else '-'}" for s in np.sin(q[:, j] - phi)]
             for j, phi in joints]
    wrist = shoulder_frame(robot)
    if wrist is not None:
        o = NumpyKinematics(robot).evaluate_all(q, robot.parameters())["origins"]
        first = robot.joints[0]
        R1 = (rpy_matrix(robot.base_rpy) @ rot_x(first.alpha))[None] @ rot_z(first.theta
                                                                             + q[:, 0])
        side = np.einsum("ni,ni->n", o[:, wrist] - o[:, 1], R1[:, :, 0])
        parts.insert(0, [f"{names[0]}{'f' if s >= 0 else 'b'}" for s in side])
    if not parts:
        return np.full(len(q), "single", dtype=object)
    return np.array([" ".join(p) for p in zip(*parts, strict=True)], dtype=object)


# --------------------------------------------------------------------- guard
def moving_frames(robot: Robot) -> np.ndarray:
    """Indices of the frame origins 1..n that move with the joints (bool mask over 0..n)."""
    q = random_configurations(robot, 6, np.random.default_rng(3))
    origins = NumpyKinematics(robot).evaluate_all(q, robot.parameters())["origins"]
    spread = np.ptp(origins, axis=0).max(axis=1)
    return spread > 1e-6


def plate_guard(robot: Robot, plate: Plate, placement: str, q: np.ndarray,
                options: CandidateOptions = CandidateOptions()) -> np.ndarray:
    """True (N,) where the stylus, the flange and every moving frame origin over the plate's
    grown footprint stay ``guard_clearance_mm`` above the plate's surface plane."""
    ev = NumpyKinematics(robot).evaluate_all(q, robot.parameters())
    T_plate_world = np.linalg.inv(plate.placements[placement].T_world_plate())
    origins = ev["origins"][:, moving_frames(robot)]  # (N, k, 3) the moving ones
    flange = ev["origins"][:, -1]
    sphere = ev["pos"]
    # the stylus: points from the flange towards the sphere (the sphere itself is seated)
    t = np.linspace(0.0, 0.9, 10)
    stylus = flange[:, None] + t[None, :, None] * (sphere - flange)[:, None]
    pts = np.concatenate([origins, flange[:, None], stylus], axis=1)
    local = pts @ T_plate_world[:3, :3].T + T_plate_world[:3, 3]
    holes = np.array(list(plate.holes.values()), dtype=float)
    lo = holes[:, :2].min(axis=0) - options.guard_margin_mm
    hi = holes[:, :2].max(axis=0) + options.guard_margin_mm
    top = holes[:, 2].max()
    over = np.all((local[..., :2] >= lo) & (local[..., :2] <= hi), axis=2)
    below = local[..., 2] < top + options.guard_clearance_mm
    return ~np.any(over & below, axis=1)


# --------------------------------------------------------------------- search
def solve_poses(robot: Robot, points: np.ndarray, R: np.ndarray, q0: np.ndarray,
                rounds: int = 10, chunk_iter: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres ``points`` (N, 3) with flange orientations ``R`` (N, 3, 3) on the
    nominal robot from the starts ``q0`` (N, n): batched IK in short rounds, problems that
    stop improving dropped early. Returns joint values (N, n) within the limits and a
    success flag (N,) (1e-7 mm, 1e-8 rad)."""
    model, p = NumpyKinematics(robot), robot.parameters()
    lo, hi = robot.joint_limits()
    rev = robot.revolute_mask
    N = len(points)
    q = np.array(q0, dtype=float)
    ok = np.zeros(N, dtype=bool)
    err_prev = np.full(N, np.inf)
    todo = np.arange(N)
    for _ in range(rounds):
        if todo.size == 0:
            break
        sol = solve_ik(model, p, points[todo], q[todo], lo, hi, target_rot=R[todo],
                       revolute=rev, tol_pos=1e-10, max_iter=chunk_iter)
        q[todo] = sol.q
        good = (sol.position_error < 1e-7) & (sol.orientation_error < 1e-8) \
            & sol.within_limits
        ok[todo[good]] = True
        err = sol.position_error + 100.0 * sol.orientation_error
        keep = ~good & (err < 0.7 * err_prev[todo])
        err_prev[todo] = err
        todo = todo[keep]
    return wrap_into_limits(q, rev, lo, hi), ok


def _filters(robot: Robot, plate: Plate, groups, gidx: np.ndarray, q: np.ndarray,
             options: CandidateOptions) -> tuple[np.ndarray, np.ndarray]:
    """Limit margin, singularity and plate guard; returns (keep mask, singular ratios)."""
    lo, hi = robot.joint_limits()
    margin = np.where(robot.revolute_mask, math.radians(options.limit_margin_deg),
                      options.limit_margin_mm)
    inside = np.all((q >= lo + margin) & (q <= hi - margin), axis=1)
    ratio = np.zeros(len(q))
    if len(q):
        ratio = singular_ratio(NumpyKinematics(robot), robot.parameters(), q,
                               length_scale(robot))
    keep = inside & (ratio >= options.min_singular_ratio)
    for name in {groups[g][0] for g in np.unique(gidx)}:
        rows = np.flatnonzero(np.array([groups[g][0] == name for g in gidx]) & keep)
        if rows.size:
            keep[rows] &= plate_guard(robot, plate, name, q[rows], options)
    return keep, ratio


def drivable(robot: Robot, q: np.ndarray, approach_mm: float) -> np.ndarray:
    """True (N,) where the touch at joints q (N, n) has a reachable approach: the joints
    that put the sphere centre ``approach_mm`` back along the stylus with the touch's
    flange orientation, solved from the touch within the limits, on its arm branch (no
    joint turning more than ``MAX_APPROACH_SWING_DEG``). The definition of
    ``optcal.programs.touches.approach_configurations`` (what ``optcal program`` checks),
    by this module's short batched solve, which drops problems that stop improving (the
    plan's touches are checked again by ``approach_configurations`` itself)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    model, p = model_for(robot), robot.parameters()
    R = model.pose(q, p)[:, :3, :3]
    target = model.position(q, p) - approach_mm * (R @ robot.tool_axis_unit())
    q_app, ok = solve_poses(robot, target, R, q, rounds=6)
    rev = robot.revolute_mask
    turn = np.abs(np.angle(np.exp(1j * (q_app - q))))[:, rev]
    swing = np.degrees(turn.max(axis=1, initial=0.0))
    return ok & (swing <= MAX_APPROACH_SWING_DEG)


def _orientation_distance(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angles (A, B) between two stacks of rotations."""
    tr = np.einsum("aij,bij->ab", R_a, R_b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def _dedupe(q: np.ndarray, key: np.ndarray, rev: np.ndarray) -> np.ndarray:
    """Indices of the distinct solutions per key (same sample) in joint space."""
    keep = []
    for k in np.unique(key):
        rows = np.flatnonzero(key == k)
        chosen: list[int] = []
        for r in rows:
            if all(np.max(np.abs(np.where(rev, np.angle(np.exp(1j * (q[r] - q[c]))),
                                          q[r] - q[c]))) > 1e-4 for c in chosen):
                chosen.append(int(r))
        keep += chosen
    return np.array(sorted(keep), dtype=int)


def sampling_plate(plate: Plate, options: CandidateOptions) -> Plate:
    """The plate whose tilt cap the stylus directions are drawn on: ``max_tilt`` less
    ``options.tilt_margin_deg`` (PlanningError when nothing is left)."""
    if options.tilt_margin_deg <= 0.0:
        return plate
    tilt = plate.max_tilt - math.radians(options.tilt_margin_deg)
    if tilt <= 0.0:
        raise PlanningError(None, f"an orientation error of {options.tilt_margin_deg:g} deg "
                            f"leaves no tilt cap within the plate's max_tilt "
                            f"({math.degrees(plate.max_tilt):g} deg)")
    return replace(plate, max_tilt=tilt)


def rim_directions(plate: Plate, placement: str, count: int, rng: np.random.Generator,
                   band: float) -> tuple[np.ndarray, np.ndarray]:
    """Stylus directions (count, 3), world, near the rim of the tilt cap: tilt uniform in
    angle over [max_tilt - band, max_tilt] (rad), azimuth and spin (count,) uniform."""
    R = plate.placements[placement].T_world_plate()[:3, :3]
    band = min(max(band, 0.0), plate.max_tilt)
    tilt = plate.max_tilt - rng.random(count) * band
    azimuth = rng.random(count) * 2.0 * math.pi
    d_plate = np.stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                        -np.cos(tilt)], 1)
    spin = rng.random(count) * 2.0 * math.pi
    return d_plate @ R.T, spin


def _main_passes(robot: Robot, plate: Plate, groups, seated: np.ndarray, reps: dict,
                 R_found: np.ndarray, found_q: np.ndarray, count: int,
                 rng: np.random.Generator, options: CandidateOptions, sampler,
                 progress=None, pass_offset: int = 0, total_passes: int = 0
                 ) -> tuple[dict, int]:
    """Orientations from ``sampler(placement, n, rng)`` started from every branch found at
    their hole, until each hole has ``count`` feasible ones (or ``max_rounds`` passes)."""
    G = len(groups)
    axis = robot.tool_axis_unit()
    rev = robot.revolute_mask
    pool: dict[str, list[np.ndarray]] = {k: [] for k in ("g", "q", "dir", "sample")}
    have = np.zeros(G, dtype=int)
    sample_base = 0
    for round_ in range(options.max_rounds):
        lacking = [g for g in range(G) if have[g] < count]
        if not lacking:
            break
        rows_g, rows_dir, rows_spin, rows_start, rows_sample = [], [], [], [], []
        for g in lacking:
            branches = sorted(reps[g].items(), key=lambda kv: -len(kv[1]))
            if not branches:  # nothing found by discovery: random starts for this hole
                branches = [("random", [])]
            branches = branches[:options.max_branches]
            need = count - have[g]
            n_samples = int(math.ceil(options.oversample * (2 ** round_) * need
                                      / len(branches)))
            d, s = sampler(groups[g][0], n_samples, rng)
            Rg = frame_from_axis(axis, d, s)
            for _label, members in branches:
                if members:
                    nearest = np.argmin(_orientation_distance(Rg, R_found[members]), axis=1)
                    starts = found_q[np.array(members)[nearest]]
                else:
                    starts = random_configurations(robot, n_samples, rng)
                rows_g.append(np.full(n_samples, g))
                rows_dir.append(d)
                rows_spin.append(s)
                rows_start.append(starts)
                rows_sample.append(sample_base + np.arange(n_samples))
            sample_base += n_samples
        gi = np.concatenate(rows_g)
        di = np.concatenate(rows_dir)
        Ri = frame_from_axis(axis, di, np.concatenate(rows_spin))
        qi, oki = solve_poses(robot, seated[gi], Ri, np.concatenate(rows_start))
        si = np.concatenate(rows_sample)
        rows = np.flatnonzero(oki)
        keep, _ = _filters(robot, plate, groups, gi[rows], qi[rows], options)
        rows = rows[keep]
        rows = rows[_dedupe(qi[rows], si[rows], rev)]
        pool["g"].append(gi[rows])
        pool["q"].append(qi[rows])
        pool["dir"].append(di[rows])
        pool["sample"].append(si[rows])
        have += np.bincount(gi[rows], minlength=G)
        if progress is not None:
            progress(pass_offset + round_ + 1, total_passes)
    n = robot.n_joints
    out = {"g": np.concatenate(pool["g"]) if pool["g"] else np.zeros(0, int),
           "q": np.concatenate(pool["q"]) if pool["q"] else np.zeros((0, n)),
           "dir": np.concatenate(pool["dir"]) if pool["dir"] else np.zeros((0, 3))}
    return out, sample_base


def _subsample(groups, gall: np.ndarray, count: int, rng: np.random.Generator,
               required: bool, accept=None) -> np.ndarray:
    """``count`` rows per group drawn at random among those ``accept(rows) -> mask``
    admits (all rows by default; all admitted ones where fewer: a warning, or PlanningError
    for none when ``required``). ``accept`` is asked about a random prefix of each group's
    rows and then about more only where some were refused, so that a costly check runs on
    little more than the rows kept."""
    G = len(groups)
    order = [rng.permutation(np.flatnonzero(gall == g)) for g in range(G)]
    taken: list[list[int]] = [[] for _ in range(G)]
    seen = np.zeros(G, dtype=int)
    while True:
        batch = []
        for g in range(G):
            need = count - len(taken[g])
            if need > 0 and seen[g] < len(order[g]):
                more = order[g][seen[g]:seen[g] + need + (need // 8 if accept else 0)]
                seen[g] += len(more)
                batch.append(more)
        if not batch:
            break
        rows = np.concatenate(batch)
        ok = np.ones(len(rows), dtype=bool) if accept is None else accept(rows)
        for r in rows[ok]:
            if len(taken[gall[r]]) < count:
                taken[gall[r]].append(int(r))
    for g in range(G):
        if not taken[g] and required:
            raise PlanningError(groups[g][1], f"placement {groups[g][0]}: no feasible "
                                "stylus orientation (reach, joint limits, singularities, "
                                "the plate guard or the approach)")
        if len(taken[g]) < count and required:
            warnings.warn(f"placement {groups[g][0]} hole {groups[g][1]}: only "
                          f"{len(taken[g])} feasible candidates of {count}", stacklevel=3)
    return np.concatenate([np.sort(np.array(t, dtype=int)) for t in taken])


def _discover(robot: Robot, cap: Plate, groups, seated: np.ndarray,
              options: CandidateOptions, rng: np.random.Generator,
              starts: CandidateSet | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Configurations seating each group's point: (group (F,), q (F, n), flange rotations
    (F, 3, 3)). Groups that ``starts`` covers take its configurations; the others random
    starts at ``discovery_samples`` orientations, ``discovery_starts`` each."""
    model, p = model_for(robot), robot.parameters()
    known_g, known_q = [], []
    covered = set()
    if starts is not None:
        index = {key: g for g, key in enumerate(groups)}
        for g_old, key in enumerate(starts.groups):
            rows = starts.members(g_old)
            if key in index and rows.size:
                covered.add(index[key])
                known_g.append(np.full(rows.size, index[key]))
                known_q.append(starts.q[rows])
    todo = [g for g in range(len(groups)) if g not in covered]
    S, K0 = options.discovery_samples, options.discovery_starts
    g_idx = np.repeat(np.array(todo, dtype=int), S)
    dirs, spins = np.zeros((len(g_idx), 3)), np.zeros(len(g_idx))
    for k, g in enumerate(todo):
        d, sp = sample_directions(cap, groups[g][0], S, rng)
        dirs[k * S:(k + 1) * S], spins[k * S:(k + 1) * S] = d, sp
    R = frame_from_axis(robot.tool_axis_unit(), dirs, spins)
    rep = np.tile(np.arange(len(g_idx)), K0)
    q, ok = solve_poses(robot, seated[g_idx[rep]], R[rep],
                        random_configurations(robot, len(rep), rng))
    found_q = np.concatenate(known_q + [q[ok]])
    found_g = np.concatenate(known_g + [g_idx[rep[ok]]]).astype(int)
    known_R = [model.pose(k, p)[:, :3, :3] for k in known_q]
    return found_g, found_q, np.concatenate(known_R + [R[rep[ok]]])


def generate_candidates(robot: Robot, plate: Plate, count: int, rng: np.random.Generator,
                        placements: list[str] | None = None,
                        options: CandidateOptions = CandidateOptions(),
                        progress=None, required: bool = True,
                        starts: CandidateSet | None = None) -> CandidateSet:
    """``count`` feasible candidates per (placement, hole) on the nominal ``robot``, drawn
    uniformly on the tilt cap, plus ``options.extra * count`` rim candidates per hole.

    Parameters
    ----------
    robot, plate : the nominal robot and the plate (all its placements by default).
    count : uniform candidates per hole (fewer are returned, with a warning, where the
        robot's reach does not allow ``count``; PlanningError where a hole has none).
    rng : random generator (directions, spins, starts, subsampling).
    progress : optional callable(done, total) per pass.
    required : False: a hole with fewer feasible candidates (or none) is neither an error
        nor a warning (for screening candidate placements).
    starts : candidates found before at some of the same (placement, hole) groups: their
        configurations start the search there instead of the random discovery pass.
    """
    names = list(plate.placements) if placements is None else list(placements)
    groups = tuple((pl, h) for pl in names for h in plate.hole_ids)
    cap = sampling_plate(plate, options)
    seated = np.concatenate([plate.seated_points_world(pl) for pl in names])
    G = len(groups)
    model, p = model_for(robot), robot.parameters()
    n_extra = int(round(options.extra * count))
    total_passes = 1 + options.max_rounds * (2 if n_extra > 0 else 1)
    # ---- discovery: random starts (or the configurations of ``starts``), by branch
    found_g, found_q, found_R = _discover(robot, cap, groups, seated, options, rng, starts)
    if progress is not None:
        progress(1, total_passes)
    reps: dict[int, dict[str, list[int]]] = {g: {} for g in range(G)}
    for k, (g, lab) in enumerate(zip(found_g, branch_labels(robot, found_q), strict=True)):
        reps[int(g)].setdefault(lab, []).append(k)
    R_found = found_R
    # ---- main passes: the uniform candidates, then the rim ones
    pool, problems = _main_passes(
        robot, plate, groups, seated, reps, R_found, found_q, count, rng, options,
        lambda pl, n, r: sample_directions(cap, pl, n, r), progress, 1, total_passes)
    accept = None
    if options.approach_mm:
        def accept(rows, qq=pool["q"]):
            return drivable(robot, qq[rows], options.approach_mm)
    chosen = _subsample(groups, pool["g"], count, rng, required=required, accept=accept)
    parts = [{k: v[chosen] for k, v in pool.items()}]
    parts[0]["uniform"] = np.ones(len(chosen), dtype=bool)
    if n_extra > 0:
        band = math.radians(options.rim_band_deg)
        rim, more = _main_passes(
            robot, plate, groups, seated, reps, R_found, found_q, n_extra, rng, options,
            lambda pl, n, r: rim_directions(cap, pl, n, r, band), progress,
            1 + options.max_rounds, total_passes)
        problems += more
        accept_rim = None if accept is None else (
            lambda rows: drivable(robot, rim["q"][rows], options.approach_mm))
        chosen = _subsample(groups, rim["g"], n_extra, rng, required=False,
                            accept=accept_rim)
        parts.append({k: v[chosen] for k, v in rim.items()})
        parts[1]["uniform"] = np.zeros(len(chosen), dtype=bool)
    allp = {k: np.concatenate([pt[k] for pt in parts]) for k in parts[0]}
    order = np.argsort(allp["g"], kind="stable")  # group by hole, uniform ones first
    gall, qall, dall, uni = (allp[k][order] for k in ("g", "q", "dir", "uniform"))
    tilt = np.zeros(len(gall))
    for name in names:
        rows = np.flatnonzero(np.array([groups[g][0] == name for g in gall]))
        tilt[rows] = tilt_of(plate, name, dall[rows])
    ratio = singular_ratio(NumpyKinematics(robot), p, qall, length_scale(robot))
    return CandidateSet(groups=groups, group=gall, q=qall, direction=dall, tilt=tilt,
                        sphere=model.position(qall, p), seated=seated,
                        branch=branch_labels(robot, qall), singular_ratio=ratio,
                        branch_joints=tuple(j for j, _ in branch_joints(robot)),
                        stats={"discovery_solutions": int(len(found_q)),
                               "problems_main": int(problems),
                               "extra_per_hole": n_extra},
                        uniform=uni)
