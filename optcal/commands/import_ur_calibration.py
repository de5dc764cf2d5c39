"""``optcal import-ur-calibration CALIB.yaml --out ROBOT.yaml [--tcp X,Y,Z]``."""

from __future__ import annotations

HELP = "read ur_robot_driver's calibration file (ur_description's kinematics:) as an MDH robot file"


def _tcp(text: str):
    import argparse

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"need X,Y,Z in mm, got {text!r}")
    return values


def add_arguments(parser) -> None:
    parser.add_argument("calibration", metavar="CALIB.yaml", help="calibration file (m, rad)")
    parser.add_argument("--out", required=True, metavar="ROBOT.yaml", help="robot file to write")
    parser.add_argument("--tcp", type=_tcp, metavar="X,Y,Z",
                        help="tool point in tool0, mm (default: the file's tcp:, else tool0)")


def run(args) -> int:
    from optcal.exceptions import ModelError
    from optcal.files.ur_calibration import robot_from_calibration
    from optcal.model.robot import save_robot

    robot, error = robot_from_calibration(args.calibration, args.tcp)
    if not error < 1e-6:
        raise ModelError(f"the MDH model disagrees with the calibration file by {error:.3g} mm "
                         "(internal error)")
    save_robot(robot, args.out)
    betas = [j.name for j in robot.joints if j.beta_declared]
    print(f"wrote {args.out}: 6 joints ({', '.join(robot.joint_names)})"
          + (f", beta on {', '.join(betas)}" if betas else "")
          + f"; forward kinematics agree with the calibration file to {error:.1e} mm")
    return 0
