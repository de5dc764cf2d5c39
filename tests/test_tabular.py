"""Dialects of text tables (separator, decimal mark) and numbers in a dialect."""

import pytest

from optcal.exceptions import DataError
from optcal.files.tabular import (
    Dialect,
    decimal_shown,
    parse_number,
    read_table,
    read_text,
)

HEADER = ["placement", "hole", "touch", "j1", "j2"]


def _text(separator, rows, eol="\n"):
    return eol.join(separator.join(r) for r in [HEADER] + rows) + eol


@pytest.mark.parametrize(("separator", "cells", "expected"), [
    (",", ["A", "1", "1", "-16.5095", "30.25"], Dialect(",", ".")),
    (";", ["A", "1", "1", "-16,5095", "30,25"], Dialect(";", ",")),
    (";", ["A", "1", "1", "-16.5095", "30.25"], Dialect(";", ".")),
    ("\t", ["A", "1", "1", "-16.5095", "30.25"], Dialect("\t", ".")),
    ("\t", ["A", "1", "1", "-16,5095", "30,25"], Dialect("\t", ",")),
    (";", ["A", "1", "1", "-16", "30"], Dialect(";", ".")),  # integers tell nothing
])
def test_the_dialect_is_read(separator, cells, expected):
    assert read_table(_text(separator, [cells]), "f.csv").dialect == expected


def test_dialect_describes_itself():
    assert Dialect(";", ",").describe() == "';' as separator and ',' as decimal mark"
    assert Dialect("\t", ".").describe() == "tab as separator and '.' as decimal mark"


def test_only_numeric_columns_tell_the_decimal_mark():
    text = _text(";", [["A", "1", "1", "-16,5", "3"], ["A", "1.5", "2", "1,25", "2"]])
    with pytest.raises(DataError):
        read_table(text, "f.csv")  # the hole '1.5' contradicts the joints' decimal commas
    assert read_table(text, "f.csv", numeric_columns={"j1", "j2", "touch"}).dialect == \
        Dialect(";", ",")


def test_mixed_decimal_marks_name_both_cells():
    rows = [["A", "1", str(k), "-16,5", "30,25"] for k in range(1, 6)]
    rows[4][4] = "1.5"  # line 6
    with pytest.raises(DataError) as err:
        read_table(_text(";", rows), "f.csv")
    e = err.value
    assert (e.file, e.line, e.column) == ("f.csv", 6, "j2")
    assert "the file uses ';' as separator and ',' as decimal mark" in e.reason
    assert "line 2, column 'j1': '-16,5'" in e.reason and "'1.5'" in e.reason
    assert "\n" not in str(e)


def test_a_header_split_equally_by_two_separators_is_ambiguous():
    with pytest.raises(DataError, match="both by ',' and by ';'") as err:
        read_table("hole,touch;j1\n1,2;3\n", "f.csv")
    assert err.value.line == 1


def test_a_line_with_another_separator_is_named():
    with pytest.raises(DataError, match="separated by ';', the header by ','") as err:
        read_table(_text(",", [["A", "1", "1", "2", "3"]]) + "A;1;2;3;4\n", "f.csv")
    assert err.value.line == 3


def test_decimal_commas_in_a_comma_file_get_a_hint():
    with pytest.raises(DataError, match="decimal commas need ';' or tab") as err:
        read_table(_text(",", [["A", "1", "1", "-16", "5", "30", "25"]]), "f.csv")
    assert err.value.line == 2


def test_records_keep_their_lines_and_quotes():
    text = 'note;hole;j1\n"a;b";1;2,5\n\n"two\nlines";2;3\n'
    table = read_table(text, "f.csv")
    assert table.dialect == Dialect(";", ",")
    assert table.rows == [["a;b", "1", "2,5"], ["two\nlines", "2", "3"]]
    assert table.lines == [2, 4]


@pytest.mark.parametrize(("text", "decimal", "value"), [
    ("-16.5095", ".", -16.5095), ("-16,5095", ",", -16.5095), ("1e-3", ".", 1e-3),
    ("2,5E+2", ",", 250.0), (",5", ",", 0.5), ("7", ",", 7.0), ("+3", ".", 3.0),
])
def test_parse_number(text, decimal, value):
    assert parse_number(text, decimal) == value


@pytest.mark.parametrize(("text", "decimal"), [
    ("1,5", "."), ("1.5", ","), ("1.234,5", ","), ("1_0", "."), ("0x1f", "."), ("", "."),
    ("1,2,3", ","), ("١", "."),
])
def test_parse_number_refuses(text, decimal):
    with pytest.raises(ValueError):
        parse_number(text, decimal)


def test_decimal_shown():
    assert [decimal_shown(c) for c in ("1.5", "-1,5", "12", "abc", "", "1.234,5")] == \
        [".", ",", None, None, None, None]


def test_read_text_encodings(tmp_path):
    text = "hole\tj1\r\n1\t2,5\r\n"
    for encoding, prefix in (("utf-8", b""), ("utf-8", b"\xef\xbb\xbf"), ("utf-16", b"")):
        path = tmp_path / f"{encoding}{len(prefix)}.txt"
        path.write_bytes(prefix + text.encode(encoding))
        assert read_text(path) == text
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"hole,j1\n1,\xe9\n")  # Latin-1
    with pytest.raises(DataError, match="cannot read the file .*UTF-8"):
        read_text(bad)
    with pytest.raises(DataError, match="not found"):
        read_text(tmp_path / "none.csv")
