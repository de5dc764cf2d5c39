"""``optcal export-urdf ROBOT.yaml --out ROBOT.urdf``."""

from __future__ import annotations

HELP = "write the robot (nominal or calibrated) as a URDF in metres, base_link to probe_tip"


def add_arguments(parser) -> None:
    parser.add_argument("robot", metavar="ROBOT.yaml", help="robot file")
    parser.add_argument("--out", required=True, metavar="ROBOT.urdf", help="URDF to write")


def run(args) -> int:
    import numpy as np

    from optcal.exceptions import ModelError
    from optcal.files.urdf import import_check, load_urdf_chain, robot_to_urdf
    from optcal.model.robot import load_robot

    robot = load_robot(args.robot)
    text = robot_to_urdf(robot)
    # verify before writing: Pinocchio reads the text back and must agree with the model
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        probe = Path(folder) / "check.urdf"
        probe.write_text(text, encoding="utf-8")
        chain = load_urdf_chain(probe, "base_link", "probe_tip")
        error = import_check(robot, chain, np.random.default_rng(0), count=100)
    if not error < 1e-6:
        raise ModelError(f"the URDF disagrees with the robot by {error:.3g} mm (internal error)")
    from optcal.files.io_utils import atomic_write_text

    atomic_write_text(args.out, text)
    print(f"wrote {args.out}: {robot.n_joints} joints from base_link to probe_tip; "
          f"Pinocchio on the URDF agrees with the robot to {error:.1e} mm")
    if robot.has_terms:
        print("note: a URDF has no place for joint terms: the compliance and harmonic terms "
              f"of {args.robot} are not in {args.out} (its geometry is; the robot file keeps "
              "them for optcal compensate and optcal program)")
    return 0
