"""How far can ANY plan go? The I relaxation over every candidate, plate pattern eliminated.

    python benchmarks/bench_planning_bound.py [--candidates 60] [--robots ur5,industrial6r]

For each bundled robot: the I-optimal design for a calibration with the plate pattern
(plate pose eliminated, simulate's joint noise weighted in), its relaxation solved on ALL
candidates (no screening). By convexity the relaxation's optimum is a lower bound on
trace(Gram M^-1) for every plan of K touches per hole made of these candidates, so
``noise * sqrt(bound)`` over the random plans' median predicted error bounds the ratio the
issue's 0.6 target asks for (predicted, this candidate pool).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from optcal.plate import load_plate  # noqa: E402
from optcal.robot import load_robot  # noqa: E402
from planning.plan import make_plan  # noqa: E402

DATA = REPO / "optcal" / "data"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=60)
    parser.add_argument("--robots", default="industrial6r,ur5,paper-p5r")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    plate = load_plate(DATA / "plates" / "six_hole.yaml")
    for name in args.robots.split(","):
        robot = load_robot(DATA / "robots" / f"{name}.yaml")
        t0 = time.perf_counter()
        res = make_plan(robot, plate, criterion="I", candidates=args.candidates, seed=0,
                        random_plans=20, elimination="plate pose", joint_noise_deg=0.002,
                        screen_keep=None)
        d = res.design
        rand = res.random_indices["median"]["pred_std_workspace_pattern_mm"]
        plan = res.indices["pred_std_workspace_pattern_mm"]
        bound = res.noise_mm * math.sqrt(max(d.bound, 0.0))
        verdict = "reachable" if bound / rand <= 0.6 else "UNREACHABLE with this pool"
        print(f"{name}: {len(res.candidates)} candidates ({args.candidates} per hole), "
              f"relaxation on all ({d.status}), {time.perf_counter() - t0:.1f} s")
        print(f"  predicted workspace error (pattern, 0.01 mm + 0.002 deg): random median "
              f"{rand:.4f} mm, best any plan can reach >= {bound:.4f} mm (ratio >= "
              f"{bound / rand:.3f}), the exchanged plan {plan:.4f} mm (ratio "
              f"{plan / rand:.3f}); target 0.6 {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
