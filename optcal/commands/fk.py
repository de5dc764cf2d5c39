"""``optcal fk ROBOT.yaml DATA.csv --out POS.csv [--angle-unit deg|rad]``."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("append the sphere centre x,y,z (mm, world) to every row of a measurement file; "
        "for a file that already has x,y,z columns (instrument points) the appended columns "
        "are fk_x,fk_y,fk_z")

POINT_FILE_COLUMNS = ("fk_x", "fk_y", "fk_z")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="robot file")
    parser.add_argument("data", metavar="DATA.csv", help="measurement file")
    parser.add_argument("--out", required=True, metavar="POS.csv", help="output CSV")
    angle_unit_option(parser)


def run(args) -> int:
    import sys

    from optcal.files.measurements import angle_unit_hint, load_measurements, write_table
    from optcal.model.kinematics import sphere_positions
    from optcal.model.robot import load_robot

    robot = load_robot(args.robot)
    data = load_measurements(args.data, robot, hole_required=False,  # every row, any hole
                             angle_unit=args.angle_unit)
    hint = angle_unit_hint(data, robot)
    if hint:
        sys.stderr.write(f"optcal fk: warning: {hint}\n")
    pos = sphere_positions(robot, data.q)
    table = data.table.copy()
    names = POINT_FILE_COLUMNS if data.has_point_columns else ("x", "y", "z")
    for k, name in enumerate(names):
        table[name] = pos[:, k]
    write_table(table, args.out)
    print(f"wrote {len(table)} rows with {','.join(names)} to {args.out}")
    return 0
