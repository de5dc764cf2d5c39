"""``optcal fk ROBOT.yaml DATA.csv --out POS.csv [--angle-unit deg|rad] [--target RX,RY,RZ]``."""

from __future__ import annotations

from optcal.commands.arguments import angle_unit_option

HELP = ("append the sphere centre x,y,z (mm, world) to every row of a measurement file; "
        "for a file that already has x,y,z columns (instrument points) the appended columns "
        "are fk_x,fk_y,fk_z, and on a file with orientation columns (6D rows) also "
        "fk_rx,fk_ry,fk_rz")

POINT_FILE_COLUMNS = ("fk_x", "fk_y", "fk_z")
ORIENTATION_FILE_COLUMNS = ("fk_rx", "fk_ry", "fk_rz")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="robot file")
    parser.add_argument("data", metavar="DATA.csv", help="measurement file")
    parser.add_argument("--out", required=True, metavar="POS.csv", help="output CSV")
    angle_unit_option(parser)
    parser.add_argument("--target", default="0,0,0", metavar="RX,RY,RZ",
                        help="the target frame's rotation relative to the flange, deg, "
                             "R = Rx Ry Rz (as identify fits it for 6D rows; default the "
                             "flange itself), for fk_rx,fk_ry,fk_rz")


def target_rotation(text: str):
    """The rotation (3, 3) of ``--target RX,RY,RZ`` (deg); ModelError when not 3 numbers."""
    import math

    import numpy as np

    from optcal.exceptions import ModelError
    from optcal.model.transforms import euler_xyz_matrix

    try:
        angles = [float(v) for v in text.split(",")]
    except ValueError:
        angles = []
    if len(angles) != 3 or not all(math.isfinite(a) for a in angles):
        raise ModelError(f"--target needs three angles RX,RY,RZ in degrees, got {text!r}")
    return euler_xyz_matrix(np.radians(angles))


def run(args) -> int:
    import sys

    import numpy as np

    from optcal.files.measurements import (
        ORIENTATION_COLUMNS,
        angle_unit_hint,
        load_measurements,
        write_table,
    )
    from optcal.model.joint_terms import effective_joints
    from optcal.model.kinematics import model_for, sphere_positions
    from optcal.model.robot import load_robot
    from optcal.model.transforms import rotation_to_euler_xyz

    W = target_rotation(args.target)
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
    if any(c in data.table.columns for c in ORIENTATION_COLUMNS):
        R = model_for(robot).pose(effective_joints(robot, data.q), robot.parameters())
        angles = np.degrees(rotation_to_euler_xyz(R[:, :3, :3] @ W))
        for k, name in enumerate(ORIENTATION_FILE_COLUMNS):
            table[name] = angles[:, k]
        names = names + ORIENTATION_FILE_COLUMNS
    write_table(table, args.out)
    print(f"wrote {len(table)} rows with {','.join(names)} to {args.out}")
    return 0
