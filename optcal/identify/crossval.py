"""How a model does on poses it has not seen: blocked cross-validation by linearised downdates.

Folds hold out whole blocks, never random rows (random rows of one session predict nothing
about other poses):

- two or more placements (plate placements, instrument set-ups): leave one placement out;
- one placement: the used rows dealt into ``FOLDS`` regions of the joint space (k-means on
  ``cos q, sin q`` of every joint); touches of holes go by whole holes when there are at least
  ``2 FOLDS`` of them (the region of a hole: the mean of its touches), else by blocks of
  configurations within the holes; instrument points by regions of their joint values.

Each fold is the fit without its rows, one linearised step from the fit's solution
(``optcal.identify.downdate.Downdates``, exact for the linearised problem); its rows are
predicted with their group's nuisance (hole point, plate or instrument pose) fitted to the
group's other rows, the model fixed, or, where the fold took the whole group, to the rows
themselves (a held-out placement's own rigid fit; a held-out hole's own centre: the
consistency of its touches). The figure, "predicted on new poses", is the RMS over every
held-out row, with the spread of the folds' RMS.

``score`` takes a linearised candidate: an extra prior precision on the corrections (a
term family pinned at zero, a prior widened or tightened) and the row weights (touches
excluded or kept), so that any list of candidate settings is ranked by the same folds from
one linearisation (``optcal.identify.choices``).

``coverage`` says where the data reach: the range of every joint and which branches
(elbow, wrist flip) they visit; ``outside`` tells poses beyond it (extrapolation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optcal.identify.downdate import Downdates
from optcal.identify.outcome import FitOutcome
from optcal.identify.problem import IdentificationProblem
from optcal.model.kinematics import sphere_positions

FOLDS = 5  # regions of the joint space within one placement
KMEANS_ROUNDS = 20
RANGE_MARGIN_DEG = 5.0  # a joint value this far beyond the data's range is outside them
WORKSPACE_MARGIN_MM = 50.0  # a probe point this far outside the data's box is outside them


@dataclass(frozen=True)
class Folds:
    """Blocks of problem rows held out in turn: ``held`` one bool mask (N,) per fold."""

    kind: str  # "placements" | "holes by joint-space region" | "joint-space regions"
    names: tuple[str, ...]
    held: tuple[np.ndarray, ...]

    def __len__(self) -> int:
        return len(self.held)


def _features(q: np.ndarray) -> np.ndarray:
    """Joint-space features (N, 2n): cos and sin of every joint (a revolute joint's branch
    and range alike; a prismatic value's scale matters little to a k-means of regions)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([np.cos(q), np.sin(q)], axis=1)


def kmeans(points: np.ndarray, k: int, rounds: int = KMEANS_ROUNDS) -> np.ndarray:
    """Labels (N,) of ``k`` regions of the points (N, d): farthest-point start from the
    first point, then Lloyd rounds; deterministic."""
    points = np.asarray(points, dtype=float)
    n = len(points)
    k = min(k, n)
    centres = [points[0]]
    dist = np.sum((points - centres[0]) ** 2, axis=1)
    for _ in range(1, k):
        centres.append(points[int(np.argmax(dist))])
        dist = np.minimum(dist, np.sum((points - centres[-1]) ** 2, axis=1))
    centres = np.array(centres)
    labels = np.zeros(n, dtype=int)
    for it in range(rounds):
        d = np.sum((points[:, None, :] - centres[None]) ** 2, axis=2)
        new = np.argmin(d, axis=1)
        if it and np.array_equal(new, labels):
            break
        labels = new
        for c in range(k):
            if np.any(labels == c):
                centres[c] = points[labels == c].mean(axis=0)
    return labels


def blocked_folds(problem: IdentificationProblem, used: np.ndarray, folds: int = FOLDS
                  ) -> Folds | None:
    """The folds of a problem's used rows (see the module docstring), None when there are
    too few rows to hold any out."""
    used = np.asarray(used, dtype=bool)
    placement = problem.meas.placement[problem.rows]
    names = list(dict.fromkeys(placement[used].tolist()))
    if len(names) >= 2:
        return Folds("placements", tuple(str(n) for n in names),
                     tuple(used & (placement == n) for n in names))
    if used.sum() < 3 * folds:
        return None
    hole = problem.meas.hole[problem.rows]
    is_touch = hole != ""
    units = np.full(problem.n_touches, -1)
    feats = _features(problem.q)
    keys = sorted({h for h in hole[used & is_touch].tolist()})
    if len(keys) >= 2 * folds:  # whole holes, by the region of their mean configuration
        at = {h: k for k, h in enumerate(keys)}
        unit_of = np.array([at.get(h, -1) for h in hole.tolist()])
        sel = used & is_touch
        units[sel] = unit_of[sel]
        centre = np.array([feats[sel & (unit_of == k)].mean(axis=0) for k in range(len(keys))])
        region = kmeans(centre, folds)
        label = np.full(problem.n_touches, -1)
        label[sel] = region[units[sel]]
        kind = "holes by joint-space region"
    else:
        label = np.full(problem.n_touches, -1)
        sel = used & is_touch
        kind = "joint-space regions"
    rest = used & ~(label >= 0)
    if rest.any():  # touches within few holes, instrument points: regions of rows
        label[rest] = kmeans(feats[rest], folds)
    held = tuple(label == k for k in range(folds) if np.any(label == k))
    if len(held) < 2:
        return None
    return Folds(kind, tuple(f"region {k + 1}" for k in range(len(held))), held)


@dataclass(frozen=True)
class Scores:
    """Held-out residuals of one candidate: per row (N,) mm (NaN where not scored), and the
    folds' RMS."""

    rows: np.ndarray
    fold_rms: np.ndarray

    @property
    def rms(self) -> float:
        r = self.rows[np.isfinite(self.rows)]
        return float(np.sqrt(np.mean(r ** 2))) if r.size else math.nan

    @property
    def spread(self) -> float:
        """The standard deviation (mm) of the folds' RMS."""
        f = self.fold_rms[np.isfinite(self.fold_rms)]
        return float(np.std(f)) if f.size > 1 else 0.0


def _solve(S: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``S^-1 rhs``; the least-norm solution where the fold leaves ``S`` singular (without a
    prior, a fold may hold out all that informs some parameter)."""
    try:
        return np.linalg.solve(S, rhs)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(S, rhs, rcond=None)[0]


class CrossValidation:
    """The folds of one fit, each predicted by the fit without it (linearised)."""

    def __init__(self, problem: IdentificationProblem, outcome: FitOutcome,
                 folds: Folds | None = None, downdates: Downdates | None = None):
        self.problem, self.outcome = problem, outcome
        self.downdates = downdates if downdates is not None else Downdates(problem, outcome)
        self.folds = folds if folds is not None else blocked_folds(problem,
                                                                   outcome.weights > 0)

    def score(self, extra: np.ndarray | None = None, scored: np.ndarray | None = None
              ) -> Scores | None:
        """The held-out residuals of the fit with the extra prior precision ``extra`` (m,)
        (objective scale, ``Downdates.without``), scored on the rows ``scored`` (N, bool;
        default the used ones); None without folds."""
        return self.scores([extra], scored)[0]

    def scores(self, extras: list[np.ndarray | None], scored: np.ndarray | None = None
               ) -> list[Scores | None]:
        """``score`` for several extra precisions, each fold reduced once."""
        if self.folds is None:
            return [None] * len(extras)
        dd, problem = self.downdates, self.problem
        m = problem.n_free
        scored = dd.used if scored is None else np.asarray(scored, dtype=bool)
        out = [np.full(problem.n_touches, np.nan) for _ in extras]
        fold_rms = np.full((len(extras), len(self.folds)), np.nan)
        x = dd.x[:m]
        for f, held in enumerate(self.folds.held):
            S, b = dd.reduced(np.flatnonzero(held))
            rows = np.flatnonzero(held & scored)
            blocks = np.unique(dd.block_of_row[rows])
            for c, extra in enumerate(extras):
                if extra is None:
                    step = -_solve(S, b)
                else:
                    step = -_solve(S + np.diag(extra), b + extra * x)
                for block in blocks:
                    o_index, _, members = dd.groups[block]
                    o = problem.observations.observations[o_index]
                    pts = dd.points[members] + dd.Jx[members] @ step
                    sub = o.subset(members - dd.start[o_index])
                    fit = dd.used[members] & ~held[members]
                    unit = sub.holdout_groups()  # a group, or a set-up within one
                    for u in np.unique(unit[held[members]]):
                        mine = unit == u
                        if np.sum(fit & mine) < o.min_rows:  # held out whole: its own
                            fit[mine] = dd.used[members][mine] & held[members][mine]
                    targets = sub.fitted_targets(pts, fit)
                    mine = held[members] & scored[members] & sub.position_rows()  # mm
                    out[c][members[mine]] = np.linalg.norm(pts[mine] - targets[mine], axis=1) \
                        / sub.probe_scale()[mine]
                values = out[c][rows]
                values = values[np.isfinite(values)]
                if values.size:
                    fold_rms[c, f] = float(np.sqrt(np.mean(values ** 2)))
        return [Scores(o, r) for o, r in zip(out, fold_rms, strict=True)]

    def prior_change(self, sigma: np.ndarray) -> np.ndarray:
        """The extra precision (m,) that makes the prior of the free corrections 1-sigma
        ``sigma`` (m,) internal units (mm, rad, rad/Nm; inf: no prior) instead of the
        fit's: a candidate prior scale (per group of lengths, angles, tool, joint terms)
        scored by ``score`` like any other."""
        problem = self.problem
        new = (problem.scales / np.asarray(sigma, dtype=float)) ** 2
        return float(self.outcome.prior_sigma) ** 2 * (new - problem.prior_precision)

    def pinning(self, names: tuple[str, ...], free: tuple[str, ...] | None = None
                ) -> np.ndarray:
        """The extra precision (m,) that pins the free corrections ``names`` at zero
        (``free``: the names of the free corrections, default the problem's)."""
        diag = np.abs(np.diag(self.downdates.S))
        big = 1e8 * max(float(diag.max()) if diag.size else 1.0, 1.0)
        free = self.problem.free_names if free is None else free
        return np.array([big if n in names else 0.0 for n in free])


def figures(scores: Scores, folds: Folds) -> dict:
    """The "predicted on new poses" section of a result: RMS, spread, folds."""
    return {"predicted_rms_mm": scores.rms, "spread_mm": scores.spread,
            "fold_kind": folds.kind, "folds": [
                {"fold": name, "rows": int(held.sum()),
                 "rms_mm": None if not math.isfinite(v) else float(v)}
                for name, held, v in zip(folds.names, folds.held, scores.fold_rms,
                                         strict=True)],
            "definition": "each fold (a whole placement, or a region of the joint space "
                          "within one) predicted by the fit without it (linearised "
                          "downdate), its group's nuisance fitted to the group's other "
                          "rows; RMS over every held-out row, spread: the folds' standard "
                          "deviation"}


# --------------------------------------------------------------------- coverage
def branch_joints(n_joints: int) -> dict[str, int]:
    """The joints (0-based) whose sign picks an arm's branch: the elbow (joint 3 of a 6-axis
    arm, 4 of a 7-axis one) and the wrist flip (the second-last joint)."""
    if n_joints < 5:
        return {}
    return {"elbow": 2 if n_joints <= 6 else 3, "wrist": n_joints - 2}


def coverage(robot, q: np.ndarray) -> dict:
    """Where joint values q (N, n) rad/mm reach: each joint's range (file units), the
    branches (sign of sin q of the branch joints) visited and the box (base frame, mm) of
    the probe points."""
    q = np.asarray(q, dtype=float)
    rev = robot.revolute_mask
    ranges = []
    for j, name in enumerate(robot.joint_names):
        lo, hi = float(q[:, j].min()), float(q[:, j].max())
        if rev[j]:
            lo, hi = math.degrees(lo), math.degrees(hi)
        ranges.append({"joint": name, "min": lo, "max": hi,
                       "unit": "deg" if rev[j] else "mm"})
    branches = {}
    for label, j in branch_joints(robot.n_joints).items():
        signs = np.sign(np.sin(q[:, j]))
        branches[label] = {"joint": robot.joint_names[j],
                           "positive": int(np.sum(signs > 0)),
                           "negative": int(np.sum(signs < 0))}
    pos = sphere_positions(robot, q) if len(q) else np.zeros((0, 3))
    box = {"min_mm": pos.min(axis=0).tolist(), "max_mm": pos.max(axis=0).tolist()} \
        if len(q) else None
    return {"rows": int(len(q)), "joint_ranges": ranges, "branches": branches,
            "workspace_box": box}


def outside(robot, cover: dict, q: np.ndarray, margin_deg: float = RANGE_MARGIN_DEG
            ) -> tuple[np.ndarray, list[str]]:
    """(N,) bool: the poses q (N, n) beyond the coverage ``cover`` (a joint beyond its range
    by more than the margin, a branch the data never visit, or a probe point outside the
    data's box by more than its margin), and the reasons."""
    q = np.asarray(q, dtype=float)
    rev = robot.revolute_mask
    out = np.zeros(len(q), dtype=bool)
    reasons = []
    for j, r in enumerate(cover["joint_ranges"]):
        v = np.degrees(q[:, j]) if rev[j] else q[:, j]
        pad = margin_deg if rev[j] else 5.0
        beyond = (v < r["min"] - pad) | (v > r["max"] + pad)
        if beyond.any():
            reasons.append(f"{r['joint']} beyond the data's {r['min']:.0f} to {r['max']:.0f} "
                           f"{r['unit']} ({int(beyond.sum())} poses)")
        out |= beyond
    for label, b in cover["branches"].items():
        j = robot.joint_names.index(b["joint"])
        signs = np.sign(np.sin(q[:, j]))
        for side, s in (("positive", 1), ("negative", -1)):
            if b[side] == 0 and np.any(signs == s):
                n = int(np.sum(signs == s))
                reasons.append(f"the {label} branch with {b['joint']} {side}, which the data "
                               f"never visit ({n} poses)")
                out |= signs == s
    box = cover.get("workspace_box")
    if box is not None and len(q):
        pos = sphere_positions(robot, q)
        away = np.any((pos < np.array(box["min_mm"]) - WORKSPACE_MARGIN_MM)
                      | (pos > np.array(box["max_mm"]) + WORKSPACE_MARGIN_MM), axis=1)
        if away.any():
            reasons.insert(0, f"the workspace beyond the box of the data's probe points "
                           f"({int(away.sum())} poses more than {WORKSPACE_MARGIN_MM:g} mm "
                           "outside it)")
        out |= away
    return out, reasons


COVERAGE_SAMPLES = 60  # random configurations within the limits for the uncertainty


def new_poses(result, downdates: Downdates | None = None) -> dict | None:
    """The "predicted on new poses" section of a result: the blocked folds' figure and
    spread, the data's coverage, and the model's predicted 1-sigma position uncertainty
    (``optcal.identify.assemble.position_std``) inside it (at the data's poses: the result's
    ``plate_mm``) and outside it (at random configurations within the limits beyond it)."""
    from optcal.identify.assemble import position_std
    from optcal.simulate import random_configurations

    if result.fit_state is None:
        return None
    problem, outcome = result.fit_state
    used = outcome.weights > 0
    cv = CrossValidation(problem, outcome, downdates=downdates)
    out: dict = {}
    scores = cv.score()
    if scores is not None:
        out.update(figures(scores, cv.folds))
    cover = coverage(problem.robot, problem.q[used])
    q = random_configurations(result.robot, COVERAGE_SAMPLES,
                              np.random.default_rng(problem.options.seed))
    beyond, reasons = outside(problem.robot, cover, q)
    cov = np.asarray(result.covariance)
    plate = (result.uncertainty or {}).get("plate_mm") or {}  # at the used rows' poses
    unc = {"inside": {"samples": int(used.sum()), "mean_mm": plate.get("mean"),
                      "max_mm": plate.get("max")},
           "outside": {"samples": int(beyond.sum()), "mean_mm": None, "max_mm": None}}
    if cov.size and beyond.any():
        pos, J = problem.position_jacobian(outcome.x, q[beyond])
        std = position_std(J, cov, pos)
        unc["outside"].update(mean_mm=float(std.mean()), max_mm=float(std.max()))
    cover.update(outside_share=float(beyond.mean()) if len(q) else 0.0,
                 not_reached=reasons, uncertainty=unc)
    out["coverage"] = cover
    return out


# --------------------------------------------------------------------- whole surfaces
def surface_folds(problem: IdentificationProblem, used: np.ndarray) -> Folds | None:
    """One fold per surface (a plane id at a placement) of the used plane touches, None
    without any."""
    used = np.asarray(used, dtype=bool)
    plane = problem.meas.plane[problem.rows]
    placement = problem.meas.placement[problem.rows]
    on = used & (plane != "")
    keys = list(dict.fromkeys(zip(placement[on].tolist(), plane[on].tolist(), strict=True)))
    if not keys:
        return None
    return Folds("surfaces", tuple(f"{p}/{f}" for p, f in keys),
                 tuple(on & (placement == p) & (plane == f) for p, f in keys))


def _rms_of(values: np.ndarray) -> float | None:
    values = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(values ** 2))) if values.size else None


def surfaces(problem: IdentificationProblem, outcome: FitOutcome,
             downdates: Downdates | None = None) -> dict | None:
    """Plane data validated by whole surfaces: each surface (a plane id at a placement)
    predicted by the fit without it, against the fit without any plane touch (the other
    data's fit; the nominal when only plane touches remain), each surface's own plane
    fitted to its touches (or a declared face placed by its placement's holes). None
    without plane touches.

    ``supported``: the fit without a surface predicts it better, on the mean over the
    surfaces, than the fit without plane data does; where it does not, the plane touches
    taught the model something that does not hold on a surface it has not seen (a table
    that is a shallow bowl, absorbed into the kinematics)."""
    used = outcome.weights > 0
    folds = surface_folds(problem, used)
    if folds is None:
        return None
    dd = downdates if downdates is not None else Downdates(problem, outcome)
    planes = np.any(np.stack(folds.held), axis=0)
    held = CrossValidation(problem, outcome, folds, dd).score().rows
    others = used & ~planes
    if others.any():
        base_kind = "the fit without plane touches"
        base = CrossValidation(problem, outcome, Folds("planes", ("planes",), (planes,)),
                               dd).score(scored=planes).rows
    else:
        base_kind = "the nominal"
        base = _own_residuals(problem, problem.probe_points(problem.p0), used)
    nominal = _own_residuals(problem, problem.probe_points(problem.p0), used)
    rows_out = []
    for name, mask in zip(folds.names, folds.held, strict=True):
        rows_out.append({"surface": name, "rows": int(mask.sum()),
                         "held_out_rms_mm": _rms_of(held[mask]),
                         "without_planes_rms_mm": _rms_of(base[mask]),
                         "nominal_rms_mm": _rms_of(nominal[mask])})
    h = [r["held_out_rms_mm"] for r in rows_out if r["held_out_rms_mm"] is not None]
    b = [r["without_planes_rms_mm"] for r in rows_out if r["without_planes_rms_mm"] is not None]
    held_mean = float(np.mean(h)) if h else None
    base_mean = float(np.mean(b)) if b else None
    supported = None if held_mean is None or base_mean is None else bool(held_mean < base_mean)
    return {"surfaces": rows_out, "held_out_rms_mm": held_mean,
            "without_planes_rms_mm": base_mean, "baseline": base_kind,
            "supported": supported,
            "definition": "each surface (a plane id at a placement) predicted by the fit "
                          "without it (linearised downdate), its plane fitted to its own "
                          "touches (a declared face: placed by its placement's holes); RMS "
                          "distance from it, against " + base_kind}


def _own_residuals(problem: IdentificationProblem, positions: np.ndarray, used: np.ndarray
                   ) -> np.ndarray:
    """Distances (N,) mm of the used rows' probe points (N, 3) from their group's nuisance
    fitted to the used rows, the model fixed (NaN elsewhere)."""
    out = np.full(problem.n_touches, np.nan)
    for o, s in zip(problem.observations, problem.observations.spans, strict=True):
        pos = positions[s]
        targets = o.fitted_targets(pos, used[s])
        out[s] = np.where(used[s], np.linalg.norm(pos - targets, axis=1), np.nan)
    return out
