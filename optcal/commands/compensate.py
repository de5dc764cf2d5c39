"""``optcal compensate CALIBRATED.yaml NOMINAL.yaml TARGETS.csv|PROGRAM --out OUT``.

TARGETS.csv (the measurement format) gets the same rows and columns with compensated joint
values. A robot program (URScript .script/.urscript, KRL .src/.dat, RAPID .mod/.modx/.prg,
or recognised by its content) gets every joint and Cartesian target compensated and the
rest of the file unchanged (``optcal.programs.compensation``).
"""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("joint commands that put the calibrated robot's sphere centre where the nominal "
        "robot puts it at the target joints (same rows and columns, new joint values), or a "
        "URScript, KRL or RAPID program with every target compensated")


def add_arguments(parser) -> None:
    parser.add_argument("calibrated", metavar="CALIBRATED.yaml", help="calibrated robot file")
    parser.add_argument("nominal", metavar="NOMINAL.yaml", help="nominal robot file")
    parser.add_argument("targets", metavar="TARGETS.csv|PROGRAM",
                        help="joint targets of the nominal model (measurement format), or a "
                        "robot program (.script, .urscript, .src, .dat, .mod, .modx, .prg)")
    parser.add_argument("--out", required=True, metavar="OUT",
                        help="output CSV, or the compensated program")
    parser.add_argument("--orientation-weight", type=float, default=1.0, metavar="W",
                        help="weight of keeping the nominal flange orientation (default 1; "
                        "the position is always exact)")
    parser.add_argument("--spin-weight", type=float, default=0.1, metavar="S",
                        help="relative weight of the rotation about the last joint axis, "
                        "which touching holes does not identify (default 0.1)")
    parser.add_argument("--keep-failed", action="store_true",
                        help="write rows that cannot be compensated within the joint limits "
                        "too (the closest reachable point with the smallest joint change), "
                        "flagged in an added column 'compensated' (1 or 0) with "
                        "'compensation_error_mm'; for a program: keep the "
                        "targets that cannot be compensated unchanged and list them; "
                        "default: error naming the line")
    parser.add_argument("--tcp", metavar="X,Y,Z,R,P,Y",
                        help="programs only: the TCP of the Cartesian targets in the flange "
                        "frame, mm and deg (rotation Rz(Y) Ry(P) Rx(R)); default: at the "
                        "robot file's tool.xyz, with the flange's orientation")
    parser.add_argument("--work-object", metavar="X,Y,Z,R,P,Y",
                        help="programs only: the frame the Cartesian targets are written in "
                        "(KRL $BASE, RAPID \\WObj), in the robot's base frame, mm and deg; "
                        "default: the base frame")
    angle_unit_option(parser, "a table of joint targets",
                      "; the commands are written in the same unit")


def run(args) -> int:
    import sys

    import numpy as np

    from optcal.compensate import CompensationSettings, compensate, load_targets
    from optcal.exceptions import DataError, ModelError
    from optcal.files.measurements import angle_unit_hint, write_table
    from optcal.model.robot import check_same_joints, load_robot
    from optcal.progress import Progress

    calibrated = load_robot(args.calibrated)
    nominal = load_robot(args.nominal)
    check_same_joints(calibrated, nominal, args.calibrated, args.nominal, names=True)
    settings = CompensationSettings(orientation_weight=args.orientation_weight,
                                    spin_weight=args.spin_weight)
    language = _program_language(args.targets)
    if language is not None:
        if args.angle_unit is not None:
            raise DataError(None, "--angle-unit applies to a table of joint targets; a "
                            "program's joint values are in its language's unit")
        return _run_program(args, calibrated, nominal, language, settings)
    for flag, value in (("--tcp", args.tcp), ("--work-object", args.work_object)):
        if value is not None:
            raise DataError(None, f"{flag} applies to programs only (the targets file is a "
                            "table of joint values)")
    targets = load_targets(args.targets, nominal, angle_unit=args.angle_unit)
    hint = angle_unit_hint(targets, nominal)
    if hint:
        sys.stderr.write(f"optcal compensate: warning: {hint}\n")
    try:
        with Progress(total=settings.max_iter, desc="compensate", unit="step") as bar:
            result = compensate(calibrated, nominal, targets.q, settings, progress=bar)
    except ModelError as exc:
        raise DataError(args.calibrated, str(exc)) from None
    failed = result.failed()
    if failed.size and not args.keep_failed:
        k = int(failed[0])
        why = ("outside the joint limits" if not result.within_limits[k] else
               f"the calibrated robot cannot reach the point within its joint limits "
               f"(closest {result.position_error_mm[k]:.3g} mm away)")
        more = f" ({failed.size} rows fail; --keep-failed writes them flagged)" \
            if failed.size > 1 else " (--keep-failed writes it flagged)"
        raise DataError(args.targets, f"cannot compensate this target: {why}{more}",
                        line=int(targets.lines[k]))
    table = targets.table.copy()
    q_file = nominal.to_file_units(result.q, targets.angle_unit)  # the targets' own units
    for j, col in enumerate(targets.joint_columns):
        table[col] = q_file[:, j]
    if args.keep_failed:
        table["compensated"] = result.ok.astype(int)
        table["compensation_error_mm"] = result.position_error_mm
    write_table(table, args.out)
    print(f"compensated {int(result.ok.sum())} of {len(table)} targets (max position error "
          f"{result.position_error_mm[result.ok].max(initial=0.0):.2g} mm, flange orientation "
          f"kept within {result.orientation_error_deg[result.ok].max(initial=0.0):.3g} deg, "
          f"stylus within {result.stylus_error_deg[result.ok].max(initial=0.0):.3g} deg)")
    if failed.size:
        print(f"{failed.size} rows could not be compensated: flagged compensated=0")
        left = failed[result.within_limits[failed]]
        if left.size:
            worst = int(left[np.argmax(result.position_error_mm[left])])
            sys.stderr.write(
                f"optcal compensate: warning: {left.size} targets cannot be reached exactly: "
                f"written at the closest reachable point with the smallest joint change, up "
                f"to {result.position_error_mm[worst]:.3g} mm left (line "
                f"{int(targets.lines[worst])}; column compensation_error_mm)\n")
    print(f"wrote {args.out}")
    return 0


def _program_language(path: str):
    """The program language of the targets file, or None for a table (today's CSV)."""
    from pathlib import Path

    from optcal.programs import EXTENSIONS, detect_language

    p = Path(path)
    if p.suffix.lower() in EXTENSIONS:
        return EXTENSIONS[p.suffix.lower()]
    if not p.is_file():
        return None  # load_targets says that it is missing
    with open(p, "rb") as fh:
        head = fh.read(65536)
    return detect_language(p, head)


def _parse_frame(flag: str, text: str | None) -> tuple[float, ...] | None:
    import math

    from optcal.exceptions import DataError

    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise DataError(None, f"{flag} must be six numbers X,Y,Z,R,P,Y (mm, deg), got "
                        f"{text!r}")
    return values


def _run_program(args, calibrated, nominal, language, settings) -> int:
    from optcal.exceptions import DataError, ModelError
    from optcal.files.io_utils import atomic_write_bytes
    from optcal.programs import read_program
    from optcal.programs.compensation import compensate_program
    from optcal.progress import Progress

    tcp = _parse_frame("--tcp", args.tcp)
    work_object = _parse_frame("--work-object", args.work_object)
    program = read_program(args.targets, language)
    if not program.targets:
        hint = (" (a KRL .src often keeps its positions in the .dat beside it: compensate "
                "that one)" if args.targets.lower().endswith(".src") else "")
        raise DataError(args.targets, f"no motion targets found in this {language.value} "
                        f"program{hint}")
    try:
        with Progress(total=1 + settings.max_iter, desc="compensate", unit="step") as bar:
            result = compensate_program(calibrated, nominal, program, tcp=tcp,
                                        settings=settings, progress=bar,
                                        work_object=work_object)
    except ModelError as exc:
        raise DataError(args.calibrated, str(exc)) from None
    if result.failures and not args.keep_failed:
        k, why = result.failures[0]
        target = program.targets[k]
        more = f"{len(result.failures)} targets fail" if len(result.failures) > 1 else \
            "1 target fails"
        raise DataError(args.targets, f"cannot compensate this target ({target.label}): {why} "
                        f"({more}; --keep-failed keeps them unchanged)", line=target.line)
    atomic_write_bytes(args.out, result.data)
    for line in result.summary():
        print(line)
    print(f"wrote {args.out}")
    return 0
