"""``optcal import-sockets DIR --robot ROBOT.yaml --out DATA.csv --plate-out PLATE.yaml
[--spacing 50] [--angle-unit rad]``."""

from __future__ import annotations

HELP = ("read socket recordings laid out as DIR/<placement>/hole_<id>.csv (MUKCa) into a "
        "measurement file and a plate file")


def add_arguments(parser) -> None:
    parser.add_argument("directory", metavar="DIR",
                        help="folder of placement folders, each with hole_<id>.csv files")
    parser.add_argument("--robot", required=True, metavar="ROBOT.yaml",
                        help="nominal robot file (joint count, units, rough placements)")
    parser.add_argument("--out", required=True, metavar="DATA.csv",
                        help="measurement file to write")
    parser.add_argument("--plate-out", required=True, metavar="PLATE.yaml",
                        help="plate file to write (holes on its x axis, rough placements)")
    parser.add_argument("--spacing", type=float, default=50.0, metavar="MM",
                        help="distance between neighbouring holes, mm (default 50)")
    parser.add_argument("--angle-unit", choices=("rad", "deg"), default="rad",
                        help="unit of the revolute joint values in the files (default rad)")


def run(args) -> int:
    import numpy as np

    from optcal.files.io_utils import atomic_write_texts
    from optcal.files.sockets import import_sockets
    from optcal.model.kinematics import sphere_positions
    from optcal.model.robot import load_robot

    robot = load_robot(args.robot)
    result = import_sockets(args.directory, robot, spacing=args.spacing,
                            angle_unit=args.angle_unit)
    csv_text = result.table.to_csv(index=False, lineterminator="\n")
    atomic_write_texts({args.out: csv_text, args.plate_out: result.plate_yaml()})
    plate = result.plate
    print(f"wrote {args.out}: {len(result.table)} touches of {len(plate.holes)} holes at "
          f"{len(plate.placements)} placements; {args.plate_out}: holes "
          f"{', '.join(plate.holes)} {args.spacing:g} mm apart")
    outside = result.outside_limits(robot)
    if outside:
        print(f"note: {outside} of {len(result.table)} configurations are outside the robot's "
              f"joint limits (joint values read as {args.angle_unit}: check --angle-unit)")
    for name in plate.placements:
        mine = [f for f in result.files if f.placement == name]
        centres = [sphere_positions(robot, f.q) for f in mine]
        scatter = np.mean(np.concatenate([np.linalg.norm(c - c.mean(axis=0), axis=1)
                                          for c in centres]))
        print(f"  {name}: {sum(len(f.q) for f in mine)} touches, nominal scatter "
              f"{scatter:.3f} mm" + _spacing_note(plate, mine, centres))
    return 0


def _spacing_note(plate, files, centres) -> str:
    import numpy as np

    if len(files) < 2:
        return ""
    first, last = files[0].hole, files[-1].hole
    nominal = np.linalg.norm(np.subtract(plate.holes[last], plate.holes[first]))
    seen = np.linalg.norm(centres[-1].mean(axis=0) - centres[0].mean(axis=0))
    return f", hole {first} to {last} {seen:.3f} mm (plate {nominal:g})"
