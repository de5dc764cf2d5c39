"""``optcal export-ur-calibration CAL.yaml --out CALIB.yaml``."""

from __future__ import annotations

HELP = ("write a calibrated 6-axis UR as ur_robot_driver's calibration file (ur_description's "
        "kinematics: entries and the tool point as tcp:)")


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="CAL.yaml", help="robot file (nominal or calibrated)")
    parser.add_argument("--out", required=True, metavar="CALIB.yaml",
                        help="calibration file to write (m, rad)")


def run(args) -> int:
    import warnings

    import numpy as np

    from optcal.exceptions import ModelError
    from optcal.files.io_utils import atomic_write_text
    from optcal.files.ur_calibration import (
        calibration_document,
        calibration_to_yaml,
        origin_chain_positions,
        parse_calibration,
    )
    from optcal.model.kinematics import sphere_positions
    from optcal.model.robot import load_robot
    from optcal.simulate import random_configurations

    robot = load_robot(args.robot)
    text = calibration_to_yaml(calibration_document(robot))
    origins, tcp = parse_calibration(text)  # checked as the text will read back
    geometric = robot.without_terms()
    q = random_configurations(geometric, 200, np.random.default_rng(0))
    error = float(np.max(np.linalg.norm(
        sphere_positions(geometric, q) - origin_chain_positions(origins, tcp, q), axis=1)))
    if not error < 1e-6:
        raise ModelError(f"the calibration file disagrees with the robot by {error:.3g} mm "
                         "(internal error)")
    atomic_write_text(args.out, text)
    print(f"wrote {args.out}: kinematics of {robot.name} (the base transform in shoulder), "
          f"tcp in tool0; its forward kinematics agree with the robot to {error:.1e} mm")
    if robot.has_terms:
        warnings.warn(f"joint terms (compliance, harmonics) of {args.robot} are not "
                      f"representable in a UR calibration file: {args.out} holds the geometry "
                      "only", stacklevel=1)
    return 0
