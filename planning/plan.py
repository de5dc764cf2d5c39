"""A calibration plan: K touches per hole chosen for the calibration the user will run.

``make_plan`` = [placements (``planning.placements``, when the planner chooses them)] ->
candidates (``planning.candidates``: feasible, away from limits and singularities, clear of
the plate, drivable from an approach; with ``cover``, a hole's candidates beyond where data
already measured reach, ``cover_candidates``) -> information (``planning.information``: the
identifiable set, each touch's information with the shop floor's errors,
``planning.shopfloor``; the predictor over the region, ``planning.region``) -> design
(``planning.design``: relaxation with a bound over every candidate, rounding, exchange) ->
the approaches checked as ``optcal program`` checks them -> ``PlanResult``
(``planning.result``: the plan file, the plan document ``to_dict``, ``table``), compared with
random plans and with an operator's hand (``planning.baselines``).

The default is what ``optcal identify --plate`` runs: the plate pattern (one unknown pose per
placement) and the I criterion, the smallest predicted position error over the region (by
default: over random configurations within the joint limits).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace

import numpy as np

from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM
from optcal.exceptions import PlanningError
from optcal.files.plate import Plate
from optcal.identify.crossval import outside
from optcal.model.params import layout_for
from optcal.model.robot import Robot
from optcal.programs.touches import approach_configurations
from planning.baselines import (  # noqa: F401 (random_selections re-exported)
    operator_selections,
    random_selections,
    single_branch_comparison,
)
from planning.candidates import CandidateOptions, CandidateSet, generate_candidates
from planning.criteria import Criterion
from planning.design import DesignResult, design, exchange, gap_of, whiten
from planning.faces import design_faces, face_blocks, face_candidates, faces_asked, faces_summary
from planning.information import (  # noqa: F401 (re-exported)
    Calibration,
    GroupBlocks,
    InformationModel,
    Predictor,
    noise_whitening,
    observability,
)
from planning.placements import choose_placements
from planning.region import Region
from planning.result import INDEX_KEYS, PlanResult, index_stats  # noqa: F401 (re-exported)
from planning.shopfloor import DEFAULT_ORIENTATION_ERROR_DEG, ShopFloor

IDENTIFIABILITY_PER_HOLE = 30  # uniform candidates per hole the identifiable set is found on


@dataclass(frozen=True)
class CandidateInformation:
    """What the candidates tell one calibration: its ``model`` (identifiable set, scales,
    predictor) and the per-candidate ``blocks``."""

    model: InformationModel
    blocks: GroupBlocks

    @property
    def free(self) -> np.ndarray:
        return self.model.free

    @property
    def predictor(self) -> Predictor:
        return self.model.predictor


def candidate_information(robot: Robot, plate: Plate, cand: CandidateSet,
                          calibration: Calibration, noise_mm: float = SEAT_NOISE_MM,
                          joint_noise_deg: float = 0.0, at: np.ndarray | None = None,
                          shop: ShopFloor | None = None, region: Region | None = None
                          ) -> CandidateInformation:
    """The information of the candidates for one calibration: the identifiable set from at
    most ``IDENTIFIABILITY_PER_HOLE`` uniform candidates per hole (a fixed draw: as many as
    that already give the rank of all of them, at a fraction of the cost), the predictor
    over the uniform candidates (around the plates), the workspace and the region, and the
    blocks of every candidate with the shop floor's errors (default: ``noise_mm`` seating
    and ``joint_noise_deg`` reading noise, no rounding, no orientation error)."""
    shop = ShopFloor(noise_mm, joint_noise_deg, orientation_error_deg=0.0) if shop is None \
        else shop
    pick = np.concatenate([np.random.default_rng(1).permutation(cand.uniform_members(g))
                           [:IDENTIFIABILITY_PER_HOLE] for g in range(len(cand.groups))])
    pick.sort()
    seated = cand.seated[cand.group]
    model = InformationModel.build(robot, plate, calibration, cand.q[pick],
                                   cand.placement[pick], cand.hole[pick], seated[pick], shop,
                                   q_plate=cand.q[cand.is_uniform],
                                   q_region=None if region is None else region.q, at=at)
    return CandidateInformation(model, model.blocks(cand.q, cand.placement, cand.hole, seated))


def plan_indices(points: InformationModel, pattern: InformationModel, M_points: np.ndarray,
                 M_pattern: np.ndarray, touches: tuple, calibration: Calibration,
                 planned: bool = True) -> dict:
    """The indices (``planning.result.INDEX_KEYS``, and ``REGION_KEYS`` with a region) of a
    plan from its information for both calibrations
    and its ``touches`` (q, placement, hole, seated positions) for the predicted error with
    the operator's orientation error (``planned``; a random plan's orientations made a few
    degrees off are as random: its figure at its own orientations)."""
    noise = points.shop.seat_noise_mm
    n_touches = len(touches[0])
    out = observability(M_points, n_touches)
    for name, model, M in (("hole_points", points, M_points),
                           ("plate_pattern", pattern, M_pattern)):
        ws, pl = model.predictor.std(M, noise)
        out[f"{name}_workspace_mm"], out[f"{name}_plate_mm"] = ws, pl
        if model.predictor.gram_region is not None:
            out[f"{name}_region_mm"] = model.predictor.criterion_std(M, noise)
    chosen, M = (pattern, M_pattern) if calibration is Calibration.PLATE_PATTERN \
        else (points, M_points)
    gram = chosen.predictor.gram_criterion
    V = chosen.covariance(*touches)
    out["pred_std_design_mm"] = chosen.predictor.criterion_std(M, noise)
    out["pred_std_planned_mm"] = noise * math.sqrt(max(float(np.trace(gram @ V)), 0.0))
    out["pred_std_mm"] = chosen.expected_std(*touches) if planned \
        else out["pred_std_planned_mm"]
    out["pred_median_mm"] = chosen.predictor.median_of(V, noise, gram=gram)
    return out


def candidate_options(options: CandidateOptions | None, shop: ShopFloor, candidates: int,
                      rim_candidates: int | None) -> CandidateOptions:
    """The candidate search's options with the shop floor's approach and tilt margin."""
    options = CandidateOptions() if options is None else options
    options = replace(options, approach_mm=shop.approach_mm,
                      tilt_margin_deg=shop.orientation_error_deg)
    if rim_candidates is not None:
        options = replace(options, extra=max(int(rim_candidates), 0) / max(candidates, 1))
    return options


def make_executable(robot: Robot, cand: CandidateSet, blocks: GroupBlocks,
                    result: DesignResult, K: int, criterion: Criterion, gram: np.ndarray,
                    approach_mm: float | None, min_angle: float = 0.0, rounds: int = 3
                    ) -> tuple[DesignResult, int]:
    """The design with every planned touch drivable as ``optcal program`` drives it
    (``approach_configurations``, the authoritative check; the candidates passed a faster
    one): a touch that fails is left out of the candidates and the exchange runs again.
    Returns the result and how many touches were replaced."""
    if not approach_mm:
        return result, 0
    allowed = np.ones(len(cand), dtype=bool)
    replaced = 0
    for _ in range(rounds):
        sel = result.selection
        bad = sel[~approach_configurations(robot, cand.q[sel], approach_mm).reachable]
        if bad.size == 0:
            return result, replaced
        replaced += bad.size
        allowed[bad] = False
        sub = np.flatnonzero(allowed)
        wb, T = whiten(blocks, cand.group, K)
        index = {int(i): k for k, i in enumerate(sub)}
        start = []
        for i in sel:  # the failed touches start from another candidate of their hole
            if allowed[i]:
                start.append(index[int(i)])
            else:
                free = [index[int(j)] for j in cand.members(cand.group[i])
                        if allowed[j] and index[int(j)] not in start]
                if not free:
                    raise PlanningError(cand.groups[cand.group[i]][1], "no candidate left "
                                        f"with a reachable {approach_mm:g} mm approach")
                start.append(free[0])
        ex = exchange(wb.subset(sub), cand.group[sub], np.array(start), K, criterion, gram,
                      cand.direction[sub], min_angle, T=T)
        ex = replace(ex, selection=sub[ex.selection])
        result = replace(result, selection=ex.selection, exchanged=ex.value, exchange=ex,
                         gap=gap_of(result.bound_all, ex.value, criterion))
    raise PlanningError(None, f"planned touches keep failing the {approach_mm:g} mm approach")


def check_enough_candidates(cand: CandidateSet, touches: int) -> None:
    """PlanningError naming the first hole with fewer uniform candidates than touches (the
    random plans draw that many from them)."""
    for g, (placement, hole) in enumerate(cand.groups):
        found = len(cand.uniform_members(g))
        if found < touches:
            raise PlanningError(hole, f"placement {placement}: only {found} feasible stylus "
                                f"orientations for {touches} touches (reach, joint limits, "
                                "singularities, the plate guard or the approach): move the "
                                "placement or plan fewer touches")


def cover_candidates(robot: Robot, cand: CandidateSet, cover: dict, touches: int
                     ) -> tuple[CandidateSet, dict]:
    """(the candidates to design on, what was done): of each hole, its candidates beyond the
    coverage ``cover`` of data already measured (``optcal.identify.crossval.coverage``:
    joint ranges, branches, the workspace box; ``outside``) where at least ``touches`` of its
    uniform ones lie there, else every candidate of the hole (a warning names how many holes
    could not be moved beyond the data)."""
    out, reasons = outside(robot, cover, cand.q)
    keep = np.ones(len(cand), dtype=bool)
    moved = 0
    for g in range(len(cand.groups)):
        members = cand.members(g)
        if out[cand.uniform_members(g)].sum() >= touches:
            keep[members] = out[members]
            moved += 1
    if moved < len(cand.groups):
        warnings.warn(f"{len(cand.groups) - moved} of {len(cand.groups)} holes have fewer than "
                      f"{touches} candidates outside the data's coverage: their touches are "
                      "planned from every candidate", stacklevel=2)
    note = {"data_rows": cover["rows"], "candidates": int(len(cand)),
            "outside": int(out.sum()), "holes": len(cand.groups), "holes_beyond": moved,
            "restricted": moved > 0, "not_reached": reasons}
    return (cand.subset(np.flatnonzero(keep)) if moved else cand), note


def make_plan(robot: Robot, plate: Plate, touches: int = 5, criterion: str | Criterion = "I",
              candidates: int = 200, rng: np.random.Generator | None = None,
              seed: int | None = None, noise_mm: float = SEAT_NOISE_MM, random_plans: int = 20,
              min_angle_deg: float = 0.0, options: CandidateOptions | None = None,
              robot_file: str | None = None, plate_file: str | None = None,
              at: np.ndarray | None = None, progress=None,
              calibration: Calibration | str = Calibration.PLATE_PATTERN,
              joint_noise_deg: float = JOINT_NOISE, screen_keep: int | None = 15,
              rim_candidates: int | None = None, region: Region | None = None,
              joint_decimals: int | None = None,
              orientation_error_deg: float = DEFAULT_ORIENTATION_ERROR_DEG,
              approach_mm: float | None = 20.0, operator_plans: int = 20,
              placements: int | None = None, faces: str | list[str] | None = None,
              cover: dict | None = None) -> PlanResult:
    """Plan ``touches`` probe orientations per hole of every placement.

    Parameters
    ----------
    robot, plate : nominal robot and plate.
    touches : K touches per hole. criterion : I (default), D, A or E.
    candidates : feasible candidates per hole drawn uniformly on the tilt cap (the random
        plans' population).
    rim_candidates : extra candidates per hole near the rim of the tilt cap, for the design
        only (default: ``options.extra * candidates``; 0: none).
    rng : random generator (default: ``numpy.random.default_rng(seed)``).
    noise_mm : 1-sigma sphere-centre (seating) noise per axis for the predicted accuracy.
    random_plans, operator_plans : random plans (every branch) and operator's plans (one
        branch per placement) to compare with.
    min_angle_deg : minimum angle between the stylus directions of one hole's touches.
    at : parameter vector (P,) where the Jacobians are taken (default: the nominal slightly
        perturbed, as ``analyse`` does, seed 0).
    progress : optional callable(done, total) over the stages.
    calibration : the calibration the design is for: PLATE_PATTERN (default, ``optcal
        identify --plate``: the known hole pattern, one unknown pose per placement) or
        HOLE_POINTS (each hole's point unknown). The indices are reported for both.
    joint_noise_deg : 1-sigma joint reading noise (deg; mm for prismatic joints).
    joint_decimals : decimals the readings are recorded with (a pendant's), or None.
    orientation_error_deg : the operator's orientation error (``planning.shopfloor``).
    approach_mm : every planned touch is drivable from this far back along the stylus.
    region : where the robot must be accurate (``planning.region``; default: the workspace).
    placements : choose this many plate placements in ``region`` (required then) instead of
        the plate file's (``planning.placements``); the result's plate holds them.
    screen_keep : candidates per hole the relaxation is solved on (None: all of them).
    faces : the plate's declared faces to plan touches on (``planning.faces``): None or
        "all" every declared face, "none" none, else ids ("top,side" or a list). The
        hole plan is then exchanged with face touches at the same number of touches;
        ``indices`` and the baselines stay those of the hole plan, ``faces`` says what the
        face touches buy.
    cover : the coverage of data already measured (``optcal.identify.crossval.coverage``):
        each hole touched where those data do not reach (``cover_candidates``).
    """
    crit = criterion if isinstance(criterion, Criterion) else Criterion(str(criterion).upper())
    calibration = Calibration(calibration)
    shop = ShopFloor(noise_mm, joint_noise_deg, joint_decimals, orientation_error_deg,
                     approach_mm)
    rng = np.random.default_rng(seed) if rng is None else rng
    clock = _Stages(progress)
    options = candidate_options(options, shop, candidates, rim_candidates)
    plate, cand, placement_design = plan_candidates(robot, plate, candidates, touches, crit,
                                                    shop, rng, options, region, placements, at)
    cover_note = None
    if cover is not None:
        cand, cover_note = cover_candidates(robot, cand, cover, touches)
    clock.done(1)
    info = {c: candidate_information(robot, plate, cand, c, at=at, shop=shop, region=region)
            for c in Calibration}
    clock.done(2)
    chosen = info[calibration]
    result, replaced = design_plan(robot, cand, chosen, touches, crit, shop,
                                   math.radians(min_angle_deg), screen_keep)
    clock.done(3)
    compared = compare_plan(info, calibration, cand, result, touches, crit, random_plans,
                            operator_plans, rng)
    error_map = plan_error_map(chosen, cand, result.selection, shop, region)
    face_plan = plan_faces(robot, plate, cand, chosen, result.selection, faces, calibration,
                           touches, crit, candidates, rng, options, noise_mm)
    clock.done(STAGES)
    names = layout_for(robot.n_joints).names
    face_plan = {"selection": result.selection, **face_plan}
    return PlanResult(robot=robot, plate=plate, candidates=cand,
                      criterion=crit, touches_per_hole=touches, seed=seed,
                      free_names=tuple(names[k] for k in chosen.free),
                      indices=compared["plan"], random_indices=index_stats(compared["random"]),
                      design=result, noise_mm=noise_mm,
                      timing_s=plan_timing(clock.times, result, placement_design),
                      robot_file=robot_file, plate_file=plate_file,
                      branches=compared["branches"], calibration=calibration,
                      joint_noise_deg=float(joint_noise_deg),
                      operator_indices=index_stats(compared["operator"]), shop=shop,
                      region=region, error_map=error_map, placement_design=placement_design,
                      approach_replaced=replaced, cover=cover_note, **face_plan)


def plan_faces(robot: Robot, plate: Plate, cand: CandidateSet, chosen: CandidateInformation,
               selection: np.ndarray, faces, calibration: Calibration, touches: int,
               crit: Criterion, candidates: int, rng: np.random.Generator,
               options: CandidateOptions, noise_mm: float) -> dict:
    """The PlanResult fields of the face touches (none without faces): the hole plan
    ``selection`` exchanged with face candidates at the same number of touches."""
    names = faces_asked(plate, faces)
    if not names:
        return {}
    if calibration is not Calibration.PLATE_PATTERN:
        if faces is not None:
            raise PlanningError(None, "face touches are planned for the calibration with the "
                                "plate pattern (the declared face moves with the plate's "
                                "pose): leave out --hole-points or --faces")
        warnings.warn("the plate file declares faces; face touches are planned for the "
                      "calibration with the plate pattern only: this plan has holes only",
                      stacklevel=2)
        return {}
    fc = face_candidates(robot, plate, names, candidates, rng, options)
    if not len(fc):
        return {}
    fd = design_faces(chosen.blocks, cand, face_blocks(chosen.model, cand, fc), fc,
                      selection, touches, crit, chosen.predictor.gram_criterion)
    rank = {p: k for k, p in enumerate(plate.placements)}
    chosen_faces = np.array(sorted(fd.faces.tolist(), key=lambda i: (rank[fc.placement[i]], i)),
                            dtype=int)
    return {"selection": fd.holes, "face_candidates": fc, "face_selection": chosen_faces,
            "faces": faces_summary(fd, fc, crit, noise_mm, names)}


STAGES = 5  # the progress steps of make_plan


class _Stages:
    """The times (s, ``time.perf_counter``) at the start and at the end of each stage, and
    the progress reported after each."""

    def __init__(self, progress):
        self.progress, self.times = progress, [time.perf_counter()]

    def done(self, step: int) -> None:
        self.times.append(time.perf_counter())
        if self.progress is not None:
            self.progress(step, STAGES)


def plan_candidates(robot: Robot, plate: Plate, candidates: int, touches: int,
                    crit: Criterion, shop: ShopFloor, rng: np.random.Generator,
                    options: CandidateOptions, region: Region | None,
                    placements: int | None, at: np.ndarray | None
                    ) -> tuple[Plate, CandidateSet, dict | None]:
    """(the plate, its candidates, the placement design): the plate's placements chosen in
    the region first when ``placements`` asks for some (``planning.placements``)."""
    placement_design = starts = None
    if placements is not None:
        chosen = choose_placements(robot, plate, region, placements, touches, crit, shop,
                                   rng, options, at=at)
        plate, placement_design, starts = chosen.plate, chosen.to_dict(), chosen.starts
    cand = generate_candidates(robot, plate, candidates, rng, options=options, starts=starts)
    check_enough_candidates(cand, touches)
    return plate, cand, placement_design


def design_plan(robot: Robot, cand: CandidateSet, info: CandidateInformation, touches: int,
                crit: Criterion, shop: ShopFloor, min_angle: float, screen_keep: int | None
                ) -> tuple[DesignResult, int]:
    """The design for the calibration of ``info`` (relaxation, then exchange) with every
    touch drivable (``make_executable``), and how many touches that replaced."""
    gram = info.predictor.gram_criterion
    result = design(info.blocks, cand.group, touches, crit, gram=gram,
                    direction=cand.direction, min_angle=min_angle, keep=screen_keep)
    return make_executable(robot, cand, info.blocks, result, touches, crit, gram,
                           shop.approach_mm, min_angle)


def compare_plan(info: dict, calibration: Calibration, cand: CandidateSet,
                 result: DesignResult, touches: int, crit: Criterion, random_plans: int,
                 operator_plans: int, rng: np.random.Generator) -> dict:
    """The indices of the plan (``plan``), of its single-branch alternatives
    (``branches``), of random plans (``random``) and of operators' plans (``operator``)."""
    points, pattern = info[Calibration.HOLE_POINTS], info[Calibration.PLATE_PATTERN]

    def indices_of(sel: np.ndarray, planned: bool = False) -> dict:
        w = np.zeros(len(cand))
        w[sel] = 1.0
        return plan_indices(points.model, pattern.model, points.blocks.information(w),
                            pattern.blocks.information(w),
                            (cand.q[sel], cand.placement[sel], cand.hole[sel],
                             cand.seated[cand.group[sel]]), calibration, planned)

    chosen = info[calibration]
    gram = chosen.predictor.gram_criterion
    return {"plan": indices_of(result.selection, planned=True),
            "branches": single_branch_comparison(chosen.blocks, cand, touches, crit, gram,
                                                 result,
                                                 lambda sel: indices_of(sel, planned=True)),
            "random": [indices_of(s) for s in random_selections(cand, touches, random_plans,
                                                                 rng)],
            "operator": [indices_of(s) for s in operator_selections(cand, touches,
                                                                     operator_plans, rng)]}


def plan_error_map(info: CandidateInformation, cand: CandidateSet, selection: np.ndarray,
                   shop: ShopFloor, region: Region | None) -> dict:
    """The predicted 1-sigma error (mm) of the plan at each of the predictor's points."""
    w = np.zeros(len(cand))
    w[selection] = 1.0
    predictor = info.predictor
    return {"points": predictor.points.tolist(),
            "std_mm": predictor.point_std(info.blocks.information(w),
                                          shop.seat_noise_mm).tolist(),
            "over": "region" if region is not None else "workspace"}


def plan_timing(times: list[float], result: DesignResult, placement_design: dict | None
                ) -> dict:
    """Seconds per stage of make_plan from the stage times (start, candidates,
    information, design, baselines)."""
    t0, t1, t2, t3, t4 = times
    placements = 0.0 if placement_design is None else placement_design["timing_s"]["total"]
    return {"placements": placements, "candidates": t1 - t0 - placements,
            "information": t2 - t1, "first_plan": result.timing_s["first_plan"],
            "relaxation": result.timing_s["relaxation"],
            "exchange": t3 - t2 - result.timing_s["first_plan"]
            - result.timing_s["relaxation"], "baselines": t4 - t3, "total": t4 - t0}
