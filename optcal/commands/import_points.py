"""``optcal import-points FILE --out DATA.csv [--layout ipa] [--map COLUMN=SOURCE ...]
[--angle-unit rad|deg] [--length-unit mm|m] [--rotation-unit deg|rad] [--euler SEQ]
[--placement NAME] [--max-std MM] [--max-std-deg DEG] [--keep-all]``."""

from __future__ import annotations

HELP = ("read an instrument export (laser tracker, 6D probe; the IPA layout or any layout "
        "through a column map) into a measurement file, leaving out stale repeats and "
        "rows above a 1-sigma limit")


def add_arguments(parser) -> None:
    from optcal.files.export_layouts import DEFAULT_MAX_STD_DEG, DEFAULT_MAX_STD_MM, LAYOUTS

    parser.add_argument("file", metavar="FILE", help="the instrument's export (a table)")
    parser.add_argument("--out", required=True, metavar="DATA.csv",
                        help="measurement file to write")
    parser.add_argument("--layout", choices=sorted(LAYOUTS),
                        help="a known export layout (ipa: the IPA UR10 recordings)")
    parser.add_argument("--map", nargs="+", default=[], metavar="COLUMN=SOURCE",
                        help="measurement column from export column: x,y,z, rx,ry,rz or "
                             "qw,qx,qy,qz, sx,sy,sz, srx,sry,srz, placement; any other "
                             "name is a joint column (in the order given); overrides the "
                             "layout's")
    parser.add_argument("--angle-unit", choices=("rad", "deg"),
                        help="unit of the joint values in the export (ipa: rad; else deg); "
                             "written in degrees")
    parser.add_argument("--length-unit", choices=("mm", "m"),
                        help="unit of the points and their 1-sigma (default mm); written "
                             "in mm")
    parser.add_argument("--rotation-unit", choices=("deg", "rad"),
                        help="unit of the Euler angles and their 1-sigma (default deg); "
                             "written in degrees")
    parser.add_argument("--euler", metavar="SEQ",
                        help="the export's Euler sequence, scipy's notation (default XYZ: "
                             "intrinsic x-y'-z'', R = Rx Ry Rz; zyx: extrinsic ...), "
                             "written as rx,ry,rz in XYZ")
    parser.add_argument("--placement", default="T", metavar="NAME",
                        help="the set-up's name when the export has no placement column "
                             "(default T)")
    parser.add_argument("--max-std", type=float, default=DEFAULT_MAX_STD_MM, metavar="MM",
                        help="rows whose position 1-sigma (any axis) exceeds this are left "
                             f"out (default {DEFAULT_MAX_STD_MM:g} mm)")
    parser.add_argument("--max-std-deg", type=float, default=DEFAULT_MAX_STD_DEG,
                        metavar="DEG",
                        help="rows whose orientation 1-sigma (any axis) exceeds this are "
                             f"left out (default {DEFAULT_MAX_STD_DEG:g} deg)")
    parser.add_argument("--keep-all", action="store_true",
                        help="keep the stale repeats and the rows above the limits (still "
                             "named)")


def run(args) -> int:
    import math

    from optcal.exceptions import ModelError
    from optcal.files.instrument_exports import import_points, parse_map
    from optcal.files.io_utils import atomic_write_text
    from optcal.files.tabular import read_text

    for name, value in (("--max-std", args.max_std), ("--max-std-deg", args.max_std_deg)):
        if not (math.isfinite(value) and value > 0):
            raise ModelError(f"{name} must be a positive number, got {value:g}")
    text = read_text(args.file, "instrument export")
    imported = import_points(text, str(args.file), layout=args.layout,
                             column_map=parse_map(args.map), angle_unit=args.angle_unit,
                             length_unit=args.length_unit, rotation_unit=args.rotation_unit,
                             euler=args.euler, placement=args.placement,
                             max_std_mm=args.max_std, max_std_deg=args.max_std_deg,
                             keep_all=args.keep_all)
    atomic_write_text(args.out, imported.csv_text())
    for entry in imported.left_out:
        print(f"left out line {entry['line']}: {entry['reason']}")
    for entry in imported.flagged:
        print(f"kept (--keep-all) line {entry['line']}: {entry['reason']}")
    print(f"wrote {len(imported.rows)} rows ({', '.join(imported.columns[1:])}) to {args.out}"
          + (f"; {len(imported.left_out)} left out" if imported.left_out else ""))
    return 0
