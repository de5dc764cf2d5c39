"""``optcal plan``: probe orientations per hole chosen for a well-conditioned calibration."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option, joint_noise_option, optional_positional
from optcal.defaults import POINT_NOISE_MM, SEAT_NOISE_MM

HELP = "choose the probe orientations (and joint values) that make the calibration best " \
       "conditioned"


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("plate", metavar="PLATE.yaml", nargs="?",
                        help="plate file (a plan of touches); not with --points")
    parser.add_argument("--out", required=True, metavar="PLAN.csv", help="plan CSV to write")
    parser.add_argument("--touches", type=int, default=5, help="touches per hole (default 5)")
    parser.add_argument("--criterion", choices=["D", "A", "E", "I"], default="I",
                        help="I (default: the smallest predicted position error over the "
                        "region for the calibration optcal identify runs), D (log det), A "
                        "(trace of the inverse), E (smallest eigenvalue)")
    parser.add_argument("--candidates", type=int, default=200,
                        help="feasible candidates per hole (default 200)")
    parser.add_argument("--rim-candidates", type=int, default=None, metavar="N",
                        help="extra candidates per hole near the rim of the tilt cap, for "
                        "the design only (random plans use the uniform ones; default: half "
                        "as many as --candidates; 0: none)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--noise", type=float, default=None, dest="noise_given", metavar="MM",
                        help="1-sigma sphere-centre noise per axis for the predicted "
                        "accuracy (default 0.01 mm; 0.02 mm with --points)")
    parser.add_argument("--min-angle", type=float, default=0.0, metavar="DEG",
                        help="minimum angle between the touches of one hole (default 0)")
    parser.add_argument("--random-plans", type=int, default=20, metavar="N",
                        help="random feasible plans to compare with (default 20)")
    parser.add_argument("--pattern", action="store_true",
                        help="design for the calibration with the plate pattern (optcal "
                        "identify --plate: one unknown plate pose per placement); the default")
    parser.add_argument("--hole-points", action="store_true",
                        help="design for the calibration without the plate pattern (optcal "
                        "identify without --plate: each hole's point unknown)")
    parser.add_argument("--region", metavar="X0:X1,Y0:Y1,Z0:Z1|TARGETS.csv",
                        help="where the robot must be accurate: a box in the world frame, "
                        "mm (write --region=... when X0 is negative), or a file of the "
                        "application's joint targets (measurement format); default: the "
                        "reachable workspace")
    parser.add_argument("--placements", type=int, metavar="N",
                        help="choose N plate placements in --region (plate flat, facing up, "
                        "yaw free) instead of the plate file's; needs --plate-out")
    parser.add_argument("--plate-out", metavar="PLATE.yaml",
                        help="with --placements: the plate file with the chosen placements "
                        "(P1, P2, ...: the plan's placement names)")
    parser.add_argument("--faces", metavar="ID,...|all|none", default=None,
                        help="plan touches that rest the probe on these faces of the plate "
                        "file's faces: too, at the same number of touches (default: every "
                        "declared face; none: holes only)")
    joint_noise_option(parser, "1-sigma joint reading noise in the predicted accuracy (as "
                       "optcal simulate)")
    parser.add_argument("--joint-decimals", type=int, default=None, metavar="K",
                        help="the readings are recorded with K decimals (a teach pendant's, "
                        "in the robot file's units): their rounding error is in the predicted "
                        "accuracy (default: full resolution)")
    parser.add_argument("--orientation-error", type=float, default=3.0, metavar="DEG",
                        help="the operator makes a touch up to this far off the planned "
                        "orientation: in the predicted accuracy, and the planned tilts keep "
                        "that far inside the plate's max_tilt (default 3)")
    parser.add_argument("--approach", type=float, default=20.0, metavar="MM",
                        help="every planned touch is reachable from this far back along the "
                        "stylus, as optcal program drives it (default 20; 0: not checked)")
    parser.add_argument("--points", type=int, metavar="N",
                        help="plan N configurations per instrument set-up (laser tracker) "
                        "instead of touches: chosen from --candidates configurations per "
                        "set-up uniform within the joint limits; --noise defaults to 0.02 mm")
    parser.add_argument("--orientation", action="store_true",
                        help="with --points: the instrument measures the target frame's "
                        "orientation too (a 6D probe); the plan says what it buys (on by "
                        "default when --cover's data carry orientations)")
    parser.add_argument("--orientation-noise", type=float, default=0.01, metavar="DEG",
                        help="with --orientation: 1-sigma per axis of a measured orientation "
                        "(default 0.01)")
    parser.add_argument("--setups", type=int, default=2, metavar="K",
                        help="instrument set-ups for --points (default 2), named T1, T2, ...")
    parser.add_argument("--cover", metavar="DATA.csv",
                        help="plan only configurations beyond where the joint readings of "
                        "DATA.csv (measurement format) reach (joint ranges, branches, "
                        "workspace box): with --points, of every set-up; with PLATE.yaml, of "
                        "every hole; every candidate (of a set-up or hole), with a warning, "
                        "when too few lie beyond")
    angle_unit_option(parser, "--cover's DATA.csv")
    parser.add_argument("--json", metavar="PLAN.json", help="also write the plan as JSON")
    parser.add_argument("--report", metavar="PLAN.pdf", help="also write the plan report")
    optional_positional(parser, "plate")


def _cover_has_orientations(args, robot) -> bool:
    """Whether ``--cover``'s rows carry orientations (a 6D instrument's)."""
    from optcal.files.measurements import load_measurements

    if args.cover is None:
        return False
    meas = load_measurements(args.cover, robot, None, hole_required=False,
                             angle_unit=args.angle_unit)
    return bool(meas.has_orientation.any())


def _coverage_of(args, robot) -> dict | None:
    """The coverage of ``--cover``'s joint readings (None without it)."""
    from optcal.exceptions import DataError
    from optcal.files.measurements import load_measurements
    from optcal.identify.crossval import coverage

    if args.cover is None:
        return None
    meas = load_measurements(args.cover, robot, None, hole_required=False,
                             angle_unit=args.angle_unit)
    if not len(meas):
        raise DataError(str(args.cover), "--cover's file has no rows of joint readings")
    return coverage(robot, meas.q)


def _print_cover(note: dict) -> None:
    """Where ``--cover``'s data do not reach and how many candidates lie there."""
    print(f"{note['outside']} of {note['candidates']} candidates lie outside the coverage of "
          f"--cover's {note['data_rows']} rows"
          + ("" if note["restricted"] else " (too few: planned from every candidate)"))
    if note["not_reached"]:
        print("the data do not reach: " + "; ".join(note["not_reached"]))


def _run_points(args, robot) -> int:
    """``--points``: a plan of instrument configurations."""
    import json
    import math
    import sys
    import warnings

    from optcal.exceptions import DataError
    from optcal.files.io_utils import atomic_write_texts, to_plain
    from optcal.progress import Progress
    from planning.points import plan_points

    if args.report:
        raise DataError(None, "--report is for plans of touches (the plate report); a point "
                        "plan's figures are printed and in --json")
    if args.setups < 1 or args.points < 3:
        raise DataError(None, "--points needs at least 3 poses and --setups at least 1")
    noise = POINT_NOISE_MM if args.noise_given is None else args.noise_given
    if not (math.isfinite(noise) and noise > 0):
        raise DataError(None, f"--noise must be a positive number, got {noise}")
    cover = _coverage_of(args, robot)
    orientation = args.orientation or _cover_has_orientations(args, robot)
    if orientation and not (math.isfinite(args.orientation_noise)
                            and args.orientation_noise > 0):
        raise DataError(None, "--orientation-noise must be a positive number, got "
                        f"{args.orientation_noise}")
    with Progress(total=1, desc="plan", unit="design") as bar, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        result = plan_points(robot, args.setups, args.points, criterion=args.criterion,
                             candidates=args.candidates, seed=args.seed, noise_mm=noise,
                             random_plans=args.random_plans, robot_file=str(args.robot),
                             cover=cover, orientation=orientation,
                             orientation_noise_deg=args.orientation_noise)
        bar(1)
    files = {args.out: result.csv_text()}  # both files or neither
    if args.json:
        files[args.json] = json.dumps(to_plain(result.to_dict()), indent=1) + "\n"
    atomic_write_texts(files)
    print(f"planned {len(result.q)} configurations ({args.setups} set-ups x {args.points}) for "
          f"{robot.name}, criterion {args.criterion}, from {args.candidates} candidates per "
          f"set-up; {len(result.free_names)} identified parameters")
    if result.cover is not None:
        _print_cover(result.cover)
    print(result.table())
    for note in _warned(caught):
        sys.stderr.write(f"optcal plan: warning: {note}\n")
    print(f"wrote {args.out}" + (f", {args.json}" if args.json else ""))
    return 0


def _check_touch_options(args) -> None:
    """DataError naming the first bad option of a plan of touches."""
    import math

    from optcal.exceptions import DataError

    if args.touches < 1:
        raise DataError(None, f"--touches must be at least 1, got {args.touches}")
    if args.candidates < args.touches:
        raise DataError(None, f"--candidates ({args.candidates}) must be at least --touches "
                        f"({args.touches})")
    args.noise = SEAT_NOISE_MM if args.noise_given is None else args.noise_given
    if not (math.isfinite(args.noise) and args.noise > 0):
        raise DataError(None, f"--noise must be a positive number, got {args.noise}")
    for flag, value in (("--joint-noise", args.joint_noise),
                        ("--orientation-error", args.orientation_error),
                        ("--approach", args.approach)):
        if not (math.isfinite(value) and value >= 0):
            raise DataError(None, f"{flag} must be a number >= 0, got {value}")
    if args.joint_decimals is not None and args.joint_decimals < 0:
        raise DataError(None, f"--joint-decimals must be at least 0, got {args.joint_decimals}")
    if args.rim_candidates is not None and args.rim_candidates < 0:
        raise DataError(None, f"--rim-candidates must be at least 0, got {args.rim_candidates}")
    if args.random_plans < 1:
        raise DataError(None, f"--random-plans must be at least 1, got {args.random_plans}")
    if args.pattern and args.hole_points:
        raise DataError(None, "--pattern and --hole-points design for different calibrations: "
                        "give one")
    if args.placements is not None:
        if args.placements < 1:
            raise DataError(None, f"--placements must be at least 1, got {args.placements}")
        if args.region is None:
            raise DataError(None, "--placements N needs --region (the plates go inside it)")
        if args.plate_out is None:
            raise DataError(None, "--placements N needs --plate-out PLATE.yaml (the plan's "
                            "placements are the ones written there)")
    elif args.plate_out is not None:
        raise DataError(None, "--plate-out is for --placements N")


def _print_summary(args, robot, result, plan: dict) -> None:
    """The plan's headline figures on standard output."""
    from optcal.reports.plan import predicted_error_sentence

    n = len(result.selection) + len(result.face_selection)
    faces = f", {len(result.face_selection)} of them on faces" if result.faces else ""
    print(f"planned {n} touches ({len(result.candidates.groups)} holes x "
          f"{args.touches}{faces}) for {robot.name}, criterion {args.criterion} for the "
          "calibration "
          f"with {result.calibration.value}, from {len(result.candidates)} feasible candidates "
          f"({int(result.candidates.is_uniform.sum())} uniform on the tilt cap, the rest near "
          f"its rim), each drivable from {args.approach:g} mm back; "
          f"{len(result.free_names)} identified parameters")
    print(result.table())
    print(predicted_error_sentence(plan))
    if result.cover is not None:
        note = result.cover
        print(f"{note['outside']} of {note['candidates']} candidates lie outside the coverage "
              f"of --cover's {note['data_rows']} rows; {note['holes_beyond']} of "
              f"{note['holes']} holes touched there (the others have too few: planned from "
              "every candidate)")
        if note["not_reached"]:
            print("the data do not reach: " + "; ".join(note["not_reached"]))
    if result.placement_design:
        names = ", ".join(f"{k} ({v})" for k, v in result.placement_design["chosen"].items())
        print(f"placements chosen: {names}")


def _warned(caught) -> tuple[str, ...]:
    """The distinct messages of caught warnings, each on one line."""
    return tuple(dict.fromkeys(" ".join(str(w.message).split()) for w in caught))


def run(args) -> int:
    import json
    import sys
    import time
    import warnings
    from dataclasses import replace

    import numpy as np

    from optcal.exceptions import DataError, OptcalError
    from optcal.files.io_utils import atomic_write_texts, to_plain
    from optcal.files.plate import load_plate, plate_to_yaml
    from optcal.model.robot import load_robot
    from optcal.progress import Progress

    t0 = time.perf_counter()
    cpu0 = time.process_time()
    robot = load_robot(args.robot)
    if args.points is not None:
        if args.plate is not None:
            raise DataError(None, "give PLATE.yaml (a plan of touches) or --points N (a plan "
                            "of instrument configurations), not both")
        if args.faces is not None:
            raise DataError(None, "--faces is for a plan of touches, not --points N")
        return _run_points(args, robot)
    if args.plate is None:
        raise DataError(None, "give PLATE.yaml (a plan of touches) or --points N")
    plate = load_plate(args.plate)
    _check_touch_options(args)
    plan_report_pdf = None
    if args.report:
        try:
            from optcal.reports.plan import plan_report_pdf
        except ImportError as exc:
            raise OptcalError("--report needs optcal.reports.plan (the plan report), which "
                              f"this installation lacks ({exc})") from None
    from planning.plan import make_plan
    from planning.region import region_of

    region = None if args.region is None else region_of(
        robot, args.region, np.random.default_rng(args.seed))
    t_load = time.perf_counter() - t0
    stages, report_parts = 5, (5 if args.report else 0)  # one bar until the report is made
    with Progress(total=stages + report_parts, desc="plan", unit="stage") as bar, \
            warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        result = make_plan(robot, plate, touches=args.touches, criterion=args.criterion,
                           candidates=args.candidates, seed=args.seed, noise_mm=args.noise,
                           random_plans=args.random_plans, min_angle_deg=args.min_angle,
                           robot_file=str(args.robot),
                           plate_file=str(args.plate_out or args.plate),
                           progress=lambda done, total: bar(done, total + report_parts),
                           joint_noise_deg=args.joint_noise,
                           rim_candidates=args.rim_candidates,
                           calibration="hole points" if args.hole_points else "plate pattern",
                           region=region, joint_decimals=args.joint_decimals,
                           orientation_error_deg=args.orientation_error,
                           approach_mm=args.approach or None, placements=args.placements,
                           faces=args.faces, cover=_coverage_of(args, robot))
        result = replace(result, warnings=_warned(caught))
        t1, cpu1 = time.perf_counter(), time.process_time()
        plan = result.to_dict()
        files: dict = {args.out: result.csv_text()}  # every file made before any is written
        if args.plate_out:
            files[args.plate_out] = plate_to_yaml(result.plate)
        if plan_report_pdf is not None:
            files[args.report] = plan_report_pdf(
                plan, result.plate, lambda done, total: bar(stages + done, stages + total))
        t2, cpu2 = time.perf_counter(), time.process_time()
        report_s = {"report": t2 - t1, "report_cpu": cpu2 - cpu1}  # CPU: load aside
        if args.json:
            plan["timing_s"] = dict(plan["timing_s"], **report_s)
            files[args.json] = json.dumps(to_plain(plan), indent=1) + "\n"
    atomic_write_texts(files)
    t3 = time.perf_counter()
    _print_summary(args, robot, result, plan)
    for note in _warned(caught):
        sys.stderr.write(f"optcal plan: warning: {note}\n")
    timing = dict(result.timing_s)
    timing["load_and_region"] = t_load
    timing.update(report_s)
    timing["write"] = t3 - t2
    timing["total"] = t3 - t0
    print("time (s): " + ", ".join(f"{k} {v:.2f}" for k, v in timing.items())
          + f" (CPU time of this process {time.process_time() - cpu0:.2f} s)")
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
