"""KRL (KUKA): targets of ``PTP``, ``LIN``, ``CIRC`` and their spline forms, and the
positions declared in a ``.dat`` file.

An aggregate ``{A1 .., A2 .., ...}`` (AXIS, E6AXIS) is a joint target in degrees;
``{X .., Y .., Z .., A .., B .., C .., S .., T ..}`` (POS, E6POS, FRAME) a TCP pose in mm and
ZYX Euler degrees with the Status and Turn bits. A target is an aggregate written in a
motion instruction, the value declared or assigned to a variable that a motion of the file
uses, and, in a data list (``DEFDAT ... ENDDAT``), every AXIS, E6AXIS, POS and E6POS value
(FRAME values there are bases and tools, not targets). ``*_REL`` motions are relative and
stay as they are, as do the external axes E1..E6 and system variables (``$TOOL``,
``$BASE``, ...). A PTP to a pose uses its S and T (see ``configuration``); LIN and CIRC
keep the current configuration (the nearest solution).
"""

from __future__ import annotations

import numpy as np

from optcal.exceptions import DataError
from optcal.programs import poses
from optcal.programs.common import (
    Dialect,
    Language,
    Lines,
    Number,
    PlannedPoint,
    PlannedTouch,
    Syntax,
    Target,
    TargetKind,
    Token,
    degrees_exact,
    format_number,
    matching_brackets,
    replacement,
    signed_number,
    split_arguments,
)
from optcal.programs.configuration import KukaStatusTurn, Nearest, kuka_status_turn

MOTIONS = {"PTP": 1, "LIN": 1, "CIRC": 2, "SPTP": 1, "SLIN": 1, "SCIRC": 2}
KEEP_CONFIGURATION = {"LIN", "CIRC", "SLIN", "SCIRC"}
AXES = ("A1", "A2", "A3", "A4", "A5", "A6")
EXTERNAL = tuple(f"E{i}" for i in range(1, 7))
POSE = ("X", "Y", "Z", "A", "B", "C")
POSITION_TYPES = {"AXIS", "E6AXIS", "POS", "E6POS"}
TYPES = POSITION_TYPES | {"FRAME"}

# Axis speed and acceleration of the touch program, percent of the maximum.
APPROACH_PERCENT = 20
TOUCH_PERCENT = 5


class KRL(Dialect):
    language = Language.KRL
    syntax = Syntax(comment=";", line_comment_at_start="&", bit_literals=True,
                    name_start="A-Za-z_$#")
    joint_fields = AXES
    joints_in_degrees = True

    def find_targets(self, tokens: list[Token], lines: Lines, file: str) -> list[Target]:
        match = matching_brackets(tokens)
        data_list = any(t.is_name("DEFDAT") for t in tokens)
        targets: list[Target] = []
        used: dict[str, str] = {}  # variable -> the motion that uses it (PTP first)
        for i, tok in enumerate(tokens):
            motion = tok.text.upper() if tok.kind == "name" else ""
            if motion not in MOTIONS:
                continue
            k = i + 1
            for _ in range(MOTIONS[motion]):
                if k >= len(tokens):
                    break
                if tokens[k].is_punct("{"):
                    targets.append(_aggregate(tokens, k, match, lines, file, motion,
                                              f"{motion} on line {lines.line(tok.start)}"))
                    k = match[k] + 1
                elif tokens[k].kind == "name":
                    name, k = _variable(tokens, k, match)
                    if used.get(name.upper()) not in ("PTP", "SPTP"):
                        used[name.upper()] = motion
                else:
                    break
                if k < len(tokens) and tokens[k].is_punct(","):
                    k += 1
        declared: dict[str, str] = {}  # variable -> declared type
        for i, tok in enumerate(tokens):
            if tok.kind != "name" or tok.text.startswith("$"):
                continue
            kind = _declaration_type(tokens, i)
            if kind:
                declared[tokens[i].text.upper()] = kind
            name, k = _variable(tokens, i, match)
            if not (k + 1 < len(tokens) and tokens[k].is_punct("=")
                    and tokens[k + 1].is_punct("{")):
                continue
            if i > 0 and not (_declaration_type(tokens, i) or
                              lines.line(tokens[i - 1].start) < lines.line(tok.start)):
                continue  # not at the start of a statement
            key = name.upper()
            base = tok.text.upper()
            in_data_list = data_list and declared.get(base) in POSITION_TYPES
            if key in used or base in used or in_data_list:
                motion = used.get(key, used.get(base, ""))
                targets.append(_aggregate(tokens, k + 1, match, lines, file, motion, name))
        return targets

    def pose(self, target: Target) -> np.ndarray:
        return poses.from_krl(*(target.value(f) for f in POSE))

    def rule(self, target: Target):
        if target.motion in KEEP_CONFIGURATION:
            return Nearest()
        status = int(target.value("S")) if "S" in target.fields else None
        turn = int(target.value("T")) if "T" in target.fields else None
        if status is None and turn is None:
            return Nearest()
        return KukaStatusTurn(status, turn)

    def pose_texts(self, target: Target, T: np.ndarray, q: np.ndarray, robot
                   ) -> dict[Number, str]:
        old = np.array([target.value(f) for f in POSE[3:]])
        position, abc = poses.to_krl(T, old)
        out: dict[Number, str] = {}
        for name, value in zip(POSE, np.concatenate([position, abc]), strict=True):
            out |= replacement(target.fields[name], value)
        status, turn = (int(v[0]) for v in kuka_status_turn(robot, q[None]))
        for name, low_bits, mask in (("S", status, 0b111), ("T", turn, 0b111111)):
            if name in target.fields:
                old_value = int(target.value(name))
                value = (old_value & ~mask) | low_bits
                if value != old_value:
                    out[target.fields[name]] = _integer_text(target.fields[name], value)
        return out

    def touch_program(self, touches: list[PlannedTouch], name: str, header: list[str]) -> str:
        lines = ["&ACCESS RVP", "&REL 1", f"DEF {name}( )"]
        lines += [f"; {h}" for h in header]
        for t in touches:
            title = t.title()[0].upper() + t.title()[1:]
            lines.append(f"; {title} (plan line {t.line})")
            lines.append(f"AXIS_SPEED({APPROACH_PERCENT})")
            lines.append(f"PTP {_axis_aggregate(t.approach)} ; approach")
            lines.append(f"AXIS_SPEED({TOUCH_PERCENT})")
            lines.append(f"PTP {_axis_aggregate(t.touch_q)} ; touch")
            step = t.step()
            lines.append(f"HALT ; {step[0].lower()}{step[1:]} and record the joints: "
                         f"{t.title()}")
            lines.append(f"PTP {_axis_aggregate(t.approach)} ; back")
        return _with_axis_speed(lines)

    def point_program(self, points: list[PlannedPoint], name: str, header: list[str]) -> str:
        lines = ["&ACCESS RVP", "&REL 1", f"DEF {name}( )"]
        lines += [f"; {h}" for h in header]
        lines.append(f"AXIS_SPEED({APPROACH_PERCENT})")
        for t in points:
            if t.first_of_setup:
                step = t.setup_step()
                lines.append(f"HALT ; {step[0].lower()}{step[1:]}")
            lines.append(f"; {t.title()[0].upper()}{t.title()[1:]} (plan line {t.line})")
            lines.append(f"PTP {_axis_aggregate(t.q)} ; point")
            step = t.step()
            lines.append(f"HALT ; {step[0].lower()}{step[1:]}")
        return _with_axis_speed(lines)


def _with_axis_speed(lines: list[str]) -> str:
    """The program's lines, its END and the local AXIS_SPEED subprogram, CRLF ends."""
    lines = lines + ["END", "", "DEF AXIS_SPEED(PERCENT:IN)",
                     "; axis speed and acceleration of the following PTP motions, percent",
                     "DECL INT PERCENT", "DECL INT I", "FOR I=1 TO 6",
                     "  $VEL_AXIS[I]=PERCENT", "  $ACC_AXIS[I]=PERCENT", "ENDFOR", "END"]
    return "\r\n".join(lines) + "\r\n"


def _axis_aggregate(q: np.ndarray) -> str:
    fields = ", ".join(f"{a} {format_number(degrees_exact(float(v)))}"
                       for a, v in zip(AXES, q, strict=True))
    return "{" + fields + "}"


def _integer_text(number: Number, value: int) -> str:
    """An integer in the notation of ``number``: 'B0110' or 'H1F' bits, or decimal."""
    text = number.text
    if text.startswith("'") and text[1:2].upper() == "B":
        digits = max(len(text) - 3, value.bit_length(), 1)
        return f"'{text[1]}{value:0{digits}b}'"
    if text.startswith("'") and text[1:2].upper() == "H":
        digits = max(len(text) - 3, 1)
        return f"'{text[1]}{value:0{digits}X}'"
    return str(value)


def _variable(tokens: list[Token], k: int, match) -> tuple[str, int]:
    """A variable (``NAME`` or ``NAME[index]``) at k: its text and the index after it."""
    name = tokens[k].text
    k += 1
    if k < len(tokens) and tokens[k].is_punct("[") and tokens[k].start == tokens[k - 1].end:
        close = match[k]
        name += "[" + "".join(t.text for t in tokens[k + 1:close]) + "]"
        k = close + 1
    return name, k


def _declaration_type(tokens: list[Token], i: int) -> str:
    """The type of a declaration ``[DECL] [GLOBAL] TYPE NAME`` whose NAME is at i."""
    if i >= 1 and tokens[i - 1].kind == "name" and tokens[i - 1].text.upper() in TYPES:
        before = tokens[i - 2] if i >= 2 else None
        if before is None or before.is_name("DECL", "GLOBAL") or before.kind != "name":
            return tokens[i - 1].text.upper()
    return ""


def _aggregate(tokens, k, match, lines, file, motion, label) -> Target:
    """The target of the aggregate ``{...}`` opening at k."""
    close = match[k]
    line = lines.line(tokens[k].start)
    start = k + 1
    if start + 1 < close and tokens[start].kind == "name" and tokens[start + 1].is_punct(":"):
        start += 2  # a typed aggregate {E6POS: X ..., ...}
    fields: dict[str, Number] = {}
    problem = None
    for a, b in split_arguments(tokens, start, close, match):
        if a == b:
            continue
        if tokens[a].kind != "name":
            raise DataError(file, f"{motion or label}: expected a field name such as A1 or X, "
                            f"found {tokens[a].text!r}", line=lines.line(tokens[a].start))
        field = tokens[a].text.upper()
        if field in fields:
            raise DataError(file, f"field {field} given twice", line=lines.line(tokens[a].start))
        number = _value(tokens, a + 1, b)
        if number is None:
            junk = [t for t in tokens[a + 1:b] if t.kind == "junk"]
            if junk:
                raise DataError(file, f"{junk[0].text!r} is not a number",
                                line=lines.line(junk[0].start))
            problem = f"its {field} is not a number written in the program"
            fields[field] = Number(tokens[a].start, tokens[b - 1].end, float("nan"), "")
            continue
        fields[field] = number
    names = set(fields)
    if names and names <= set(AXES + EXTERNAL) and names & set(AXES):
        kind, needed = TargetKind.JOINT, AXES
    elif names and names <= set(POSE + ("S", "T") + EXTERNAL):
        kind, needed = TargetKind.CARTESIAN, POSE
    else:
        unknown = sorted(names - set(AXES + POSE + ("S", "T") + EXTERNAL)) or ["(none)"]
        raise DataError(file, f"{motion or label}: not a KRL position (field {unknown[0]}; "
                        f"expected A1..A6 or X, Y, Z, A, B, C, S, T)", line=line)
    missing = [f for f in needed if f not in fields]
    if missing and problem is None:
        problem = (f"it is a partial target (no {', '.join(missing)}: those keep their "
                   f"current values)")
    return Target(kind, line, tokens[k].start, tokens[close].end, fields, label=label,
                  motion=motion, problem=problem,
                  bit_fields=frozenset({"S", "T"} & names))


def _value(tokens: list[Token], a: int, b: int) -> Number | None:
    """A field's value: a signed number, or KRL bits 'B0101' / 'H1F'."""
    if b - a == 1 and tokens[a].kind == "bits":
        text = tokens[a].text
        base = 2 if text[1].upper() == "B" else 16
        digits = text[2:-1]
        return Number(tokens[a].start, tokens[a].end, float(int(digits, base)) if digits else 0.0,
                      text)
    return signed_number(tokens, a, b)
