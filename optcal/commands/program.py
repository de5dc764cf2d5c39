"""``optcal program PLAN.csv ROBOT.yaml --format urscript|krl|rapid --out FILE``."""

from __future__ import annotations

HELP = ("the plan as a robot program (URScript, KRL or RAPID): approach, touch and a stop "
        "to record, for every planned touch; for a point plan, a joint move and a stop to "
        "measure, for every planned point")


def add_arguments(parser) -> None:
    parser.add_argument("plan", metavar="PLAN.csv", help="plan file (from optcal plan)")
    parser.add_argument("robot", metavar="ROBOT.yaml", help="nominal robot file")
    parser.add_argument("--format", required=True, choices=["urscript", "krl", "rapid"],
                        help="urscript (Universal Robots, .script), krl (KUKA, .src) or "
                        "rapid (ABB, .mod)")
    parser.add_argument("--out", required=True, metavar="FILE", help="program file to write")
    parser.add_argument("--approach", type=float, default=None, metavar="MM",
                        help="approach distance back along the stylus (default 20 mm; "
                        "a point plan has none)")


def run(args) -> int:
    from pathlib import Path

    from optcal.files.io_utils import atomic_write_text
    from optcal.files.measurements import load_measurements
    from optcal.model.robot import load_robot
    from optcal.programs.common import Language, program_name
    from optcal.programs.points import is_point_plan, point_program
    from optcal.programs.touches import NAME_LIMITS, touch_program

    robot = load_robot(args.robot)
    language = Language(args.format)
    plan = load_measurements(args.plan, robot, hole_required=False)
    if is_point_plan(plan):
        text = point_program(robot, plan, language, args.out)
        atomic_write_text(args.out, text)
        if args.approach is not None:
            print("note: --approach is not used: a point plan touches nothing")
        print(f"{len(plan)} planned points, {len(plan)} joint moves ({language.value}); "
              f"wrote {args.out}")
    else:
        plan = load_measurements(args.plan, robot)
        approach = 20.0 if args.approach is None else args.approach
        text = touch_program(robot, plan, language, args.out, approach_mm=approach)
        atomic_write_text(args.out, text)
        print(f"{len(plan)} planned touches, {3 * len(plan)} joint moves ({language.value}); "
              f"wrote {args.out}")
    stem = Path(args.out).stem
    name = program_name(stem, NAME_LIMITS[language])
    if language is Language.KRL and name.lower() != stem.lower():
        print(f"note: KUKA loads a program only from a file named after its DEF: rename "
              f"{args.out} to {name}{Path(args.out).suffix}")
    return 0
