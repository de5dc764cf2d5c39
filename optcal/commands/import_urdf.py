"""``optcal import-urdf ROBOT.urdf --base LINK --tip LINK --out ROBOT.yaml
[--inertials OTHER.urdf]``."""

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
    parser.add_argument("--inertials", metavar="OTHER.urdf",
                        help="take the link masses and centres of mass from another URDF of "
                        "the same arm (the same base link and joint names), for a URDF "
                        "without them")


def run(args) -> int:
    import numpy as np

    from optcal.exceptions import ModelError
    from optcal.files.urdf import (
        gravity_check,
        import_check,
        load_urdf_chain,
        robot_from_chain,
        same_joints_chain,
        with_chain_inertials,
    )
    from optcal.model.robot import save_robot

    chain = load_urdf_chain(args.urdf, args.base, args.tip)
    robot = robot_from_chain(chain, args.name)
    error = import_check(robot, chain, np.random.default_rng(0), count=200)
    if not error < 1e-6:
        raise ModelError(f"the MDH model disagrees with the URDF by {error:.3g} mm "
                         "(internal error)")
    source = chain
    if args.inertials:
        source = same_joints_chain(args.inertials, chain)
        robot = with_chain_inertials(robot, source)
    torque_error, torque_size = gravity_check(robot, source, np.random.default_rng(0))
    if robot.has_inertials and not torque_error <= 1e-6 * max(torque_size, 1.0) \
            and source is chain:
        raise ModelError(f"the gravity torques disagree with the URDF's by {torque_error:.3g} "
                         "N m (internal error)")
    calibration = None
    save_robot(robot, args.out, calibration)
    betas = [j.name for j in robot.joints if j.beta_declared]
    print(f"wrote {args.out}: {robot.n_joints} joints ({', '.join(robot.joint_names)}) from "
          f"{args.base} to {args.tip}" + (f", beta on {', '.join(betas)}" if betas else ""))
    print(f"forward kinematics agree with Pinocchio on the URDF to {error:.1e} mm")
    if robot.has_inertials:
        total = sum(j.mass for j in robot.joints)
        print(f"link masses {total:.3g} kg in all from {source.file}; gravity torques agree "
              f"with Pinocchio on it to {torque_error:.1e} N m (largest {torque_size:.3g} "
              "N m)")
    else:
        print("the URDF has no link masses: joint compliance under gravity (identify --terms) "
              "needs them (--inertials OTHER.urdf)")
    return 0
