"""Measurement files: the seed paper's table, fill-down rules, units, and every malformed case
of the contract (file, 1-based line and column named)."""

import math

import numpy as np
import pandas as pd
import pytest

from optcal.exceptions import DataError
from optcal.measurements import (
    load_measurements,
    measurements_frame,
    parse_measurements,
    write_table,
)
from optcal.robot import load_robot
from tests.conftest import SEED_TABLE, any_robot_path, robot_path


@pytest.fixture
def p5r():
    return load_robot(robot_path("paper-p5r"))


def test_seed_table(p5r):
    m = load_measurements(SEED_TABLE, p5r)
    assert len(m) == 30
    assert m.joint_columns == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert not m.has_placement and set(m.placement) == {"A"}
    groups = m.groups()
    assert [h for _, h, _ in groups] == ["1", "2", "3", "4", "5", "6"]
    assert all(len(rows) == 5 for _, _, rows in groups)
    assert list(m.hole) == [str(h) for h in range(1, 7) for _ in range(5)]
    np.testing.assert_array_equal(m.touch, np.tile(np.arange(1, 6), 6))
    np.testing.assert_array_equal(m.lines, np.arange(2, 32))
    # first row: 64,-38.20,63.80,16.09,90.78,0 (j1 in mm, the rest in deg)
    assert m.q[0, 0] == 64.0
    np.testing.assert_allclose(m.q[0, 1:], np.radians([-38.20, 63.80, 16.09, 90.78, 0]),
                               rtol=0, atol=1e-15)
    raw = pd.read_csv(SEED_TABLE)
    np.testing.assert_array_equal(m.q[:, 0], raw["j1"].to_numpy())
    np.testing.assert_allclose(np.degrees(m.q[:, 1:]), raw[[f"j{i}" for i in range(2, 7)]],
                               rtol=0, atol=1e-12)
    # the table keeps every column as text, blanks included
    assert list(m.table.columns) == list(raw.columns)
    assert m.table["hole"].tolist()[:2] == ["1", ""]


def test_q_columns_are_accepted(p5r):
    text = SEED_TABLE.read_text().replace("j1,j2,j3,j4,j5,j6", "q1,q2,q3,q4,q5,q6")
    m = parse_measurements(text, p5r, "q.csv")
    assert m.joint_columns == tuple(f"q{i}" for i in range(1, 7))
    np.testing.assert_array_equal(m.q, load_measurements(SEED_TABLE, p5r).q)


def test_placements_fill_down_and_other_columns(p5r):
    text = ("placement,hole,touch,note,j1,j2,j3,j4,j5,j6\n"
            "A,1,1,x,1,2,3,4,5,6\n"
            ",,2,,1,2,3,4,5,6\n"
            ",2,1,,1,2,3,4,5,6\n"
            "B,1.0,1,,1,2,3,4,5,6\n"
            ",,2,,1,2,3,4,5,6\n")
    m = parse_measurements(text, p5r, "pl.csv")
    assert m.has_placement
    assert list(m.placement) == ["A", "A", "A", "B", "B"]
    assert list(m.hole) == ["1", "1", "2", "1", "1"]
    assert [(pl, h, list(r)) for pl, h, r in m.groups()] == [
        ("A", "1", [0, 1]), ("A", "2", [2]), ("B", "1", [3, 4])]
    sub = m.subset(np.array([3, 4]))
    assert list(sub.placement) == ["B", "B"] and list(sub.lines) == [5, 6]


def test_rad_robot_reads_radians():
    p5r = load_robot(robot_path("paper-p5r"))
    text = "hole,j1,j2,j3,j4,j5,j6\n1,10,0.5,0,0,0,0\n"
    deg = parse_measurements(text, p5r, "d.csv")
    assert deg.q[0, 0] == 10.0 and deg.q[0, 1] == pytest.approx(math.radians(0.5))
    rad_robot = load_robot(any_robot_path("mixed_prismatic"))
    text = "hole,r1,r2,lift,r4,r5,r6\n1,0.5,0,10,0,0,0\n"
    assert parse_measurements(text, rad_robot, "r.csv").q[0, 0] == 0.5


def test_write_table_round_trips_exactly(p5r, tmp_path):
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, (20, 6)) * np.array([300, 3, 3, 3, 3, 3])
    frame = measurements_frame(p5r, ["A"] * 20, [str(1 + k % 6) for k in range(20)],
                               np.arange(1, 21), q, extra={"x": rng.normal(size=20)})
    write_table(frame, tmp_path / "t.csv")
    m = load_measurements(tmp_path / "t.csv", p5r)
    np.testing.assert_array_equal(m.q[:, 0], q[:, 0])
    np.testing.assert_allclose(m.q, q, rtol=1e-15, atol=0)
    back = pd.read_csv(tmp_path / "t.csv")
    np.testing.assert_array_equal(back["x"].to_numpy(), frame["x"].to_numpy())
    np.testing.assert_array_equal(back[list(p5r.joint_names)].to_numpy(),
                                  frame[list(p5r.joint_names)].to_numpy())


HEADER = "hole,touch,j1,j2,j3,j4,j5,j6"


def _file(tmp_path, *lines):
    path = tmp_path / "bad data.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


# case -> (lines of the file, expected line, expected column, words of the reason)
BAD = {
    "missing joint column": ((HEADER.replace(",j4", ""), "1,1,1,2,3,5,6"), 1, "j4", "missing"),
    "non-numeric": ((HEADER, "1,1,1,2,3,4,5,6", "", ",2,1,2,x3,4,5,6"), 4, "j3", "not a number"),
    "empty": ((HEADER, "1,1,1,2,3,4,5,6", ",2,1,2,3,,5,6"), 3, "j4", "empty"),
    "blank cell of spaces": ((HEADER, "1,1,1,2,3,4,5,   "), 2, "j6", "empty"),
    "short row": ((HEADER, "1,1,1,2,3,4,5"), 2, "j6", "empty"),
    "nan": ((HEADER, "", "", "1,1,1,2,3,4,nan,6"), 4, "j5", "finite"),
    "NaN": ((HEADER, "1,1,NaN,2,3,4,5,6"), 2, "j1", "finite"),
    "inf": ((HEADER, "1,1,1,2,3,4,5,6", "1,2,1,inf,3,4,5,6"), 3, "j2", "finite"),
    "-Infinity": ((HEADER, "1,1,1,2,3,4,5,-Infinity"), 2, "j6", "finite"),
    "overflow": ((HEADER, "1,1,1e999,2,3,4,5,6"), 2, "j1", "finite"),
    "underscore": ((HEADER, "1,1,1_0,2,3,4,5,6"), 2, "j1", "not a number"),
    "duplicated column": (("hole,touch,j1,j2,j3,j3,j4,j5,j6", "1,1,1,2,3,3,4,5,6"), 1, "j3",
                          "duplicated"),
    "duplicated other column": (("hole,note,touch,note,j1,j2,j3,j4,j5,j6",
                                 "1,a,1,b,1,2,3,4,5,6"), 1, "note", "duplicated"),
    "blank first hole": ((HEADER, "", ",1,1,2,3,4,5,6"), 3, "hole", "blank hole"),
    "blank hole on a new placement": (("placement," + HEADER, "A,1,1,1,2,3,4,5,6",
                                       "B,,1,1,2,3,4,5,6"), 3, "hole", "blank hole"),
    "no hole column": (("touch,j1,j2,j3,j4,j5,j6", "1,1,2,3,4,5,6"), 1, "hole", "hole"),
    "bad touch": ((HEADER, "1,first,1,2,3,4,5,6"), 2, "touch", "touch"),
    "quoted cell over two lines": (("note," + HEADER, '"two\nlines",1,1,1,2,3,4,5,6',
                                    "x,1,2,1,2,3,4,5,z"), 4, "j6", "not a number"),
    "too many fields": ((HEADER, "1,1,1,2,3,4,5,6", "1,2,1,2,3,4,5,6,7"), 3, None, "fields"),
    "unterminated quote": ((HEADER, '1,1,"1,2,3,4,5,6'), 2, None, "CSV"),
    "header only": ((HEADER,), 2, None, "no data"),
    "blank header": (("", HEADER, "1,1,1,2,3,4,5,6"), 1, None, "header"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_files_name_file_line_and_column(case, p5r, tmp_path):
    lines, line, column, words = BAD[case]
    path = _file(tmp_path, *lines)
    with pytest.raises(DataError) as err:
        load_measurements(path, p5r)
    e = err.value
    assert (e.file, e.line, e.column) == (str(path), line, column)
    assert words in e.reason
    message = str(e)
    assert message.startswith(str(path)) and f"line {line}" in message
    assert "\n" not in message
    if column is not None:
        assert f"column '{column}'" in message


def test_hole_not_in_plate(p5r, plate, tmp_path):
    path = _file(tmp_path, HEADER, "1,1,1,2,3,4,5,6", "", "7,1,1,2,3,4,5,6")
    with pytest.raises(DataError, match="hole '7' is not in the plate") as err:
        load_measurements(path, p5r, plate=plate)
    assert (err.value.line, err.value.column) == (4, "hole")
    # without the plate any hole id is fine
    assert list(load_measurements(path, p5r).hole) == ["1", "7"]


def test_empty_and_missing_files(p5r, tmp_path):
    with pytest.raises(DataError, match="not found"):
        load_measurements(tmp_path / "none.csv", p5r)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DataError, match="empty"):
        load_measurements(empty, p5r)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\xfa")
    with pytest.raises(DataError, match="cannot read"):
        load_measurements(binary, p5r)


def test_bom_and_crlf_and_trailing_commas(p5r, tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes(("\ufeff" + HEADER + ",\r\n1,1,1,2,3,4,5,6,\r\n\r\n,2,1,2,3,4,5,x,\r\n")
                     .encode("utf-8"))
    with pytest.raises(DataError) as err:
        load_measurements(path, p5r)
    assert (err.value.line, err.value.column) == (4, "j6")
    path.write_bytes(("\ufeff" + HEADER + ",\r\n1,1,1,2,3,4,5,6,\r\n").encode("utf-8"))
    m = load_measurements(path, p5r)
    assert m.q[0, 0] == 1.0 and list(m.lines) == [2]
