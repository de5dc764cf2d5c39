"""URScript (Universal Robots): targets of ``movej``, ``movel``, ``movep``, ``servoj``,
``movec``.

A target is the first argument of a move (the first two of ``movec``), or the value assigned
to a variable (``name = [...]``, ``global name = p[...]``) that a move uses: a list of six
numbers is a joint target (rad), ``p[x, y, z, rx, ry, rz]`` a TCP pose (m, rotation vector),
also inside ``get_inverse_kin(p[...])``. Lists and poses used otherwise (``set_tcp``,
``force_mode``, ``pose_trans`` offsets) are not targets and stay as they are. The
controller goes to a pose's joint solution nearest to its current joints.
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
    format_number,
    matching_brackets,
    replacement,
    signed_number,
    split_arguments,
)
from optcal.programs.configuration import Nearest

MOVES = {"movej": 1, "movel": 1, "movep": 1, "servoj": 1, "movec": 2}
JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
POSE = ("x", "y", "z", "rx", "ry", "rz")

# Speeds of the touch program (rad/s^2, rad/s): to the approach, and the last millimetres.
APPROACH_SPEED = "a=0.8, v=0.5"
TOUCH_SPEED = "a=0.3, v=0.05"


class URScript(Dialect):
    language = Language.URSCRIPT
    syntax = Syntax(comment="#", quotes="\"'", backslash_escapes=True)
    joint_fields = JOINTS
    joints_in_degrees = False

    def find_targets(self, tokens: list[Token], lines: Lines, file: str) -> list[Target]:
        match = matching_brackets(tokens)
        targets: list[Target] = []
        used: dict[str, str] = {}  # variable -> the move that uses it
        for i, tok in enumerate(tokens):
            if tok.kind == "name" and tok.text in MOVES and _next_is(tokens, i, "("):
                args = split_arguments(tokens, i + 2, match[i + 1], match)
                for a, b in args[:MOVES[tok.text]]:
                    a, b = _inside_inverse_kin(tokens, a, b, match)
                    if b - a == 1 and tokens[a].kind == "name":
                        used.setdefault(tokens[a].text, tok.text)
                        continue
                    target = _literal(tokens, a, b, match, lines, file, tok.text,
                                      f"{tok.text} on line {lines.line(tok.start)}")
                    if target is not None:
                        targets.append(target)
        for i, tok in enumerate(tokens):  # the values of the variables the moves use
            if tok.kind != "name" or tok.text not in used or not _next_is(tokens, i, "="):
                continue
            starts_statement = i == 0 or tokens[i - 1].is_name("global", "local") or \
                lines.line(tokens[i - 1].start) < lines.line(tok.start)
            if not starts_statement:
                continue
            a = i + 2
            b = _literal_end(tokens, a, match)
            if b is None or (b < len(tokens)
                             and lines.line(tokens[b].start) == lines.line(tokens[b - 1].start)):
                continue  # not a literal alone on the right-hand side
            target = _literal(tokens, a, b, match, lines, file, used[tok.text], tok.text)
            if target is not None:
                targets.append(target)
        return targets

    def pose(self, target: Target) -> np.ndarray:
        return poses.from_urscript(*(target.value(f) for f in POSE))

    def rule(self, target: Target):
        return Nearest()

    def pose_texts(self, target: Target, T: np.ndarray, q: np.ndarray, robot
                   ) -> dict[Number, str]:
        old = np.array([target.value(f) for f in POSE[3:]])
        position, rotvec = poses.to_urscript(T, old)
        out: dict[Number, str] = {}
        for name, value in zip(POSE, np.concatenate([position, rotvec]), strict=True):
            out |= replacement(target.fields[name], value)
        return out

    def touch_program(self, touches: list[PlannedTouch], name: str, header: list[str]) -> str:
        lines = [f"# {h}" for h in header]
        lines.append(f"def {name}():")
        for t in touches:
            lines.append(f"  # {t.title()[0].upper()}{t.title()[1:]} (plan line {t.line})")
            lines.append(f"  movej({_joint_list(t.approach)}, {APPROACH_SPEED})  # approach")
            lines.append(f"  movej({_joint_list(t.touch_q)}, {TOUCH_SPEED})  # touch")
            lines.append(f'  popup("{t.step()} and record the joints: {t.title()}", '
                         f'title="optcal", blocking=True)')
            lines.append(f"  movej({_joint_list(t.approach)}, {TOUCH_SPEED})  # back")
        lines.append("end")
        return "\n".join(lines) + "\n"

    def point_program(self, points: list[PlannedPoint], name: str, header: list[str]) -> str:
        lines = [f"# {h}" for h in header]
        lines.append(f"def {name}():")
        for t in points:
            if t.first_of_setup:
                lines.append(f'  popup("{t.setup_step()}", title="optcal", blocking=True)')
            lines.append(f"  # {t.title()[0].upper()}{t.title()[1:]} (plan line {t.line})")
            lines.append(f"  movej({_joint_list(t.q)}, {APPROACH_SPEED})  # point")
            lines.append(f'  popup("{t.step()}", title="optcal", blocking=True)')
        lines.append("end")
        return "\n".join(lines) + "\n"


def _joint_list(q: np.ndarray) -> str:
    return "[" + ", ".join(format_number(float(v)) for v in q) + "]"


def _next_is(tokens: list[Token], i: int, text: str) -> bool:
    return i + 1 < len(tokens) and tokens[i + 1].is_punct(text)


def _inside_inverse_kin(tokens, a, b, match) -> tuple[int, int]:
    """``get_inverse_kin(x, ...)`` as a move's argument: its pose argument."""
    if b - a >= 3 and tokens[a].is_name("get_inverse_kin") and tokens[a + 1].is_punct("(") \
            and match[a + 1] == b - 1:
        args = split_arguments(tokens, a + 2, b - 1, match)
        if args:
            return args[0]
    return a, b


def _literal_end(tokens, a, match) -> int | None:
    """End (exclusive) of a list ``[...]`` or pose ``p[...]`` literal starting at a."""
    if a < len(tokens) and tokens[a].is_punct("["):
        return match[a] + 1
    if a + 1 < len(tokens) and tokens[a].text == "p" and tokens[a + 1].is_punct("[") \
            and tokens[a].end == tokens[a + 1].start:
        return match[a + 1] + 1
    return None


def _literal(tokens, a, b, match, lines, file, motion, label) -> Target | None:
    """The target written as tokens [a, b), or None if they are not a list or pose."""
    if _literal_end(tokens, a, match) != b:
        return None
    is_pose = not tokens[a].is_punct("[")
    open_at = a + 1 if is_pose else a
    items = split_arguments(tokens, open_at + 1, b - 1, match)
    names = POSE if is_pose else JOINTS
    line = lines.line(tokens[a].start)
    if len(items) != 6:
        what = "pose p[x, y, z, rx, ry, rz]" if is_pose else "joint target"
        raise DataError(file, f"{motion}: a {what} needs 6 values, this one has {len(items)}",
                        line=line)
    fields: dict[str, Number] = {}
    problem = None
    for name, (i, j) in zip(names, items, strict=True):
        number = signed_number(tokens, i, j)
        if number is None:
            junk = [t for t in tokens[i:j] if t.kind == "junk"]
            if junk:
                raise DataError(file, f"{junk[0].text!r} is not a number",
                                line=lines.line(junk[0].start))
            problem = f"its {name} is not a number written in the program"
            continue
        fields[name] = number
    return Target(TargetKind.CARTESIAN if is_pose else TargetKind.JOINT, line,
                  tokens[a].start, tokens[b - 1].end, fields, label=label, motion=motion,
                  problem=problem)
