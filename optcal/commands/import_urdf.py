"""``optcal import-urdf ROBOT.urdf --base LINK --tip LINK --out ROBOT.yaml``."""

from __future__ import annotations

HELP = "read the serial chain between two links of a URDF as an MDH robot file"


def add_arguments(parser) -> None:
    parser.add_argument("urdf", metavar="ROBOT.urdf", help="URDF file")
    parser.add_argument("--base", required=True, metavar="LINK", help="link of the robot base")
    parser.add_argument("--tip", required=True, metavar="LINK",
                        help="link whose origin is the probe-sphere centre (its z axis is "
                        "the stylus direction)")
    parser.add_argument("--out", required=True, metavar="ROBOT.yaml", help="robot file to write")
    parser.add_argument("--name", help="robot name (default: the URDF's)")


def run(args) -> int:
    import numpy as np

    from optcal.exceptions import ModelError
    from optcal.robot import save_robot
    from optcal.urdf import import_check, load_urdf_chain, robot_from_chain

    chain = load_urdf_chain(args.urdf, args.base, args.tip)
    robot = robot_from_chain(chain, args.name)
    error = import_check(robot, chain, np.random.default_rng(0), count=200)
    if not error < 1e-6:
        raise ModelError(f"the MDH model disagrees with the URDF by {error:.3g} mm "
                         "(internal error)")
    calibration = None
    save_robot(robot, args.out, calibration)
    betas = [j.name for j in robot.joints if j.beta_declared]
    print(f"wrote {args.out}: {robot.n_joints} joints ({', '.join(robot.joint_names)}) from "
          f"{args.base} to {args.tip}" + (f", beta on {', '.join(betas)}" if betas else ""))
    print(f"forward kinematics agree with Pinocchio on the URDF to {error:.1e} mm")
    return 0
