"""How far can ANY plan go? The default design's bound over every candidate, two ways.

    python benchmarks/bench_planning_bound.py [--candidates 200] [--robots ur5,industrial6r]
                                              [--cvxpy]

For each bundled robot: the default plan (I for the plate-pattern calibration, the shop
floor's errors) from the default candidate pool (``--candidates`` uniform per hole plus half
as many near the rim). Its criterion is the predicted squared workspace error over noise^2
(touches weighed by their covariance), and the design bounds it over EVERY candidate by
Frank-Wolfe steps over all of them (``planning.bounds``): ``noise * sqrt(bound)`` is the
smallest predicted error any plan of these candidates can reach. With ``--cvxpy`` the
relaxation is also solved in cvxpy (CLARABEL) on a screen of 15 candidates per hole and its
weights turned into a bound over every candidate: the two bounds side by side, and their
times. Then where the plan's error goes: the direction carrying most of it, and the
information along it in the plan and in random plans.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.harness import Targets, bundled, six_hole_plate  # noqa: E402
from planning.plan import make_plan  # noqa: E402

GAP = 0.05  # the plan's predicted error at most this fraction above the bound


def floor(robot, plate, res) -> None:
    """Where the plan's predicted error goes: the eigen-direction of M carrying the largest
    share of trace(Gram M^-1), its main parameters, and the information along it in the plan
    and in random plans (equal information = a part of the error no choice of orientations
    reduces)."""
    import numpy as np

    from optcal.model.params import layout_for
    from planning.plan import Calibration, candidate_information, random_selections

    c = res.candidates
    pattern = candidate_information(robot, plate, c, Calibration.PLATE_PATTERN, shop=res.shop,
                                    region=res.region)
    free, blocks, pred = pattern.free, pattern.blocks, pattern.predictor

    def info(sel):
        w = np.zeros(len(c))
        w[sel] = 1.0
        return blocks.information(w)

    M = info(res.selection)
    ev, V = np.linalg.eigh(M)
    share = np.einsum("ik,ij,jk->k", V, pred.gram_criterion, V) / ev
    k = int(np.argmax(share))
    u = V[:, k]
    names = layout_for(robot.n_joints).names
    top = np.argsort(-np.abs(u))[:4]
    rand = [float(u @ info(s) @ u) for s in random_selections(c, res.touches_per_hole, 20,
                                                               np.random.default_rng(9))]
    print(f"  the plan's largest error direction carries {share[k] / share.sum():.0%} of its "
          f"predicted variance: {', '.join(f'{names[free[j]]} {u[j]:+.2f}' for j in top)}; "
          f"information along it: plan {ev[k]:.4g}, random plans median "
          f"{np.median(rand):.4g} (best {max(rand):.4g})")


def judge(figures: dict[str, dict]) -> Targets:
    """The targets: per robot, the plan within ``GAP`` of the bound over every candidate
    (and, with cvxpy, its bound at most the plan's error)."""
    targets = Targets("bench_planning_bound")
    for name, f in figures.items():
        targets.check(f"{name}: the plan's predicted error {f['gap']:.2%} above the bound over "
                      f"every candidate (<= {GAP:.0%})", 0.0 <= f["gap"] <= GAP)
        if "cvxpy_bound_mm" in f:
            targets.check(f"{name}: cvxpy's bound {f['cvxpy_bound_mm']:.4f} mm at most the "
                          f"plan's {f['plan_mm']:.4f} mm",
                          f["cvxpy_bound_mm"] <= f["plan_mm"] * (1 + 1e-9))
    return targets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--candidates", type=int, default=200)
    parser.add_argument("--cvxpy", action="store_true",
                        help="also the cvxpy relaxation on a screen (slower)")
    parser.add_argument("--robots", default="industrial6r,ur5,paper-p5r")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    plate = six_hole_plate()
    figures = {}
    for name in args.robots.split(","):
        robot = bundled(name)
        t0 = time.perf_counter()
        res = make_plan(robot, plate, candidates=args.candidates, seed=0, random_plans=50)
        d = res.design
        noise = res.noise_mm
        print(f"{name}: {len(res.candidates)} candidates ({args.candidates} uniform per hole "
              f"and the rim ones), {time.perf_counter() - t0:.1f} s")
        print(f"  design criterion as predicted error: plan {noise * math.sqrt(d.exchanged):.4f}"
              f" mm, best any plan of these candidates can reach >= "
              f"{noise * math.sqrt(max(d.bound_all, 0.0)):.4f} mm ({d.fw_steps} Frank-Wolfe "
              f"steps, {d.timing_s['relaxation']:.2f} s): gap {d.error_gap:.2%} of the "
              f"predicted error")
        figures[name] = {"gap": d.error_gap, "plan_mm": noise * math.sqrt(d.exchanged)}
        if args.cvxpy:
            from planning.design import design
            from planning.plan import Calibration, candidate_information

            info = candidate_information(robot, plate, res.candidates,
                                         Calibration.PLATE_PATTERN, shop=res.shop)
            t1 = time.perf_counter()
            cv = design(info.blocks, res.candidates.group, res.touches_per_hole, d.criterion,
                        gram=info.predictor.gram_criterion,
                        direction=res.candidates.direction, relax="cvxpy")
            print(f"  cvxpy on {cv.screened} screened candidates ({cv.status}, "
                  f"{time.perf_counter() - t1:.1f} s with its exchange): bound over every "
                  f"candidate {noise * math.sqrt(max(cv.bound_all, 0.0)):.4f} mm (linear bound "
                  f"alone {noise * math.sqrt(max(cv.bound_linear, 0.0)):.4f} mm), plan "
                  f"{noise * math.sqrt(cv.exchanged):.4f} mm")
            figures[name]["cvxpy_bound_mm"] = noise * math.sqrt(max(cv.bound_all, 0.0))
        floor(robot, plate, res)
    return judge(figures).finish(None)


if __name__ == "__main__":
    raise SystemExit(main())
