"""RAPID (ABB): robtarget and jointtarget values.

A robtarget ``[[x, y, z], [q1, q2, q3, q4], [cf1, cf4, cf6, cfx], [eax_a, ..., eax_f]]`` is a
TCP pose (mm, unit quaternion scalar first) with the arm configuration; a jointtarget
``[[j1, ..., j6], [eax_a, ..., eax_f]]`` joint values in degrees. Targets are every
robtarget and jointtarget declared with a value (``CONST``, ``PERS``, ``VAR``, arrays too),
every value assigned to such a variable (``p10 := [...];``), and the aggregates written in
a move instruction (``MoveJ``, ``MoveL``, ``MoveC``, ``MoveAbsJ`` and their ``DO``, ``AO``,
``GO``, ``Sync`` forms, ``TriggJ``/``TriggL``/``TriggC``). The external axes (9E9 when
unused) stay as they are. The controller picks the joint solution of a robtarget by its
confdata (see ``configuration``).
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
from optcal.programs.configuration import AbbConfiguration, abb_confdata

JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
EXTERNAL = ("eax_a", "eax_b", "eax_c", "eax_d", "eax_e", "eax_f")
ROBTARGET = (("x", "y", "z"), ("q1", "q2", "q3", "q4"), ("cf1", "cf4", "cf6", "cfx"),
             EXTERNAL)
JOINTTARGET = (JOINTS, EXTERNAL)
CIRCULAR = {"movec", "movecdo", "movecsync", "movecao", "movecgo", "triggc"}
MOVES = {"movej", "movel", "moveabsj", "movejdo", "moveldo", "movejsync", "movelsync",
         "movejao", "movelao", "movejgo", "movelgo", "triggj", "triggl"} | CIRCULAR
TYPES = {"robtarget": ROBTARGET, "jointtarget": JOINTTARGET}

# Speeds of the touch program (speeddata): to the approach, and the last millimetres.
APPROACH_SPEED = "v200"
TOUCH_SPEED = "v20"


class RAPID(Dialect):
    language = Language.RAPID
    syntax = Syntax(comment="!")
    joint_fields = JOINTS
    joints_in_degrees = True

    def find_targets(self, tokens: list[Token], lines: Lines, file: str) -> list[Target]:
        match = matching_brackets(tokens)
        targets: list[Target] = []
        declared: dict[str, str] = {}
        for i, tok in enumerate(tokens):
            if tok.kind != "name":
                continue
            low = tok.text.lower()
            if low in TYPES and i >= 1 and tokens[i - 1].is_name("CONST", "PERS", "VAR") \
                    and i + 1 < len(tokens) and tokens[i + 1].kind == "name":
                declared[tokens[i + 1].text.lower()] = low
                k = i + 2
                if k < len(tokens) and tokens[k].is_punct("{"):
                    k = match[k] + 1  # array dimensions
                if k + 1 < len(tokens) and tokens[k].is_punct(":="):
                    targets += _values(tokens, k + 1, match, lines, file, low,
                                       tokens[i + 1].text, "")
            elif low in declared and i + 1 < len(tokens) and tokens[i + 1].is_punct(":=") \
                    and not (i >= 1 and tokens[i - 1].kind == "name"
                             and tokens[i - 1].text.lower() in TYPES):
                targets += _values(tokens, i + 2, match, lines, file, declared[low],
                                   tok.text, "")
            elif low in MOVES and not (i + 1 < len(tokens) and tokens[i + 1].is_punct("(")):
                targets += _move_targets(tokens, i, match, lines, file)
        return targets

    def pose(self, target: Target) -> np.ndarray:
        return poses.from_rapid(*(target.value(f) for f in ("x", "y", "z", "q1", "q2", "q3",
                                                            "q4")))

    def rule(self, target: Target):
        return AbbConfiguration(*(int(target.value(f)) for f in ROBTARGET[2]))

    def pose_texts(self, target: Target, T: np.ndarray, q: np.ndarray, robot
                   ) -> dict[Number, str]:
        old = np.array([target.value(f) for f in ROBTARGET[1]])
        position, quat = poses.to_rapid(T, old)
        out: dict[Number, str] = {}
        for name, value in zip(ROBTARGET[0] + ROBTARGET[1], np.concatenate([position, quat]),
                               strict=True):
            out |= replacement(target.fields[name], value)
        for name, value in zip(ROBTARGET[2], abb_confdata(robot, q[None])[0], strict=True):
            if int(value) != target.value(name):
                out[target.fields[name]] = str(int(value))
        return out

    def touch_program(self, touches: list[PlannedTouch], name: str, header: list[str]) -> str:
        lines = [f"MODULE {name}"]
        lines += [f"  ! {h}" for h in header]
        lines.append("  PROC main()")
        for t in touches:
            title = t.title()[0].upper() + t.title()[1:]
            lines.append(f"    ! {title} (plan line {t.line})")
            lines.append(f"    MoveAbsJ {_jointtarget(t.approach)}, {APPROACH_SPEED}, fine, "
                         "tool0;  ! approach")
            lines.append(f"    MoveAbsJ {_jointtarget(t.touch_q)}, {TOUCH_SPEED}, fine, "
                         "tool0;  ! touch")
            if t.plane:  # TPWrite takes at most 80 characters
                lines.append(f'    TPWrite "{t.step(12)}: {t.title()[:36]}";')
            else:
                lines.append(f'    TPWrite "Seat the probe and record: {t.title()[:44]}";')
            lines.append("    Stop;")
            lines.append(f"    MoveAbsJ {_jointtarget(t.approach)}, {TOUCH_SPEED}, fine, "
                         "tool0;  ! back")
        lines += ["  ENDPROC", "ENDMODULE"]
        return "\n".join(lines) + "\n"

    def point_program(self, points: list[PlannedPoint], name: str, header: list[str]) -> str:
        lines = [f"MODULE {name}"]
        lines += [f"  ! {h}" for h in header]
        lines.append("  PROC main()")
        for t in points:  # TPWrite takes at most 80 characters
            if t.first_of_setup:
                lines += [f'    TPWrite "{t.setup_step()[:78]}";', "    Stop;"]
            lines.append(f"    ! {t.title()[0].upper()}{t.title()[1:]} (plan line {t.line})")
            lines.append(f"    MoveAbsJ {_jointtarget(t.q)}, {APPROACH_SPEED}, fine, "
                         "tool0;  ! point")
            lines += [f'    TPWrite "{t.step()[:78]}";', "    Stop;"]
        lines += ["  ENDPROC", "ENDMODULE"]
        return "\n".join(lines) + "\n"


def _jointtarget(q: np.ndarray) -> str:
    values = ", ".join(format_number(degrees_exact(float(v))) for v in q)
    return f"[[{values}], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]]"


def _move_targets(tokens, i, match, lines, file) -> list[Target]:
    """The aggregates written as a move instruction's target(s)."""
    end = i + 1
    while end < len(tokens) and not tokens[end].is_punct(";"):
        end = match.get(end, end) + 1
    motion = tokens[i].text
    count = 2 if motion.lower() in CIRCULAR else 1
    shape = JOINTTARGET if motion.lower() == "moveabsj" else ROBTARGET
    out: list[Target] = []
    for a, b in split_arguments(tokens, i + 1, end, match):
        if len(out) == count or a == b:
            break
        if tokens[a].is_punct("\\"):
            continue  # an optional argument such as \Conc
        if tokens[a].is_punct("[") and match[a] + 1 == b:
            out.append(_target(tokens, a, match, lines, file, shape, motion,
                               f"{motion} on line {lines.line(tokens[i].start)}"))
        else:
            count -= 1  # a named target (declared above) or an expression (Offs(...))
    return out


def _values(tokens, k, match, lines, file, type_name, label, motion) -> list[Target]:
    """The targets of a declared or assigned value at k (one aggregate, or an array)."""
    if not (k < len(tokens) and tokens[k].is_punct("[")):
        return []  # a function call or another variable: nothing written here
    shape = TYPES[type_name]
    if _depth(tokens, k) > 2:  # an array of targets
        out = []
        for index, (a, _b) in enumerate(split_arguments(tokens, k + 1, match[k], match), 1):
            if tokens[a].is_punct("["):
                out += _values(tokens, a, match, lines, file, type_name,
                               f"{label}{{{index}}}" if "{" not in label else f"{label[:-1]},"
                               f"{index}}}", motion)
        return out
    return [_target(tokens, k, match, lines, file, shape, motion, label)]


def _depth(tokens, k) -> int:
    """Nesting depth of the aggregate at k along its first elements."""
    depth = 0
    while k < len(tokens) and tokens[k].is_punct("["):
        depth += 1
        k += 1
    return depth


def _target(tokens, k, match, lines, file, shape, motion, label) -> Target:
    line = lines.line(tokens[k].start)
    what = "robtarget [[x, y, z], [q1, q2, q3, q4], [cf1, cf4, cf6, cfx], [eax_a, ..., eax_f]]" \
        if shape is ROBTARGET else "jointtarget [[j1, ..., j6], [eax_a, ..., eax_f]]"
    parts = split_arguments(tokens, k + 1, match[k], match)
    if len(parts) != len(shape):
        raise DataError(file, f"a {what} has {len(shape)} parts, this one has {len(parts)}",
                        line=line)
    fields: dict[str, Number] = {}
    problem = None
    for names, (a, b) in zip(shape, parts, strict=True):
        if not (tokens[a].is_punct("[") and match[a] + 1 == b):
            raise DataError(file, f"expected a {what}", line=lines.line(tokens[a].start))
        items = split_arguments(tokens, a + 1, b - 1, match)
        if len(items) != len(names):
            raise DataError(file, f"a {what}: [{', '.join(names)}] needs {len(names)} values, "
                            f"this one has {len(items)}", line=lines.line(tokens[a].start))
        for name, (i, j) in zip(names, items, strict=True):
            number = signed_number(tokens, i, j)
            if number is None:
                junk = [t for t in tokens[i:j] if t.kind == "junk"]
                if junk:
                    raise DataError(file, f"{junk[0].text!r} is not a number",
                                    line=lines.line(junk[0].start))
                problem = problem or f"its {name} is not a number written in the program"
                continue
            fields[name] = number
    kind = TargetKind.CARTESIAN if shape is ROBTARGET else TargetKind.JOINT
    if kind is TargetKind.CARTESIAN and problem is None:
        quat = np.array([fields[f].value for f in ROBTARGET[1]])
        if abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            written = ", ".join(fields[n].text for n in ROBTARGET[1])
            raise DataError(file, f"the quaternion [{written}] is not a unit quaternion",
                            line=line)
    return Target(kind, line, tokens[k].start, tokens[match[k]].end, fields, label=label,
                  motion=motion, problem=problem)
