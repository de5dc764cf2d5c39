"""Measurement files: the seed paper's table, fill-down rules, units, and every malformed case
of the contract (file, 1-based line and column named)."""

import math

import numpy as np
import pandas as pd
import pytest

from optcal.exceptions import DataError
from optcal.files.measurements import (
    load_measurements,
    measurements_frame,
    parse_measurements,
    write_table,
)
from optcal.model.robot import load_robot
from tests.conftest import SEED_TABLE, any_robot_path, robot_path


def _setups(meas):
    """(placement, row indices) of each instrument set-up (point rows), in order."""
    return [(pl, np.flatnonzero(meas.is_point & (meas.placement == pl)))
            for pl in meas.placements() if (meas.is_point & (meas.placement == pl)).any()]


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


# ----------------------------------------------------- files as the shop floor writes them
def _excel(text: str) -> str:
    """The seed table as Excel writes it in a decimal-comma locale: ';' and ','."""
    return text.replace(",", ";").replace(".", ",")


@pytest.mark.parametrize("form", ["excel decimal comma", "semicolon", "tab", "tab comma",
                                  "utf-16 tab", "bom crlf"])
def test_dialects_read_the_same_numbers(form, p5r, tmp_path):
    plain = SEED_TABLE.read_text()
    text, encoding = {
        "excel decimal comma": ("\ufeff" + _excel(plain).replace("\n", ";\r\n"), "utf-8"),
        "semicolon": (plain.replace(",", ";"), "utf-8"),
        "tab": (plain.replace(",", "\t"), "utf-8"),
        "tab comma": (plain.replace(",", "\t").replace(".", ","), "utf-8"),
        "utf-16 tab": (plain.replace(",", "\t").replace("\n", "\r\n"), "utf-16"),
        "bom crlf": ("\ufeff" + plain.replace("\n", "\r\n"), "utf-8"),
    }[form]
    path = tmp_path / "shop floor.csv"
    path.write_bytes(text.encode(encoding))
    m = load_measurements(path, p5r)
    reference = load_measurements(SEED_TABLE, p5r)
    np.testing.assert_array_equal(m.q, reference.q)
    np.testing.assert_array_equal(m.lines, reference.lines)
    assert list(m.hole) == list(reference.hole)
    np.testing.assert_array_equal(m.touch, reference.touch)
    # the table writes back as a plain CSV that reads the same numbers
    write_table(m.table, tmp_path / "back.csv")
    np.testing.assert_array_equal(load_measurements(tmp_path / "back.csv", p5r).q, reference.q)
    assert m.table.loc[0, "j2"] == "-38.20"


def test_an_inconsistent_decimal_mark_is_said_in_one_line(p5r, tmp_path):
    lines = _excel(SEED_TABLE.read_text()).splitlines()
    lines[6] = lines[6].replace("49,8", "49.8")  # line 7: 2;1;18;49.8;-53,7;...
    path = _file(tmp_path, *lines)
    with pytest.raises(DataError) as err:
        load_measurements(path, p5r)
    e = err.value
    assert (e.file, e.line, e.column) == (str(path), 7, "j2")
    assert "uses ';' as separator and ',' as decimal mark" in e.reason
    assert "'49.8'" in e.reason and "missing joint column" not in e.reason


def test_decimal_commas_in_a_comma_separated_file(p5r, tmp_path):
    """Not readable (',' cannot be both), and the error says why."""
    path = _file(tmp_path, HEADER, "1,1,1,2,3,4,5,6", "1,2,1,2,3,4,5,6,5")
    with pytest.raises(DataError, match="decimal commas need ';' or tab") as err:
        load_measurements(path, p5r)
    assert err.value.line == 3


def test_a_mixed_separator_header_is_not_called_a_missing_column(p5r, tmp_path):
    path = _file(tmp_path, "hole;touch;j1,j2,j3,j4,j5,j6", "1;1;1,2,3,4,5,6")
    with pytest.raises(DataError, match="different separator") as err:
        load_measurements(path, p5r)
    assert "missing joint column" not in str(err.value)


def test_every_command_reads_the_excel_dialect(p5r, tmp_path, monkeypatch, capsys):
    """fk and compensate on a ';'/decimal-comma file write exactly what they write for the
    plain file; so does simulate --plan; evaluate --data and identify accept it (the
    commands run in this process, as ``optcal ...`` runs them)."""
    from optcal.cli import main
    from tests.conftest import PLATE_PATH

    monkeypatch.setenv("OPTCAL_NO_PROGRESS", "1")

    def optcal(*args):
        code = main([str(a) for a in args])
        assert code == 0, capsys.readouterr().err

    excel = tmp_path / "excel.csv"
    excel.write_text(_excel(SEED_TABLE.read_text()))
    robot = robot_path("paper-p5r")
    for name, data in (("plain", SEED_TABLE), ("excel", excel)):
        optcal("fk", robot, data, "--out", tmp_path / f"fk_{name}.csv")
        optcal("compensate", robot, robot, data, "--out", tmp_path / f"c_{name}.csv")
    assert (tmp_path / "fk_plain.csv").read_text() == (tmp_path / "fk_excel.csv").read_text()
    assert (tmp_path / "c_plain.csv").read_text() == (tmp_path / "c_excel.csv").read_text()

    data, truth = tmp_path / "data.csv", tmp_path / "true.yaml"
    optcal("simulate", robot, PLATE_PATH, "--out", data, "--truth", truth, "--seed", "2",
           "--placements", "A", "--touches", "3")
    excel_data = tmp_path / "data_excel.csv"
    excel_data.write_text(data.read_text().replace(",", ";").replace(".", ","))
    for name, plan in (("plain", data), ("excel", excel_data)):
        optcal("simulate", robot, PLATE_PATH, "--plan", plan, "--out", tmp_path / f"s_{name}",
               "--truth", tmp_path / f"t_{name}.yaml", "--seed", "3")
    assert (tmp_path / "s_plain").read_text() == (tmp_path / "s_excel").read_text()
    optcal("evaluate", robot, truth, truth, "--plate", PLATE_PATH, "--data", excel_data,
           "--count", "20")
    optcal("identify", robot, excel_data, "--plate", PLATE_PATH, "--out", tmp_path / "cal.yaml")
    assert "calibration" in (tmp_path / "cal.yaml").read_text()


def test_targets_without_hole_in_the_excel_dialect(p5r, tmp_path):
    from optcal.compensate import load_targets

    path = tmp_path / "targets.csv"
    path.write_text("j1;j2;j3;j4;j5;j6;label\r\n64;-38,20;63,80;16,09;90,78;0;home\r\n")
    targets = load_targets(path, p5r)
    assert list(targets.table.columns) == ["j1", "j2", "j3", "j4", "j5", "j6", "label"]
    np.testing.assert_allclose(np.degrees(targets.q[0, 1:]), [-38.2, 63.8, 16.09, 90.78, 0],
                               rtol=0, atol=1e-12)
    assert list(targets.hole) == [""]


# ------------------------------------------------------------------ point measurements
POINTS = ("placement,hole,touch,j1,j2,j3,j4,j5,j6,x,y,z\n"
          "A,1,1,64,-38.20,63.80,16.09,90.78,0,,,\n"
          ",,2,63,-37.80,61.30,19.50,90.78,0,,,\n"
          "T1,,1,10,1,2,3,4,5,-1056.032,542.466,395.448\n"
          ",,2,11,1,2,3,4,5,-1056.5,542,395\n"
          "A,2,1,64,-38.20,63.80,16.09,90.78,0, , ,\n"
          "T2,,1,12,1,2,3,4,5,1,2,3\n")


def test_points_and_touches_in_one_file(p5r):
    m = parse_measurements(POINTS, p5r, "p.csv")
    assert list(m.is_point) == [False, False, True, True, False, True]
    assert list(m.placement) == ["A", "A", "T1", "T1", "A", "T2"]
    assert list(m.hole) == ["1", "1", "", "", "2", ""]
    assert [(pl, h, list(r)) for pl, h, r in m.groups()] == [("A", "1", [0, 1]),
                                                             ("A", "2", [4])]
    assert [(pl, list(r)) for pl, r in _setups(m)] == [("T1", [2, 3]), ("T2", [5])]
    assert m.point[2].tolist() == [-1056.032, 542.466, 395.448]
    assert np.isnan(m.point[[0, 1, 4]]).all()
    assert m.has_point_columns and m.placements() == ["A", "T1", "T2"]
    sub = m.subset(np.array([3, 4]))
    assert list(sub.is_point) == [True, False] and sub.point[0].tolist() == [-1056.5, 542, 395]
    assert list(sub.lines) == [5, 6] and list(sub.hole) == ["", "2"]
    assert _setups(m.subset(m.is_point))[0][0] == "T1"


def test_points_need_no_hole_column(p5r, tmp_path):
    text = ("placement;x;y;z;j1;j2;j3;j4;j5;j6\r\n"
            "T1;-1056,032;542,466;395,448;37,52;-13,51;31,62;30,45;-51,43;86,27\r\n")
    path = tmp_path / "tracker.csv"
    path.write_text(text)
    m = load_measurements(path, p5r)
    assert m.point.tolist() == [[-1056.032, 542.466, 395.448]]
    assert m.groups() == [] and list(m.hole) == [""]
    assert m.q[0, 0] == 37.52


def test_files_without_xyz_have_no_points(p5r):
    m = load_measurements(SEED_TABLE, p5r)
    assert not m.is_point.any() and m.point.shape == (30, 3) and _setups(m) == []
    assert not m.has_point_columns
    # one or two of x, y, z are just other columns
    m = parse_measurements("hole,x,y,j1,j2,j3,j4,j5,j6\n1,a,,1,2,3,4,5,6\n", p5r, "o.csv")
    assert not m.is_point.any()


POINT_HEADER = "placement,hole,j1,j2,j3,j4,j5,j6,x,y,z"
BAD_POINTS = {
    "partial": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,,3"), 2, "y", "x, z given, y empty"),
    "partial z": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,2,"), 2, "z", "z empty"),
    "non-numeric": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,2,3", "T1,,1,2,3,4,5,6,1,b,3"), 3, "y",
                    "not a number"),
    "nan": ((POINT_HEADER, "T1,,1,2,3,4,5,6,nan,2,3"), 2, "x", "finite"),
    "inf": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,2,-inf"), 2, "z", "finite"),
    "touch in a point placement": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,2,3",
                                    ",1,1,2,3,4,5,6,,,"), 3, "x", "one kind only"),
    "point in a touch placement": ((POINT_HEADER, "A,1,1,2,3,4,5,6,,,",
                                    "A,,1,2,3,4,5,6,1,2,3"), 3, "x", "one kind only"),
    "touch without a hole column": (("placement,j1,j2,j3,j4,j5,j6,x,y,z",
                                     "T1,1,2,3,4,5,6,1,2,3", "A,1,2,3,4,5,6,,,"), 1, "hole",
                                    "line 3 is a touch"),
    "blank hole on a touch after points": ((POINT_HEADER, "T1,,1,2,3,4,5,6,1,2,3",
                                            "A,,1,2,3,4,5,6,,,"), 3, "hole", "blank hole"),
}


@pytest.mark.parametrize("case", list(BAD_POINTS))
def test_malformed_points_name_file_line_and_column(case, p5r, tmp_path):
    lines, line, column, words = BAD_POINTS[case]
    path = _file(tmp_path, *lines)
    with pytest.raises(DataError) as err:
        load_measurements(path, p5r)
    e = err.value
    assert (e.file, e.line, e.column) == (str(path), line, column)
    assert words in e.reason, e.reason
    assert "\n" not in str(e)


def test_a_plate_checks_touch_holes_only(p5r, plate):
    m = parse_measurements(POINTS, p5r, "p.csv", plate=plate)
    assert m.is_point.sum() == 3


def test_make_measurements_is_the_one_factory(p5r):
    from optcal.files.measurements import make_measurements

    q = np.arange(12.0).reshape(2, 6)
    m = make_measurements(q, "T1", point=[[1, 2, 3], [4.5, 5, 6]], robot=p5r)
    assert list(m.placement) == ["T1", "T1"] and not m.has_placement
    assert list(m.is_point) == [True, True] and list(m.hole) == ["", ""]
    assert list(m.lines) == [2, 3] and np.isnan(m.touch).all()
    assert list(m.table.columns) == ["placement", "hole", "touch", *p5r.joint_names,
                                     "x", "y", "z"]
    assert m.table["x"].tolist() == ["1", "4.5"]
    assert float(m.table.loc[1, "j2"]) == pytest.approx(np.degrees(7.0), rel=1e-15)
    touches = make_measurements(q, ["A", "B"], ["1", "2"], touch=[1, 1])
    assert not touches.is_point.any() and touches.joint_columns == tuple(
        f"q{i}" for i in range(1, 7))
    assert [h for _, h, _ in touches.groups()] == ["1", "2"]
    with pytest.raises(DataError, match="hole has 1 rows"):
        make_measurements(q, "A", ["1"])
    with pytest.raises(DataError, match="three finite coordinates"):
        make_measurements(q, "A", point=[[1, 2, np.nan], [np.nan] * 3])
    # the old positional construction still works, the point defaulting to touches
    from optcal.files.measurements import Measurements

    old = Measurements("f", m.placement, m.hole, m.touch, m.q, m.lines, m.table,
                       m.joint_columns, False)
    assert old.point.shape == (2, 3) and not old.is_point.any()


@pytest.mark.parametrize(("lines", "words"), [
    ((HEADER, '1,1,"1,5",2,3,4,5,6'), "a decimal comma needs ';' or tab"),
    ((HEADER.replace(",", ";"), "1;1;1.234,5;2;3;4;5;6"), "thousands separators"),
])
def test_numbers_that_cannot_be_read_say_why(lines, words, p5r, tmp_path):
    with pytest.raises(DataError, match=words) as err:
        load_measurements(_file(tmp_path, *lines), p5r)
    assert (err.value.line, err.value.column) == (2, "j1")
