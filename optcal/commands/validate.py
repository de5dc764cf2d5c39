"""``optcal validate MODEL [MODEL ...] DATA.csv [--plate PLATE.yaml] [--base LINK --tip LINK]
[--json V.json] [--report V.pdf] [--max-error MM] [--angle-unit deg|rad]``."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("score robot models (robot files or URDFs) side by side on measurements: touch "
        "consistency and hole spacing per placement, point RMS after a rigid fit, ISO 9283 "
        "AP/RP on repeated poses")

EXIT_REJECTED = 3  # --max-error exceeded (outputs written)

def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="MODEL [MODEL ...] DATA.csv: robot files (.yaml) or URDFs "
                        "(.urdf, with --base and --tip), then the measurement file")
    parser.add_argument("--plate", metavar="PLATE.yaml",
                        help="plate file: adds the hole-spacing error against its pattern")
    parser.add_argument("--base", metavar="LINK", help="a URDF model's base link")
    parser.add_argument("--tip", metavar="LINK",
                        help="a URDF model's link whose origin is the sphere centre")
    parser.add_argument("--json", metavar="V.json", help="write the figures as JSON")
    parser.add_argument("--report", metavar="V.pdf", help="write the validation report (PDF)")
    parser.add_argument("--max-error", type=float, metavar="MM",
                        help="acceptance test: exit 3 (after writing the outputs) when the "
                        "first model's consistency (touches) or RMS (points) on any "
                        "placement exceeds MM")
    angle_unit_option(parser)


def load_model(path: str, base: str | None, tip: str | None):
    """A robot file, or the chain from ``base`` to ``tip`` of a URDF."""
    from optcal.exceptions import DataError

    if path.lower().endswith(".urdf"):
        if not (base and tip):
            raise DataError(path, "a URDF model needs --base LINK and --tip LINK")
        from optcal.files.urdf import load_urdf_chain, robot_from_chain

        return robot_from_chain(load_urdf_chain(path, base, tip))
    from optcal.model.robot import load_robot

    return load_robot(path)


def run(args) -> int:
    import json
    import math
    import sys

    from optcal.exceptions import DataError
    from optcal.files.io_utils import atomic_write_texts
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.model.robot import check_same_joints
    from optcal.validate import failing_placements, fitted_on, score_model

    if len(args.files) < 2:
        raise DataError(None, "give at least one MODEL and the DATA.csv file")
    if args.max_error is not None and not (math.isfinite(args.max_error)
                                           and args.max_error > 0):
        raise DataError(None, "must be a positive number of mm", key="--max-error")
    *model_files, data_file = args.files
    robots = [load_model(f, args.base, args.tip) for f in model_files]
    for f, robot in zip(model_files[1:], robots[1:], strict=True):
        check_same_joints(robot, robots[0], f, model_files[0], what="the first model")
    plate = load_plate(args.plate) if args.plate else None
    data = load_measurements(data_file, robots[0], plate, angle_unit=args.angle_unit)
    for f, robot in zip(model_files, robots, strict=True):
        held = set((robot.calibration or {}).get("held_out") or [])
        seen = sorted(set(data.placement.astype(str)) - held)
        if fitted_on(robot, data_file) and seen:
            sys.stderr.write(f"optcal validate: warning: {f} was fitted on {data_file} "
                             f"(placements {', '.join(seen)}): these figures are not a "
                             "validation" + (f" (held out: {', '.join(sorted(held))})"
                                             if held else "") + "\n")
    doc = {"data": data_file, "plate": args.plate, "max_error_mm": args.max_error,
           "models": [{"model": f} | score_model(r, data, plate)
                      for f, r in zip(model_files, robots, strict=True)]}
    failing = ([] if args.max_error is None
               else failing_placements(doc["models"][0], args.max_error))
    if args.max_error is not None:
        doc["accepted"] = not failing
        doc["failing_placements"] = failing
    outputs: dict = {}
    if args.json:
        outputs[args.json] = json.dumps(doc, indent=2) + "\n"
    if args.report:
        from optcal.reports.validate import validation_pdf
        from optcal.validate import residual_maps

        outputs[args.report] = validation_pdf(doc, [residual_maps(r, data) for r in robots])
    if outputs:
        atomic_write_texts(outputs)
    print(side_by_side(doc))
    if args.max_error is not None:
        print(f"acceptance ({model_files[0]}, max {args.max_error:g} mm): "
              + ("PASSED" if not failing else f"FAILED on {', '.join(failing)}"))
    for path in outputs:
        print(f"wrote {path}")
    return EXIT_REJECTED if failing else 0


def _cell(value) -> str:
    if value is None:
        return "-"
    return str(value) if isinstance(value, int) else f"{value:.4f}"


def side_by_side(doc: dict) -> str:
    """The terminal table: placement and figure rows, one column per model."""
    from optcal.validate import table_rows

    heads = ["placement", "figure"] + [m["model"] for m in doc["models"]]
    rows = [[p, label] + [_cell(v) for v in values] for p, label, values in table_rows(doc)]
    widths = [max(len(r[k]) for r in [heads, *rows]) for k in range(len(heads))]
    lines = ["  ".join(c.ljust(w) if k < 2 else c.rjust(w)
                       for k, (c, w) in enumerate(zip(r, widths, strict=True))).rstrip()
             for r in [heads, *rows]]
    return "\n".join(lines)
