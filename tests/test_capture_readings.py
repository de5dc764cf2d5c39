"""Joint readings typed or pasted on the capture page (optcal.capture.readings)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from optcal.capture.readings import ReadingError, check_joint_values, parse_joint_text

NAMES = ("j1", "j2", "j3", "j4", "j5", "j6")


@pytest.mark.parametrize("text, expected", [
    ("-16.5095,30.25,0,1,2,3", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),
    ("-16,5095;30,25;0;1;2;3", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),  # Excel, German locale
    ("-16.5095;30.25;0;1;2;3;", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),  # trailing separator
    ("-16,5095\t30,25\t0\t1\t2\t3", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),  # a pendant export
    ("-16.5095\t30.25\t0\t1\t2\t3\n", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),
    ("  -16.5095  30.25 0 1 2 3 ", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),
    ("-16,5095 30,25 0 1 2 3", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),
    ("[-16.5095, 30.25, 0, 1, 2, 3]", (-16.5095, 30.25, 0.0, 1.0, 2.0, 3.0)),  # URScript list
    ("1e1, -2.5E-1, +3, .5, 5., 6", (10.0, -0.25, 3.0, 0.5, 5.0, 6.0)),
])
def test_layouts_that_read_one_way(text, expected):
    assert parse_joint_text(text, 6, NAMES) == expected


@pytest.mark.parametrize(("text", "n", "values"), [
    ("-16,5095;30,25", 2, (-16.5095, 30.25)),
    ("-16.5, 30.25", 2, (-16.5, 30.25)),
    ("-16.5,30.25", 2, (-16.5, 30.25)),
    ("-16,5 30,25", 2, (-16.5, 30.25)),
    ("-16,5\t30,25\t", 2, (-16.5, 30.25)),
    ("1;2;3;", 3, (1.0, 2.0, 3.0)),
    ("  [0.1, 0.2, 0.3] ", 3, (0.1, 0.2, 0.3)),
    ("1,5,2,5", 4, (1.0, 5.0, 2.0, 5.0)),
    ("1,5", 1, (1.5,)),
    ("64 -38,2 63,8 16,09 90,78 0", 6, (64, -38.2, 63.8, 16.09, 90.78, 0)),
])
def test_any_count_of_values(text, n, values):
    assert parse_joint_text(text, n) == values


@pytest.mark.parametrize(("text", "n", "words"), [
    ("1,5,2,5", 2, "seen 4 field(s)"),
    ("1,2,3", 2, "expected 2 joint values"),
    ("1;x;3", 3, "'x' is not a number"),
    ("1,5;2.5", 2, "with '.' and ','"),
    ("1 inf", 2, "not a finite number"),
    ("[]", 2, "no joint values"),
    ("1;;3", 3, "'' is not a number"),
    ("1.234,5 2", 2, "'5 2' is not a number"),
])
def test_any_count_refused_in_one_line(text, n, words):
    with pytest.raises(ReadingError) as err:
        parse_joint_text(text, n)
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("text, count, words", [
    ("1,5,2,5,3,5,4,5,5,5,6,5", 6, ["expected 6 joint values (j1..j6)", "12 field(s)",
                                     "separated by ','", "separate the values by ';'"]),
    ("1;2;3;4;5", 6, ["expected 6 joint values", "seen 5 field(s) separated by ';'"]),
    ("1;2;x;4;5;6", 6, ["'x' is not a number"]),
    ("1 ,2", 2, ["ambiguous line", "separated by ','", "separated by spaces with a decimal "
                 "comma"]),
    ("1;nan;3;4;5;6", 6, ["j2: not a finite number"]),
    ("1;1e999;3;4;5;6", 6, ["j2: not a finite number"]),
    ("", 6, ["no joint values"]),
    ("1;2;3;4;5;6\n1;2;3;4;5;6", 6, ["2 lines pasted"]),
    ("1, 2,5", 2, ["expected 2 joint values", "3 field(s)"]),  # "1," is no decimal comma
])
def test_lines_that_cannot_be_read_say_what_was_seen(text, count, words):
    with pytest.raises(ReadingError) as err:
        parse_joint_text(text, count, NAMES[:count])
    message = str(err.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


@given(st.lists(st.floats(-400, 400, allow_nan=False), min_size=6, max_size=6),
       st.sampled_from([";", "\t", " ", "  "]), st.booleans())
def test_any_separator_and_decimal_mark_round_trips(values, separator, comma):
    values = [round(v, 6) for v in values]
    text = separator.join(repr(v).replace(".", ",") if comma else repr(v) for v in values)
    assert parse_joint_text(text, 6, NAMES) == tuple(values)


@given(st.text(max_size=60))
def test_any_text_gives_six_floats_or_a_one_line_error(text):
    try:
        values = parse_joint_text(text, 6, NAMES)
    except ReadingError as exc:
        assert "\n" not in str(exc)
    else:
        assert len(values) == 6 and all(math.isfinite(v) for v in values)


def test_json_lists_are_checked():
    assert check_joint_values([1, 2.5, -3, 0, 0, 1e-3], 6, NAMES) == (1.0, 2.5, -3.0, 0.0,
                                                                      0.0, 0.001)
    for bad, word in (([1, 2, 3], "got 3"), ("1;2", "must be a list"),
                      ([1, 2, 3, 4, 5, float("nan")], "j6"), ([1, 2, 3, 4, True, 6], "j5"),
                      ([1, 2, "3", 4, 5, 6], "j3"), ([1, 2, 3, 4, 5, float("inf")], "finite")):
        with pytest.raises(ReadingError, match=word):
            check_joint_values(bad, 6, NAMES)
