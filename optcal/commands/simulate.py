"""``optcal simulate ROBOT.yaml [PLATE.yaml] --out DATA.csv --truth TRUE.yaml ...``."""

from __future__ import annotations

from optcal.commands.arguments import noise_options, optional_positional
from optcal.defaults import POINT_NOISE_MM, SEAT_NOISE_MM

HELP = ("draw a true robot (nominal + random errors) and write the joint readings it records "
        "touching every hole of every placement, and/or the probe points an instrument "
        "(laser tracker) measures (--points)")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("plate", metavar="PLATE.yaml", nargs="?",
                        help="plate file (touches); optional with --points")
    parser.add_argument("--out", required=True, metavar="DATA.csv", help="measurement CSV")
    parser.add_argument("--truth", required=True, metavar="TRUE.yaml",
                        help="where to write the true robot")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--touches", type=int, default=5, help="touches per hole (default 5)")
    parser.add_argument("--preset", choices=["industrial", "paper", "real"],
                        default="industrial",
                        help="size of the parameter errors (default industrial: 0.5 mm, "
                        "0.1 deg; paper: 3 mm, 1.5 deg; real: the sizes the shared real data "
                        "show, 0.42 mm, 0.11 deg, tool 6.4 mm, with joint compliance under "
                        "gravity 0.8 deg/kNm where the file has link masses, harmonic joint "
                        "errors 0.021 deg, Student-t seating noise 0.09 mm (11.5 degrees of "
                        "freedom) and a tilt-dependent seating bias)")
    parser.add_argument("--error-scale", type=float, default=1.0, metavar="F",
                        help="multiply the preset's errors by F (default 1)")
    noise_options(parser, seat_default=None, seat_note="; the real preset's: 0.09")
    parser.add_argument("--joint-decimals", type=int, default=None, metavar="K",
                        help="round the recorded readings to K decimals in the robot file's "
                        "units, as a teach pendant shows them (default: not rounded)")
    parser.add_argument("--plan", metavar="PLAN.csv",
                        help="touch at the plan's orientations instead of random ones")
    parser.add_argument("--placements", metavar="A,B",
                        help="comma-separated placements to simulate (default all)")
    parser.add_argument("--points", type=int, metavar="N",
                        help="also (or, without PLATE, only) N probe points per instrument "
                        "set-up, at configurations uniform within the joint limits, measured "
                        "in the instrument's frame (x,y,z columns; set-ups named T1, T2, ...; "
                        "their poses go to the truth file)")
    parser.add_argument("--instruments", type=int, metavar="K",
                        help="instrument set-ups for --points (default 1), each 2-4 m from "
                        "the base, random yaw, tilted up to 5 deg")
    parser.add_argument("--point-noise", type=float, metavar="MM",
                        help="1-sigma instrument noise for --points, mm per axis "
                        "(default 0.02)")
    parser.add_argument("--compliance", type=float, default=0.0, metavar="DEG_PER_KNM",
                        help="give the true robot joint compliance under gravity: 1-sigma "
                        "deflection per joint, deg per kN m of gravity torque (needs link "
                        "masses in the robot file; default 0, off)")
    parser.add_argument("--harmonic", type=float, default=0.0, metavar="DEG",
                        help="give the true robot first-harmonic joint errors (sin q and cos "
                        "q parts): 1-sigma, deg (default 0, off)")
    parser.add_argument("--face-touches", type=int, default=None, metavar="N",
                        help="where the plate file declares faces: rest the probe N times on "
                        "every face at every placement (plane rows), at points spread over "
                        "the face, with the seating noise along the face's normal (default "
                        "12, or 0 when the --plan holds face touches: those are touched at "
                        "their planned joints; 0: no random face touches)")
    parser.add_argument("--face-bowl", type=float, default=0.0, metavar="MM",
                        help="make every face a shallow bowl (a paraboloid, lowest at its "
                        "centre) of MM RMS about its best plane, as real tables are (default "
                        "0: flat)")
    optional_positional(parser, "plate")


def _check_options(args):
    """The options that do not need a file: DataError naming the first bad one."""
    import math

    from optcal.exceptions import DataError

    if args.touches < 1:
        raise DataError(None, f"--touches must be at least 1, got {args.touches}")
    if args.face_touches is not None and args.face_touches < 0:
        raise DataError(None, f"--face-touches must be at least 0, got {args.face_touches}")
    if args.joint_decimals is not None and args.joint_decimals < 0:
        raise DataError(None, f"--joint-decimals must be at least 0, got {args.joint_decimals}")
    for flag, value in (("--seat-noise", args.seat_noise), ("--joint-noise", args.joint_noise),
                        ("--error-scale", args.error_scale),
                        ("--point-noise", args.point_noise),
                        ("--compliance", args.compliance), ("--harmonic", args.harmonic),
                        ("--face-bowl", args.face_bowl)):
        if value is not None and (not math.isfinite(value) or value < 0):
            raise DataError(None, f"{flag} must be a finite number >= 0, got {value}")
    point_plan = bool(args.plan) and args.plate is None
    if args.points is None and not point_plan:
        for flag, value in (("--instruments", args.instruments),
                            ("--point-noise", args.point_noise)):
            if value is not None:
                raise DataError(None, f"{flag} needs --points N")
        if args.plate is None:
            raise DataError(None, "give PLATE.yaml (touches), --points N (instrument points) "
                            "or both, or --plan with a point plan")
    elif args.points is not None:
        if args.points < 1:
            raise DataError(None, f"--points must be at least 1, got {args.points}")
        if args.instruments is not None and args.instruments < 1:
            raise DataError(None, f"--instruments must be at least 1, got {args.instruments}")
    if args.plate is None and args.placements is not None:
        raise DataError(None, "--placements needs PLATE.yaml")


def _touch_plan(args, robot, plate):
    """(placements to touch, plan dict or None, the plan's face touches (placement, plane,
    q) or None) from --placements and --plan."""
    import numpy as np

    from optcal.exceptions import DataError
    from optcal.files.measurements import load_measurements

    placements = None
    if args.placements:
        placements = [p.strip() for p in args.placements.split(",") if p.strip()]
        unknown = [p for p in placements if p not in plate.placements]
        if unknown:
            raise DataError(args.plate, f"placement '{unknown[0]}' is not in the plate file "
                            f"(known: {', '.join(plate.placements)})", column="placements")
    plan = face_plan = None
    if args.plan:
        planned = load_measurements(args.plan, robot, plate)
        for k in np.flatnonzero(planned.is_plane):
            if planned.plane[k] not in plate.faces:
                raise DataError(args.plan, f"face '{planned.plane[k]}' is not declared in the "
                                "plate file's faces:", line=int(planned.lines[k]),
                                column="plane")
        rows = np.flatnonzero(planned.is_plane)
        if rows.size:
            face_plan = (planned.placement[rows], planned.plane[rows], planned.q[rows])
        if planned.is_point.any():
            k = int(planned.lines[planned.is_point][0])
            raise DataError(args.plan, "a plan for --plan holds touches only (this row has "
                            "x, y, z); instrument points are drawn with --points", line=k,
                            column="x")
        plan = {(pl, h): planned.q[idx] for pl, h, idx in planned.groups()}
        unknown = sorted({pl for pl, _ in plan if pl not in plate.placements})
        if unknown:
            raise DataError(args.plan, f"placement '{unknown[0]}' is not in the plate file",
                            column="placement")
        if placements is None:
            placements = [p for p in plate.placements if any(k[0] == p for k in plan)]
        if face_plan is not None:
            keep = np.isin(face_plan[0], placements)
            face_plan = tuple(v[keep] for v in face_plan) if keep.any() else None
    return placements, plan, face_plan


def _point_plan(args, robot) -> dict:
    """{set-up: configurations (k, n)} of a point plan (``optcal plan --points``: rows with
    a placement and the joints, no hole)."""
    from optcal.exceptions import DataError
    from optcal.files.measurements import load_measurements

    planned = load_measurements(args.plan, robot, hole_required=False)
    if "hole" in planned.table.columns:
        raise DataError(args.plan, "a plan with holes needs PLATE.yaml (or give a point plan "
                        "made by 'optcal plan --points')", column="hole")
    return {name: planned.q[planned.placement == name] for name in planned.placements()}


def _instruments_doc(exp) -> dict:
    """The instrument set-ups for the truth file: xyz (mm), rpy (deg, Rz Ry Rx) and the
    exact T_world_instrument."""
    import math

    from optcal.model.transforms import rotation_to_rpy

    return {name: {"xyz": [float(v) for v in T[:3, 3]],
                   "rpy": [math.degrees(a) for a in rotation_to_rpy(T[:3, :3])],
                   "T_world_instrument": T.tolist()} for name, T in exp.instruments.items()}


def run(args) -> int:
    import math
    from dataclasses import replace

    import numpy as np
    import pandas as pd

    from optcal.exceptions import DataError, ModelError
    from optcal.files.io_utils import atomic_write_texts, dump_yaml
    from optcal.files.measurements import measurements_frame
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot, robot_to_yaml
    from optcal.progress import Progress
    from optcal.simulate import (
        FACE_TOUCHES,
        REAL,
        ErrorPreset,
        perturb_robot,
        perturb_terms,
        simulate_face_touches,
        simulate_planned_face_touches,
        simulate_points,
        simulate_touches,
    )

    _check_options(args)
    robot = load_robot(args.robot)
    plate = load_plate(args.plate) if args.plate else None
    placements, plan, face_plan = _touch_plan(args, robot, plate) if plate \
        else (None, None, None)
    instruments = 1 if args.instruments is None else args.instruments
    if plate is not None and args.points is not None:
        clash = [f"T{k}" for k in range(1, instruments + 1) if f"T{k}" in plate.placements]
        if clash:
            raise DataError(args.plate, f"placement '{clash[0]}' has the name of an "
                            "instrument set-up (T1, T2, ...): rename it", column="placements")
    rng = np.random.default_rng(args.seed)
    seating = SEAT_NOISE_MM if args.seat_noise is None else args.seat_noise
    if args.preset == REAL.value:
        truth = REAL.true_robot(robot, rng, args.error_scale)
        seating = REAL.seating(rng, args.seat_noise)
    else:
        truth = perturb_robot(robot, rng, ErrorPreset(args.preset), args.error_scale)
    if args.compliance or args.harmonic:
        try:
            truth = perturb_terms(truth, rng, math.radians(args.compliance) / 1e3,
                                  math.radians(args.harmonic))
        except ModelError as exc:
            raise DataError(args.robot, str(exc), key="joints") from None
    truth = replace(truth, name=f"{robot.name}-true")
    frames, counts = [], []
    if plate is not None:
        with Progress(total=1, desc="simulate", unit="hole") as bar:
            exp = simulate_touches(truth, plate, rng, touches=args.touches,
                                   placements=placements, seat_noise=seating,
                                   joint_noise=args.joint_noise, plan=plan, nominal=robot,
                                   progress=bar, joint_decimals=args.joint_decimals)
        frames.append(measurements_frame(robot, exp.placement, exp.hole, exp.touch,
                                         exp.q_recorded))
        holes = len(set(zip(exp.placement, exp.hole, strict=True)))
        counts.append(f"{len(exp.q_recorded)} touches ({holes} holes)")
    default_faces = 0 if face_plan is not None else FACE_TOUCHES  # a plan's own face rows
    per_face = default_faces if args.face_touches is None else args.face_touches
    if face_plan is not None:
        faces = simulate_planned_face_touches(truth, robot, plate, *face_plan, rng,
                                              seat_noise=seating, joint_noise=args.joint_noise,
                                              bowl_mm=args.face_bowl,
                                              joint_decimals=args.joint_decimals)
        frames.append(measurements_frame(robot, faces.placement, [""] * len(faces.plane),
                                         faces.touch, faces.q_recorded, plane=faces.plane))
        counts.append(f"{len(faces.plane)} planned plane touches "
                      f"({len(set(zip(faces.placement, faces.plane, strict=True)))} faces)")
    if plate is not None and plate.faces and per_face > 0:
        faces = simulate_face_touches(truth, plate, rng, touches=per_face,
                                      placements=placements, seat_noise=seating,
                                      joint_noise=args.joint_noise, bowl_mm=args.face_bowl,
                                      joint_decimals=args.joint_decimals)
        if face_plan is not None:  # numbered after the planned ones
            faces = replace(faces, touch=faces.touch + len(face_plan[0]))
        frames.append(measurements_frame(robot, faces.placement, [""] * len(faces.plane),
                                         faces.touch, faces.q_recorded, plane=faces.plane))
        counts.append(f"{len(faces.plane)} plane touches "
                      f"({len(set(zip(faces.placement, faces.plane, strict=True)))} faces)")
    info = {"nominal": str(args.robot), "plate": args.plate, "seed": args.seed,
            "preset": args.preset, "error_scale": args.error_scale,
            "seat_noise_mm": getattr(seating, "noise", seating),
            "joint_noise": args.joint_noise,
            "compliance_deg_per_knm": args.compliance, "harmonic_deg": args.harmonic,
            "joint_decimals": args.joint_decimals, "plan": args.plan}
    if plate is not None and plate.faces:
        info["faces"] = {"touches_per_face": per_face, "bowl_rms_mm": args.face_bowl}
    if args.preset == REAL.value:
        info["seating"] = {"student_t_dof": seating.tail,
                           "bias_mm_per_sin_tilt": np.asarray(seating.bias).tolist()}
    point_plan = _point_plan(args, robot) if args.plan and plate is None else None
    if point_plan is not None and args.points is None:
        args.points = max(len(q) for q in point_plan.values())
    if args.points is not None:
        noise = POINT_NOISE_MM if args.point_noise is None else args.point_noise
        if point_plan is not None:  # the plan's set-ups and configurations
            instruments = len(point_plan)
        points = simulate_points(truth, rng, args.points, instruments, noise_mm=noise,
                                 joint_noise=args.joint_noise,
                                 joint_decimals=args.joint_decimals,
                                 configurations=None if point_plan is None
                                 else list(point_plan.values()))
        if point_plan is not None:
            names = dict(zip([f"T{k + 1}" for k in range(instruments)], point_plan,
                             strict=True))
            points = replace(points, placement=np.array([names[p] for p in points.placement],
                                                        dtype=object),
                             instruments={names[k]: T for k, T in points.instruments.items()})
        xyz = {axis: points.point_measured[:, k] for k, axis in enumerate("xyz")}
        frames.append(measurements_frame(robot, points.placement, [""] * len(points.touch),
                                         points.touch, points.q_recorded, extra=xyz))
        plural = "s" if instruments != 1 else ""
        counts.append(f"{len(points.touch)} instrument points ({instruments} set-up{plural})")
        info["points"] = {"per_instrument": args.points, "noise_mm": noise,
                          "instruments": _instruments_doc(points)}
    frame = pd.concat(frames, ignore_index=True)
    if "plane" in frame.columns:  # right after the hole, blank on the other rows
        frame["plane"] = frame["plane"].fillna("")
        columns = [c for c in frame.columns if c != "plane"]
        columns.insert(columns.index("hole") + 1, "plane")
        frame = frame[columns]
    if args.joint_decimals is not None:  # the shortest text of each rounded reading
        names = list(robot.joint_names)
        frame[names] = frame[names].round(args.joint_decimals)
    if plate is None:
        frame = frame.drop(columns=["hole"])  # points need no hole
    text = robot_to_yaml(truth).rstrip("\n") + "\n" + dump_yaml({"simulation": info})
    # both files or neither
    atomic_write_texts({args.out: frame.to_csv(index=False, lineterminator="\n"),
                        args.truth: text})
    print(f"simulated {' and '.join(counts)} "
          f"with preset '{args.preset}' x {args.error_scale:g}, seed {args.seed}")
    print(f"wrote {args.out} and the true robot {args.truth}")
    return 0
