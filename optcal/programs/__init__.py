"""Robot programs: URScript (Universal Robots), KRL (KUKA) and RAPID (ABB).

``read_program`` finds every motion target of a program with its exact text span
(``optcal.programs.common``); ``optcal.programs.touches`` writes the plan as a program that
visits every planned touch (``optcal program``), ``optcal.programs.points`` a point plan as
one that stops at every planned point to measure; ``optcal.programs.compensation`` moves the
targets of a program for a calibrated robot and rewrites only their numbers
(``optcal compensate ... PROGRAM``).

Conventions: joint targets are in the language's unit (URScript rad, KRL and RAPID deg) and
joint i is joint i of the robot file. A Cartesian target is the pose of the TCP in the
robot's own base frame (the robot file's ``base`` is ignored, as ``optcal compensate``
ignores it), and the TCP is by default the frame at ``tool.xyz`` (the probe sphere's centre)
with the flange's orientation; ``optcal compensate --tcp`` gives another one.
"""

from __future__ import annotations

import re
from pathlib import Path

from optcal.exceptions import DataError
from optcal.programs.common import (
    Dialect,
    Language,
    Program,
    Target,
    TargetKind,
    decode_program,
)

__all__ = ["Dialect", "Language", "Program", "Target", "TargetKind", "EXTENSIONS",
           "detect_language", "dialect_for", "parse_program", "read_program"]

EXTENSIONS = {".script": Language.URSCRIPT, ".urscript": Language.URSCRIPT,
              ".src": Language.KRL, ".dat": Language.KRL,
              ".mod": Language.RAPID, ".modx": Language.RAPID, ".prg": Language.RAPID}
NOT_PROGRAMS = {".csv", ".tsv"}  # tables, read as measurement files

_RAPID = re.compile(r"^\s*MODULE\s+\w+", re.IGNORECASE | re.MULTILINE)
_URSCRIPT = re.compile(r"^\s*def\s+\w+\s*\([^)]*\)\s*:|\b(movej|movel|movep|servoj)\s*\(",
                       re.MULTILINE)
_KRL = re.compile(r"^\s*(&ACCESS|(GLOBAL\s+)?DEF(DAT|FCT)?\s+\w+)", re.IGNORECASE | re.MULTILINE)


def dialect_for(language: Language) -> Dialect:
    """The parser and writer of a language."""
    match language:
        case Language.URSCRIPT:
            from optcal.programs.urscript import URScript
            return URScript()
        case Language.KRL:
            from optcal.programs.krl import KRL
            return KRL()
        case Language.RAPID:
            from optcal.programs.rapid import RAPID
            return RAPID()


def detect_language(path: str | Path, data: bytes | None = None) -> Language | None:
    """The language of a program file by its extension, or by its content when the
    extension says nothing; None for a table (``.csv``, or content that is no program)."""
    suffix = Path(path).suffix.lower()
    if suffix in EXTENSIONS:
        return EXTENSIONS[suffix]
    if suffix in NOT_PROGRAMS or data is None:
        return None
    try:
        text, _ = decode_program(data, str(path))
    except DataError:
        return None
    head = text[:20000]
    if _RAPID.search(head):
        return Language.RAPID
    if _URSCRIPT.search(head):
        return Language.URSCRIPT
    if _KRL.search(head):
        return Language.KRL
    return None


def parse_program(text: str, language: Language, file: str = "<program>") -> list[Target]:
    """The motion targets of program text, in text order (DataError on a malformed one)."""
    return dialect_for(language).parse(text, file)


def read_program(path: str | Path, language: Language | None = None) -> Program:
    """Read a program file and its targets (the language from ``detect_language`` unless
    given). Raises DataError naming the file (and the line)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), "program file not found")
    data = path.read_bytes()
    language = language or detect_language(path, data)
    if language is None:
        raise DataError(str(path), "not a URScript, KRL or RAPID program (by its extension "
                        "and its content)")
    text, encoding = decode_program(data, str(path))
    targets = parse_program(text, language, str(path))
    return Program(str(path), language, data, encoding, text, tuple(targets))
