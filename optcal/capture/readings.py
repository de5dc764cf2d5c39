"""Joint readings as the operator gives them: a JSON list, or a line typed or pasted from a
pendant (the one parser of a pasted line of joint values).

A pasted line may separate its values by ``,`` ``;`` tab or spaces and write decimals with a
point or a comma (``-16,5095;30,25;...``). Every reading of the line that gives exactly the
expected number of values is tried; when they agree the line is read, otherwise the one-line
error says what was seen (the separator, the decimal mark, how many values).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from optcal.exceptions import OptcalError
from optcal.files.tabular import parse_number


class ReadingError(OptcalError):
    """A joint reading that cannot be used (one line, says what was seen)."""


@dataclass(frozen=True)
class _Layout:
    separator: str  # as named in messages
    pattern: str  # regular expression splitting the fields
    decimal: str  # "." or ","


_LAYOUTS = (
    _Layout("tab", r"\s*\t\s*", "."), _Layout("tab", r"\s*\t\s*", ","),
    _Layout("';'", r"\s*;\s*", "."), _Layout("';'", r"\s*;\s*", ","),
    _Layout("','", r"\s*,\s*", "."),
    _Layout("spaces", r"\s+", "."), _Layout("spaces", r"\s+", ","),
)
_BRACKETS = "[](){}"
_DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+([eE][+-]?\d+)?", re.ASCII)  # a digit after the comma


def check_joint_values(values, count: int, names: tuple[str, ...] = ()) -> tuple[float, ...]:
    """A JSON list of ``count`` finite numbers, as floats; ReadingError otherwise."""
    if not isinstance(values, list):
        raise ReadingError(f"'joints' must be a list of {count} numbers")
    if len(values) != count:
        raise ReadingError(f"expected {count} joint values ({_names(names, count)}), got "
                           f"{len(values)}")
    out = []
    for k, value in enumerate(values):
        name = names[k] if k < len(names) else f"joint {k + 1}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ReadingError(f"{name}: {value!r} is not a number")
        try:
            value = float(value)
        except OverflowError:
            raise ReadingError(f"{name}: the number is too large") from None
        if not math.isfinite(value):
            raise ReadingError(f"{name}: {value} is not a finite number")
        out.append(value)
    return tuple(out)


def parse_joint_text(text: str, count: int, names: tuple[str, ...] = ()) -> tuple[float, ...]:
    """The ``count`` joint values of one typed or pasted line (robot units).

    Raises ReadingError (one line) for an empty or multi-line text, a line that no layout
    reads as ``count`` numbers, or one that two layouts read differently.
    """
    if not isinstance(text, str):
        raise ReadingError("'text' must be a string")
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    if not lines:
        raise ReadingError(f"no joint values: type or paste the {count} readings "
                           f"({_names(names, count)})")
    if len(lines) > 1:
        raise ReadingError(f"{len(lines)} lines pasted: give the {count} readings of one "
                           "touch on one line")
    line = lines[0].strip().strip(_BRACKETS).strip()
    if not line:
        raise ReadingError(f"no joint values: type or paste the {count} readings "
                           f"({_names(names, count)})")
    readings: dict[tuple[str, ...], tuple[tuple[float, ...], _Layout]] = {}
    for layout in _LAYOUTS:
        values = _read(line, layout)
        if values is not None and len(values) == count:  # keyed by text: nan == nan here
            readings.setdefault(tuple(repr(v) for v in values), (values, layout))
    if len(readings) == 1:
        values = next(iter(readings.values()))[0]
        bad = [k for k, v in enumerate(values) if not math.isfinite(v)]
        if bad:
            name = names[bad[0]] if bad[0] < len(names) else f"joint {bad[0] + 1}"
            raise ReadingError(f"{name}: not a finite number")
        return values
    if len(readings) > 1:
        seen = " or ".join(_describe(layout, count) for _, layout in readings.values())
        raise ReadingError(f"ambiguous line: it reads as {seen}; use ';' or tab between the "
                           "values and one decimal mark")
    raise ReadingError(_what_was_seen(line, count, names))


def _read(line: str, layout: _Layout) -> tuple[float, ...] | None:
    """The values of ``line`` in ``layout``, or None where a field is not a number."""
    fields = re.split(layout.pattern, line)
    if fields and fields[-1] == "":
        fields = fields[:-1]  # a trailing separator, as spreadsheets copy
    out = []
    for field in fields:
        other = "," if layout.decimal == "." else "."
        if other in field or (layout.decimal == "," and "," in field
                              and not _DECIMAL_COMMA.fullmatch(field)):
            return None
        try:
            out.append(parse_number(field.replace(",", ".")))
        except ValueError:
            return None
    return tuple(out)


def _describe(layout: _Layout, count: int) -> str:
    mark = "point" if layout.decimal == "." else "comma"
    return f"{count} values separated by {layout.separator} with a decimal {mark}"


def _what_was_seen(line: str, count: int, names: tuple[str, ...]) -> str:
    """The one-line message for a line that no layout reads as ``count`` numbers."""
    seps = [name for name, char in (("tab", "\t"), ("';'", ";"), ("','", ",")) if char in line]
    if not seps and re.search(r"\S\s+\S", line):
        seps = ["spaces"]
    marks = [name for name, char in (("'.'", "."), ("','", ",")) if char in line]
    best = max((_fields(line, layout) for layout in _LAYOUTS), key=len, default=[])
    what = f"seen {len(best)} field(s)"
    if seps:
        what += f" separated by {' and '.join(seps)}"
    if marks:
        what += f", with {' and '.join(marks)} in the numbers"
    bad = [f for f in best if not _is_number(f)]
    if bad:
        what += f"; {bad[0]!r} is not a number"
    hint = ""
    if "','" in seps and "','" in marks and "'.'" not in marks:
        hint = "; with decimal commas, separate the values by ';', tab or spaces"
    return f"expected {count} joint values ({_names(names, count)}): {what}{hint}"


def _fields(line: str, layout: _Layout) -> list[str]:
    fields = re.split(layout.pattern, line)
    return fields[:-1] if fields and fields[-1] == "" else fields


def _is_number(field: str) -> bool:
    for candidate in (field, field.replace(",", ".")):
        try:
            parse_number(candidate)
            return True
        except ValueError:
            continue
    return False


def _names(names: tuple[str, ...], count: int) -> str:
    if len(names) == count and count:
        return f"{names[0]}..{names[-1]}" if count > 2 else ", ".join(names)
    return f"{count} numbers"
