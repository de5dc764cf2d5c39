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

from optcal.files.plate import load_plate  # noqa: E402
from optcal.identify import identify  # noqa: E402
from optcal.model.kinematics import model_for  # noqa: E402
from optcal.model.robot import load_robot  # noqa: E402
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations, simulate_touches  # noqa: E402
from optcal.study.trial import read_back  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "optcal" / "data"


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--touches", type=int, default=5, help="touches per hole")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    nominal = load_robot(DATA / "robots" / "industrial6r.yaml")
    plate = load_plate(DATA / "plates" / "six_hole.yaml")
    rng = np.random.default_rng(1)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    t0 = time.perf_counter()
    exp = simulate_touches(truth, plate, rng, touches=args.touches)
    print(f"simulated {len(exp.q_recorded)} touches in {time.perf_counter() - t0:.1f} s")
    meas = read_back(nominal, plate, exp)
    q_ws = random_configurations(nominal, 300, np.random.default_rng(2))
    model = model_for(nominal)
    for label, pl in (("plate pattern", plate), ("hole points", None)):
        positions = {}
        for method in ("nlp", "lm"):
            identify(nominal, meas, pl, method=method)
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                result = identify(nominal, meas, pl, method=method)
                times.append(time.perf_counter() - t0)
            s = result.solver
            print(f"{label:13s} {method:3s}: identify() {1e3 * np.median(times):7.1f} ms median "
                  f"of {args.repeat} (solver {1e3 * s['time_s']:.1f} ms, {s['iterations']} "
                  f"iterations, {s['status']})")
            positions[method] = model.position(q_ws, result.robot.parameters())
        gap = np.linalg.norm(positions["nlp"] - positions["lm"], axis=1).max()
        print(f"{label:13s} nlp vs lm: max sphere-position difference over the workspace "
              f"{gap:.2e} mm (target < 1e-4 mm)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
