"""Plane touches in measurement files: a ``plane`` id on a touch with no hole; blank plane
cells do not repeat; a hole and a plane on one row, or a blank after a plane touch, are
errors naming the file, line and column."""

import numpy as np
import pytest

from optcal.exceptions import DataError
from optcal.files.measurements import parse_measurements, read_back_readings
from optcal.model.robot import load_robot
from tests.conftest import robot_path

HEADER = "placement,hole,plane,touch,j1,j2,j3,j4,j5,j6"


@pytest.fixture
def p5r():
    return load_robot(robot_path("paper-p5r"))


def _parse(p5r, *rows):
    return parse_measurements("\n".join((HEADER,) + rows) + "\n", p5r, file="d.csv")


def test_plane_rows_and_hole_rows(p5r):
    m = _parse(p5r, "A,1,,1,1,2,3,4,5,6", "A,,,2,1,2,3,4,5,7", "A,,top,3,1,2,3,4,5,8",
               "A,,top,4,1,2,3,4,5,9", "A,2,,5,1,2,3,4,5,1")
    assert list(m.hole) == ["1", "1", "", "", "2"]
    assert list(m.plane) == ["", "", "top", "top", ""]
    assert list(m.is_plane) == [False, False, True, True, False]
    assert [h for _, h, _ in m.groups()] == ["1", "2"]  # plane touches are no hole's
    assert [(pl, f, list(r)) for pl, f, r in m.plane_groups()] == [("A", "top", [2, 3])]


def test_plane_ids_are_text_like_holes(p5r):
    m = _parse(p5r, "A,,1.0,1,1,2,3,4,5,6")
    assert list(m.plane) == ["1"]


def test_hole_and_plane_on_one_row_is_an_error(p5r):
    with pytest.raises(DataError) as err:
        _parse(p5r, "A,1,,1,1,2,3,4,5,6", "A,2,top,2,1,2,3,4,5,6")
    msg = str(err.value)
    assert "d.csv" in msg and "line 3" in msg and "plane" in msg


def test_blank_after_a_plane_touch_is_an_error(p5r):
    with pytest.raises(DataError) as err:
        _parse(p5r, "A,1,,1,1,2,3,4,5,6", "A,,top,2,1,2,3,4,5,6", "A,,,3,1,2,3,4,5,6")
    msg = str(err.value)
    assert "line 4" in msg and "hole" in msg and "do not repeat" in msg


def test_blank_plane_does_not_repeat(p5r):
    m = _parse(p5r, "A,,top,1,1,2,3,4,5,6", "A,3,,2,1,2,3,4,5,6", "A,,,3,1,2,3,4,5,6")
    assert list(m.plane) == ["top", "", ""]
    assert list(m.hole) == ["", "3", "3"]


def test_plane_rows_round_trip(p5r):
    q = np.radians(np.tile([10.0, 20, 30, 40, 50, 60], (3, 1)))
    q[:, 0] = [1.0, 2.0, 3.0]
    m = read_back_readings(p5r, ["A"] * 3, ["1", "", ""], [1, 2, 3], q,
                           plane=["", "top", "top"])
    assert list(m.plane) == ["", "top", "top"] and list(m.hole) == ["1", "", ""]
    assert list(m.subset(np.array([1, 2])).plane) == ["top", "top"]
