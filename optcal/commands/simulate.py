"""``optcal simulate ROBOT.yaml PLATE.yaml --out DATA.csv --truth TRUE.yaml ...``."""

from __future__ import annotations

HELP = ("draw a true robot (nominal + random errors) and write the joint readings it records "
        "touching every hole of every placement")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("plate", metavar="PLATE.yaml", help="plate file")
    parser.add_argument("--out", required=True, metavar="DATA.csv", help="measurement CSV")
    parser.add_argument("--truth", required=True, metavar="TRUE.yaml",
                        help="where to write the true robot")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--touches", type=int, default=5, help="touches per hole (default 5)")
    parser.add_argument("--preset", choices=["industrial", "paper"], default="industrial",
                        help="size of the parameter errors (default industrial: 0.5 mm, "
                        "0.1 deg; paper: 3 mm, 1.5 deg)")
    parser.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                        help="multiply the preset's errors by F (default 1)")
    parser.add_argument("--seat-noise", type=float, default=0.01, metavar="MM",
                        help="1-sigma seating noise, mm per axis (default 0.01)")
    parser.add_argument("--joint-noise", type=float, default=0.002, metavar="J",
                        help="1-sigma joint reading noise, deg (revolute) or mm (prismatic) "
                        "(default 0.002)")
    parser.add_argument("--plan", metavar="PLAN.csv",
                        help="touch at the plan's orientations instead of random ones")
    parser.add_argument("--placements", metavar="A,B",
                        help="comma-separated placements to simulate (default all)")


def run(args) -> int:
    from dataclasses import replace

    import numpy as np

    from optcal.exceptions import DataError
    from optcal.io_utils import atomic_write_texts, dump_yaml
    from optcal.measurements import load_measurements, measurements_frame
    from optcal.plate import load_plate
    from optcal.progress import Progress
    from optcal.robot import load_robot, robot_to_yaml
    from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches

    robot = load_robot(args.robot)
    plate = load_plate(args.plate)
    if args.touches < 1:
        raise DataError(None, f"--touches must be at least 1, got {args.touches}")
    for flag, value in (("--seat-noise", args.seat_noise), ("--joint-noise", args.joint_noise),
                        ("--error-scale", args.error_scale)):
        if not np.isfinite(value) or value < 0:
            raise DataError(None, f"{flag} must be a finite number >= 0, got {value}")
    placements = None
    if args.placements:
        placements = [p.strip() for p in args.placements.split(",") if p.strip()]
        unknown = [p for p in placements if p not in plate.placements]
        if unknown:
            raise DataError(args.plate, f"placement '{unknown[0]}' is not in the plate file "
                            f"(known: {', '.join(plate.placements)})", column="placements")
    plan = None
    if args.plan:
        planned = load_measurements(args.plan, robot, plate)
        plan = {(pl, h): planned.q[idx] for pl, h, idx in planned.groups()}
        unknown = sorted({pl for pl, _ in plan if pl not in plate.placements})
        if unknown:
            raise DataError(args.plan, f"placement '{unknown[0]}' is not in the plate file",
                            column="placement")
        if placements is None:
            placements = [p for p in plate.placements if any(k[0] == p for k in plan)]
    rng = np.random.default_rng(args.seed)
    truth = perturb_robot(robot, rng, ErrorPreset(args.preset), args.error_scale)
    truth = replace(truth, name=f"{robot.name}-true")
    with Progress(total=1, desc="simulate", unit="hole") as bar:
        exp = simulate_touches(truth, plate, rng, touches=args.touches, placements=placements,
                               seat_noise=args.seat_noise, joint_noise=args.joint_noise,
                               plan=plan, nominal=robot, progress=bar)
    frame = measurements_frame(robot, exp.placement, exp.hole, exp.touch, exp.q_recorded)
    info = {"simulation": {"nominal": str(args.robot), "plate": str(args.plate),
                           "seed": args.seed, "preset": args.preset,
                           "error_scale": args.error_scale, "seat_noise_mm": args.seat_noise,
                           "joint_noise": args.joint_noise, "plan": args.plan}}
    text = robot_to_yaml(truth).rstrip("\n") + "\n" + dump_yaml(info)
    # both files or neither
    atomic_write_texts({args.out: frame.to_csv(index=False, lineterminator="\n"),
                        args.truth: text})
    holes = len(set(zip(exp.placement, exp.hole, strict=True)))
    print(f"simulated {len(frame)} touches ({holes} holes) "
          f"with preset '{args.preset}' x {args.error_scale:g}, seed {args.seed}")
    print(f"wrote {args.out} and the true robot {args.truth}")
    return 0
