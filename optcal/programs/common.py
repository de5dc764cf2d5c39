"""What the three robot languages have in common: tokens, targets, and rewriting.

A robot program is read as text (its bytes decoded losslessly, see ``decode_program``) and
cut into tokens (names, numbers, strings, punctuation; comments and blanks skipped). Each
language's parser finds its motion targets among the tokens; a target is a list of numeric
*fields* (``Number``: the exact text span of one literal in the program and its value). A
program is rewritten by replacing only those spans, so everything else (comments, logic,
speeds, line endings, encoding) stays byte-identical.
"""

from __future__ import annotations

import abc
import bisect
import codecs
import enum
import math
import re
from dataclasses import dataclass, field

import numpy as np

from optcal.exceptions import DataError
from optcal.files.io_utils import exact_angle


class Language(enum.Enum):
    """The robot languages optcal reads and writes."""

    URSCRIPT = "urscript"  # Universal Robots
    KRL = "krl"  # KUKA Robot Language
    RAPID = "rapid"  # ABB


class TargetKind(enum.Enum):
    JOINT = "joint"  # joint values
    CARTESIAN = "cartesian"  # a TCP pose (and, for KRL and RAPID, the arm configuration)


# ------------------------------------------------------------------------- tokens
@dataclass(frozen=True)
class Token:
    """One token: kind is ``name``, ``number``, ``string``, ``bits`` (KRL 'B010'),
    ``punct`` or ``junk`` (a malformed number such as ``1.2.3``); ``start:end`` is its span
    in the program text."""

    kind: str
    text: str
    start: int
    end: int

    def is_punct(self, text: str) -> bool:
        return self.kind == "punct" and self.text == text

    def is_name(self, *names: str) -> bool:
        """A name token equal (case-insensitively) to one of ``names``."""
        return self.kind == "name" and self.text.lower() in {n.lower() for n in names}


@dataclass(frozen=True)
class Syntax:
    """The lexical rules of one language: comment start, string quotes, name characters."""

    comment: str  # a character that starts a comment to the end of the line
    quotes: str = '"'  # string delimiters
    backslash_escapes: bool = False  # "\"" inside strings (URScript)
    line_comment_at_start: str = ""  # characters that comment a whole line when first on it
    bit_literals: bool = False  # KRL 'B0101' / 'H1F'
    name_start: str = "A-Za-z_"  # regex class of a name's first character


_NUMBER = r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_PUNCT = r":=|==|<>|<=|>=|!=|[^\s\w]"


class Lines:
    """Offsets to 1-based line numbers (any of \\n, \\r\\n, \\r ends a line)."""

    def __init__(self, text: str):
        self._starts = [0] + [m.end() for m in re.finditer(r"\r\n|\r|\n", text)]

    def line(self, offset: int) -> int:
        return bisect.bisect_right(self._starts, offset)


def tokenize(text: str, syntax: Syntax, file: str) -> list[Token]:
    """The tokens of ``text`` (comments and blanks dropped). Raises DataError (with the
    line) on an unterminated string or unbalanced brackets."""
    string_body = r'(?:\\.|[^"\\\r\n])*' if syntax.backslash_escapes else r'[^"\r\n]*'
    strings = "|".join(re.escape(q) + string_body.replace('"', q) + re.escape(q)
                       for q in syntax.quotes)
    parts = [r"(?P<blank>\s+)", rf"(?P<comment>{re.escape(syntax.comment)}[^\r\n]*)"]
    if syntax.bit_literals:
        parts.append(r"(?P<bits>'[BbHh][0-9A-Fa-f]*')")
    parts += [rf"(?P<string>{strings})",
              rf"(?P<number>{_NUMBER})(?![\w.])",
              rf"(?P<junk>{_NUMBER}[\w.]*)",
              rf"(?P<name>[{syntax.name_start}][\w$]*)",
              rf"(?P<open>[{''.join(re.escape(q) for q in syntax.quotes)}])",
              rf"(?P<punct>{_PUNCT})"]
    master = re.compile("|".join(parts))
    lines = Lines(text)
    whole_line = re.compile(rf"[ \t]*[{re.escape(syntax.line_comment_at_start)}][^\r\n]*") \
        if syntax.line_comment_at_start else None
    tokens: list[Token] = []
    pos = 0
    line_start = True
    while pos < len(text):
        if line_start and whole_line is not None:
            m = whole_line.match(text, pos)
            if m:
                pos = m.end()
                continue
        m = master.match(text, pos)
        if m is None:  # cannot happen: the punct class matches any other character
            raise DataError(file, f"unexpected character {text[pos]!r}", line=lines.line(pos))
        kind = m.lastgroup
        line_start = kind == "blank" and ("\n" in m.group() or "\r" in m.group())
        if kind == "open":
            raise DataError(file, "unterminated string", line=lines.line(pos))
        if kind not in ("blank", "comment"):
            tokens.append(Token(kind, m.group(), m.start(), m.end()))
        pos = m.end()
    _check_brackets(tokens, lines, file)
    return tokens


_CLOSE = {")": "(", "]": "[", "}": "{"}


def _check_brackets(tokens: list[Token], lines: Lines, file: str) -> None:
    stack: list[Token] = []
    for tok in tokens:
        if tok.kind != "punct":
            continue
        if tok.text in "([{":
            stack.append(tok)
        elif tok.text in _CLOSE:
            if not stack or stack[-1].text != _CLOSE[tok.text]:
                raise DataError(file, f"unbalanced '{tok.text}'", line=lines.line(tok.start))
            stack.pop()
    if stack:
        raise DataError(file, f"'{stack[-1].text}' is never closed",
                        line=lines.line(stack[-1].start))


def matching_brackets(tokens: list[Token]) -> dict[int, int]:
    """Index of each opening bracket's closing token (the brackets are balanced)."""
    out: dict[int, int] = {}
    stack: list[int] = []
    for i, tok in enumerate(tokens):
        if tok.kind == "punct" and tok.text in "([{":
            stack.append(i)
        elif tok.kind == "punct" and tok.text in _CLOSE:
            out[stack.pop()] = i
    return out


def split_arguments(tokens: list[Token], start: int, stop: int, match: dict[int, int],
                    separator: str = ",") -> list[tuple[int, int]]:
    """Token ranges [a, b) of the top-level items between ``start`` and ``stop``
    (exclusive), split at ``separator``; brackets nest."""
    items: list[tuple[int, int]] = []
    i = a = start
    while i < stop:
        tok = tokens[i]
        if tok.kind == "punct" and tok.text in "([{":
            i = match[i] + 1
            continue
        if tok.is_punct(separator):
            items.append((a, i))
            a = i + 1
        i += 1
    if a < stop or items:
        items.append((a, stop))
    return items


def signed_number(tokens: list[Token], a: int, b: int) -> Number | None:
    """The tokens [a, b) as one numeric literal with an optional sign written right before
    it, or None (also for a sign apart from its number, ``- 9E9``: not a literal to
    rewrite in place)."""
    sign = 1.0
    first = a
    if b - a == 2 and tokens[a].kind == "punct" and tokens[a].text in "+-":
        if tokens[a].end != tokens[a + 1].start:
            return None
        sign = -1.0 if tokens[a].text == "-" else 1.0
        a += 1
    if b - a != 1 or tokens[a].kind != "number":
        return None
    tok = tokens[a]
    return Number(tokens[first].start, tok.end, sign * float(tok.text),
                  tokens[first].text + tok.text if first != a else tok.text)


# ------------------------------------------------------------------------- targets
@dataclass(frozen=True)
class Number:
    """A numeric literal of the program: its span ``start:end``, its value, its text."""

    start: int
    end: int
    value: float
    text: str


@dataclass(frozen=True)
class Target:
    """A motion target found in a program.

    fields : the target's numbers by field name, in the language's own names and units
        (URScript ``j1..j6`` rad or ``x, y, z`` m and ``rx, ry, rz`` rad; KRL ``A1..A6``
        deg or ``X, Y, Z`` mm, ``A, B, C`` deg, ``S, T``; RAPID ``j1..j6`` deg or
        ``x, y, z`` mm, ``q1..q4``, ``cf1, cf4, cf6, cfx``).
    problem : why this target cannot be compensated (a field that is not a literal, a
        partial target), or None.
    motion : the instruction that uses it (``movej``, ``PTP``, ``MoveL``, ...; "" for a
        declaration), which decides how a controller picks the arm configuration.
    """

    kind: TargetKind
    line: int
    start: int
    end: int
    fields: dict[str, Number]
    label: str = ""
    motion: str = ""
    problem: str | None = None
    bit_fields: frozenset[str] = field(default_factory=frozenset)

    def value(self, name: str) -> float:
        return self.fields[name].value


@dataclass(frozen=True)
class Program:
    """A decoded program and its targets (in text order)."""

    file: str
    language: Language
    data: bytes
    encoding: str
    text: str
    targets: tuple[Target, ...]

    def rewrite(self, replacements: dict[Number, str]) -> bytes:
        """The program's bytes with the given numbers' spans replaced by new text."""
        out = []
        pos = 0
        for number in sorted(replacements, key=lambda n: n.start):
            out.append(self.text[pos:number.start])
            out.append(replacements[number])
            pos = number.end
        out.append(self.text[pos:])
        return encode_program("".join(out), self.encoding)


def decode_program(data: bytes, file: str) -> tuple[str, str]:
    """Text and encoding of a program file, decoded so that encoding the text again gives
    the same bytes: UTF-16 or UTF-8 when the bytes say so (a byte-order mark is kept as
    the text's first character), else Latin-1 (every byte one character)."""
    for bom, codec in ((codecs.BOM_UTF16_LE, "utf-16-le"), (codecs.BOM_UTF16_BE, "utf-16-be")):
        if data.startswith(bom):
            try:
                return data.decode(codec), codec
            except UnicodeDecodeError as exc:
                raise DataError(file, f"not valid UTF-16 text ({exc.reason})") from None
    if b"\x00" in data:
        raise DataError(file, "not a text file (it holds NUL bytes)")
    try:
        return data.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "latin-1"


def encode_program(text: str, encoding: str) -> bytes:
    """The inverse of ``decode_program``."""
    return text.encode(encoding)


# ------------------------------------------------------------------------- numbers
def format_number(value: float) -> str:
    """Shortest text that reads back as exactly ``value``, positional (no exponent), with a
    decimal point (``90.0``, ``-0.5``, ``1.2345678901234567``)."""
    if not math.isfinite(value):
        raise ValueError(f"cannot write {value} into a program")
    if value == 0.0:
        return "0.0"
    return np.format_float_positional(float(value), unique=True, trim="0")


def degrees_exact(rad: float) -> float:
    """The double in degrees, near ``degrees(rad)``, whose conversion back to radians
    (``d * pi / 180``) gives ``rad`` exactly when one exists (the shortest such)."""
    return exact_angle(rad, "deg")


def replacement(number: Number, value: float) -> dict[Number, str]:
    """``{number: new text}`` when ``value`` differs from the number's, else nothing (so an
    unchanged field keeps its text, whatever its notation)."""
    if float(value) == number.value:
        return {}
    return {number: format_number(float(value))}


def program_name(stem: str, limit: int, fallback: str = "optcal_touches") -> str:
    """An identifier for a program from a file stem (letters, digits and _; a letter
    first; at most ``limit`` characters)."""
    name = re.sub(r"\W", "_", stem, flags=re.ASCII)
    if not name or not name[0].isalpha():
        name = f"p_{name}" if name else fallback
    return name[:limit]


def plain_text(text: str, limit: int = 200) -> str:
    """Text safe inside a comment or string of any of the languages: printable ASCII, no
    quotes or backslashes, at most ``limit`` characters."""
    text = "".join(c if 32 <= ord(c) < 127 and c not in "\"\\'" else "_" for c in str(text))
    return text[:limit]


# ------------------------------------------------------------------------- dialects
@dataclass(frozen=True)
class PlannedTouch:
    """One planned touch as a program visits it: approach and touch joints (rad)."""

    placement: str
    hole: str
    touch: str
    line: int  # the plan file's line
    approach: np.ndarray
    touch_q: np.ndarray
    plane: str = ""  # a face touch's face id ("" for a hole touch)

    def title(self) -> str:
        where = f"face {plain_text(self.plane, 40)}" if self.plane else \
            f"hole {plain_text(self.hole, 40)}"
        return f"placement {plain_text(self.placement, 40)}, {where}, touch " \
            f"{plain_text(self.touch, 20)}"

    def step(self, limit: int = 40) -> str:
        """What the operator does at the stop: seat the probe in the hole, or rest it on
        the face (its id at most ``limit`` characters)."""
        if self.plane:
            return f"Rest the probe on the face {plain_text(self.plane, limit)}"
        return "Seat the probe"


@dataclass(frozen=True)
class PlannedPoint:
    """One planned configuration of a point plan, where the instrument measures: joints
    (rad)."""

    setup: str  # the plan's placement: the instrument's set-up
    point: str  # its number within the set-up
    line: int  # the plan file's line
    q: np.ndarray
    first_of_setup: bool = False  # the set-up's first point (the operator sets it up)

    def title(self) -> str:
        return f"set-up {plain_text(self.setup, 40)}, point {plain_text(self.point, 20)}"

    def step(self) -> str:
        """What the operator (or the instrument) does at the stop."""
        return f"Measure point {plain_text(self.point, 20)} of set-up " \
            f"{plain_text(self.setup, 40)}"

    def setup_step(self) -> str:
        """The stop before a set-up's first point."""
        return f"Set up the instrument for set-up {plain_text(self.setup, 40)}"


class Dialect(abc.ABC):
    """One robot language: its lexical rules, where its targets are, what their fields
    mean, how a controller picks a joint solution, and the touch program."""

    language: Language
    syntax: Syntax
    joint_fields: tuple[str, ...]  # the fields of a joint target, in joint order
    joints_in_degrees: bool

    def parse(self, text: str, file: str) -> list[Target]:
        """Every motion target of the program, in text order. DataError (with the line) on
        a malformed program."""
        tokens = tokenize(text, self.syntax, file)
        lines = Lines(text)
        targets = self.find_targets(tokens, lines, file)
        for t in targets:
            for name, number in t.fields.items():
                if number.text and not math.isfinite(number.value):
                    raise DataError(file, f"{number.text!r} ({name}) is not a finite number",
                                    line=lines.line(number.start))
        return sorted(targets, key=lambda t: t.start)

    def check_robot(self, robot) -> None:
        """ModelError unless the robot has 6 revolute joints (what all three drive)."""
        from optcal.exceptions import ModelError

        if robot.n_joints != 6 or not bool(np.all(robot.revolute_mask)):
            kinds = ", ".join(j.type.value for j in robot.joints)
            raise ModelError(f"a {self.language.value} program drives 6 revolute joints; the "
                             f"robot '{robot.name}' has {robot.n_joints} ({kinds})")

    def joints(self, target: Target) -> np.ndarray:
        """A joint target's values, rad."""
        values = np.array([target.value(f) for f in self.joint_fields])
        return values * (math.pi / 180.0) if self.joints_in_degrees else values

    def joint_texts(self, target: Target, q: np.ndarray) -> dict[Number, str]:
        """New texts of a joint target's fields for joint values q (rad)."""
        out: dict[Number, str] = {}
        for name, value in zip(self.joint_fields, q, strict=True):
            out |= replacement(target.fields[name],
                               degrees_exact(value) if self.joints_in_degrees else value)
        return out

    @abc.abstractmethod
    def find_targets(self, tokens: list[Token], lines: Lines, file: str) -> list[Target]:
        """The targets among the tokens."""

    @abc.abstractmethod
    def pose(self, target: Target) -> np.ndarray:
        """A Cartesian target's TCP pose in the base frame, 4x4, mm."""

    @abc.abstractmethod
    def rule(self, target: Target):
        """How the controller picks the joint solution of a Cartesian target
        (``optcal.programs.configuration``)."""

    @abc.abstractmethod
    def pose_texts(self, target: Target, T: np.ndarray, q: np.ndarray, robot
                   ) -> dict[Number, str]:
        """New texts of a Cartesian target's fields for the TCP pose T (4x4, mm) that the
        nominal robot reaches at the joints q (rad), with q's configuration fields."""

    @abc.abstractmethod
    def touch_program(self, touches: list[PlannedTouch], name: str, header: list[str]) -> str:
        """The program that visits the planned touches (see ``optcal.programs.touches``)."""

    @abc.abstractmethod
    def point_program(self, points: list[PlannedPoint], name: str, header: list[str]) -> str:
        """The program that visits the planned points (see ``optcal.programs.points``)."""
