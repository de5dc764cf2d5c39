"""Dialects of text tables (separator, decimal mark), numbers in a dialect, and one pasted
line of joint readings."""

import pytest

from optcal.exceptions import DataError
from optcal.files.tabular import (
    Dialect,
    decimal_shown,
    parse_number,
    parse_reading,
    read_table,
    read_text,
    sniff,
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
def test_sniff(separator, cells, expected):
    assert sniff(_text(separator, [cells]), "f.csv") == expected


def test_dialect_describes_itself():
    assert Dialect(";", ",").describe() == "';' as separator and ',' as decimal mark"
    assert Dialect("\t", ".").describe() == "tab as separator and '.' as decimal mark"


def test_only_numeric_columns_tell_the_decimal_mark():
    text = _text(";", [["A", "1", "1", "-16,5", "3"], ["A", "1.5", "2", "1,25", "2"]])
    with pytest.raises(DataError):
        sniff(text, "f.csv")  # the hole '1.5' contradicts the joints' decimal commas
    assert sniff(text, "f.csv", numeric_columns={"j1", "j2", "touch"}) == Dialect(";", ",")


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


# ------------------------------------------------------------------ one pasted reading
@pytest.mark.parametrize(("text", "n", "values"), [
    ("-16,5095;30,25", 2, [-16.5095, 30.25]),
    ("-16.5 30.25", 2, [-16.5, 30.25]),
    ("-16.5, 30.25", 2, [-16.5, 30.25]),
    ("-16.5,30.25", 2, [-16.5, 30.25]),
    ("-16,5 30,25", 2, [-16.5, 30.25]),
    ("-16,5\t30,25\t", 2, [-16.5, 30.25]),
    ("-16.5\t30.25", 2, [-16.5, 30.25]),
    ("1;2;3;", 3, [1.0, 2.0, 3.0]),
    ("  [0.1, 0.2, 0.3] ", 3, [0.1, 0.2, 0.3]),
    ("1,5,2,5", 4, [1.0, 5.0, 2.0, 5.0]),
    ("1,5", 1, [1.5]),
    ("64 -38,2 63,8 16,09 90,78 0", 6, [64, -38.2, 63.8, 16.09, 90.78, 0]),
])
def test_parse_reading(text, n, values):
    assert parse_reading(text, n) == values


@pytest.mark.parametrize(("text", "n", "words"), [
    ("1,5,2,5", 2, "ambiguous"),
    ("1,2,3", 2, "expected 2 joint values, got 3"),
    ("1;2", 3, "expected 3 joint values, got 2"),
    ("1;x;3", 3, "value 2 of 3 ('x') is not a number"),
    ("1,5;2.5", 2, "mixes ',' and '.'"),
    ("1 nan", 2, "not finite"),
    ("1 inf", 2, "not finite"),
    ("", 2, "empty"),
    ("[]", 2, "empty"),
    ("1;;3", 3, "value 2 of 3 is empty"),
    ("1\n2", 2, "one line"),
    ("1.234,5 2", 2, "not a number"),
])
def test_parse_reading_refuses(text, n, words):
    with pytest.raises(DataError) as err:
        parse_reading(text, n, source="pasted reading")
    assert words in str(err.value)
    assert str(err.value).startswith("pasted reading: ")
    assert "\n" not in str(err.value)
