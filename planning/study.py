"""The planner's side of a Monte Carlo study (``optcal.study``, ``optcal study``).

Two adapters, the only places a study touches the planner's internals:

- ``predicted_errors``: what the planner predicts a plan's calibrations will achieve (the
  distribution over calibrations of the workspace and plate-region RMS error after the
  best rigid alignment, calibration with the plate pattern), from the planner's model of
  the calibration (``planning.information.InformationModel``);
- ``random_plan_pool``: the population the planner's random baseline plans are drawn from
  (``planning.candidates``: feasible nominal joint values at stylus directions uniform on
  the tilt cap, every arm branch the limits allow).
"""

from __future__ import annotations

import math

import numpy as np

from optcal.defaults import WORKSPACE_SEED
from optcal.files.plate import Plate
from optcal.model.robot import Robot

PREDICTION_SAMPLES = 4000  # Monte Carlo draws of the linear model (as Predictor's median)
PLATE_REGION_COUNT = 300  # configurations of the predicted plate region
PLATE_REGION_SEED = WORKSPACE_SEED
RANDOM_POOL_KEY = 0x72616E64  # the pool's SeedSequence is [seed, this]: no trial's


def predicted_for(robot: Robot, plate: Plate, rows, settings,
                  q_region: np.ndarray | None = None, q_plate: np.ndarray | None = None
                  ) -> dict:
    """``predicted_errors`` of the plan ``rows`` (``optcal.files.measurements.Measurements``) at a
    study's noise and rounding (``optcal.study.StudySettings``), and over its region (and
    its plate region ``q_plate``, when given)."""
    return predicted_errors(robot, plate, rows.q, rows.placement, rows.hole,
                            settings.seat_noise_mm, settings.joint_noise,
                            settings.joint_decimals, q_region, q_plate)


def random_plans(robot: Robot, plate: Plate, plan: dict, seed: int, candidates: int = 200):
    """The random-plans alternative of ``plan`` (``optcal.study.RandomPlans``): per trial,
    as many touches per hole as the plan has, drawn from ``random_plan_pool`` (generated
    once, from ``SeedSequence([seed, RANDOM_POOL_KEY])``)."""
    from optcal.study import RandomPlans

    rng = np.random.default_rng(np.random.SeedSequence([seed, RANDOM_POOL_KEY]))
    pool = random_plan_pool(robot, plate, plan, rng, candidates=candidates)
    counts = {k: min(len(np.atleast_2d(q)), len(pool[k])) for k, q in plan.items()
              if k in pool}
    return RandomPlans({k: pool[k] for k in counts}, counts)


def predicted_errors(robot: Robot, plate: Plate, plan_q: np.ndarray, placements,
                     holes, noise_mm: float, joint_noise_deg: float,
                     joint_decimals: int | None = None,
                     q_region: np.ndarray | None = None,
                     q_plate: np.ndarray | None = None) -> dict:
    """The predicted distribution over calibrations of a plan's errors after alignment.

    Parameters
    ----------
    robot, plate : nominal robot and plate.
    plan_q : (N, n) planned nominal joint values (internal: rad, mm).
    placements, holes : (N,) text ids of each touch.
    noise_mm : 1-sigma seating noise of the sphere centre, mm per axis.
    joint_noise_deg : 1-sigma joint reading noise, deg (mm for prismatic joints).
    joint_decimals : the readings rounded to this many decimals in the robot file's units
        (their rounding error uniform, ``planning.shopfloor.ShopFloor``); None: not rounded.
    q_region : (S, n) configurations of the region where the robot must be accurate
        (``planning.region``); with it the result has ``region_rms`` too.
    q_plate : (S, n) the plate region's configurations (default: the nominal's, below).

    Returns
    -------
    ``{"workspace_rms": {"median", "p10", "p90", "mean", "rms"}, "plate_rms": {...},
    ["region_rms": {...},] "identified_parameters": [...], "noise_mm", "joint_noise_deg",
    "joint_decimals", "samples"}`` in mm.
    The planner's model of ``optcal identify --plate`` (``planning.information.
    InformationModel``: the identifiable set, the plate pattern's nuisance eliminated, the
    sandwich covariance ``noise^2 V`` of its least-squares fit with the joint reading
    errors and their rounding). One calibration's squared RMS error is ``noise^2 sum_k l_k
    z_k^2`` with ``l_k`` the eigenvalues of ``Gram V`` and ``z_k`` standard normal (fixed
    draws); ``rms`` (the root mean square over calibrations) is ``noise sqrt(trace(Gram
    V))``. The workspace is the planner's (400 configurations within the limits, seed
    2026); the plate region is ``optcal.alignment.plate_configurations`` of the nominal
    (300, seed 2026).
    """
    from optcal.alignment import plate_configurations
    from planning.information import Calibration, InformationModel
    from planning.shopfloor import ShopFloor

    plan_q = np.atleast_2d(np.asarray(plan_q, dtype=float))
    placement = np.asarray(placements, dtype=object).astype(str)
    hole = np.asarray(holes, dtype=object).astype(str)
    seated = {pl: dict(zip(plate.hole_ids, plate.seated_points_world(pl), strict=True))
              for pl in dict.fromkeys(placement)}
    points = np.array([seated[pl][h] for pl, h in zip(placement, hole, strict=True)])
    shop = ShopFloor(seat_noise_mm=noise_mm, joint_noise=joint_noise_deg,
                     joint_decimals=joint_decimals, orientation_error_deg=0.0,
                     approach_mm=None)
    if q_plate is None:
        q_plate = plate_configurations(robot, plate, PLATE_REGION_COUNT,
                                       np.random.default_rng(PLATE_REGION_SEED))
    model = InformationModel.build(robot, plate, Calibration.PLATE_PATTERN, plan_q,
                                   placement, hole, points, shop, q_plate, q_region=q_region)
    V = model.covariance(plan_q, placement, hole, points)
    predictor = model.predictor
    names = robot.layout().names
    region = {} if q_region is None else {
        "region_rms": _over_calibrations(predictor.gram_region, V, noise_mm)}
    return {"workspace_rms": _over_calibrations(predictor.gram_workspace, V, noise_mm),
            "plate_rms": _over_calibrations(predictor.gram_plate, V, noise_mm), **region,
            "identified_parameters": [names[k] for k in model.free],
            "noise_mm": float(noise_mm), "joint_noise_deg": float(joint_noise_deg),
            "joint_decimals": joint_decimals, "samples": PREDICTION_SAMPLES}


def _over_calibrations(gram: np.ndarray, V: np.ndarray, noise_mm: float) -> dict:
    """median, p10, p90, mean and rms over calibrations of the RMS error (mm) of the
    linear model with the covariance ``noise^2 V``."""
    if not np.all(np.isfinite(V)):
        return dict.fromkeys(("median", "p10", "p90", "mean", "rms"), math.inf)
    lam = np.linalg.eigvals(gram @ V).real
    z = np.random.default_rng(0).standard_normal((PREDICTION_SAMPLES, len(lam)))
    e = noise_mm * np.sqrt(np.maximum(z ** 2 @ lam, 0.0))
    p10, median, p90 = np.percentile(e, [10.0, 50.0, 90.0])
    return {"median": float(median), "p10": float(p10), "p90": float(p90),
            "mean": float(e.mean()),
            "rms": float(noise_mm * math.sqrt(max(float(np.trace(gram @ V)), 0.0)))}


def random_plan_pool(robot: Robot, plate: Plate, keys, rng: np.random.Generator,
                     candidates: int = 200) -> dict[tuple[str, str], np.ndarray]:
    """Feasible nominal joint values (M, n) per (placement, hole) in ``keys``: ``candidates``
    per hole drawn uniformly on the tilt cap, on every arm branch (the planner's random
    baseline population; no rim candidates). Fewer where the robot's reach allows fewer."""
    from planning.candidates import CandidateOptions, generate_candidates

    keys = list(keys)
    placements = [p for p in plate.placements if any(k[0] == p for k in keys)]
    cand = generate_candidates(robot, plate, candidates, rng, placements=placements,
                               options=CandidateOptions(extra=0.0))
    pool = {}
    for g, key in enumerate(cand.groups):
        if key in keys:
            pool[key] = cand.q[cand.uniform_members(g)]
    return pool
