"""Benchmark of the identification targets, printed as tables with PASS/FAIL (exit 1 on a
miss).

Run from the repository root::

    python benchmarks/bench_identify.py            # full run (5 seeds x 8 noise draws)
    python benchmarks/bench_identify.py --quick    # 2 seeds, smaller speed problems

Simulated with the bundled robots (paper-p5r, ur5, industrial6r) and the bundled six-hole
plate: 2 placements x 6 holes x 5 touches, seating noise 0.01 mm, joint noise 0.002 deg,
presets ``industrial`` and ``paper`` of the contract. The judged accuracy table touches at
the orientations of the default plan (``optcal plan ROBOT PLATE``: criterion I, made once per
robot on its nominal model), as optcal's workflow tells the operator to; the true robot
reproduces each planned flange orientation (``optcal.simulate.simulate_touches``). A second,
unjudged table touches at random orientations uniform in the tilt cone, reached from the
placement's reference configuration (one arm branch per placement, as ``optcal simulate``
without ``--plan`` does), to show what planning buys (on the UR5 about 10x: a single branch
observes its arm-scale direction poorly). Accuracy is the RMS sphere-centre error after the
best rigid alignment against the true robot over the "plate" region of ``optcal.alignment``
(configurations seating the true robot's probe in the holes at random orientations in the
tilt cone).

The Cramer-Rao prediction: Fisher information at the TRUE parameters and true joint values,
with the true noise (per touch covariance ``seat^2 I + J_q diag(joint^2) J_q^T``), unknowns the
identified parameters and one pose per placement (the plate pattern); the predicted RMS
position error over the same region after a (linearised) best rigid alignment is
``sqrt(trace((I - Pi) J C J^T (I - Pi)) / M)``. The achieved and predicted figures are compared
as root mean squares over the seeds.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import argparse
import math
import os
import statistics
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass

import numpy as np

from benchmarks.harness import (
    BUNDLED_ROBOTS,
    PLATE_PATH,
    Targets,
    load,
    median_time,
    read_back,
    robot_path,
    run_optcal,
    subprocess_env,
)
from optcal.alignment import plate_configurations, region_errors
from optcal.files.measurements import (
    Measurements,
    measurements_frame,
    write_table,
)
from optcal.files.plate import Plate, load_plate
from optcal.hole_spacing import ValidationWarning, validate
from optcal.identify import build_problem, identify, make_options, one_blas_thread
from optcal.identify.paper_method import identify_paper
from optcal.identify.solvers.gauss_newton import lm_stage
from optcal.identify.solvers.ipopt import ipopt_stage
from optcal.model.buffered import buffered
from optcal.model.compiled import compiled_for
from optcal.model.ik import solve_ik
from optcal.model.kinematics import NumpyKinematics, SphereJacobian, model_for
from optcal.model.params import layout_for
from optcal.model.robot import Robot, load_robot
from optcal.model.transforms import rigid_motion_basis, skew
from optcal.simulate import (
    ErrorPreset,
    perturb_robot,
    reference_configuration,
    seat_from_reference,
    simulate_touches,
)

ROBOTS = BUNDLED_ROBOTS
SEAT_NOISE = 0.01  # mm, 1 sigma per axis
RESEAT_TRIES = 5  # draws of a seat before a re-seating counts as failed
JOINT_NOISE = 0.002  # deg (revolute) / mm (prismatic), 1 sigma
REGION_COUNT = 120  # configurations of the plate region
BETTER = 20.0  # the worst fit at least this many times better than the nominal
CRB_RATIO = 1.2  # the RMS error at most this times the Cramer-Rao prediction
SPACING_MM = 0.05  # the hole-spacing error after calibration (worst fit)


# --------------------------------------------------------------------- simulated data
@dataclass(frozen=True)
class Dataset:
    nominal: Robot
    truth: Robot
    q_true: np.ndarray
    q_rec: np.ndarray
    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    meas: Measurements


def simulate(nominal: Robot, plate: Plate, rng: np.random.Generator, preset: ErrorPreset,
             touches: int = 5, seat_noise: float = SEAT_NOISE,
             joint_noise: float = JOINT_NOISE, truth: Robot | None = None,
             plan: dict | None = None) -> Dataset:
    """A true robot and its recorded touches of every hole of every placement: at the
    stylus orientations of ``plan`` ({(placement, hole): nominal joints (K, n)}, as
    ``optcal.simulate.simulate_touches`` takes it) or, without one, at random orientations
    in the tilt cone reached from the placement's reference configuration (one arm
    branch)."""
    truth = perturb_robot(nominal, rng, preset) if truth is None else truth
    if plan is not None:
        exp = simulate_touches(truth, plate, rng, plan=plan, nominal=nominal,
                               seat_noise=seat_noise, joint_noise=joint_noise)
        return Dataset(nominal, truth, exp.q_true, exp.q_recorded, exp.placement, exp.hole,
                       exp.touch, read_back(nominal, plate, exp.placement, exp.hole,
                                                     exp.touch, exp.q_recorded))
    rows = {"placement": [], "hole": [], "touch": [], "q": []}
    for name in plate.placements:
        seated = plate.seated_points_world(name)
        q_ref = reference_configuration(truth, plate, name, rng)
        count = len(seated) * touches
        hole_of = np.repeat(np.arange(len(seated)), touches)
        target = seated[hole_of] + seat_noise * rng.normal(size=(count, 3))
        q = seat_from_reference(truth, plate, name, target, q_ref, rng, rounds=30)
        unreached = int(np.sum(~np.all(np.isfinite(q), axis=1)))
        if unreached:
            raise RuntimeError(f"{truth.name}: {unreached} touches unreachable on {name}")
        rows["placement"] += [name] * count
        rows["hole"] += [plate.hole_ids[h] for h in hole_of]
        rows["touch"] += list(np.tile(np.arange(1, touches + 1), len(seated)))
        rows["q"].append(q)
    q_true = np.concatenate(rows["q"])
    scale = np.where(truth.revolute_mask, math.radians(joint_noise), joint_noise)
    q_rec = q_true + scale * rng.normal(size=q_true.shape)
    placement = np.array(rows["placement"], dtype=object)
    hole = np.array(rows["hole"], dtype=object)
    touch = np.array(rows["touch"])
    return Dataset(nominal, truth, q_true, q_rec, placement, hole, touch,
                   read_back(nominal, plate, placement, hole, touch, q_rec))


def renoise(ds: Dataset, plate: Plate, rng: np.random.Generator,
            seat_noise: float = SEAT_NOISE, joint_noise: float = JOINT_NOISE) -> Dataset:
    """The same truth and stylus orientations with new seating and joint noise: each touch
    re-seated at a new noisy point (inverse kinematics from its joints, same flange
    orientation; a seat the solver misses is drawn again), new reading noise."""
    truth = ds.truth
    model, p = model_for(truth), truth.parameters()
    seated = {n: dict(zip(plate.hole_ids, plate.seated_points_world(n), strict=True))
              for n in plate.placements}
    points = np.array([seated[pl][h] for pl, h in zip(ds.placement, ds.hole, strict=True)])
    R = model.pose(ds.q_true, p)[:, :3, :3]
    lo, hi = truth.joint_limits()
    q = np.full_like(ds.q_true, np.nan)
    todo = np.arange(len(points))
    for _ in range(RESEAT_TRIES):  # a seat the solver misses is drawn again
        target = points[todo] + seat_noise * rng.normal(size=(len(todo), 3))
        sol = solve_ik(model, p, target, ds.q_true[todo], lo, hi, target_rot=R[todo],
                       revolute=truth.revolute_mask, tol_pos=1e-10)
        ok = sol.converged & sol.within_limits
        q[todo[ok]] = sol.q[ok]
        todo = todo[~ok]
        if not len(todo):
            break
    if len(todo):
        raise RuntimeError(f"re-seating failed for {len(todo)} touches")
    scale = np.where(truth.revolute_mask, math.radians(joint_noise), joint_noise)
    q_rec = q + scale * rng.normal(size=q.shape)
    meas = read_back(ds.nominal, plate, ds.placement, ds.hole, ds.touch, q_rec)
    return Dataset(ds.nominal, truth, q, q_rec, ds.placement, ds.hole, ds.touch, meas)


def densify(ds: Dataset, plate: Plate, rng: np.random.Generator, copies: int,
            spread_deg: float = 3.0) -> Dataset:
    """A large data set from a small one, cheaply: every touch repeated ``copies`` times,
    each copy with its flange orientation turned by a random rotation of up to
    ``spread_deg`` (kept only within the tilt cone) and new seating and joint noise, solved
    by inverse kinematics from the original touch (a few iterations)."""
    from scipy.spatial.transform import Rotation

    from optcal.simulate import tilt_of

    truth = ds.truth
    model, p = model_for(truth), truth.parameters()
    seated = {n: dict(zip(plate.hole_ids, plate.seated_points_world(n), strict=True))
              for n in plate.placements}
    rep = np.repeat(np.arange(len(ds.q_true)), copies)
    placement, hole, q0 = ds.placement[rep], ds.hole[rep], ds.q_true[rep]
    points = np.array([seated[pl][h] for pl, h in zip(placement, hole, strict=True)])
    target = points + SEAT_NOISE * rng.normal(size=points.shape)
    turn = Rotation.from_rotvec(math.radians(spread_deg) * rng.uniform(-1, 1, (len(rep), 3)))
    R = turn.as_matrix() @ model.pose(q0, p)[:, :3, :3]
    lo, hi = truth.joint_limits()
    sol = solve_ik(model, p, target, q0, lo, hi, target_rot=R, revolute=truth.revolute_mask,
                   max_iter=30, tol_pos=1e-10)
    axis = R @ truth.tool_axis_unit()
    tilt = np.zeros(len(rep))
    for name in plate.placements:
        rows = placement == name
        tilt[rows] = tilt_of(plate, name, axis[rows])
    keep = sol.converged & sol.within_limits & (tilt <= plate.max_tilt)
    scale = np.where(truth.revolute_mask, math.radians(JOINT_NOISE), JOINT_NOISE)
    q_true = sol.q[keep]
    q_rec = q_true + scale * rng.normal(size=q_true.shape)
    touch = np.concatenate([np.arange(1, np.sum((placement[keep] == pl) & (hole[keep] == h))
                                      + 1) for pl, h in dict.fromkeys(
        zip(placement[keep], hole[keep], strict=True))])
    meas = read_back(ds.nominal, plate, placement[keep], hole[keep], touch, q_rec)
    return Dataset(ds.nominal, truth, q_true, q_rec, placement[keep], hole[keep], touch, meas)


# --------------------------------------------------------------------- Cramer-Rao bound
def rigid_basis(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3M, 6) of the infinitesimal rigid motions of points (M, 3)."""
    Q, _ = np.linalg.qr(rigid_motion_basis(points).reshape(-1, 6))
    return Q


def crb_rms(ds: Dataset, plate: Plate, free: list[str], q_region: np.ndarray,
            seat_noise: float = SEAT_NOISE, joint_noise: float = JOINT_NOISE
            ) -> tuple[float, float]:
    """Predicted RMS position error (mm) over q_region after best rigid alignment: of the
    Cramer-Rao bound (efficient estimator, true noise covariance), and of unweighted least
    squares (the sandwich covariance ``H^-1 G^T Sigma G H^-1``, ``H = G^T G``)."""
    truth = ds.truth
    model, p = model_for(truth), truth.parameters()
    idx = layout_for(truth.n_joints).indices(free)
    ev = model.evaluate_all(ds.q_true, p)
    Jp, Jq = ev["Jp"][:, :, idx], ev["Jq"]
    sig_q = np.where(truth.revolute_mask, math.radians(joint_noise), joint_noise)
    cov = seat_noise ** 2 * np.eye(3)[None] + np.einsum("nij,j,nkj->nik", Jq, sig_q ** 2, Jq)
    W = np.linalg.inv(cov)
    names = list(plate.placements)
    F, K = len(idx), len(names)
    seated = {n: dict(zip(plate.hole_ids, plate.seated_points_world(n), strict=True))
              for n in names}
    s_world = np.array([seated[pl][h] for pl, h in zip(ds.placement, ds.hole, strict=True)])
    G = np.zeros((len(ds.q_true), 3, F + 6 * K))
    G[:, :, :F] = Jp
    k_of = np.array([names.index(pl) for pl in ds.placement])
    pose = -np.concatenate([np.repeat(np.eye(3)[None], len(s_world), 0), -skew(s_world)], 2)
    for k in range(K):
        rows = k_of == k
        G[rows, :, F + 6 * k:F + 6 * k + 6] = pose[rows]
    info = np.einsum("nia,nij,njb->ab", G, W, G)
    H_inv = np.linalg.inv(np.einsum("nia,nib->ab", G, G))
    meat = np.einsum("nia,nij,njb->ab", G, cov, G)
    Jr = model.jacobian_p(q_region, p)[:, :, idx].reshape(-1, F)
    Q = rigid_basis(model.position(q_region, p))
    Kr = Jr - Q @ (Q.T @ Jr)
    out = []
    for C in (np.linalg.inv(info)[:F, :F], (H_inv @ meat @ H_inv)[:F, :F]):
        L = np.linalg.cholesky(0.5 * (C + C.T))
        out.append(float(np.sqrt(np.sum((Kr @ L) ** 2) / len(q_region))))
    return out[0], out[1]


# --------------------------------------------------------------------- helpers
def identified_names(result) -> list[str]:
    return [row["name"] for row in result.to_dict()["parameters"]
            if row["status"] == "identified"]


def spacing(nominal: Robot, model: Robot, meas: Measurements, plate: Plate) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ValidationWarning)
        return validate(nominal, model, meas, plate).to_dict()["summary"]


def rms_over(values) -> float:
    values = np.asarray(list(values), dtype=float)
    return float(np.sqrt(np.mean(values ** 2)))


# --------------------------------------------------------------------- accuracy
@dataclass(frozen=True)
class Case:
    """One robot, preset and seed (one true robot and one set of stylus orientations);
    ``ours_rms`` etc. are RMS over the noise replicates."""

    robot: str
    preset: str
    seed: int
    replicates: int
    nominal_rms: float
    ours_rms: float
    ours_each: tuple[float, ...]
    crb_rms: float
    ls_rms: float  # predicted for unweighted least squares
    spacing_third: float  # mean over pairs, after, ours (worst replicate)
    spacing_mean: float
    paper_rms: float
    paper_spacing: float
    paper_scale: float
    n_free: int
    time_s: float


def run_case(name: str, preset: ErrorPreset, seed: int, plate: Plate, replicates: int,
             plan: dict | None = None) -> Case:
    nominal = load_robot(robot_path(name))
    rng = np.random.default_rng(1000 * seed + (0 if preset is ErrorPreset.INDUSTRIAL else 1))
    base = simulate(nominal, plate, rng, preset, plan=plan)
    q_region = plate_configurations(base.truth, plate, REGION_COUNT, rng)
    ours, sp3, spm, times, free = [], [], [], [], []
    nominal_rms = math.nan
    for k in range(replicates):
        ds = base if k == 0 else renoise(base, plate, rng)
        t0 = time.perf_counter()
        result = identify(nominal, ds.meas, plate)
        times.append(time.perf_counter() - t0)
        fig = region_errors("plate", "", q_region, nominal, ds.truth, result.robot)
        nominal_rms = fig.nominal_rms_mm
        ours.append(fig.model_rms_mm)
        s_ours = spacing(nominal, result.robot, ds.meas, plate)
        sp3.append(s_ours["after_third"]["mean"])
        spm.append(s_ours["after_mean"]["mean"])
        if k == 0:
            free = identified_names(result)
            paper = identify_paper(nominal, ds.meas)
            theirs = region_errors("plate", "", q_region, nominal, ds.truth, paper.robot)
            s_paper = spacing(nominal, paper.robot, ds.meas, plate)
    crb, ls = crb_rms(base, plate, free, q_region)
    return Case(name, preset.value, seed, replicates, nominal_rms, rms_over(ours),
                tuple(ours), crb, ls, max(sp3), max(spm), theirs.model_rms_mm,
                s_paper["after_third"]["mean"], paper.length_scale(base.truth), len(free),
                statistics.median(times))


def default_plans(plate: Plate) -> dict[str, dict]:
    """The plan of ``optcal plan ROBOT PLATE`` (defaults: criterion I, 200 candidates, seed
    0) of every bundled robot, made once on its NOMINAL model: the touches the operator is
    told to make, whatever the true robot turns out to be."""
    from planning.plan import make_plan

    plans = {}
    for name in ROBOTS:
        t0 = time.perf_counter()
        result = make_plan(load_robot(robot_path(name)), plate, seed=0)
        plans[name] = result.plan_dict()
        branches = len(set(result.candidates.branch[result.selection]))
        print(f"  plan for {name}: {time.perf_counter() - t0:.1f} s, {branches} arm branches")
    return plans


def accuracy_section(seeds: list[int], replicates: int, plate: Plate,
                     plans: dict[str, dict] | None = None, judged: bool = True
                     ) -> tuple[list[tuple[str, bool]], dict[tuple[str, str], dict]]:
    """The accuracy table; with ``plans`` the touches are at the planned orientations, else
    at random ones on one arm branch. ``judged``: return the target checks (else only
    print). Also returns the table's figures by (robot, preset)."""
    where = ("the orientations of the default `optcal plan` (I, made on the nominal)"
             if plans else "random orientations in the tilt cone, one arm branch per "
             "placement (no plan)")
    print("\n== Accuracy over the plate region, with --plate (mm, RMS after best rigid "
          f"alignment; seeds {seeds}, {replicates} noise draws each); touches at {where} ==")
    cases = []
    for name in ROBOTS:
        for preset in ErrorPreset:
            for seed in seeds:
                cases.append(run_case(name, preset, seed, plate, replicates,
                                      None if plans is None else plans[name]))
    head = (f"{'robot':<13}{'preset':<11}{'nominal':>9}{'ours mean':>10}{'ours worst':>11}"
            f"{'x better':>9}{'CRB':>9}{'ours/CRB':>9}{'LS/CRB':>8}{'spacing':>9}{'sp worst':>9}"
            f"{'paper':>9}{'paper wst':>10}{'paper sp':>9}{'p scale':>8}")
    print(head)
    figures = {}
    for name in ROBOTS:
        for preset in ErrorPreset:
            cs = [c for c in cases if c.robot == name and c.preset == preset.value]
            worst_ratio = min(c.nominal_rms / max(c.ours_each) for c in cs)
            crb_ratio = rms_over(c.ours_rms for c in cs) / rms_over(c.crb_rms for c in cs)
            sp_worst = max(c.spacing_third for c in cs)
            figures[name, preset.value] = {
                "nominal": float(np.mean([c.nominal_rms for c in cs])),
                "ours": float(np.mean([c.ours_rms for c in cs])), "worst_ratio": worst_ratio,
                "crb_ratio": crb_ratio, "spacing_worst": sp_worst,
                "paper": float(np.mean([c.paper_rms for c in cs])),
                "paper_spacing": float(np.mean([c.paper_spacing for c in cs]))}
            print(f"{name:<13}{preset.value:<11}{np.mean([c.nominal_rms for c in cs]):>9.4f}"
                  f"{np.mean([c.ours_rms for c in cs]):>10.5f}"
                  f"{max(max(c.ours_each) for c in cs):>11.5f}{worst_ratio:>9.1f}"
                  f"{rms_over(c.crb_rms for c in cs):>9.5f}{crb_ratio:>9.3f}"
                  f"{rms_over(c.ls_rms for c in cs) / rms_over(c.crb_rms for c in cs):>8.3f}"
                  f"{np.mean([c.spacing_third for c in cs]):>9.4f}{sp_worst:>9.4f}"
                  f"{np.mean([c.paper_rms for c in cs]):>9.4f}"
                  f"{max(c.paper_rms for c in cs):>10.4f}"
                  f"{np.mean([c.paper_spacing for c in cs]):>9.4f}"
                  f"{np.mean([c.paper_scale for c in cs]):>8.4f}")
    print("  nominal/ours/paper: RMS error over the plate region (ours: mean and worst fit; "
          "'x better': nominal / worst fit);\n  CRB and ours/CRB: root mean square over "
          "seeds (and noise draws); LS/CRB: the predicted error of unweighted least squares "
          "(sandwich covariance)\n  over the CRB, i.e. what ignoring the per-touch noise "
          "covariance costs;\n  spacing: mean over pairs of |d - s| from the 3rd "
          "touches after calibration (mean over seeds of the worst draw, worst);\n  paper: "
          "the seed paper's one-step method on the first draw; p scale: its lengths / true "
          "lengths (least squares factor)")
    print("\n  per seed:")
    print(f"  {'robot':<13}{'preset':<11}{'seed':>5}{'nominal':>9}{'ours rms':>10}"
          f"{'CRB':>10}{'ratio':>7}{'LS pred':>9}{'sp 3rd':>9}{'sp avg':>9}{'paper':>10}{'free':>5}"
          f"{'t ident s':>10}  ours per draw")
    for c in cases:
        each = " ".join(f"{v:.4f}" for v in c.ours_each)
        print(f"  {c.robot:<13}{c.preset:<11}{c.seed:>5}{c.nominal_rms:>9.4f}"
              f"{c.ours_rms:>10.5f}{c.crb_rms:>10.5f}{c.ours_rms / c.crb_rms:>7.2f}"
              f"{c.ls_rms:>9.5f}"
              f"{c.spacing_third:>9.4f}{c.spacing_mean:>9.4f}{c.paper_rms:>10.4f}"
              f"{c.n_free:>5}{c.time_s:>10.3f}  {each}")
    return (accuracy_checks(figures) if judged else []), figures


def accuracy_checks(figures: dict[tuple[str, str], dict]) -> list[tuple[str, bool]]:
    """The accuracy targets of the table's figures by (robot, preset)."""
    checks = []
    for (name, preset), f in figures.items():
        checks.append((f"{name}/{preset}: ours >= {BETTER:g}x better than nominal (worst fit "
                       f"{f['worst_ratio']:.1f}x)", f["worst_ratio"] >= BETTER))
        checks.append((f"{name}/{preset}: ours <= {CRB_RATIO} x CRB (RMS over seeds and "
                       f"draws {f['crb_ratio']:.3f})", f["crb_ratio"] <= CRB_RATIO))
        checks.append((f"{name}/{preset}: spacing after <= {SPACING_MM} mm (worst fit, mean "
                       f"over pairs, 3rd touch, {f['spacing_worst']:.4f})",
                       f["spacing_worst"] <= SPACING_MM))
    return checks


def zero_noise_section(plate: Plate) -> tuple[list[tuple[str, bool]], float]:
    """The zero-noise checks, and the largest recovery error (mm) over the cases."""
    print("\n== Zero noise: recovery of the truth (max error after alignment, mm) ==")
    checks, largest = [], 0.0
    print(f"{'robot':<13}{'preset':<11}{'plate max':>12}{'workspace max':>15}")
    for name in ROBOTS:
        for preset in ErrorPreset:
            nominal = load_robot(robot_path(name))
            rng = np.random.default_rng(77)
            ds = simulate(nominal, plate, rng, preset, seat_noise=0.0, joint_noise=0.0)
            result = identify(nominal, ds.meas, plate)
            q_pl = plate_configurations(ds.truth, plate, REGION_COUNT, rng)
            from optcal.simulate import random_configurations

            q_ws = random_configurations(ds.truth, REGION_COUNT, rng)
            pl = region_errors("plate", "", q_pl, nominal, ds.truth, result.robot)
            ws = region_errors("workspace", "", q_ws, nominal, ds.truth, result.robot)
            print(f"{name:<13}{preset.value:<11}{pl.model_max_mm:>12.2e}"
                  f"{ws.model_max_mm:>15.2e}")
            checks.append((f"{name}/{preset.value}: zero-noise recovery <= 1e-6 mm (plate "
                           f"{pl.model_max_mm:.1e}, workspace {ws.model_max_mm:.1e})",
                           max(pl.model_max_mm, ws.model_max_mm) <= 1e-6))
            largest = max(largest, pl.model_max_mm, ws.model_max_mm)
    return checks, largest


# --------------------------------------------------------------------- speed
def scipy_like_for_like(problem, residuals, x0: np.ndarray, loss: str, f_scale: float):
    """scipy.optimize.least_squares (trf, 2-point, default tolerances) on ``residuals`` over
    ALL of the problem's NLP variables (the same free corrections in the same scaled units,
    and the same nuisance unknowns), from the same start ``x0`` and with the same box."""
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    sol = least_squares(lambda x: residuals(x).ravel(), x0, method="trf", jac="2-point",
                        bounds=(problem.lbx, problem.ubx), loss=loss, f_scale=f_scale)
    return time.perf_counter() - t0, sol


def numpy_residuals(problem):
    """The problem's touch residuals (N, 3) with the positions in plain numpy (the numpy
    batch form of the kinematics, ``NumpyKinematics.position``)."""
    kin = NumpyKinematics(problem.robot)

    def residuals(x):
        return kin.position(problem.q, problem.parameters_of(x)) - problem.targets(x)

    return residuals


def like_for_like(nominal: Robot, meas: Measurements, quick: bool
                  ) -> tuple[list[tuple[str, bool]], dict[str, dict]]:
    """Ours against scipy least_squares on ONE fixed problem: the hole-point problem of these
    touches (identifiable set, scaled variables, bounds and start of ``build_problem``),
    weights 1, no outlier stage; squared loss, and the robust pseudo-Huber loss at a fixed
    scale s (= scipy's 'soft_l1' with f_scale=s, the same minimiser). Also returns the
    times (s) by loss: ours LM and IPOPT, scipy on the CasADi and on the numpy residuals."""
    print("  (ours and scipy both timed with BLAS limited to one thread, as identify() runs)")
    import scipy.optimize  # noqa: F401  (its OpenBLAS loaded before the limit is set)

    with one_blas_thread():
        return _like_for_like(nominal, meas, quick)


def vm_residuals(problem):
    """The problem's residuals with the positions of the model's ``fk_pos`` mapped in
    CasADi's virtual machine (not compiled: ``IdentificationProblem.residuals`` now runs the
    compiled function, which is timed apart, for information)."""
    fun = model_for(problem.robot).fk_pos

    def residuals(x):
        return buffered(fun, len(problem.q))(problem.q, problem.parameters_of(x))[0] \
            - problem.targets(x)

    return residuals


def compiled_residuals(problem):
    """The problem's residuals with the positions of the model's ``fk_pos`` (the function of
    ``IdentificationProblem.residuals``) compiled to C, as our LM path's Jacobian is
    (``optcal.model.compiled``); None without a compiler. For information only."""
    fun = compiled_for(model_for(problem.robot).fk_pos, shared=(1,))
    if fun is None:
        return None
    return lambda x: fun(problem.q, problem.parameters_of(x))[0] - problem.targets(x)


def _like_for_like(nominal: Robot, meas: Measurements, quick: bool
                   ) -> tuple[list[tuple[str, bool]], dict[str, dict]]:
    checks, times_by_loss = [], {}
    repeat = 3 if quick else 7
    repeat_scipy = 1 if quick else 3
    for loss, scipy_loss, s in (("squared", "linear", 1.0), ("huber", "soft_l1", 0.03)):
        # no prior: the same least-squares problem as scipy gets
        problem = build_problem(nominal, meas, None, make_options(loss=loss, prior_class="none"))
        N, m = problem.n_touches, len(problem.free)
        w = np.ones(N)
        x0 = problem.x0
        args = (problem, x0, w, s, s, None)

        def lm(args=args):
            return lm_stage(*args)[0]

        def ip(args=args):
            return ipopt_stage(*args)[0]

        for _ in range(3):  # functions built and warm (the first calls run slower)
            lm(), ip()
        t_lm, st_lm = median_time(lm, repeat)
        t_ip, st_ip = median_time(ip, repeat)
        runs = {}
        for name, residuals in (("casadi", vm_residuals(problem)),
                                ("numpy", numpy_residuals(problem)),
                                ("compiled", compiled_residuals(problem))):
            if residuals is not None:
                times = [scipy_like_for_like(problem, residuals, x0, scipy_loss, s)
                         for _ in range(repeat_scipy)]
                runs[name] = (statistics.median(t for t, _ in times), times[-1][1])
        (t_ca, sol_ca), (t_np, sol_np) = runs["casadi"], runs["numpy"]
        gap = max(np.max(np.abs(problem.parameters_of(st_lm.x) - problem.parameters_of(x)))
                  for x in (st_ip.x, sol_ca.x, sol_np.x))
        compiled = SphereJacobian.of(model_for(nominal)).compiled
        print(f"like for like, {loss} loss{'' if loss == 'squared' else f' at s={s} mm'}: "
              f"hole-point problem, {m} free corrections + {problem.n_nuisance} point "
              f"coordinates, {N} touches, same start (build_problem's x0), same box, weights "
              f"1, one solve (no staging/outliers/uncertainty); {load()}")
        print(f"  ours LM/OSQP path (lm_stage, residuals and Jacobian "
              f"{'compiled to C' if compiled else 'in the CasADi virtual machine'}) "
              f"{1e3 * t_lm:.2f} ms ({st_lm.iterations} iterations), ours IPOPT (ipopt_stage) "
              f"{1e3 * t_ip:.2f} ms ({st_ip.iterations} iterations) [medians of {repeat}]")
        print(f"  scipy least_squares(trf, 2-point, default tol, loss={scipy_loss!r}) on "
              f"the problem's residuals in CasADi's virtual machine: {1e3 * t_ca:.1f} ms "
              f"({sol_ca.nfev} evaluations, status {sol_ca.status}); on the numpy residuals: "
              f"{1e3 * t_np:.1f} ms ({sol_np.nfev} evaluations, status {sol_np.status}) "
              f"[medians of {repeat_scipy}]")
        print(f"  objective at the end: ours LM {st_lm.objective:.12g}, IPOPT "
              f"{st_ip.objective:.12g}, scipy {sol_ca.cost:.12g} / {sol_np.cost:.12g}; "
              f"largest parameter difference from our LM solution {gap:.1e} (mm / rad)")
        print(f"  ratios scipy/ours: LM {t_ca / t_lm:.1f}x (CasADi residuals), "
              f"{t_np / t_lm:.1f}x (numpy); IPOPT {t_ca / t_ip:.1f}x / {t_np / t_ip:.1f}x")
        if "compiled" in runs:
            t_cc = runs["compiled"][0]
            print(f"  for information (not the target's baseline): scipy on the same residual "
                  f"function compiled to C as ours is: {1e3 * t_cc:.1f} ms, "
                  f"{t_cc / t_lm:.1f}x our LM time")
        checks.append((f"speed ratio vs scipy >= 50x, {loss} loss, like for like (LM path: "
                       f"{t_ca / t_lm:.1f}x on the CasADi residuals, {t_np / t_lm:.1f}x on "
                       f"numpy; IPOPT {t_ca / t_ip:.1f}x / {t_np / t_ip:.1f}x)",
                       min(t_ca, t_np) / t_lm >= 50))
        times_by_loss[loss] = {"lm": t_lm, "ipopt": t_ip, "scipy_casadi": t_ca,
                               "scipy_numpy": t_np}
    return checks, times_by_loss


def speed_section(plate: Plate, quick: bool, full_big: bool = False
                  ) -> tuple[list[tuple[str, bool]], dict]:
    """The speed checks, and the figures: times (s) of the 60-touch identify(), the big
    identify() and the CLI, the big problem's touches, and the like-for-like times."""
    print(f"\n== Speed (industrial6r, industrial preset; {load()}) ==")
    checks = []
    nominal = load_robot(robot_path("industrial6r"))
    ds = simulate(nominal, plate, np.random.default_rng(5), ErrorPreset.INDUSTRIAL)
    identify(nominal, ds.meas, plate)  # builds the model's functions for this size
    t60, res = median_time(lambda: identify(nominal, ds.meas, plate), 3 if quick else 7)
    solver = res.to_dict()["solver"]
    print(f"60 touches, --plate: identify() {1e3 * t60:.1f} ms (median, whole call after a "
          f"first call on the same data: identifiability, NLP build, fits, refits, "
          f"uncertainty, validation; solver time {1e3 * solver['time_s']:.1f} ms, "
          f"{solver['iterations']} iterations, {solver['refits']} refits; {load()})")
    checks.append((f"60-touch identify < 50 ms ({1e3 * t60:.1f} ms)", t60 < 0.05))

    big_touches = 180 if full_big or not quick else 17  # copies of each of the 60 touches
    limit = 180.0
    env = subprocess_env()
    try:
        done = subprocess.run([sys.executable, __file__, "--big", str(big_touches)], env=env,
                              capture_output=True, text=True, timeout=limit)
        fields = next(line for line in done.stdout.splitlines()
                      if line.startswith("BIG")).split()
        touches, t_big, status = int(fields[1]), float(fields[2]), " ".join(fields[3:])
        print(f"{touches} touches, --plate: identify() {t_big:.3f} s (first call at this "
              f"size, model built: includes building the problem's functions; solver "
              f"{status}; {load()})")
    except subprocess.TimeoutExpired as exc:
        t_big, touches = math.inf, 60 * big_touches
        partial = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        sim = next((line.split()[2] for line in partial.splitlines()
                    if line.startswith("SIM")), None)
        where = (f"simulating took {float(sim):.1f} s, identify() did not finish"
                 if sim else "still simulating")
        print(f"{touches} touches, --plate: stopped after {limit:.0f} s ({where})")
    except (IndexError, ValueError, StopIteration):
        t_big, touches = math.inf, 60 * big_touches
        print(f"{touches} touches: the run failed: {done.stderr.strip()[-300:]}")
    if big_touches == 180:
        checks.append((f"10k-touch identify < 2 s ({t_big:.3f} s)", t_big < 2.0))

    with tempfile.TemporaryDirectory() as folder:
        data = Path(folder) / "data.csv"
        write_table(measurements_frame(nominal, ds.placement, ds.hole, ds.touch, ds.q_rec),
                    data)
        times = []
        for _ in range(1 if quick else 3):
            seconds, done = run_optcal("identify", robot_path("industrial6r"), data, "--out",
                                       Path(folder) / "cal.yaml", "--plate", PLATE_PATH)
            times.append(seconds)
            if done.returncode != 0:
                print(f"optcal identify failed: {done.stderr.strip()}")
                times[-1] = math.inf
        t_cli = statistics.median(times)
        print(f"60-touch `python -m optcal identify ... --plate` end to end: {t_cli:.2f} s "
              f"(median of {len(times)}: process start to exit; {load()})")
        checks.append((f"60-touch CLI < 3 s ({t_cli:.2f} s)", t_cli < 3.0))

    more, like = like_for_like(nominal, ds.meas, quick)
    return checks + more, {"t60": t60, "big_touches": touches, "t_big": t_big, "t_cli": t_cli,
                           "cli_runs": len(times), "like": like}


# --------------------------------------------------------------------- outlier
def displace_touch(ds: Dataset, k: int, offset: np.ndarray, plate: Plate) -> Dataset:
    """The data set with touch k re-seated ``offset`` mm away (same flange orientation)."""
    truth = ds.truth
    model, p = model_for(truth), truth.parameters()
    T = model.pose(ds.q_true[k:k + 1], p)
    target = model.position(ds.q_true[k:k + 1], p) + offset
    lo, hi = truth.joint_limits()
    sol = solve_ik(model, p, target, ds.q_true[k:k + 1], lo, hi, target_rot=T[:, :3, :3],
                   revolute=truth.revolute_mask, tol_pos=1e-10)
    if not sol.converged[0]:
        raise RuntimeError("could not displace the touch")
    q_true = ds.q_true.copy()
    q_rec = ds.q_rec.copy()
    q_rec[k] += sol.q[0] - q_true[k]
    q_true[k] = sol.q[0]
    meas = read_back(ds.nominal, plate, ds.placement, ds.hole, ds.touch, q_rec)
    return Dataset(ds.nominal, truth, q_true, q_rec, ds.placement, ds.hole, ds.touch, meas)


def outlier_section(seeds: list[int], plate: Plate) -> tuple[list[tuple[str, bool]], dict]:
    """The outlier checks, and the figures: seeds flagged, worst ratio to the clean fit,
    plain least squares' mean ratio."""
    print("\n== A touch 1 mm off among 60 (industrial6r, industrial preset, --plate) ==")
    nominal = load_robot(robot_path("industrial6r"))
    print(f"{'seed':>5}{'clean':>10}{'outlier':>10}{'ratio':>8}{'plain LS':>10}"
          f"{'LS ratio':>9}  flagged")
    ratios, flagged_all, ls_ratios, flagged_count, excluded_count = [], True, [], 0, 0
    for seed in seeds:
        rng = np.random.default_rng(500 + seed)
        ds = simulate(nominal, plate, rng, ErrorPreset.INDUSTRIAL)
        k = 12 + 2  # placement A, hole 3, touch 3
        axis_x = plate.placements["A"].T_world_plate()[:3, 0]
        bad = displace_touch(ds, k, 1.0 * axis_x, plate)
        q_region = plate_configurations(ds.truth, plate, REGION_COUNT, rng)
        clean = identify(nominal, ds.meas, plate)
        robust = identify(nominal, bad.meas, plate)
        plain = identify(nominal, bad.meas, plate, loss="squared", keep_outliers=True)
        e = [region_errors("plate", "", q_region, nominal, ds.truth, r.robot).model_rms_mm
             for r in (clean, robust, plain)]
        lines = [o["line"] for o in robust.to_dict()["outliers"]]
        loss = (robust.fit.get("choices") or {}).get("loss") or {}
        kept = loss.get("kept_touches") or []  # flagged, kept: excluding it did not pay
        flagged = int(bad.meas.lines[k]) in lines or any(
            n.endswith(f"line {int(bad.meas.lines[k])}") for n in kept)
        flagged_all &= flagged
        flagged_count += flagged
        excluded_count += int(bad.meas.lines[k]) in lines
        ratios.append(e[1] / e[0])
        ls_ratios.append(e[2] / e[0])
        print(f"{seed:>5}{e[0]:>10.5f}{e[1]:>10.5f}{ratios[-1]:>8.2f}{e[2]:>10.5f}"
              f"{ls_ratios[-1]:>9.2f}  {flagged} (excluded lines {lines}, flagged and kept "
              f"{kept}, displaced line {int(bad.meas.lines[k])})")
    worst = max(ratios)
    print(f"worst ratio {worst:.2f}, plain least squares mean ratio {np.mean(ls_ratios):.2f}")
    return [(f"1 mm outlier flagged in every seed ({flagged_all})", flagged_all),
            (f"accuracy with the outlier <= 1.5 x clean (worst {worst:.2f})", worst <= 1.5)], \
        {"seeds": len(seeds), "flagged": flagged_count, "excluded": excluded_count,
         "worst": worst,
         "ls_mean": float(np.mean(ls_ratios))}


def big_identify(plate: Plate, touches: int) -> int:
    """(Run in a subprocess with a time limit.) Print 'BIG <touches> <seconds> <status>'."""
    nominal = load_robot(robot_path("industrial6r"))
    rng = np.random.default_rng(6)
    small = simulate(nominal, plate, rng, ErrorPreset.INDUSTRIAL)
    identify(nominal, small.meas, plate)  # the model's functions are built
    t0 = time.perf_counter()
    base = simulate(nominal, plate, rng, ErrorPreset.INDUSTRIAL, touches=5,
                    truth=small.truth)
    big = densify(base, plate, rng, copies=touches)
    print(f"SIM {len(big.meas)} {time.perf_counter() - t0:.3f}", flush=True)
    t0 = time.perf_counter()
    result = identify(nominal, big.meas, plate)
    elapsed = time.perf_counter() - t0
    solver = result.to_dict()["solver"]
    print(f"BIG {len(big.meas)} {elapsed:.6f} {solver['name']} {solver['status']}, "
          f"{solver['iterations']} iterations, {1e3 * solver['time_s']:.0f} ms in the solver"
          f"{'; ' + solver['choice'] if 'choice' in solver else ''}")
    return 0


# --------------------------------------------------------------------- the results file
def accuracy_sentences(figures: dict[tuple[str, str], dict], seeds: int, draws: int
                       ) -> list[str]:
    """The judged accuracy table in two sentences."""
    def robot_text(name: str) -> str:
        ind, pap = figures[name, "industrial"], figures[name, "paper"]
        return (f"{name} {ind['nominal']:.3f} -> {ind['ours']:.4f} mm ({ind['crb_ratio']:.2f}x) "
                f"/ {pap['nominal']:.2f} -> {pap['ours']:.4f} mm ({pap['crb_ratio']:.2f}x)")

    worst = [f["worst_ratio"] for f in figures.values()]
    paper = [f["paper_spacing"] for f in figures.values()]
    return [f"Simulated plate calibrations (six-hole plate, 2 placements x 6 holes x 5 touches "
            f"at the default plan's orientations, seating noise {SEAT_NOISE} mm, joint noise "
            f"{JOINT_NOISE} deg; seeds x noise draws per robot and preset: {seeds} x {draws}): "
            f"RMS error over the plate region after the best rigid alignment, nominal -> "
            f"optcal (mean of the fits; in brackets its ratio to the Cramer-Rao prediction), "
            f"industrial / paper preset: "
            + "; ".join(robot_text(name) for name in ROBOTS) + ".",
            f"The worst fit is {min(worst):.0f}-{max(worst):.0f}x better than the nominal; "
            f"the hole-spacing error after calibration is at most "
            f"{max(f['spacing_worst'] for f in figures.values()):.3f} mm (the seed paper's "
            f"one-step method on the same data: {min(paper):.2f}-{max(paper):.2f} mm)."]


def random_sentence(figures: dict[tuple[str, str], dict]) -> str:
    """The unjudged table at random orientations in one sentence."""
    (name, preset), worst = max(figures.items(), key=lambda item: item[1]["ours"])
    ours = [f["ours"] for f in figures.values()]
    return (f"Touching at random orientations on one arm branch instead (no plan, not judged) "
            f"gives {min(ours):.4f}-{max(ours):.4f} mm, the worst {name} ({preset} preset) "
            f"{worst['nominal']:.3f} -> {worst['ours']:.4f} mm, its worst fit only "
            f"{worst['worst_ratio']:.0f}x better than the nominal.")


def robustness_sentence(zero_max: float, outlier: dict) -> str:
    return (f"Zero noise: the truth recovered to {zero_max:.1e} mm or better; a touch seated "
            f"1 mm off among 60 (industrial6r) was flagged in {outlier['flagged']} of "
            f"{outlier['seeds']} seeds (excluded where the held-out validation says that "
            f"pays, in {outlier['excluded']}), the accuracy with it {outlier['worst']:.2f}x the "
            f"clean fit's at worst (plain least squares: {outlier['ls_mean']:.1f}x on average).")


def speed_sentence(speed: dict) -> str:
    big = (f"{speed['t_big']:.2f} s" if math.isfinite(speed["t_big"])
           else "not finished within 180 s")
    sq, hu = speed["like"]["squared"], speed["like"]["huber"]
    return (f"Speed on industrial6r: identify() of 60 touches {1e3 * speed['t60']:.1f} ms, of "
            f"{speed['big_touches']} touches {big}, `optcal identify` of 60 touches end to end "
            f"{speed['t_cli']:.2f} s (median of {speed['cli_runs']}); like for like against "
            f"scipy least_squares (trf, 2-point) on the same problem, start and box, our LM "
            f"path takes {1e3 * sq['lm']:.2f} ms against scipy's "
            f"{1e3 * sq['scipy_casadi']:.1f} ms, "
            f"{sq['scipy_casadi'] / sq['lm']:.0f}x ({sq['scipy_numpy'] / sq['lm']:.0f}x on "
            f"numpy residuals) for the squared loss and {hu['scipy_casadi'] / hu['lm']:.0f}x "
            f"({hu['scipy_numpy'] / hu['lm']:.0f}x) for the pseudo-Huber loss; IPOPT "
            f"{sq['scipy_casadi'] / sq['ipopt']:.1f}x and "
            f"{hu['scipy_casadi'] / hu['ipopt']:.1f}x.")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds, small speed problems")
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds (default 5)")
    parser.add_argument("--draws", type=int, default=None,
                        help="noise draws per seed (default 8, quick 2)")
    parser.add_argument("--planned-only", action="store_true",
                        help="skip the (unjudged) accuracy table at random orientations")
    parser.add_argument("--speed-only", action="store_true",
                        help="only the speed section (with the 10k run even with --quick)")
    parser.add_argument("--big", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    warnings.simplefilter("ignore", UserWarning)  # identify's notes; the figures say it all
    plate = load_plate(PLATE_PATH)
    if args.big is not None:
        return big_identify(plate, args.big)
    seeds = list(range(args.seeds or (2 if args.quick else 5)))
    draws = args.draws or (2 if args.quick else 8)
    t0 = time.perf_counter()
    checks, sentences = [], []
    if not args.speed_only:
        print("\n== Plans (made once per robot on the nominal model) ==")
        plans = default_plans(plate)
        more, planned = accuracy_section(seeds, draws, plate, plans)
        checks += more
        sentences += accuracy_sentences(planned, len(seeds), draws)
        if not args.planned_only:
            sentences.append(random_sentence(accuracy_section(seeds, draws, plate, None,
                                                              judged=False)[1]))
        more, zero = zero_noise_section(plate)
        checks += more
        more, outlier = outlier_section(seeds, plate)
        checks += more
        sentences.append(robustness_sentence(zero, outlier))
    more, speed = speed_section(plate, args.quick, full_big=args.speed_only)
    checks += more
    sentences.append(speed_sentence(speed))
    targets = Targets("bench_identify").extend(checks)
    code = targets.finish(" ".join(sentences))
    print(f"benchmark took {time.perf_counter() - t0:.0f} s")
    return code

if __name__ == "__main__":
    sys.exit(main())
