"""Tables as the shop floor writes them: the separator and the decimal mark of a text table.

A measurement or plan file is CSV in the contract, but the same table also arrives as Excel
writes it in a decimal-comma locale (``;`` between cells, ``-16,5095``), as a tab-separated
paste from a pendant export, in UTF-16 ("Unicode text"), with a BOM and CRLF line ends.

- The separator is read from the header line: the one of ``,`` ``;`` tab that splits it into
  the most cells (a tie between two of them is an error).
- The decimal mark is ``.`` for a ``,``-separated table. For ``;`` or tab it is what the
  numeric cells show: ``,`` when they hold decimal commas, ``.`` when they hold decimal
  points (integers say nothing); a table showing both is an error naming both cells.
- ``parse_number`` reads one cell in a dialect (``optcal.capture.readings`` reads one pasted
  line of joint values with it).

Errors are ``DataError`` naming the file, the 1-based line and the column.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optcal.exceptions import DataError

SEPARATORS = (",", ";", "\t")
_NAMES = {",": "','", ";": "';'", "\t": "tab", " ": "spaces", ".": "'.'"}

_DIGITS = r"(\d+({m}\d*)?|{m}\d+)([eE][+-]?\d+)?"
_POINT_NUMBER = re.compile(r"[+-]?" + _DIGITS.format(m=r"\."), re.ASCII)
_COMMA_NUMBER = re.compile(r"[+-]?" + _DIGITS.format(m=","), re.ASCII)
_NON_FINITE = re.compile(r"[+-]?(inf|infinity|nan)", re.ASCII | re.IGNORECASE)


def _name(mark: str) -> str:
    return _NAMES.get(mark, repr(mark))


@dataclass(frozen=True)
class Dialect:
    """How a table is written: ``separator`` (``,`` ``;`` or tab) and ``decimal`` (``.`` or
    ``,``)."""

    separator: str = ","
    decimal: str = "."

    def describe(self) -> str:
        """E.g. "';' as separator and ',' as decimal mark"."""
        return f"{_name(self.separator)} as separator and {_name(self.decimal)} as decimal mark"


PLAIN_CSV = Dialect(",", ".")


@dataclass(frozen=True)
class Table:
    """A text table: the header (stripped names), the data records (each padded to the
    header's width) and the 1-based file line each record starts on, in ``dialect``."""

    dialect: Dialect
    header: list[str]
    rows: list[list[str]]
    lines: list[int]


def parse_number(text: str, decimal: str = ".") -> float:
    """A decimal number as written in a cell (no ``_``, hex, thousands separators or
    non-ASCII digits), with ``decimal`` (``.`` or ``,``) as decimal mark.

    Raises ValueError for anything else; ``nan``/``inf`` (and overflowing numbers) parse to
    non-finite floats, which callers reject with their own message."""
    pattern = _COMMA_NUMBER if decimal == "," else _POINT_NUMBER
    if pattern.fullmatch(text):
        return float(text.replace(",", "."))
    if _NON_FINITE.fullmatch(text):
        return float(text)
    raise ValueError(text)


def parse_column(cells: list[str], decimal: str = ".") -> np.ndarray | None:
    """The finite numbers (k,) of a column of cells, each as ``parse_number`` reads it, in one
    vectorised pass; None when any cell is not such a number (the caller then reads the cells
    one by one, to name the first bad one)."""
    pattern = (_COMMA_NUMBER if decimal == "," else _POINT_NUMBER).pattern
    column = [c.strip() for c in cells]
    joined = "\n".join(column)
    if not re.fullmatch(f"(?:{pattern})(?:\n(?:{pattern}))*", joined, re.ASCII):
        return None
    if decimal == ",":
        column = [c.replace(",", ".") for c in column]
    values = np.array(column, dtype=float)
    return values if np.all(np.isfinite(values)) else None


def decimal_shown(cell: str) -> str | None:
    """The decimal mark a cell shows (``.`` or ``,``), or None (an integer, text, empty)."""
    if "." in cell and _POINT_NUMBER.fullmatch(cell):
        return "."
    if "," in cell and _COMMA_NUMBER.fullmatch(cell):
        return ","
    return None


def read_text(path: str | Path, what: str = "file") -> str:
    """The text of a table file: UTF-16 when it starts with a UTF-16 BOM (Excel's "Unicode
    text"), else UTF-8 with or without a BOM. Raises DataError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), f"{what} not found")
    try:
        data = path.read_bytes()
        if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
            return data.decode("utf-16")
        return data.decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(str(path), f"cannot read the {what} (not UTF-8 or UTF-16 text: save it "
                        f"as 'CSV UTF-8'; {exc})") from None


def _first_record(text: str, separator: str) -> list[str] | None:
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=separator, strict=True)
    try:
        return next(reader)
    except (StopIteration, csv.Error):
        return None


def sniff_separator(text: str, file: str = "<data>") -> str:
    """The separator of a table, from its header line: the one of ``,`` ``;`` tab that
    splits it into the most cells (``,`` when none splits it). Raises DataError when two
    split it equally."""
    counts = {}
    for separator in SEPARATORS:
        record = _first_record(text, separator)
        counts[separator] = 0 if record is None else len(record)
    best = max(counts.values())
    if best <= 1:
        return ","
    tied = [s for s, c in counts.items() if c == best]
    if len(tied) > 1:
        raise DataError(file, f"the header is split into {best} columns both by "
                        f"{_name(tied[0])} and by {_name(tied[1])}: use one separator",
                        line=1)
    return tied[0]


def _read_header(text: str, separator: str, file: str) -> list[str]:
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=separator, strict=True)
    try:
        header = next(reader)
    except StopIteration:
        raise DataError(file, "the file is empty", line=1) from None
    except csv.Error as exc:
        raise DataError(file, f"not a valid CSV header ({exc})", line=1) from None
    header = [h.strip() for h in header]
    if not any(header):
        raise DataError(file, "the first line must be a header", line=1)
    seen: set[str] = set()
    for h in header:
        if h == "":
            continue
        if h in seen:
            raise DataError(file, "duplicated column", line=1, column=h)
        seen.add(h)
    return header


def _other_separator(record: list[str], dialect_separator: str, width: int) -> str | None:
    """The separator a one-cell record is written with instead, if any (3 cells or more)."""
    if width < 2 or len([c for c in record if c.strip()]) != 1:
        return None
    cell = next(c for c in record if c.strip())
    for separator in SEPARATORS:
        if separator != dialect_separator and len(cell.split(separator)) >= min(width, 3):
            return separator
    return None


def _records(text: str, separator: str, file: str, width: int
             ) -> tuple[list[list[str]], list[int]]:
    """Data records after the header, each with the 1-based file line it starts on (quoted
    cells may span lines; fully blank lines are dropped without shifting the count)."""
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=separator, strict=True)
    rows: list[list[str]] = []
    lines: list[int] = []
    previous = 0
    try:
        for record in reader:
            start, previous = previous + 1, reader.line_num
            if start == 1:
                continue  # the header
            if all(cell.strip() == "" for cell in record):
                continue
            other = _other_separator(record, separator, width)
            if other is not None:
                raise DataError(file, f"this line is separated by {_name(other)}, the header "
                                f"by {_name(separator)}", line=start)
            if len(record) > width:
                if any(cell.strip() for cell in record[width:]):
                    hint = (" (numbers with decimal commas need ';' or tab between the cells)"
                            if separator == "," else "")
                    raise DataError(file, f"{len(record)} fields, the header has {width}"
                                    + hint, line=start)
                record = record[:width]
            rows.append(record + [""] * (width - len(record)))
            lines.append(start)
    except csv.Error as exc:
        raise DataError(file, f"not a valid CSV table ({exc})", line=previous + 1) from None
    return rows, lines


def sniff_decimal(separator: str, header: list[str], rows: list[list[str]], lines: list[int],
                  file: str = "<data>", numeric_columns: Collection[str] | None = None) -> str:
    """The decimal mark of a table's numbers (``.`` or ``,``): ``.`` for a ``,``-separated
    table, else the mark the cells of ``numeric_columns`` (default: every column) show.
    Raises DataError naming the first cell that contradicts an earlier one."""
    if separator == ",":
        return "."
    positions = [k for k, name in enumerate(header)
                 if name and (numeric_columns is None or name in numeric_columns)]
    first: tuple[str, int, str, str] | None = None  # mark, line, column, cell
    for row, line in zip(rows, lines, strict=True):
        for k in positions:
            cell = row[k].strip()
            mark = decimal_shown(cell)
            if mark is None:
                continue
            if first is None:
                first = (mark, line, header[k], cell)
            elif mark != first[0]:
                seen = Dialect(separator, first[0]).describe()
                raise DataError(file, f"the file uses {seen} (line {first[1]}, column "
                                f"'{first[2]}': {first[3]!r}), but this cell has {cell!r}",
                                line=line, column=header[k])
    return "." if first is None else first[0]


def read_table(text: str, file: str = "<data>",
               numeric_columns: Collection[str] | None = None) -> Table:
    """Header and records of a table's text in its own dialect (``Table.dialect``, found as
    the module docstring says). Raises DataError
    (file, line, column) on an empty file, a bad or duplicated header, a record wider than
    the header, a record written with another separator, or mixed decimal marks."""
    if not text.strip():
        raise DataError(file, "the file is empty", line=1)
    separator = sniff_separator(text, file)
    header = _read_header(text, separator, file)
    rows, lines = _records(text, separator, file, len(header))
    decimal = sniff_decimal(separator, header, rows, lines, file, numeric_columns)
    return Table(Dialect(separator, decimal), header, rows, lines)
