"""Benchmark of calibration from laser-tracker points (point measurements of the contract),
and FIGAROH side by side on the same data.

Run from the repository root::

    python benchmarks/bench_tracker.py                 # 10 seeds per robot, then FIGAROH
    python benchmarks/bench_tracker.py --seeds 3 --no-figaroh

Targets (exit 1 on a miss):

- tracker data, 2 set-ups x 40 poses (configurations uniform within the joint limits, the
  probe above the base plane), 0.02 mm noise per axis: the workspace error after the best
  rigid alignment (RMS over the seeds, 300 random configurations) at most 1.2 x the
  Cramer-Rao prediction and at least 20 x below the nominal's, on every bundled robot;
- against FIGAROH (``benchmarks/figaroh_side.py``, UR10, extra ``figaroh``): equal or better
  accuracy, at least 10 x faster end to end.

The Cramer-Rao prediction: the information of the identified parameters at the TRUE robot
and true joint values, each set-up's pose eliminated (``planning.information``), noise
0.02 mm per axis; the predicted RMS position error over the same configurations after the
(linearised) best rigid alignment (``Predictor.std``).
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
import time
import warnings

import numpy as np

from benchmarks import figaroh_side
from benchmarks.harness import Targets, robot_path
from optcal.alignment import aligned_errors
from optcal.files.measurements import make_measurements
from optcal.identify import identify
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.params import layout_for
from optcal.model.robot import load_robot
from optcal.observations import InstrumentPoints
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations, simulate_points
from planning.information import GroupBlocks, Predictor, scaled_jacobians

ROBOTS = ("industrial6r", "ur5", "paper-p5r")
NOISE_MM = 0.02
SETUPS, POSES = 2, 40
REGION = 300
CRB_RATIO = 1.2  # the workspace error at most this times the Cramer-Rao prediction
BETTER = 20.0  # and at least this many times below the nominal's


def visible(robot, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` configurations uniform within the limits with the probe above the base."""
    out = np.zeros((0, robot.n_joints))
    while len(out) < count:
        q = random_configurations(robot, 4 * count, rng)
        out = np.concatenate([out, q[sphere_positions(robot, q)[:, 2] > 0.0]])
    return out[:count]


def measurements_of(nominal, exp):
    return make_measurements(exp.q_recorded, placement=exp.placement, point=exp.point_measured,
                             touch=exp.touch, robot=nominal)


def crb_rms(truth, q_true: np.ndarray, setups: np.ndarray, free: list[str],
            q_region: np.ndarray, noise_mm: float) -> float:
    """The Cramer-Rao prediction (mm) of the workspace RMS error after rigid alignment."""
    idx = layout_for(truth.n_joints).indices(free)
    scales = np.ones(len(layout_for(truth.n_joints)))
    p = truth.parameters()
    pos = model_for(truth).position(q_true, p)
    obs = InstrumentPoints.of(setups, pos, pos)
    J = scaled_jacobians(truth, q_true, idx, scales, at=p)
    M = GroupBlocks.build(J, obs.directions(pos), obs.group).information()
    return Predictor.build(truth, idx, scales, q_region, at=p).std(M, noise_mm)[1]


def crb_section(seeds: int, joint_noise: float) -> dict[str, dict]:
    """The table, and its figures by robot (mm)."""
    print(f"\n== Tracker data: {SETUPS} set-ups x {POSES} poses, {NOISE_MM} mm noise, joint "
          f"noise {joint_noise} deg, industrial preset; {seeds} seeds; load "
          f"{os.getloadavg()[0]:.2f} ==")
    print(f"{'robot':<14}{'nominal':>10}{'ours':>10}{'CRB':>10}{'ours/CRB':>10}"
          f"{'x better':>10}{'worst':>10}{'fit ms':>9}")
    figures = {}
    for name in ROBOTS:
        nominal = load_robot(robot_path(name))
        achieved, predicted, nominal_err, worst, times = [], [], [], 0.0, []
        terms_kept = []  # seeds where the default kept joint terms on this geometric truth
        for seed in range(seeds):
            rng = np.random.default_rng(700 + seed)
            truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
            q = [visible(truth, POSES, rng) for _ in range(SETUPS)]
            exp = simulate_points(truth, rng, poses=POSES, instruments=SETUPS,
                                  noise_mm=NOISE_MM, configurations=q,
                                  joint_noise=joint_noise)
            meas = measurements_of(nominal, exp)
            t0 = time.perf_counter()
            result = identify(nominal, meas, validation=False)
            chosen = (result.fit.get("choices") or {}).get("terms", {}).get("chosen")
            if chosen not in (None, "geometry only"):
                terms_kept.append(f"{name} seed {seed}: {chosen}")
                result = identify(nominal, meas, validation=False, terms=())  # the CRB's model
            times.append(time.perf_counter() - t0)
            q_region = random_configurations(truth, REGION, np.random.default_rng(seed))
            truth_pos = sphere_positions(truth, q_region)
            e = aligned_errors(sphere_positions(result.robot, q_region), truth_pos)
            e0 = aligned_errors(sphere_positions(nominal, q_region), truth_pos)
            achieved.append(float(np.sqrt(np.mean(e ** 2))))
            nominal_err.append(float(np.sqrt(np.mean(e0 ** 2))))
            worst = max(worst, achieved[-1] / nominal_err[-1])
            predicted.append(crb_rms(truth, exp.q_true, exp.placement,
                                     list(result.free_names), q_region, NOISE_MM))
        rms = lambda v: math.sqrt(float(np.mean(np.square(v))))  # noqa: E731
        ours, crb, nom = rms(achieved), rms(predicted), rms(nominal_err)
        print(f"{name:<14}{nom:>10.4f}{ours:>10.5f}{crb:>10.5f}{ours / crb:>10.3f}"
              f"{nom / ours:>10.1f}{1 / worst:>10.1f}{1e3 * np.median(times):>9.1f}")
        if terms_kept:
            print(f"  the default kept joint terms on a geometric truth: {'; '.join(terms_kept)}"
                  " (the CRB compares the geometric refit)")
        figures[name] = {"nominal": nom, "ours": ours, "crb": crb, "worst": 1 / worst,
                         "fit_ms": 1e3 * float(np.median(times)), "terms_kept": terms_kept,
                         "seeds": seeds}
    return figures


def judge(figures: dict[str, dict]) -> list[tuple[str, bool]]:
    """The targets of ``crb_section``'s figures (without joint noise)."""
    checks = []
    for name, f in figures.items():
        ours, crb, nom = f["ours"], f["crb"], f["nominal"]
        checks.append((f"{name}: tracker workspace error {ours:.5f} mm <= {CRB_RATIO} x CRB "
                       f"({ours / crb:.3f}x)", ours <= CRB_RATIO * crb))
        checks.append((f"{name}: tracker workspace error >= {BETTER:g} x below the nominal "
                       f"({nom / ours:.0f}x)", nom / ours >= BETTER))
        kept = len(f.get("terms_kept", []))
        checks.append((f"{name}: the default keeps no joint term on a geometric truth "
                       f"(kept in {kept} of {f.get('seeds', '?')} seeds)", kept == 0))
    return checks


def tracker_sentence(clean: dict[str, dict], noisy: dict[str, dict], seeds: int,
                     noisy_seeds: int) -> str:
    robots = "; ".join(f"{name} {f['nominal']:.3f} -> {f['ours']:.4f} mm "
                       f"({f['ours'] / f['crb']:.2f}x, {f['nominal'] / f['ours']:.0f}x, "
                       f"{f['fit_ms']:.0f} ms)" for name, f in clean.items())
    ratios = [f["ours"] / f["crb"] for f in noisy.values()]
    return (f"Laser-tracker points ({SETUPS} set-ups x {POSES} poses uniform in the joint "
            f"limits, {NOISE_MM} mm noise per axis, industrial preset, {seeds} seeds): "
            f"workspace RMS error after the best rigid alignment over {REGION} random "
            f"configurations (RMS over the seeds), nominal -> optcal (in brackets: the ratio "
            f"to the Cramer-Rao prediction, the improvement over the nominal, the median fit "
            f"time): {robots}. With 0.002 deg "
            f"joint noise as well ({noisy_seeds} seeds, not judged) optcal is "
            f"{min(ratios):.2f}-{max(ratios):.2f}x the prediction (which counts the point "
            f"noise only).")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--no-figaroh", action="store_true", help="skip FIGAROH")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    targets = Targets("bench_tracker")
    clean = crb_section(args.seeds, 0.0)
    targets.extend(judge(clean))
    noisy = crb_section(min(args.seeds, 3), 0.002)  # for information: with joint noise too
    sentences = [tracker_sentence(clean, noisy, args.seeds, min(args.seeds, 3))]
    if not args.no_figaroh and targets.needs("figaroh", figaroh_side.TARGET,
                                             "pip install -e '.[figaroh]'"):
        print("\n== FIGAROH side by side (benchmarks/figaroh_side.py) ==")
        outcome = figaroh_side.run(["--seeds", "0,1,2"], optcal_fit=figaroh_side.optcal_fit)
        targets.check(f"{figaroh_side.TARGET} (its table above)", outcome.status == 0)
        sentences.append(outcome.comparison_text())
    return targets.finish(" ".join(sentences))

if __name__ == "__main__":
    sys.exit(main())
