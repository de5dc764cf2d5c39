"""Where to put the plate: N placements in the region, chosen with the touches at them.

Candidate placements (``candidate_placements``): the plate flat and facing up (rpy
``[0, 0, yaw]``), its seated sphere centres inside the region's box (the part of it the
region's reachable points span, ``reachable_box``), on a grid of
``GRID_XY`` x ``GRID_XY`` positions by ``GRID_Z`` heights (the ranges where every hole stays
inside, ends included) for each yaw of ``YAWS_DEG``, its holes at least
``BASE_CLEARANCE_MM`` from the robot's base origin horizontally (where the robot stands).
Each candidate placement gets a few candidate touches per hole (``COARSE_CANDIDATES``
uniform on the tilt cap and half as many near its rim, the same filters and approach rule
as the plan's); a placement is admissible
when every hole has at least ``MIN_FEASIBLE`` feasible candidates and two of them at least
``max_tilt`` apart (half the cap's width): every hole reachable with enough orientation
spread on the nominal.

The choice of N placements and K touches per hole at each is the same kind of design
problem as the touches' alone (``planning.design`` with ``Sites``): the relaxation gives each
placement a weight ``u_j`` in [0, 1] (sum N) and each touch a weight ``w_i <= u_j`` (K u_j
per hole; ``planning.design.build_relaxation(..., sites=)`` is that problem in cvxpy), solved
by Frank-Wolfe steps over every candidate placement and touch (``planning.bounds``), whose
linearisations bound every choice of N placements and their touches; the N placements of
largest weight are rounded, their touches rounded and
then exchanged, and a placement is swapped for another while that improves the criterion
(the touches at the new one: the K of best gradient per hole, then exchanged). The gap of
that design to its bound is reported; for N = 1 (or at most ``MAX_ENUMERATED`` choices of
N placements) every choice is bounded alone and the worst of those bounds is the bound (the
relaxation's is loose there: it mixes placements). The plan then places its full
candidate pool at the chosen placements (``planning.plan.make_plan``).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from optcal.exceptions import PlanningError
from optcal.files.plate import Placement, Plate
from optcal.model.robot import Robot
from planning.bounds import (
    Sites,
    frank_wolfe,
    gradient_weight,
    schur_gradient,
    uniform_weights,
    vertex,
)
from planning.candidates import CandidateOptions, CandidateSet, generate_candidates
from planning.criteria import Criterion, criterion_value, error_gap, gap_of, score
from planning.design import exchange, round_weights, whiten
from planning.information import Calibration, GroupBlocks, InformationModel
from planning.region import Region
from planning.shopfloor import ShopFloor

GRID_XY = 3  # positions per horizontal axis
GRID_Z = 2  # heights
YAWS_DEG = (0.0, 90.0)
BASE_CLEARANCE_MM = 150.0  # the plate's holes this far (horizontally) from the base origin
COARSE_CANDIDATES = 10  # uniform candidates per hole at each candidate placement
MIN_FEASIBLE = 5  # feasible candidates every hole of an admissible placement has
KEEP_SITES = 8  # candidate placements the relaxation is solved on
KEEP_TOUCHES = 8  # candidate touches per hole the relaxation is solved on
MAX_SWAPS = 12
MAX_ENUMERATED = 10  # with one site or this few choices of sites, each is bounded alone
ENUMERATED_STEPS = 20  # Frank-Wolfe steps for each of them
IDENTIFIABILITY_ROWS = 400  # candidate touches the identifiable set is found on
COARSE_OPTIONS = dict(discovery_samples=6, discovery_starts=2, max_branches=4, max_rounds=1)


def clear_of_base(plate: Plate, placement: Placement, base_xy: np.ndarray) -> bool:
    """Whether the plate's hole footprint stays ``BASE_CLEARANCE_MM`` (horizontally) from
    the robot's base origin: the robot stands there."""
    T = placement.T_world_plate()
    holes = plate.seated_points_plate() @ T[:3, :3].T + T[:3, 3]
    lo, hi = holes[:, :2].min(axis=0), holes[:, :2].max(axis=0)
    nearest = np.clip(base_xy, lo, hi)
    return bool(np.linalg.norm(nearest - base_xy) >= BASE_CLEARANCE_MM)


def candidate_placements(plate: Plate, box: np.ndarray,
                         base_xy: np.ndarray | None = None) -> dict[str, Placement]:
    """The candidate placements (the module's grid) whose seated sphere centres all lie in
    the box (3, 2) mm, clear of the robot's base at ``base_xy`` (mm, world) when given;
    named C1, C2, ... in grid order."""
    seated = plate.seated_points_plate()
    out: dict[str, Placement] = {}
    for yaw in np.radians(YAWS_DEG):
        c, s = math.cos(yaw), math.sin(yaw)
        offsets = seated @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        lo = box[:, 0] - offsets.min(axis=0)
        hi = box[:, 1] - offsets.max(axis=0)
        if np.any(hi < lo):
            continue
        axes = [np.linspace(lo[k], hi[k], n) if hi[k] > lo[k] else np.array([lo[k]])
                for k, n in enumerate((GRID_XY, GRID_XY, GRID_Z))]
        for x in axes[0]:
            for y in axes[1]:
                for z in axes[2]:
                    name = f"C{len(out) + 1}"
                    pl = Placement(name, (float(x), float(y), float(z)),
                                   (0.0, 0.0, float(yaw)))
                    if base_xy is None or clear_of_base(plate, pl, base_xy):
                        out[name] = pl
    if not out:
        raise PlanningError(None, "the plate does not fit in the region flat, clear of the "
                            f"robot's base (its holes span {np.ptp(seated[:, 0]):g} x "
                            f"{np.ptp(seated[:, 1]):g} mm)")
    return out


def reachable_box(region: Region) -> np.ndarray:
    """The part of the region's box (3, 2) that its reachable points span."""
    lo = np.maximum(region.points.min(axis=0), region.box[:, 0])
    hi = np.minimum(region.points.max(axis=0), region.box[:, 1])
    return np.stack([lo, hi], axis=1)


def spread_ok(cand: CandidateSet, g: int, plate: Plate) -> bool:
    """Whether hole group g has at least MIN_FEASIBLE feasible candidates whose stylus
    directions lie at least ``max_tilt`` apart (two of them: half the cap's width)."""
    rows = cand.members(g)
    if len(rows) < MIN_FEASIBLE:
        return False
    d = cand.direction[rows]
    return bool(np.min(d @ d.T) <= math.cos(plate.max_tilt))


@dataclass(frozen=True)
class SiteDesign:
    """The chosen sites and touches (candidate indices) and the design's figures."""

    sites: np.ndarray
    selection: np.ndarray
    value: float
    bound: float
    relaxed: float  # the relaxation's value at its last weights
    status: str
    rounded: float
    swaps: int
    fw_steps: int


def site_state_value(blocks: GroupBlocks, sel: np.ndarray, criterion: Criterion,
                     gram: np.ndarray, T: np.ndarray) -> float:
    w = np.zeros(len(blocks.JJ))
    w[sel] = 1.0
    return criterion_value(blocks.information(w), criterion, gram, T)


def _exchange_at(blocks, hole, site, chosen, sel, K, criterion, gram, direction, T):
    """The touch exchange over the candidates of the chosen sites."""
    sub = np.flatnonzero(np.isin(site, chosen))
    index = {int(i): k for k, i in enumerate(sub)}
    ex = exchange(blocks.subset(sub), hole[sub], np.array([index[int(i)] for i in sel]), K,
                  criterion, gram, direction[sub], T=T, max_sweeps=5)
    return sub[ex.selection], ex.value


def _swap_sites(blocks, hole, sites: Sites, chosen, sel, K, criterion, gram, direction, T):
    """Swap one chosen site for another while that improves the criterion: the new site's
    touches are its K of best gradient per hole at the current design, then the touches of
    every chosen site are exchanged. Returns (sites, selection, value, swaps)."""
    value = site_state_value(blocks, sel, criterion, gram, T)
    swaps = 0
    for _ in range(MAX_SWAPS):
        w = np.zeros(len(hole))
        w[sel] = 1.0
        g = schur_gradient(blocks, w, gradient_weight(blocks, w, criterion, gram, T))
        best_touches = np.flatnonzero(vertex(g if criterion.maximise else -g, hole, K))
        best = (score(value, criterion), None)
        for out in chosen:
            keep = sel[sites.site[sel] != out]
            for new in range(sites.n_sites):
                if new in chosen:
                    continue
                trial = np.concatenate([keep, best_touches[sites.site[best_touches] == new]])
                s = score(site_state_value(blocks, trial, criterion, gram, T), criterion)
                if s > best[0] + 1e-9 * max(1.0, abs(best[0])):
                    best = (s, (out, new, trial))
        if best[1] is None:
            break
        out, new, trial = best[1]
        chosen = [j for j in chosen if j != out] + [new]
        sel, value = _exchange_at(blocks, hole, sites.site, chosen, trial, K, criterion,
                                  gram, direction, T)
        swaps += 1
    return chosen, sel, value, swaps


def design_sites(blocks: GroupBlocks, hole: np.ndarray, sites: Sites, K: int,
                 criterion: Criterion, gram: np.ndarray, direction: np.ndarray,
                 fw_steps: int = 40) -> SiteDesign:
    """``sites.count`` sites and K touches per hole at each (the module's docstring): a
    first plan (the vertex of best gradient at the uniform design, exchanged and swapped),
    the relaxation over every site and candidate by Frank-Wolfe steps from half-way between
    the uniform design and the first plan (its bound), then its rounding, exchanged and
    swapped; the better of the two plans."""
    hole = np.asarray(hole)
    blocks, T = whiten(blocks, hole, K, sites)
    w0 = uniform_weights(hole, K, sites)
    g = schur_gradient(blocks, w0, gradient_weight(blocks, w0, criterion, gram, T))
    v = vertex(g if criterion.maximise else -g, hole, K, sites)
    first = _refine(blocks, hole, sites, np.flatnonzero(v), K, criterion, gram, direction, T)
    v = np.zeros(len(hole))
    v[first[1]] = 1.0
    fw = frank_wolfe(blocks, hole, 0.5 * (w0 + v), K, criterion, gram, T, sites=sites,
                     steps=fw_steps)
    # rounding: the sites of largest weight, then the touches of largest weight there
    u = np.bincount(sites.site, weights=fw.weights, minlength=sites.n_sites)
    chosen = np.argsort(-u, kind="stable")[:sites.count]
    at = np.flatnonzero(np.isin(sites.site, chosen))
    sel = at[round_weights(fw.weights[at], hole[at], K, direction[at])]
    rounded = site_state_value(blocks, sel, criterion, gram, T)
    best = _refine(blocks, hole, sites, sel, K, criterion, gram, direction, T)
    if score(first[2], criterion) > score(best[2], criterion):
        best = first
    chosen, sel, value, swaps = best
    bound = fw.bound
    if sites.count == 1 or math.comb(sites.n_sites, sites.count) <= MAX_ENUMERATED:
        bound = _enumerated_bound(blocks, hole, sites, K, criterion, gram, T, ENUMERATED_STEPS,
                                  bound)
    return SiteDesign(np.array(sorted(chosen)), np.sort(sel), float(value), bound,
                      float(fw.value), "frank-wolfe", float(rounded), swaps, fw.steps)


def _enumerated_bound(blocks, hole, sites: Sites, K, criterion, gram, T, steps, bound):
    """A tighter bound when the choices of sites are few: every plan uses one combination
    of sites, so the worst of the combinations' own bounds (Frank-Wolfe on their
    candidates alone) bounds every plan; the better of it and ``bound``."""
    worst = -math.inf if criterion.maximise else math.inf
    for combo in itertools.combinations(range(sites.n_sites), sites.count):
        rows = np.flatnonzero(np.isin(sites.site, combo))
        fw = frank_wolfe(blocks.subset(rows), hole[rows], uniform_weights(hole[rows], K), K,
                         criterion, gram, T, steps=steps)
        worst = max(worst, fw.bound) if criterion.maximise else min(worst, fw.bound)
    return min(bound, worst) if criterion.maximise else max(bound, worst)


def _refine(blocks, hole, sites: Sites, sel, K, criterion, gram, direction, T):
    """A plan's touches exchanged, then its sites swapped: (sites, selection, value,
    swaps)."""
    chosen = [int(j) for j in np.unique(sites.site[sel])]
    sel, _ = _exchange_at(blocks, hole, sites.site, chosen, sel, K, criterion, gram,
                          direction, T)
    return _swap_sites(blocks, hole, sites, chosen, sel, K, criterion, gram, direction, T)


@dataclass(frozen=True)
class PlacementChoice:
    """The plate with the chosen placements (named P1, P2, ...), the candidate placements
    and which were admissible, and the design's figures."""

    plate: Plate
    candidates: dict[str, Placement]
    admissible: tuple[str, ...]
    chosen: tuple[str, ...]  # candidate names of P1, P2, ...
    design: SiteDesign
    criterion: Criterion
    coarse_candidates: int
    timing_s: dict
    starts: CandidateSet | None = None  # the coarse candidates at P1, P2, ... (renamed)

    def to_dict(self) -> dict:
        d = self.design
        gap = gap_of(d.bound, d.value, self.criterion)
        return {"count": len(self.chosen), "candidates": len(self.candidates),
                "admissible": len(self.admissible),
                "chosen": {f"P{k + 1}": name for k, name in enumerate(self.chosen)},
                "candidate_placements": {
                    name: {"xyz": list(pl.xyz), "yaw_deg": math.degrees(pl.rpy[2]),
                           "admissible": name in self.admissible}
                    for name, pl in self.candidates.items()},
                "criterion": self.criterion.value, "value": d.value, "bound": d.bound,
                "relaxed": d.relaxed, "rounded": d.rounded,
                "status": d.status, "gap": gap,
                "error_gap": error_gap(d.bound, d.value)
                if self.criterion is Criterion.I else math.nan,
                "swaps": d.swaps, "frank_wolfe_steps": d.fw_steps,
                "coarse_candidates_per_hole": self.coarse_candidates,
                "timing_s": self.timing_s}


def choose_placements(robot: Robot, plate: Plate, region: Region | None, count: int,
                      touches: int, criterion: Criterion, shop: ShopFloor,
                      rng: np.random.Generator, options: CandidateOptions | None = None,
                      at: np.ndarray | None = None) -> PlacementChoice:
    """``count`` plate placements in the region chosen with K = ``touches`` touches per hole
    for the calibration with the plate pattern (the module's docstring)."""
    if region is None:
        raise PlanningError(None, "choosing the placements needs the region (--region)")
    if count < 1:
        raise PlanningError(None, f"the number of placements must be at least 1, got {count}")
    t0 = time.perf_counter()
    grid = candidate_placements(plate, reachable_box(region), np.asarray(robot.base_xyz)[:2])
    options = CandidateOptions() if options is None else options
    coarse = replace(options, **COARSE_OPTIONS)
    cand = generate_candidates(robot, replace(plate, placements=grid), COARSE_CANDIDATES,
                               rng, options=coarse, required=False)
    t1 = time.perf_counter()
    ok_site = {name: True for name in grid}
    for g, (name, _) in enumerate(cand.groups):
        ok_site[name] = ok_site[name] and spread_ok(cand, g, replace(plate, placements=grid))
    admissible = tuple(name for name in grid if ok_site[name])
    if len(admissible) < count:
        raise PlanningError(None, f"only {len(admissible)} of the {len(grid)} candidate "
                            f"placements in the region reach every hole with enough "
                            f"orientation spread; {count} asked for")
    keep = np.flatnonzero(np.isin(cand.placement, admissible))
    cand = cand.subset(keep)
    sites_plate = replace(plate, placements={n: grid[n] for n in admissible})
    seated = cand.seated[cand.group]
    pick = np.sort(np.random.default_rng(1).permutation(len(cand))[:IDENTIFIABILITY_ROWS])
    model = InformationModel.build(robot, sites_plate, Calibration.PLATE_PATTERN, cand.q[pick],
                                   cand.placement[pick], cand.hole[pick], seated[pick], shop,
                                   q_plate=cand.q, q_region=region.q, at=at)
    blocks = model.blocks(cand.q, cand.placement, cand.hole, seated)
    names = list(admissible)
    site = np.array([names.index(p) for p in cand.placement])
    t2 = time.perf_counter()
    result = design_sites(blocks, cand.group, Sites(site, count), touches, criterion,
                          model.predictor.gram_criterion, cand.direction)
    chosen = tuple(names[j] for j in result.sites)
    placements = {f"P{k + 1}": Placement(f"P{k + 1}", grid[n].xyz, grid[n].rpy)
                  for k, n in enumerate(chosen)}
    rename = {n: f"P{k + 1}" for k, n in enumerate(chosen)}
    starts = replace(cand, groups=tuple((rename.get(pl, pl), h) for pl, h in cand.groups))
    t3 = time.perf_counter()
    return PlacementChoice(replace(plate, placements=placements), grid, admissible, chosen,
                           result, criterion, COARSE_CANDIDATES,
                           {"candidates": t1 - t0, "information": t2 - t1,
                            "design": t3 - t2, "total": t3 - t0}, starts)
