"""Benchmark of planning for the workspace, its targets judged on the bundled robots and plate.

    python benchmarks/bench_planning.py [--quick] [--robots ur5,industrial6r] [--seeds 128]
                                        [--skip-placements] [--skip-cli] [--workers N]

The simulated calibrations run on ``optcal study``'s engine (local processes on every core,
``--workers 1``: serial; the same numbers either way).

For each robot, with the defaults of ``optcal plan`` (I for the plate-pattern calibration,
200 candidates per hole, 0.01 mm seating and 0.002 deg joint noise, touches 3 deg off the
plan, every touch drivable from 20 mm back):

1. the default plan's checks (reach on the nominal, joint limits, tilt within max_tilt less
   the orientation error, every approach reachable as ``optcal program`` solves it) and its
   gap to the bound over every candidate, as a fraction of the predicted error (<= 5 %);
2. against an operator's hand (what ``optcal simulate`` does without ``--plan``: random
   stylus orientations within the tilt cone on ONE arm branch per placement, the same
   counts): predicted (the median over 20 operator's plans drawn on the nominal) and
   confirmed by simulated calibrations (the same seeds, hence the same true robots, for
   both; median RMS workspace error after rigid alignment; a one-sided bootstrap interval):
   <= 0.6x; random plans on every branch (drawn from the uniform candidates) printed as
   information;
3. ``--placements 3`` in a region (the box around the plate file's placements grown by 200
   mm across and from 100 mm below to 300 mm above them: a rule, not a per-robot constant):
   the region's error against the same number of touches planned at one placement in it
   (``--placements 1 --touches 15``), predicted and confirmed (<= 0.4x), with the floor the
   placement design's bound puts on the ratio;
4. ``optcal plan --region ... --placements 3 --plate-out ...`` (200 candidates per hole) as a
   subprocess: wall time <= 20 s, against ``optcal simulate`` timed in the same run, with
   the machine's load.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from benchmarks.harness import PLATE_PATH, Targets, load, robot_path, run_optcal  # noqa: E402
from optcal.files.plate import load_plate  # noqa: E402
from optcal.model.kinematics import model_for  # noqa: E402
from optcal.model.robot import load_robot  # noqa: E402
from optcal.programs.touches import approach_configurations  # noqa: E402
from planning.baselines import operator_touches, random_selections  # noqa: E402
from planning.confirm import (  # noqa: E402
    operator_trial,
    plan_trial,
    run_trials,
    workspace_configurations,
)
from planning.plan import Calibration, candidate_information, make_plan  # noqa: E402
from planning.region import box_text, region_of  # noqa: E402
from planning.result import touches_by_hole  # noqa: E402

PLATE = PLATE_PATH
TARGETS = Targets("bench_planning")  # the run's targets (main judges them)
SUMMARY: list[str] = []
OPERATOR_DRAWS = 20
ENGINE = None  # optcal.study's engine for the simulated calibrations (main sets it)


def target(name: str, ok: bool, detail: str) -> None:
    TARGETS.check(f"{name}: {detail}", ok, echo=True)


def ratio_interval(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> tuple:
    """Median(a) / median(b) and its bootstrap 5th and 95th percentiles (paired seeds)."""
    ratios = []
    for _ in range(2000):
        k = rng.integers(0, len(a), len(a))
        ratios.append(np.median(a[k]) / np.median(b[k]))
    return float(np.median(a) / np.median(b)), *np.percentile(ratios, [5, 95])


def check_plan(name: str, robot, plate, res) -> None:
    c, sel = res.candidates, res.selection
    pos = model_for(robot).position(res.q, robot.parameters())
    reach = float(np.abs(pos - c.seated[c.group[sel]]).max())
    lo, hi = robot.joint_limits()
    within = bool(np.all(res.q >= lo) and np.all(res.q <= hi))
    tilt = float(np.degrees(c.tilt[sel].max()))
    cap = np.degrees(plate.max_tilt) - res.shop.orientation_error_deg
    drivable = approach_configurations(robot, res.q, res.shop.approach_mm).reachable
    target(f"{name} default plan executable", reach < 0.01 and within and tilt <= cap + 1e-9
           and bool(drivable.all()),
           f"reach error {reach:.1e} mm, within limits {within}, max tilt {tilt:.2f} deg "
           f"(<= {cap:g}), {int(drivable.sum())}/{len(drivable)} approaches reachable at "
           f"{res.shop.approach_mm:g} mm ({res.approach_replaced} replaced after the design)")


def bench_default(name: str, candidates: int, seeds: int) -> None:
    robot = load_robot(robot_path(name))
    plate = load_plate(PLATE)
    print(f"\n== {name}: default plan, {candidates} candidates per hole ({load()})")
    t0 = time.perf_counter()
    res = make_plan(robot, plate, candidates=candidates, seed=0, random_plans=50)
    print(f"  make_plan {time.perf_counter() - t0:.1f} s: "
          + ", ".join(f"{k} {v:.2f}" for k, v in res.timing_s.items()))
    check_plan(name, robot, plate, res)
    print("  " + res.design_line())
    d = res.design
    target(f"{name} gap to the all-candidate bound <= 5% of the predicted error",
           0.0 <= d.error_gap <= 0.05, f"{d.error_gap:.2%} (criterion {d.gap:.4f} relative; "
           f"bound {d.bound_all:.6g}, plan {d.exchanged:.6g})")
    # the operator's hand, predicted: plans drawn as optcal simulate draws them, on the nominal
    model = candidate_information(robot, plate, res.candidates, Calibration.PLATE_PATTERN,
                                  shop=res.shop).model
    rng = np.random.default_rng(99)
    op_pred, op_median = [], []
    gram, noise = model.predictor.gram_criterion, res.shop.seat_noise_mm
    for _ in range(OPERATOR_DRAWS):
        V = model.covariance(*operator_touches(robot, plate, res.touches_per_hole, rng))
        op_pred.append(noise * np.sqrt(np.trace(gram @ V)))
        op_median.append(model.predictor.median_of(V, noise, gram=gram))
    p_plan, p_op = res.indices["pred_std_mm"], float(np.median(op_pred))
    p_rand = res.random_indices["median"]["pred_std_mm"]
    print(f"  predicted workspace error (1 sigma, with the shop floor's errors): plan "
          f"{p_plan:.4f} mm (median over calibrations {res.indices['pred_median_mm']:.4f}); "
          f"operator's hand median of {OPERATOR_DRAWS} {p_op:.4f} mm (median over "
          f"calibrations {np.median(op_median):.4f}); random plans on every "
          f"branch median {p_rand:.4f} mm (information)")
    target(f"{name} predicted error <= 0.6 x an operator's hand", p_plan <= 0.6 * p_op,
           f"ratio {p_plan / p_op:.3f}")
    q_score = workspace_configurations(robot)
    common = dict(nominal=robot, plate=plate, shop=res.shop, q_score=q_score,
                  engine=ENGINE)
    t0 = time.perf_counter()
    planned = run_trials(plan_trial, range(seeds), plan=res.plan_dict(), **common)
    t1 = time.perf_counter()
    operator = run_trials(operator_trial, range(seeds), touches=res.touches_per_hole,
                          **common)
    t2 = time.perf_counter()
    random_plan = touches_by_hole(res.candidates, random_selections(
        res.candidates, res.touches_per_hole, 1, np.random.default_rng(7))[0])
    randoms = run_trials(plan_trial, range(seeds), plan=random_plan, **common)
    ratio, lo, hi = ratio_interval(planned, operator, np.random.default_rng(5))
    print(f"  confirmed over {seeds} simulated calibrations (median RMS workspace error): plan "
          f"{np.median(planned):.4f} mm ({t1 - t0:.0f} s), operator's hand "
          f"{np.median(operator):.4f} mm ({t2 - t1:.0f} s), one random all-branch plan "
          f"{np.median(randoms):.4f} mm (information)")
    target(f"{name} confirmed error <= 0.6 x an operator's hand ({seeds} calibrations)",
           ratio <= 0.6,
           f"ratio {ratio:.3f} (bootstrap 90% {lo:.3f}..{hi:.3f})")
    SUMMARY.append(f"{name:<14} default: gap {d.error_gap:6.2%}; vs operator predicted "
                   f"{p_plan / p_op:.3f}, confirmed {ratio:.3f}; vs random (all branches) "
                   f"predicted {p_plan / p_rand:.3f}, confirmed "
                   f"{np.median(planned) / np.median(randoms):.3f}")


def bench_region(robot, plate) -> str:
    """The benchmark's region: the plate file's placements grown (the module's rule)."""
    pts = np.concatenate([plate.seated_points_world(n) for n in plate.placements])
    box = np.stack([pts.min(0) - [200.0, 200.0, 100.0], pts.max(0) + [200.0, 200.0, 300.0]], 1)
    return box_text(box)


def placement_floor(robot, plate, region, shop, candidates: int, count: int, touches: int):
    """The bound (design criterion, noise^2 units) over every choice of ``count`` of the
    admissible candidate placements with K touches per hole from the plan's full candidate
    pool at each (Frank-Wolfe over all of them), and the number of candidate touches."""
    from dataclasses import replace

    from planning.bounds import Sites, frank_wolfe, uniform_weights
    from planning.candidates import generate_candidates
    from planning.design import Criterion, whiten
    from planning.information import InformationModel
    from planning.placements import candidate_placements, reachable_box, spread_ok
    from planning.plan import candidate_options

    grid = candidate_placements(plate, reachable_box(region), np.asarray(robot.base_xyz)[:2])
    sites = replace(plate, placements=grid)
    cand = generate_candidates(robot, sites, candidates, np.random.default_rng(3),
                               options=candidate_options(None, shop, candidates, None),
                               required=False)
    ok = {n: True for n in grid}
    for g, (n, _) in enumerate(cand.groups):
        ok[n] = ok[n] and spread_ok(cand, g, sites)
    names = [n for n in grid if ok[n]]
    cand = cand.subset(np.flatnonzero(np.isin(cand.placement, names)))
    seated = cand.seated[cand.group]
    pick = np.sort(np.random.default_rng(1).permutation(len(cand))[:600])
    model = InformationModel.build(robot, sites, Calibration.PLATE_PATTERN, cand.q[pick],
                                   cand.placement[pick], cand.hole[pick], seated[pick], shop,
                                   q_plate=cand.q, q_region=region.q)
    blocks = model.blocks(cand.q, cand.placement, cand.hole, seated)
    site = Sites(np.array([names.index(p) for p in cand.placement]), count)
    wb, T = whiten(blocks, cand.group, touches, site)
    fw = frank_wolfe(wb, cand.group, uniform_weights(cand.group, touches, site), touches,
                     Criterion.I, model.predictor.gram_criterion, T, sites=site, steps=80)
    return fw.bound, len(cand), len(names)


def bench_placements(name: str, candidates: int, seeds: int) -> None:
    robot = load_robot(robot_path(name))
    plate = load_plate(PLATE)
    spec = bench_region(robot, plate)
    region = region_of(robot, spec, np.random.default_rng(0))
    print(f"\n== {name}: --placements in the region {spec} ({len(region.q)} configurations; "
          f"{load()})")
    plans = {}
    for count, touches in ((3, 5), (1, 15)):
        t0 = time.perf_counter()
        plans[count] = make_plan(robot, plate, touches=touches, candidates=candidates,
                                 seed=0, region=region, placements=count, random_plans=5,
                                 operator_plans=5)
        res, pd = plans[count], plans[count].placement_design
        where = ", ".join(f"{k} {tuple(round(v) for v in pl.xyz)} yaw "
                          f"{np.degrees(pl.rpy[2]):.0f}" for k, pl in res.plate.placements.items())
        print(f"  {count} placement(s) x {touches} touches per hole: {where}; predicted "
              f"{res.indices['pred_std_mm']:.4f} mm; placement design gap "
              f"{pd['error_gap']:.2%} ({pd['admissible']} of {pd['candidates']} candidate "
              f"placements admissible), touches' gap {res.design.error_gap:.2%}; "
              f"{time.perf_counter() - t0:.1f} s")
    p3, p1 = (plans[k].indices["pred_std_mm"] for k in (3, 1))
    t0 = time.perf_counter()
    bound, n_touch, n_sites = placement_floor(robot, plate, region, plans[3].shop, candidates,
                                              3, 5)
    floor = plans[3].noise_mm * np.sqrt(max(bound, 0.0)) / \
        plans[1].indices["pred_std_design_mm"]
    print(f"  predicted ratio {p3 / p1:.3f}; no choice of 3 of the {n_sites} admissible "
          f"candidate placements with 5 of their {candidates}+ candidate touches per hole "
          f"({n_touch} in all) predicts below {floor:.3f}x the one-placement plan (design "
          f"criterion: the bound by Frank-Wolfe over all of them, "
          f"{time.perf_counter() - t0:.0f} s)")
    common = dict(nominal=robot, shop=plans[3].shop, q_score=region.q, engine=ENGINE)
    three = run_trials(plan_trial, range(seeds), plate=plans[3].plate,
                       plan=plans[3].plan_dict(), **common)
    one = run_trials(plan_trial, range(seeds), plate=plans[1].plate,
                     plan=plans[1].plan_dict(), **common)
    ratio, lo, hi = ratio_interval(three, one, np.random.default_rng(6))
    print(f"  confirmed over {seeds} simulated calibrations (median RMS region error): 3 "
          f"placements {np.median(three):.4f} mm, 1 placement {np.median(one):.4f} mm")
    target(f"{name} --placements 3 region error <= 0.4 x one placement (confirmed)",
           ratio <= 0.4, f"ratio {ratio:.3f} (bootstrap 90% {lo:.3f}..{hi:.3f}; predicted "
           f"{p3 / p1:.3f}, bound floor {floor:.3f})")
    SUMMARY.append(f"{name:<14} placements: 3 vs 1 predicted {p3 / p1:.3f}, confirmed "
                   f"{ratio:.3f}, floor {floor:.3f}")


def bench_cli(names: list[str], candidates: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t_base, base = run_optcal("simulate", robot_path("industrial6r"), PLATE, "--out",
                                  f"{tmp}/d.csv", "--truth", f"{tmp}/t.yaml")
        print(f"\n== optcal plan --placements 3, {candidates} candidates per hole; baseline "
              f"optcal simulate industrial6r {t_base:.2f} s (exit {base.returncode}); {load()}")
        plate = load_plate(PLATE)
        for name in names:
            robot_file = robot_path(name)
            spec = bench_region(load_robot(robot_file), plate)
            before = load()
            wall, proc = run_optcal("plan", robot_file, PLATE, "--out", f"{tmp}/plan.csv",
                                    f"--region={spec}", "--placements", "3", "--plate-out",
                                    f"{tmp}/plate.yaml", "--candidates", candidates)
            print(f"  optcal plan {name} --region={spec} --placements 3: exit "
                  f"{proc.returncode}, wall {wall:.2f} s, ratio to simulate "
                  f"{wall / t_base:.2f} ({before} before, {load()} after)")
            for line in proc.stdout.splitlines():
                if line.startswith("time (s)"):
                    print("    " + line)
            if proc.returncode:
                print(proc.stderr)
            target(f"optcal plan {name} --placements 3, {candidates} candidates <= 20 s",
                   proc.returncode == 0 and wall <= 20.0, f"{wall:.2f} s")
            SUMMARY.append(f"{name:<14} optcal plan --placements 3: {wall:.1f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="one robot, 60 candidates, 16 seeds (the CLI timing keeps 200)")
    parser.add_argument("--robots", default=None, help="comma-separated robot names")
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--skip-placements", action="store_true")
    parser.add_argument("--skip-cli", action="store_true")
    parser.add_argument("--skip-default", action="store_true")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for the simulated calibrations (default: every core)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    global ENGINE
    from optcal.study import make_engine

    ENGINE = make_engine(args.workers)
    robots = (args.robots.split(",") if args.robots else
              (["industrial6r"] if args.quick else ["industrial6r", "ur5", "paper-p5r"]))
    candidates = 60 if args.quick else 200
    seeds = args.seeds or (16 if args.quick else 128)
    t0 = time.perf_counter()
    print(f"bench_planning: robots {', '.join(robots)}, {seeds} seeds, {load()}, "
          f"{os.cpu_count()} CPUs, simulated calibrations on {ENGINE.description}")
    if not args.skip_cli:
        bench_cli(robots, 200)
    for name in robots:
        if not args.skip_default:
            bench_default(name, candidates, seeds)
        if not args.skip_placements:
            bench_placements(name, candidates, seeds)
    print(f"\nsummary ({time.perf_counter() - t0:.0f} s, {load()}):")
    for line in SUMMARY:
        print("  " + line)
    return TARGETS.finish(f"Planning for the workspace ({', '.join(robots)}; {seeds} "
                          f"simulated calibrations per comparison; {candidates} candidates per "
                          "hole): " + "; ".join(" ".join(line.split()) for line in SUMMARY)
                          + ".")

if __name__ == "__main__":
    raise SystemExit(main())
