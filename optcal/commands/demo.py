"""``optcal demo [--out DIR] [--robot NAME|FILE] [--seed S]``: the whole workflow on bundled
data.

1. plan the probe orientations (``planning.make_plan``) and write the plan and its report;
2. draw a "true" robot (nominal + errors of the preset) and simulate its touches at the
   planned orientations (``optcal.simulate``);
3. identify with the plate pattern, read back from the written data file, with the truth's
   figures (``optcal.identify``), and write the calibrated robot, the result and the report;
4. compensate a few joint targets (the nominal's first planned touch of every hole) and check,
   on the true robot, where the commands put the sphere centre.

Every step prints its headline; ``demo.json`` holds the same numbers.
"""

from __future__ import annotations

from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM

HELP = "the whole workflow on bundled data: plan, simulate, identify, compensate, both reports"

BUNDLED_ROBOTS = ("industrial6r", "ur5", "paper-p5r")
FILES = ("plan.csv", "plan_report.pdf", "data.csv", "true.yaml", "calibrated.yaml",
         "result.json", "identify_report.pdf", "targets.csv", "commands.csv", "demo.json")


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="reports", metavar="DIR",
                        help="folder for every file (default: reports/ in the current folder)")
    parser.add_argument("--robot", default="industrial6r", metavar="NAME|FILE",
                        help=f"a bundled robot ({', '.join(BUNDLED_ROBOTS)}; default "
                        "industrial6r) or a robot file")
    parser.add_argument("--plate", metavar="PLATE.yaml",
                        help="plate file (default: the bundled six-hole plate)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the plan, the true robot and the noise (default 0)")
    parser.add_argument("--preset", choices=("industrial", "paper"), default="industrial",
                        help="size of the true robot's errors (default industrial)")
    parser.add_argument("--candidates", type=int, default=80, metavar="N",
                        help="feasible candidate orientations per hole for the plan (default "
                        "80; optcal plan uses 200)")


def _bundled(kind: str, name: str):
    from importlib import resources
    from pathlib import Path

    return Path(str(resources.files("optcal") / "data" / kind / name))


def _robot_path(text: str):
    from pathlib import Path

    from optcal.exceptions import DataError

    path = Path(text)
    if path.is_file():
        return path
    if text in BUNDLED_ROBOTS:
        return _bundled("robots", f"{text}.yaml")
    raise DataError(text, f"neither a robot file nor a bundled robot (bundled: "
                    f"{', '.join(BUNDLED_ROBOTS)})", column="--robot")


def _stat(values) -> dict:
    import numpy as np

    values = np.asarray(values, dtype=float)
    return {"mean": float(values.mean()), "max": float(values.max())}


class _Demo:
    """The demo's shared state: its arguments, robot, plate, files and printed figures."""

    def __init__(self, args, robot_file, plate_file, out):
        from optcal.files.plate import load_plate
        from optcal.model.robot import load_robot

        self.args, self.robot_file, self.plate_file = args, robot_file, plate_file
        self.robot = load_robot(robot_file)
        self.plate = load_plate(plate_file)
        out.mkdir(parents=True, exist_ok=True)
        self.paths = {name: out / name for name in FILES}
        self.summary: dict = {"robot": {"name": self.robot.name, "file": str(robot_file)},
                              "plate": {"name": self.plate.name, "file": str(plate_file)},
                              "seed": args.seed, "preset": args.preset}


def run(args) -> int:
    import json
    import time
    from pathlib import Path

    from optcal.exceptions import DataError
    from optcal.files.io_utils import atomic_write_text, to_plain

    t_start = time.perf_counter()
    if args.candidates < 5:
        raise DataError(None, f"--candidates must be at least 5, got {args.candidates}")
    robot_file = _robot_path(args.robot)
    plate_file = Path(args.plate) if args.plate else _bundled("plates", "six_hole.yaml")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise DataError(str(out), "--out must be a folder, this is a file")
    demo = _Demo(args, robot_file, plate_file, out)
    robot, plate = demo.robot, demo.plate
    print(f"optcal demo: robot {robot.name} ({robot_file}), plate {plate.name} "
          f"({len(plate.holes)} holes x {len(plate.placements)} placements), seed {args.seed}")
    plan = _plan(demo)
    truth = _simulate(demo, plan)
    meas = _identify(demo, truth)
    _compensate(demo, plan, truth, meas)
    summary, paths = demo.summary, demo.paths
    summary["time_s"] = time.perf_counter() - t_start
    summary["files"] = {name: str(path) for name, path in paths.items()}
    atomic_write_text(paths["demo.json"], json.dumps(to_plain(summary), indent=1) + "\n")
    print(f"done in {summary['time_s']:.0f} s; files in {out.resolve()}:")
    for name in FILES:
        print(f"  {paths[name]}")
    print(f"open {paths['identify_report.pdf']} and {paths['plan_report.pdf']}")
    return 0


def _plan(demo: _Demo):
    """1. the plan, its file and its report."""
    import time
    import warnings

    from optcal.files.io_utils import atomic_write_texts
    from optcal.progress import Progress
    from optcal.reports.plan import plan_report_pdf, predicted_error_sentence
    from planning.plan import make_plan

    args, robot, plate, paths = demo.args, demo.robot, demo.plate, demo.paths
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with Progress(total=10, desc="1/4 plan", unit="stage") as bar:
            plan = make_plan(robot, plate, touches=5, candidates=args.candidates,
                             seed=args.seed, random_plans=10, robot_file=str(demo.robot_file),
                             plate_file=str(demo.plate_file),
                             progress=lambda done, total: bar(done, total + 5))
            doc = plan.to_dict()
            pdf = plan_report_pdf(doc, plate, lambda done, total: bar(5 + done, 5 + total))
    atomic_write_texts({paths["plan.csv"]: plan.csv_text(), paths["plan_report.pdf"]: pdf})
    pred, rand = plan.indices, plan.random_indices["median"]
    demo.summary["plan"] = {
        "touches": len(plan.selection), "pred_std_mm": pred["pred_std_mm"],
        "random_median_pred_std_mm": rand["pred_std_mm"],
        "operator_median_pred_std_mm": plan.operator_indices["median"]["pred_std_mm"],
        "time_s": time.perf_counter() - t0}
    print(f"[1/4] plan: {len(plan.selection)} touches ({len(plan.candidates.groups)} holes "
          f"x 5) chosen from {len(plan.candidates)} feasible candidates. "
          f"{predicted_error_sentence(doc)}")
    return plan


def _simulate(demo: _Demo, plan):
    """2. a true robot touching at the planned orientations; the data and the truth."""
    import time
    from dataclasses import replace

    import numpy as np

    from optcal.files.io_utils import atomic_write_text, dump_yaml
    from optcal.files.measurements import measurements_frame, write_table
    from optcal.model.robot import robot_to_yaml
    from optcal.progress import Progress
    from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches

    args, robot, paths = demo.args, demo.robot, demo.paths
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    truth = replace(perturb_robot(robot, rng, ErrorPreset(args.preset)),
                    name=f"{robot.name}-true")
    seat_noise, joint_noise = SEAT_NOISE_MM, JOINT_NOISE
    with Progress(total=1, desc="2/4 simulate", unit="hole") as bar:
        exp = simulate_touches(truth, demo.plate, rng, seat_noise=seat_noise,
                               joint_noise=joint_noise, plan=plan.plan_dict(), nominal=robot,
                               progress=bar)
    write_table(measurements_frame(robot, exp.placement, exp.hole, exp.touch, exp.q_recorded),
                paths["data.csv"])
    info = {"simulation": {"nominal": str(demo.robot_file), "plate": str(demo.plate_file),
                           "seed": args.seed, "preset": args.preset, "error_scale": 1.0,
                           "seat_noise_mm": seat_noise, "joint_noise": joint_noise,
                           "plan": str(paths["plan.csv"])}}
    atomic_write_text(paths["true.yaml"],
                      robot_to_yaml(truth).rstrip("\n") + "\n" + dump_yaml(info))
    demo.summary["simulate"] = {"touches": len(exp.q_recorded), "seat_noise_mm": seat_noise,
                                "joint_noise": joint_noise, "time_s": time.perf_counter() - t0}
    print(f"[2/4] simulate: {len(exp.q_recorded)} touches of a true robot (preset "
          f"'{args.preset}', seat noise {seat_noise} mm, joint noise {joint_noise} deg) at "
          "the planned orientations")
    return truth


def _identify(demo: _Demo, truth):
    """3. identify from the file just written, as a user would (``optcal identify``'s own
    path); the calibrated robot, the result and its report."""
    import time

    from optcal.commands.identify import identify_with_files, output_files, warning_lines
    from optcal.files.io_utils import atomic_write_texts, to_plain
    from optcal.files.measurements import load_measurements

    args, robot, plate, paths, summary = demo.args, demo.robot, demo.plate, demo.paths, \
        demo.summary
    t0 = time.perf_counter()
    meas = load_measurements(paths["data.csv"], robot, plate)
    result = identify_with_files(robot, meas, plate, robot_file=demo.robot_file,
                                 data_file=paths["data.csv"], plate_file=demo.plate_file,
                                 truth=truth, truth_file=paths["true.yaml"],
                                 desc="3/4 identify", leave_one_out=True, seed=args.seed)
    atomic_write_texts(output_files(result, paths["calibrated.yaml"], paths["result.json"],
                                    paths["identify_report.pdf"], desc="3/4 report"))
    doc = to_plain(result.to_dict())
    spacing = doc["validation"]["summary"]
    before, after = spacing["before_third"], spacing["after_third"]
    t_nom, t_cal = doc["truth"]["nominal"], doc["truth"]["model"]
    verdict = doc["assessment"] or {}
    summary["identify"] = {"status": doc["solver"]["status"], "converged": doc["converged"],
                           "shown_better": verdict.get("shown_better"),
                           "predicted_better": verdict.get("predicted_better"),
                           "spacing_before_mm": before, "spacing_after_mm": after,
                           "truth_region": doc["truth"]["region"],
                           "truth_nominal_rms_mm": t_nom["rms_mm"],
                           "truth_model_rms_mm": t_cal["rms_mm"],
                           "truth_model_max_mm": t_cal["max_mm"],
                           "time_s": time.perf_counter() - t0}
    free = sum(1 for p in doc["parameters"] if p["status"] == "identified")
    print(f"[3/4] identify: {free} of {len(doc['parameters'])} parameters identified from "
          f"{describe(doc['data'])} with the plate pattern (solver {doc['solver']['name']}: "
          f"{doc['solver']['status']})")
    for line in warning_lines(result):
        print(f"      warning: {line}")
    lopo = (doc["validation"] or {}).get("leave_one_placement_out")
    if lopo:
        print(f"      leave one placement out: RMS {lopo['held_out_rms_mm']:.4f} mm (nominal "
              f"{lopo['nominal_rms_mm']:.4f} mm)")
    print(f"      hole-spacing error (3rd touch, as the seed paper): mean "
          f"{before['mean']:.4f} -> {after['mean']:.4f} mm, max {before['max']:.4f} -> "
          f"{after['max']:.4f} mm")
    print(f"      error vs the true robot after rigid alignment ({doc['truth']['region']} "
          f"region): RMS {t_nom['rms_mm']:.4f} -> {t_cal['rms_mm']:.4f} mm (max "
          f"{t_cal['max_mm']:.4f} mm)")

    return meas


def describe(data: dict) -> str:
    from optcal.identify.result import describe_data

    return describe_data(data)


def _compensate(demo: _Demo, plan, truth, meas) -> None:
    """4. compensate the nominal's first planned touch of every hole; where the commands put
    the true robot's sphere."""
    import time

    import numpy as np

    from optcal.alignment import best_rigid_transform
    from optcal.compensate import base_frame_parameters, compensate, load_targets
    from optcal.files.measurements import write_table
    from optcal.model.kinematics import model_for, sphere_positions
    from optcal.model.robot import load_robot
    from optcal.progress import Progress

    robot, paths, summary = demo.robot, demo.paths, demo.summary
    t0 = time.perf_counter()
    frame = plan.frame()
    first = frame[frame["touch"] == 1]
    write_table(first[["placement", "hole", "touch", *robot.joint_names]],
                paths["targets.csv"])
    targets = load_targets(paths["targets.csv"], robot)
    calibrated = load_robot(paths["calibrated.yaml"])
    with Progress(total=1, desc="4/4 compensate", unit="step") as bar:
        comp = compensate(calibrated, robot, targets.q, progress=bar)
    table = targets.table.copy()
    q_file = robot.to_file_units(comp.q)
    for j, col in enumerate(targets.joint_columns):
        table[col] = q_file[:, j]
    write_table(table, paths["commands.csv"])
    # where do the commands put the TRUE robot's sphere? In the calibrated model's base
    # frame, after the rigid alignment of the truth onto the model over the touches.
    p_model = model_for(calibrated).position(meas.q, base_frame_parameters(calibrated))
    align = best_rigid_transform(sphere_positions(truth, meas.q), p_model)
    intended = model_for(robot).position(targets.q, base_frame_parameters(robot))
    miss_before = np.linalg.norm(align.apply(sphere_positions(truth, targets.q)) - intended,
                                 axis=1)
    miss_after = np.linalg.norm(align.apply(sphere_positions(truth, comp.q)) - intended,
                                axis=1)
    summary["compensate"] = {"targets": len(targets.q), "ok": int(comp.ok.sum()),
                             "model_position_error_max_mm": float(comp.position_error_mm.max()),
                             "true_before_mm": _stat(miss_before),
                             "true_after_mm": _stat(miss_after),
                             "time_s": time.perf_counter() - t0}
    print(f"[4/4] compensate: {int(comp.ok.sum())} of {len(targets.q)} targets (the nominal's "
          f"first planned touch of each hole); true robot off the intended point: mean "
          f"{miss_before.mean():.4f} -> {miss_after.mean():.4f} mm, max "
          f"{miss_before.max():.4f} -> {miss_after.max():.4f} mm")
