"""``optcal study ROBOT.yaml PLATE.yaml PLAN.csv [--trials 200] ...``: Monte Carlo study."""

from __future__ import annotations

from optcal.commands.arguments import noise_options

HELP = ("simulated calibrations of a plan (true robot drawn, touches at the plan, identify "
        "with the plate pattern, error after alignment), on local cores or a Dask cluster")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("plate", metavar="PLATE.yaml", help="plate file")
    parser.add_argument("plan", metavar="PLAN.csv", help="plan file (optcal plan)")
    parser.add_argument("--trials", type=int, default=200,
                        help="simulated calibrations (default 200; as many again for "
                        "--against)")
    parser.add_argument("--seed", type=int, default=0,
                        help="random seed (default 0): trial k's numbers depend only on the "
                        "seed and k")
    parser.add_argument("--preset", choices=["industrial", "paper"], default="industrial",
                        help="size of the true robot's parameter errors (default industrial: "
                        "0.5 mm, 0.1 deg; paper: 3 mm, 1.5 deg)")
    parser.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                        help="multiply the preset's errors by F (default 1)")
    noise_options(parser)
    parser.add_argument("--joint-decimals", type=int, default=None, metavar="K",
                        help="round the recorded readings to K decimals in the robot file's "
                        "units (default: not rounded)")
    parser.add_argument("--region", metavar="X0:X1,Y0:Y1,Z0:Z1|TARGETS.csv",
                        help="also score every calibration where the robot must be accurate: "
                        "a box in the world frame, mm (write --region=... when X0 is "
                        "negative), or a file of the application's joint targets, as optcal "
                        "plan --region")
    parser.add_argument("--against", metavar="random|one-branch|PLAN2.csv",
                        help="also study an alternative with the same true robots: random "
                        "plans (random stylus orientations in the tilt cone on every arm "
                        "branch), random orientations all on one arm branch per placement, "
                        "or another plan file")
    parser.add_argument("--compare", nargs="+", metavar="[PLATE.yaml:]PLAN.csv",
                        help="also study these candidates (another plan on the plate, or "
                        "another plate with its plan) with the same true robots, and report "
                        "for every pair the difference in workspace and plate-region error "
                        "with its 95%% confidence interval from the paired trials")
    parser.add_argument("--until", type=float, default=None, metavar="MM",
                        help="run trials in rounds (50, 100, 200, ... per arm, at most "
                        "--trials) until every 95%% interval (of the pairs' differences, or "
                        "of the plan's mean errors) is narrower than MM")
    parser.add_argument("--random-candidates", type=int, default=200, metavar="N",
                        help="feasible candidates per hole the random plans are drawn from "
                        "(default 200, as optcal plan)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="local worker processes (default: every core; 1: serially in "
                        "this process)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run the trials on this Dask scheduler's workers (needs the "
                        "'distributed' extra)")
    parser.add_argument("--checkpoint", metavar="FILE",
                        help="append every trial's outcome to FILE as it comes; run again "
                        "with the same FILE, a stopped study resumes where it was and ends "
                        "with the same figures")
    parser.add_argument("--json", metavar="STUDY.json", help="write the figures as JSON")
    parser.add_argument("--report", metavar="STUDY.pdf", help="write the study report")


def run(args) -> int:
    from optcal.exceptions import DataError
    from optcal.simulate import ErrorPreset
    from optcal.study import StudySettings, check_seed, check_trials
    from optcal.study.engines import make_engine

    check_trials(args.trials)  # the study's own checks, before any work
    check_seed(args.seed)
    settings = StudySettings(preset=ErrorPreset(args.preset), error_scale=args.error_scale,
                             seat_noise_mm=args.seat_noise, joint_noise=args.joint_noise,
                             joint_decimals=args.joint_decimals)
    if args.until is not None and not args.until > 0:
        raise DataError(None, f"--until must be a width > 0 in mm, got {args.until:g}")
    if args.random_candidates < 1:
        raise DataError(None, f"--random-candidates must be at least 1, got "
                        f"{args.random_candidates}")
    engine = make_engine(args.workers, args.scheduler).start()  # they import meanwhile
    try:
        return _study(args, settings, engine)
    finally:
        engine.close()


def _study(args, settings, engine) -> int:
    """The study of ``args`` on the started ``engine``."""
    import json

    from optcal.exceptions import DataError
    from optcal.files.io_utils import atomic_write_text, to_plain
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot
    from optcal.progress import Progress
    from optcal.study import make_spec, run_study, run_until

    robot = load_robot(args.robot)
    plate = load_plate(args.plate)
    region = _region(args, robot)
    arms, pending = _arms(args, robot, plate, settings, None if region is None else region.q)
    spec = make_spec(robot, plate, arms, settings, seed=args.seed,
                     region_q=None if region is None else region.q,
                     region=None if region is None else region.to_dict())
    predicted = _predictions(spec, pending)
    with Progress(total=args.trials * len(arms), desc="study", unit="trial") as bar:
        if args.until is None:
            result = run_study(spec, args.trials, engine, progress=bar, predicted=predicted,
                               checkpoint=args.checkpoint)
        else:
            result = run_until(spec, args.until, args.trials, engine, progress=bar,
                               predicted=predicted, checkpoint=args.checkpoint)
    total = result.trials * len(arms)
    doc = to_plain(result.to_dict())
    if doc["plan"]["completed"] == 0:
        raise DataError(args.plan, "every trial of the plan failed, the first: "
                        + doc["plan"]["failed"][0]["reason"])
    print(f"{engine.description}: {total} trials")
    print(result.table())
    if args.report:
        from optcal.reports.study import write_study_report

        write_study_report(doc, args.report, engine=engine.description)
        print(f"wrote {args.report}")
    if args.json:
        atomic_write_text(args.json, json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


def _region(args, robot):
    """``planning.region``'s Region of --region (the same configurations as ``optcal plan
    --region`` draws with the same seed), or None."""
    if args.region is None:
        return None
    import numpy as np

    from planning.region import region_of

    return region_of(robot, args.region, np.random.default_rng(args.seed))


def _arms(args, robot, plate, settings, q_region=None):
    """The plan's arm, the alternative's (with --against) and the candidates' (with
    --compare), and per arm name how to predict it (given the plate region's
    configurations) or None."""
    from functools import partial
    from pathlib import Path

    from threadpoolctl import threadpool_limits

    from optcal.study import Arm, PlannedTouches, load_plan, one_branch
    from planning.study import predicted_for, random_plans

    with threadpool_limits(limits=1):  # the same bits whatever the machine's BLAS threads
        plan, rows = load_plan(args.plan, robot, plate)
        arms = [Arm("plan", Path(args.plan).name, PlannedTouches(plan), args.plan)]
        predicted = {"plan": partial(predicted_for, robot, plate, rows, settings, q_region)}
        match args.against:
            case None:
                pass
            case "random":
                arms.append(Arm("against", "random plans", random_plans(
                    robot, plate, plan, args.seed, candidates=args.random_candidates)))
                predicted["against"] = None
            case "one-branch":
                arms.append(Arm("against", "one branch (random orientations)",
                                one_branch(plan, plate)))
                predicted["against"] = None
            case other:
                plan2, rows2 = load_plan(other, robot, plate)
                arms.append(Arm("against", Path(other).name, PlannedTouches(plan2), other))
                predicted["against"] = partial(predicted_for, robot, plate, rows2, settings,
                                               q_region)
        for k, candidate in enumerate(args.compare or (), start=1):
            name = f"compare_{k}"
            cand_plate, plan_file = _candidate(candidate, plate)
            plan_c, rows_c = load_plan(plan_file, robot, cand_plate)
            label = Path(plan_file).name if cand_plate is plate else \
                f"{Path(candidate.split(':')[0]).name}:{Path(plan_file).name}"
            arms.append(Arm(name, label, PlannedTouches(plan_c), plan_file,
                            None if cand_plate is plate else cand_plate))
            predicted[name] = partial(predicted_for, robot, cand_plate, rows_c, settings,
                                      q_region)
    return arms, predicted


def _predictions(spec, pending: dict) -> dict:
    """The planner's prediction of every arm that has one, over the plate region the study
    scores it at (its configurations solved once, for both)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return {arm.name: None if pending.get(arm.name) is None else
                pending[arm.name](q_plate=spec.score[k]["plate"])
                for k, arm in enumerate(spec.arms)}


def _candidate(text: str, plate):
    """(plate, plan file) of a --compare candidate: ``PLAN.csv`` on the study's plate or
    ``PLATE.yaml:PLAN.csv``."""
    from optcal.files.plate import load_plate

    head, sep, tail = text.partition(":")
    if sep and head.lower().endswith((".yaml", ".yml")):
        return load_plate(head), tail
    return plate, text
