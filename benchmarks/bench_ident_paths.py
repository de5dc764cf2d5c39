"""Timing of the two identification paths (IPOPT 'nlp' and Gauss-Newton/OSQP 'lm') on one
simulated data set, and how far apart their calibrated models are.

    python benchmarks/bench_ident_paths.py [--touches 5] [--repeat 7]

Prints, for the plate-pattern and the hole-point problem, the median time of the whole
``identify()`` call (after a first call that builds the functions), the solver's own time and
iterations, and the largest distance between the two paths' sphere positions over 300 random
workspace configurations.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.harness import PLATE_PATH, Targets, bundled, median_time, read_back  # noqa: E402
from optcal.files.plate import load_plate  # noqa: E402
from optcal.identify import identify  # noqa: E402
from optcal.model.kinematics import model_for  # noqa: E402
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations, simulate_touches  # noqa: E402

SAME_MM = 1e-4  # the two paths' calibrated sphere positions over the workspace


def measure(touches: int, repeat: int) -> dict:
    """Per problem ('plate pattern', 'hole points'): the largest distance (mm) between the
    two paths' sphere positions over the workspace and each path's solver status."""
    nominal = bundled("industrial6r")
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(1)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    t0 = time.perf_counter()
    exp = simulate_touches(truth, plate, rng, touches=touches)
    print(f"simulated {len(exp.q_recorded)} touches in {time.perf_counter() - t0:.1f} s")
    meas = read_back(nominal, plate, exp.placement, exp.hole, exp.touch, exp.q_recorded)
    q_ws = random_configurations(nominal, 300, np.random.default_rng(2))
    model = model_for(nominal)
    figures = {}
    for label, pl in (("plate pattern", plate), ("hole points", None)):
        positions, status = {}, {}
        for method in ("nlp", "lm"):
            identify(nominal, meas, pl, method=method)
            seconds, result = median_time(lambda m=method, pl=pl: identify(
                nominal, meas, pl, method=m), repeat)
            s = result.solver
            print(f"{label:13s} {method:3s}: identify() {1e3 * seconds:7.1f} ms median "
                  f"of {repeat} (solver {1e3 * s['time_s']:.1f} ms, {s['iterations']} "
                  f"iterations, {s['status']})")
            positions[method] = model.position(q_ws, result.robot.parameters())
            status[method] = result.success
        gap = float(np.linalg.norm(positions["nlp"] - positions["lm"], axis=1).max())
        print(f"{label:13s} nlp vs lm: max sphere-position difference over the workspace "
              f"{gap:.2e} mm (target < {SAME_MM:g} mm)")
        figures[label] = {"gap_mm": gap, "converged": status}
    return figures


def judge(figures: dict) -> Targets:
    """The targets of the figures ``measure`` returns."""
    targets = Targets("bench_ident_paths")
    for label, f in figures.items():
        targets.check(f"{label}: nlp and lm converged ({f['converged']}) to sphere positions "
                      f"{f['gap_mm']:.1e} mm apart over the workspace (< {SAME_MM:g} mm)",
                      all(f["converged"].values()) and f["gap_mm"] < SAME_MM)
    return targets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--touches", type=int, default=5, help="touches per hole")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    return judge(measure(args.touches, args.repeat)).finish(None)


if __name__ == "__main__":
    raise SystemExit(main())
