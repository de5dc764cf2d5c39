"""``optcal compensate CALIBRATED.yaml NOMINAL.yaml TARGETS.csv --out COMMANDS.csv``."""

from __future__ import annotations

HELP = ("joint commands that put the calibrated robot's sphere centre where the nominal "
        "robot puts it at the target joints (same rows and columns, new joint values)")


def add_arguments(parser) -> None:
    parser.add_argument("calibrated", metavar="CALIBRATED.yaml", help="calibrated robot file")
    parser.add_argument("nominal", metavar="NOMINAL.yaml", help="nominal robot file")
    parser.add_argument("targets", metavar="TARGETS.csv",
                        help="joint targets of the nominal model (measurement format)")
    parser.add_argument("--out", required=True, metavar="COMMANDS.csv", help="output CSV")
    parser.add_argument("--orientation-weight", type=float, default=1.0, metavar="W",
                        help="weight of keeping the nominal flange orientation (default 1; "
                        "the position is always exact)")
    parser.add_argument("--spin-weight", type=float, default=0.1, metavar="S",
                        help="relative weight of the rotation about the last joint axis, "
                        "which touching holes does not identify (default 0.1)")
    parser.add_argument("--keep-failed", action="store_true",
                        help="write rows that cannot be compensated within the joint limits "
                        "too (best joints found), flagged in an added column 'compensated' "
                        "(1 or 0) with 'compensation_error_mm'; default: error naming the line")


def run(args) -> int:
    import numpy as np

    from optcal.compensate import CompensationSettings, compensate, load_targets
    from optcal.exceptions import DataError, ModelError
    from optcal.measurements import write_table
    from optcal.progress import Progress
    from optcal.robot import load_robot

    calibrated = load_robot(args.calibrated)
    nominal = load_robot(args.nominal)
    if calibrated.joint_names != nominal.joint_names or any(
            a.type is not b.type for a, b in zip(calibrated.joints, nominal.joints, strict=False)):
        raise DataError(args.calibrated, f"its joints ({', '.join(calibrated.joint_names)}) "
                        f"differ from the nominal robot's in {args.nominal} "
                        f"({', '.join(nominal.joint_names)})", column="joints")
    for flag, value in (("--orientation-weight", args.orientation_weight),
                        ("--spin-weight", args.spin_weight)):
        if not np.isfinite(value) or value < 0:
            raise DataError(None, f"{flag} must be a finite number >= 0, got {value}")
    targets = load_targets(args.targets, nominal)
    settings = CompensationSettings(orientation_weight=max(args.orientation_weight, 1e-6),
                                    spin_weight=args.spin_weight)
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
    q_file = nominal.to_file_units(result.q)  # the targets' own units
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
    print(f"wrote {args.out}")
    return 0
