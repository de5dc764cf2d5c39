"""Helpers shared by the command modules' argument parsers (standard library only)."""

from __future__ import annotations


def optional_positional(parser, name: str) -> None:
    """Let an optional positional argument (``nargs='?'``) also come after the options.

    argparse gives an optional positional its empty value at once, so ``cmd ROBOT.yaml
    --out D.csv PLATE.yaml`` would leave PLATE unrecognised, which a required positional of
    an older form of the command accepted: one leftover file name is taken as ``name``."""
    parse_known_args = parser.parse_known_args

    def parse(args=None, namespace=None):
        namespace, extras = parse_known_args(args, namespace)
        if getattr(namespace, name, None) is None and extras and \
                not extras[0].startswith("-"):
            setattr(namespace, name, extras[0])
            extras = extras[1:]
        return namespace, extras

    parser.parse_known_args = parse


def angle_unit_option(parser, data: str = "the data file", more: str = "") -> None:
    """``--angle-unit deg|rad``: the unit of the revolute joint values in ``data``, stated
    apart from the robot file's own angle unit (``args.angle_unit``, None: the robot
    file's); ``more`` ends the help text."""
    parser.add_argument("--angle-unit", choices=("deg", "rad"), default=None,
                        help=f"unit of the revolute joint values in {data} (default: the "
                        "robot file's units.angle, degrees unless it says rad); the robot "
                        f"file's own angles keep its unit{more}")
