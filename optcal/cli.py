"""The ``optcal`` command line: one subcommand per verb, each a module of optcal.commands.

A command module has ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
Its top level imports only the standard library, so that ``optcal --help`` starts fast; the
heavy libraries are imported inside ``run``. Errors: one line on standard error and a
non-zero exit code (2 for bad input, 1 for an internal failure); ``--debug`` shows the
traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from optcal import __version__

# Subcommand name -> module (in the order ``--help`` lists them).
COMMANDS = {
    "fk": "optcal.commands.fk",
    "simulate": "optcal.commands.simulate",
    "plan": "optcal.commands.plan",
    "identify": "optcal.commands.identify",
    "evaluate": "optcal.commands.evaluate",
    "compensate": "optcal.commands.compensate",
    "program": "optcal.commands.program",
    "report": "optcal.commands.report",
    "export-urdf": "optcal.commands.export_urdf",
    "import-urdf": "optcal.commands.import_urdf",
    "export-ur-calibration": "optcal.commands.export_ur_calibration",
    "import-ur-calibration": "optcal.commands.import_ur_calibration",
    "import-sockets": "optcal.commands.import_sockets",
    "import-points": "optcal.commands.import_points",
    "study": "optcal.commands.study",
    "demo": "optcal.commands.demo",
    "capture": "optcal.commands.capture",
    "validate": "optcal.commands.validate",
}


class _OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on standard error."""

    def error(self, message: str):  # noqa: D102 (argparse API)
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="optcal",
        description="Kinematic calibration of serial robots by the multi-hole method.")
    parser.add_argument("--version", action="version", version=f"optcal {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP)
        cmd.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                         help="show the full traceback on errors")
        module.add_arguments(cmd)
        cmd.set_defaults(_module=module_name)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    import warnings

    with warnings.catch_warnings():
        if not args.debug:  # --debug keeps Python's own form, with the source line
            warnings.showwarning = _warning_printer(args.command)
        return _run(args)


def _warning_printer(command: str):
    """A ``warnings.showwarning`` that writes ``optcal COMMAND: warning: ...``, one line."""

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"optcal {command}: warning: {_one_line(message)}\n")

    return show


def _run(args) -> int:
    """The command's ``run``, its errors turned into one line and an exit code."""
    from optcal.exceptions import OptcalError

    try:
        module = importlib.import_module(args._module)
        return int(module.run(args) or 0)
    except OptcalError as exc:
        if args.debug:
            raise
        sys.stderr.write(f"optcal {args.command}: error: {_one_line(exc)}\n")
        return 2
    except OSError as exc:  # a path that cannot be read or written: bad input too
        if args.debug:
            raise
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        sys.stderr.write(f"optcal {args.command}: error: {where}{exc.strerror or exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write(f"optcal {args.command}: interrupted\n")
        return 130
    except Exception as exc:  # an internal failure: still one line unless --debug
        if args.debug:
            raise
        sys.stderr.write(f"optcal {args.command}: internal error: {type(exc).__name__}: "
                         f"{_one_line(exc)} (rerun with --debug for the traceback)\n")
        return 1


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__
