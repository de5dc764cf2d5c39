"""Helpers shared by the command modules' argument parsers (standard library only)."""

from __future__ import annotations

from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM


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


def noise_options(parser, who: str = "", seat_default: float | None = SEAT_NOISE_MM,
                  seat_note: str = "") -> None:
    """``--seat-noise MM`` and ``--joint-noise J``, the simulated readings' 1-sigma noise
    (defaults ``optcal.defaults``); ``who`` starts the help texts ("simulator: "),
    ``seat_default`` None leaves the seating noise to the command (``seat_note`` says how)."""
    parser.add_argument("--seat-noise", type=float, metavar="MM", default=seat_default,
                        help=f"{who}1-sigma seating noise, mm per axis (default "
                        f"{SEAT_NOISE_MM:g}{seat_note})")
    joint_noise_option(parser, f"{who}1-sigma joint reading noise")


def joint_noise_option(parser, text: str = "1-sigma joint reading noise") -> None:
    """``--joint-noise J``: deg (revolute) or mm (prismatic), default ``optcal.defaults``."""
    parser.add_argument("--joint-noise", type=float, default=JOINT_NOISE, metavar="J",
                        help=f"{text}, deg (revolute) or mm (prismatic) (default "
                        f"{JOINT_NOISE:g})")
