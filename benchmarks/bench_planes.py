"""Benchmark of plane touches (the probe resting on a flat face) on the bundled robots.

Run from the repository root::

    python benchmarks/bench_planes.py            # 8 seeds per robot and design
    python benchmarks/bench_planes.py --quick    # 2 seeds, a smaller speed file

Targets (exit 1 on a miss):

- holes plus the plate's face against holes alone, at the same number of touches, as
  planning chooses them: ``make_plan`` (5 touches per hole, the six-hole plate at its two
  placements with its top face declared; where the planner puts no touch on the top face,
  the top and the side face) exchanges hole touches for face touches by the I criterion;
  the hole plan it starts from is the plan without faces. On every bundled robot: never
  worse, as predicted (the plan's figures: the predicted 1-sigma position error over the
  workspace) and as simulated (both plans simulated with the same true robots and seeds at
  the planned joints, ``identify --plate`` with its plane validation, the workspace RMS
  error against the truth after the best rigid alignment over 300 random configurations,
  RMS over the seeds; worse only
  within twice the standard error of the seeds' paired difference); how many face touches
  the planner chose and the gain are printed. Printed, not judged: a fixed 48 hole + 12 face
  touches against 60 hole touches at random orientations (5 per hole; 4 per hole and 6 on
  the face per placement);
- plane touches alone (the top and a side face at both placements, the top alone where a
  robot cannot reach the side, 20 touches each, one unknown plane per face and placement;
  three times as many seeds as the other sections): every parameter the identifiability analysis
  calls identifiable is recovered within 1.1 x the Cramer-Rao figure: the estimate's
  error e in the metric of the Cramer-Rao covariance C, sqrt(mean over the seeds of
  e^T C^-1 e / m), at most 1.1 (1 for an efficient estimate; the RMS over seeds and
  parameters of e_k / sigma_k and the worst parameter's are printed, not judged: the
  correlated parameters make them spread more), the truth's parameters outside the
  identifiable set kept at their nominal values (what planes cannot see);
- bowl refusal: plane touches alone on faces that are shallow bowls of 0.26 and 0.42 mm
  RMS (a good nominal: the industrial errors x 0.2) never give a written model worse than
  the nominal over the workspace;
- speed: a file of 2,000 touches of holes and 500 face touches identifies (``optcal
  identify --plate``, whole process) in under 2 s.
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
import subprocess
import tempfile
import time
import warnings
from dataclasses import replace

import numpy as np

from benchmarks.harness import BUNDLED_ROBOTS, Targets, robot_path, six_hole_plate
from optcal.alignment import aligned_errors
from optcal.exceptions import PlanningError
from optcal.files.measurements import read_back_readings
from optcal.files.plate import Face
from optcal.identify import identify
from optcal.identify.assemble import position_std
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from optcal.simulate import (
    perturb_robot,
    random_configurations,
    simulate_face_touches,
    simulate_planned_face_touches,
    simulate_touches,
)
from planning.plan import make_plan
from planning.result import touches_by_hole

NOISE_MM = 0.01
REGION = 300
CRB_RATIO = 1.1
SPEED_S = 2.0
BOWLS_MM = (0.26, 0.42)
TOP = Face("top", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
SIDE = Face("side", (0.0, -20.0, -10.0), (0.0, -1.0, 0.0))
HOLES_ONLY, MIXED = (5, 0), (4, 6)  # (touches per hole, face touches per placement)


def reachable_faces(nominal) -> tuple[Face, ...]:
    """The top and the side face, or the top alone where the robot cannot reach the side
    face at every placement."""
    try:
        simulate_face_touches(nominal, plate_with(SIDE), np.random.default_rng(0), touches=4)
    except PlanningError:
        return (TOP,)
    return (TOP, SIDE)


def rms(values) -> float:
    return math.sqrt(float(np.mean(np.square(values))))


def plate_with(*faces: Face):
    return replace(six_hole_plate(), faces={f.name: f for f in faces})


def measurements(nominal, plate, holes=None, faces=None):
    """The rows of a hole and a face experiment (either None) read back as identify does."""
    pl, h, f, t, q = [], [], [], [], []
    for exp, is_face in ((holes, False), (faces, True)):
        if exp is None:
            continue
        n = len(exp.q_recorded)
        pl += list(exp.placement)
        h += [""] * n if is_face else list(exp.hole)
        f += list(exp.plane) if is_face else [""] * n
        t += list(exp.touch)
        q.append(exp.q_recorded)
    return read_back_readings(nominal, pl, h, t, np.concatenate(q), plate=plate, plane=f)


def fit(nominal, meas, plate, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(nominal, meas, plate, validation=False, terms=(), **options)


def crb_covariance(result) -> tuple[np.ndarray, object, np.ndarray]:
    """(the Cramer-Rao covariance (m, m) of the free corrections, internal units, at noise
    NOISE_MM without a prior; the problem; the solution) of a fit."""
    problem, outcome = result.fit_state
    A = problem.information_jacobian(outcome.x)
    return NOISE_MM ** 2 * np.linalg.pinv(A.T @ A), problem, outcome.x


def workspace_error(model, truth, q_region) -> float:
    truth_pos = sphere_positions(truth, q_region)
    return rms(aligned_errors(sphere_positions(model, q_region), truth_pos))


# --------------------------------------------------------------------- holes + face
def fixed_section(seeds: int) -> dict[str, dict]:
    """Per robot: predicted and simulated workspace errors of the fixed designs (mm), at
    random orientations (printed, not judged)."""
    plate = plate_with(TOP)
    print(f"\n== Holes alone ({HOLES_ONLY[0]} per hole) against holes ({MIXED[0]} per hole) "
          f"plus the top face ({MIXED[1]} per placement), 60 touches each, random "
          f"orientations, --plate; {seeds} seeds, seat noise {NOISE_MM} mm (not judged) ==")
    print(f"{'robot':<14}{'pred holes':>11}{'pred +face':>11}{'gain':>7}"
          f"{'sim holes':>11}{'sim +face':>11}{'gain':>7}")
    out = {}
    for name in BUNDLED_ROBOTS:
        nominal = load_robot(robot_path(name))
        pred = {HOLES_ONLY: [], MIXED: []}
        sim = {HOLES_ONLY: [], MIXED: []}
        for seed in range(seeds):
            q_region = random_configurations(nominal, REGION, np.random.default_rng(seed))
            for design in (HOLES_ONLY, MIXED):
                rng = np.random.default_rng(900 + seed)
                truth = perturb_robot(nominal, rng)
                holes = simulate_touches(truth, plate, rng, touches=design[0],
                                         seat_noise=NOISE_MM, joint_noise=0.0)
                faces = simulate_face_touches(truth, plate, rng, touches=design[1],
                                              seat_noise=NOISE_MM, joint_noise=0.0) \
                    if design[1] else None
                result = fit(nominal, measurements(nominal, plate, holes, faces), plate,
                             choose_planes=False)
                cov, problem, x = crb_covariance(result)
                pos, J = problem.position_jacobian(x, q_region)
                pred[design].append(float(np.mean(position_std(J, cov, pos))))
                sim[design].append(workspace_error(result.robot, truth, q_region))
        f = {"pred_holes": float(np.mean(pred[HOLES_ONLY])), "pred_mixed": float(
            np.mean(pred[MIXED])), "sim_holes": rms(sim[HOLES_ONLY]),
            "sim_mixed": rms(sim[MIXED]), "seeds": seeds}
        print(f"{name:<14}{f['pred_holes']:>11.4f}{f['pred_mixed']:>11.4f}"
              f"{f['pred_holes'] / f['pred_mixed']:>7.2f}{f['sim_holes']:>11.4f}"
              f"{f['sim_mixed']:>11.4f}{f['sim_holes'] / f['sim_mixed']:>7.2f}")
        out[name] = f
    return out


PLAN_TOUCHES, PLAN_CANDIDATES = 5, 100  # touches per hole, candidates per hole


def check_face_geometry(plan, plate) -> float:
    """The largest distance (mm) of the nominal robot's sphere centre at the planned face
    touches' joints from the face's sphere plane as identification takes it
    (``Plate.face_plane_world``: the declared face moved with the placement's pose, out by
    the sphere radius)."""
    fc = plan.face_candidates
    if fc is None or not len(fc):
        return 0.0
    centre = sphere_positions(plan.robot, fc.q)
    return max(abs(float(n @ c) - d) for n, d, c in (
        (*plate.face_plane_world(f, p), c) for p, f, c in zip(fc.placement, fc.face, centre,
                                                               strict=True)))


def face_plan(nominal, seed: int):
    """(plan, plate, the faces asked): the top face; top and side where the planner puts
    no touch on the top face and the robot reaches the side."""
    for faces in ((TOP,), (TOP, SIDE)):
        if len(faces) > 1 and SIDE not in reachable_faces(nominal):
            break
        plate = plate_with(*faces)
        plan = make_plan(nominal, plate, touches=PLAN_TOUCHES, candidates=PLAN_CANDIDATES,
                         seed=seed, random_plans=1, operator_plans=1)
        if plan.faces and plan.faces["face_touches"]:
            break
    return plan, plate, [f.name for f in faces]


def subset(exp, rows: np.ndarray):
    """The rows ``rows`` of a simulated experiment."""
    return replace(exp, **{k: getattr(exp, k)[rows] for k in (
        "placement", "hole", "touch", "q_recorded", "q_true", "directions", "seated_true")})


def simulate_plans(truth, nominal, plate, plan, rng):
    """(the hole plan's measurements, the plan with faces' measurements) simulated on
    ``truth`` with common noise: every hole candidate either plan touches is simulated
    once, each plan takes its own touches of them (the hole plan is the design the face
    exchange starts from), the plan with faces adds its face touches."""
    cand = plan.candidates
    union = np.union1d(plan.design.selection, plan.selection)
    holes = simulate_touches(truth, plate, rng, plan=touches_by_hole(cand, union),
                             nominal=nominal)
    order = [i for pl in plate.placements for h in plate.hole_ids for i in union
             if cand.groups[cand.group[i]] == (pl, h)]
    row = {int(i): k for k, i in enumerate(order)}
    mine = {key: np.array([row[int(i)] for i in sel]) for key, sel in (
        ("holes", plan.design.selection), ("mixed", plan.selection))}
    faces, fs = None, plan.face_selection
    if len(fs):
        fc = plan.face_candidates
        faces = simulate_planned_face_touches(truth, nominal, plate, fc.placement[fs],
                                              fc.face[fs], fc.q[fs], rng)
    return (measurements(nominal, plate, subset(holes, mine["holes"]), None),
            measurements(nominal, plate, subset(holes, mine["mixed"]), faces))


def gain_section(seeds: int) -> dict[str, dict]:
    """Per robot: the planned face touches, predicted (the plan's) and simulated workspace
    errors of the hole plan and of the plan with faces (mm)."""
    print(f"\n== Planned: hole plan ({PLAN_TOUCHES} per hole, I criterion) against the plan "
          f"exchanging hole touches for face touches at the same count, --plate; {seeds} "
          "seeds, the default shop floor ==")
    print(f"{'robot':<14}{'faces':>10}{'face tch':>9}{'pred holes':>11}{'pred +face':>11}"
          f"{'gain':>7}{'sim holes':>11}{'sim +face':>11}{'gain':>7}{'2 SE':>7}")
    out = {}
    for name in BUNDLED_ROBOTS:
        nominal = load_robot(robot_path(name))
        plan, plate, faces = face_plan(nominal, seed=1)
        sim = {False: [], True: []}
        kept = 0
        for seed in range(seeds):
            q_region = random_configurations(nominal, REGION, np.random.default_rng(seed))
            rng = np.random.default_rng(700 + seed)
            truth = perturb_robot(nominal, rng)
            for with_faces, meas in zip((False, True), simulate_plans(truth, nominal, plate,
                                                                      plan, rng), strict=True):
                result = fit(nominal, meas, plate)  # as identify --plate: planes validated
                sim[with_faces].append(workspace_error(result.robot, truth, q_region))
                planes = (result.fit.get("choices") or {}).get("planes")
                kept += bool(with_faces and planes and planes["kept"])
        holes, mixed = np.square(sim[False]), np.square(sim[True])
        diff = mixed - holes  # paired: the same truth and noise seeds
        se = float(np.std(diff, ddof=1) / math.sqrt(len(diff))) if len(diff) > 1 else 0.0
        f = {"faces": faces, "face_touches": plan.faces["face_touches"],
             "per_face": plan.faces["per_face"], "touches": plan.faces["touches"],
             "pred_holes": plan.faces["holes_only_mm"], "pred_mixed": plan.faces["with_faces_mm"],
             "sim_holes": rms(sim[False]), "sim_mixed": rms(sim[True]),
             "sim_mixed_limit": math.sqrt(max(float(np.mean(holes)) + 2.0 * se, 0.0)),
             "face_plane_mm": check_face_geometry(plan, plate), "seeds": seeds,
             "planes_kept": kept}
        print(f"{name:<14}{'+'.join(faces):>10}{f['face_touches']:>9}{f['pred_holes']:>11.4f}"
              f"{f['pred_mixed']:>11.4f}{f['pred_holes'] / f['pred_mixed']:>7.3f}"
              f"{f['sim_holes']:>11.4f}{f['sim_mixed']:>11.4f}"
              f"{f['sim_holes'] / f['sim_mixed']:>7.3f}"
              f"{f['sim_mixed_limit'] / f['sim_holes']:>7.3f}")
        print(f"{'':<14}face touches kept by the plane validation in {kept} of {seeds} "
              "simulated runs")
        print(f"{'':<14}face touches per placement: {f['per_face'] or 'none'}; at the "
              "planned joints the sphere centre is off the identified face's sphere plane by "
              f"{f['face_plane_mm']:.1e} mm")
        out[name] = f
    return out


# --------------------------------------------------------------------- planes alone
def crb_section(seeds: int) -> dict[str, dict]:
    """Per robot: the RMS over seeds and identifiable parameters of (estimate - truth) /
    Cramer-Rao sigma, planes alone (the truth's other parameters at the nominal's)."""
    print(f"\n== Plane touches alone: top and side faces (top alone where the side is out of "
          "reach), 20 touches each per placement, "
          f"one unknown plane each; {seeds} seeds, seat noise {NOISE_MM} mm, no joint "
          "noise, no prior, squared loss ==")
    print(f"{'robot':<14}{'identifiable':>13}{'ratio':>8}{'RMS z':>8}{'worst param z':>16}")
    out = {}
    for name in BUNDLED_ROBOTS:
        nominal = load_robot(robot_path(name))
        plate = plate_with(*reachable_faces(nominal))
        z_all, chi2, names, free = [], [], None, None
        for seed in range(seeds):
            rng = np.random.default_rng(500 + seed)
            drawn = perturb_robot(nominal, rng)
            if free is None:  # the identifiable set of these touches
                try:
                    faces = simulate_face_touches(drawn, plate, rng, touches=20,
                                                  seat_noise=NOISE_MM, joint_noise=0.0)
                except PlanningError:
                    continue  # this robot does not reach a face: no figure of its seed
                probe = fit(nominal, measurements(nominal, None, None, faces), None,
                            prior_class="none", loss="squared", keep_outliers=True,
                            choose_planes=False)
                free = probe.fit_state[0].free
            p_true = nominal.parameters().copy()
            p_true[free] = drawn.parameters()[free]  # what planes cannot see stays nominal
            truth = nominal.with_parameters(p_true)
            try:
                faces = simulate_face_touches(truth, plate, rng, touches=20,
                                              seat_noise=NOISE_MM, joint_noise=0.0)
            except PlanningError:
                continue  # as above
            result = fit(nominal, measurements(nominal, None, None, faces), None,
                         prior_class="none", loss="squared", keep_outliers=True,
                         choose_planes=False)
            cov, problem, _ = crb_covariance(result)
            if not np.array_equal(problem.free, free):
                continue  # another identifiable set: not comparable seed to seed
            names = tuple(problem.free_names)
            error = (result.robot.parameters() - p_true)[problem.free]
            z_all.append(error / np.sqrt(np.diag(cov)))
            chi2.append(float(error @ np.linalg.solve(cov, error)) / len(error))
        z = np.array(z_all)
        per_param = np.sqrt(np.mean(z ** 2, axis=0))
        f = {"identifiable": len(names), "names": list(names), "rms_z": rms(z),
             "ratio": math.sqrt(float(np.mean(chi2))),
             "worst": float(per_param.max()), "worst_name": names[int(per_param.argmax())],
             "seeds": len(z_all)}
        print(f"{name:<14}{f['identifiable']:>13}{f['ratio']:>8.3f}{f['rms_z']:>8.3f}"
              f"{f['worst']:>10.2f} ({f['worst_name']})")
        out[name] = f
    return out


# --------------------------------------------------------------------- bowls
def bowl_section(seeds: int) -> dict[str, dict]:
    """Per robot: over seeds and bowl sizes, the written (or refused) planes-alone models'
    workspace error against the nominal's."""
    print(f"\n== Plane touches alone on bowls of {', '.join(f'{b:g}' for b in BOWLS_MM)} mm "
          f"RMS, a good nominal (industrial x 0.2); {seeds} seeds ==")
    print(f"{'robot':<14}{'runs':>6}{'refused':>9}{'written worse':>15}"
          f"{'forced/nominal':>16}")
    out = {}
    for name in BUNDLED_ROBOTS:
        nominal = load_robot(robot_path(name))
        plate = plate_with(*reachable_faces(nominal))
        runs = refused = worse = 0
        ratios = []
        for seed in range(seeds):
            for bowl in BOWLS_MM:
                rng = np.random.default_rng(300 + seed)
                truth = perturb_robot(nominal, rng, scale=0.2)
                faces = simulate_face_touches(truth, plate, rng, touches=16, bowl_mm=bowl)
                meas = measurements(nominal, None, None, faces)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    result = identify(nominal, meas, None, terms=())
                q_region = random_configurations(nominal, REGION, np.random.default_rng(seed))
                e_nominal = workspace_error(nominal, truth, q_region)
                runs += 1
                if not result.writable:
                    refused += 1
                    forced = fit(nominal, meas, None, choose_planes=False)
                    ratios.append(workspace_error(forced.robot, truth, q_region) / e_nominal)
                elif workspace_error(result.robot, truth, q_region) > e_nominal:
                    worse += 1
        f = {"runs": runs, "refused": refused, "written_worse": worse,
             "forced_ratio": float(np.median(ratios)) if ratios else None}
        forced = "-" if f["forced_ratio"] is None else f"{f['forced_ratio']:.1f}x"
        print(f"{name:<14}{runs:>6}{refused:>9}{worse:>15}{forced:>16}")
        out[name] = f
    return out


# --------------------------------------------------------------------- speed
def speed_section(quick: bool) -> dict:
    """Whole-process time (s, median of 3) of ``optcal identify --plate`` on 2,000 hole and
    500 face touches (ur5)."""
    from optcal.files.measurements import measurements_frame
    from optcal.files.plate import plate_to_yaml

    nominal = load_robot(robot_path("ur5"))
    plate = plate_with(TOP)
    rng = np.random.default_rng(4)
    truth = perturb_robot(nominal, rng)
    per_hole = 2000 // 12 + 1  # 6 holes x 2 placements
    holes = simulate_touches(truth, plate, rng, touches=per_hole)
    faces = simulate_face_touches(truth, plate, rng, touches=250)
    keep = np.arange(2000)
    import pandas as pd

    frame = pd.concat([
        measurements_frame(nominal, holes.placement[keep], holes.hole[keep],
                           holes.touch[keep], holes.q_recorded[keep]),
        measurements_frame(nominal, faces.placement, [""] * len(faces.plane), faces.touch,
                           faces.q_recorded, plane=faces.plane)], ignore_index=True)
    frame["plane"] = frame["plane"].fillna("")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1",
               OPTCAL_NO_PROGRESS="1")
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        data, plate_file = Path(tmp) / "mixed.csv", Path(tmp) / "plate.yaml"
        frame.to_csv(data, index=False, lineterminator="\n")
        plate_file.write_text(plate_to_yaml(plate))
        for _ in range(1 if quick else 3):
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "optcal", "identify",
                                   str(robot_path("ur5")), str(data), "--plate",
                                   str(plate_file), "--out", str(Path(tmp) / "cal.yaml")],
                                  cwd=ROOT, env=env, capture_output=True, text=True)
            times.append(time.perf_counter() - t0 if done.returncode == 0 else math.inf)
    seconds = float(np.median(times))
    print(f"\n== Speed: 2,000 hole touches + 500 face touches, optcal identify --plate, "
          f"whole process: {seconds:.2f} s ==")
    return {"seconds": seconds, "rows": int(len(frame))}


# --------------------------------------------------------------------- judging
def judge(gain: dict, crb: dict, bowls: dict, speed: dict) -> list[tuple[str, bool]]:
    checks = []
    for name, f in gain.items():
        chose = f"{f['face_touches']} of {f['touches']} touches on {'+'.join(f['faces'])}"
        checks.append((f"{name}: planned holes + face ({chose}) predicted no worse than the "
                       f"hole plan ({f['pred_mixed']:.4f} against {f['pred_holes']:.4f} mm, "
                       f"gain {f['pred_holes'] / f['pred_mixed']:.3f}x)",
                       f["pred_mixed"] <= f["pred_holes"] * (1 + 1e-9)))
        checks.append((f"{name}: planned holes + face simulated no worse than the hole plan "
                       f"({f['sim_mixed']:.4f} against {f['sim_holes']:.4f} mm, gain "
                       f"{f['sim_holes'] / f['sim_mixed']:.3f}x; limit {f['sim_mixed_limit']:.4f}"
                       " mm: 2 standard errors of the paired difference)",
                       f["sim_mixed"] <= f["sim_mixed_limit"]))
        checks.append((f"{name}: the planner's face touches rest on the face identification "
                       f"takes ({f['face_plane_mm']:.1e} mm off)", f["face_plane_mm"] < 1e-6))
    for name, f in crb.items():
        checks.append((f"{name}: planes alone recover the {f['identifiable']} identifiable "
                       f"parameters within {CRB_RATIO} x the Cramer-Rao figure ({f['ratio']:.3f}"
                       f"x over {f['seeds']} seeds; RMS of error / sigma {f['rms_z']:.3f})",
                       f["ratio"] <= CRB_RATIO))
    for name, f in bowls.items():
        checks.append((f"{name}: planes alone on bowls write no model worse than the "
                       f"nominal ({f['written_worse']} of {f['runs']}; {f['refused']} "
                       "refused)", f["written_worse"] == 0))
    if speed is not None:
        checks.append((f"2,000 hole + 500 face touches identify in {speed['seconds']:.2f} s "
                       f"(< {SPEED_S:g} s, whole process)", speed["seconds"] < SPEED_S))
    return checks


def summary(gain: dict, crb: dict, bowls: dict, speed: dict) -> str:
    g = "; ".join(f"{n} {f['face_touches']} face touches, {f['pred_holes'] / f['pred_mixed']:.3f}x "
                  f"predicted, {f['sim_holes'] / f['sim_mixed']:.3f}x simulated"
                  for n, f in gain.items())
    c = "; ".join(f"{n} {f['identifiable']} parameters, {f['ratio']:.2f}x"
                  for n, f in crb.items())
    b = "; ".join(f"{n} {f['refused']} of {f['runs']} refused, {f['written_worse']} written "
                  "worse" for n, f in bowls.items())
    return (f"Plane touches: planned holes + the plate's face against the hole plan at the "
            f"same number of touches (gain in workspace error): {g}. Planes alone (two faces, "
            f"two placements): {c} "
            f"(estimate error against the Cramer-Rao covariance). Bowls of 0.26-0.42 mm RMS, "
            f"planes alone: {b}. 2,000 hole + 500 face touches: {speed['seconds']:.2f} s whole "
            "process.")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--quick", action="store_true", help="2 seeds, one speed run")
    parser.add_argument("--only", choices=("gain", "crb", "bowls", "speed"),
                        help="run one section only (its targets judged, no summary written)")
    args = parser.parse_args(argv)
    seeds = 2 if args.quick else args.seeds
    warnings.simplefilter("ignore")
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    targets = Targets("bench_planes")

    def wanted(section: str) -> bool:
        return args.only in (None, section)

    if wanted("gain"):
        fixed_section(seeds)
    gain = gain_section(3 * seeds) if wanted("gain") else {}  # paired differences: noisy
    crb = crb_section(max(12, 3 * seeds)) if wanted("crb") else {}  # pooled z: spread shrinks
    bowls = bowl_section(seeds) if wanted("bowls") else {}
    speed = speed_section(args.quick) if wanted("speed") else None
    targets.extend(judge(gain, crb, bowls, speed))
    done = not args.quick and args.only is None
    return targets.finish(summary(gain, crb, bowls, speed) if done else None)


if __name__ == "__main__":
    sys.exit(main())
