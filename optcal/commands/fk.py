"""``optcal fk ROBOT.yaml DATA.csv --out POS.csv``."""

from __future__ import annotations

HELP = "append the sphere centre x,y,z (mm, world) to every row of a measurement file"


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="robot file")
    parser.add_argument("data", metavar="DATA.csv", help="measurement file")
    parser.add_argument("--out", required=True, metavar="POS.csv", help="output CSV")


def run(args) -> int:
    from optcal.kinematics import sphere_positions
    from optcal.measurements import load_measurements, write_table
    from optcal.robot import load_robot

    robot = load_robot(args.robot)
    data = load_measurements(args.data, robot)
    pos = sphere_positions(robot, data.q)
    table = data.table.copy()
    for k, axis in enumerate("xyz"):
        table[axis] = pos[:, k]
    write_table(table, args.out)
    print(f"wrote {len(table)} rows with x,y,z to {args.out}")
    return 0
