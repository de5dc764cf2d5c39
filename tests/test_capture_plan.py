"""The plan as capture reads it (optcal.capture.plan)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from optcal.capture.plan import load_capture_plan
from optcal.exceptions import DataError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, robot_path


@pytest.fixture(scope="module")
def robot():
    return load_robot(robot_path("industrial6r"))


def test_the_plan_of_optcal_plan(capture_files, robot):
    plate = load_plate(PLATE_PATH)
    plan = load_capture_plan(capture_files.plan, robot, plate)
    with open(capture_files.plan, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(plan) == len(rows) == 60
    assert len({t.key for t in plan.touches}) == 60
    for touch, row in zip(plan.touches, rows, strict=True):
        assert touch.key == (row["placement"], row["hole"], int(row["touch"]))
        assert touch.q_file == tuple(float(row[f"j{j}"]) for j in range(1, 7))  # exactly
        axis = np.array([float(row[f"axis_{c}"]) for c in "xyz"])
        assert np.allclose(touch.axis, axis, atol=1e-9)  # the nominal FK gives the columns
        assert touch.tilt_deg == pytest.approx(float(row["tilt_deg"]), abs=1e-7)
        assert touch.tilt_deg <= math.degrees(plate.max_tilt) + 1e-6
        assert plan.find(touch.key) is touch
    assert plan.find(("A", "1", 99)) is None


def test_touch_numbers_missing_and_duplicated(tmp_path, robot):
    header = "placement,hole,j1,j2,j3,j4,j5,j6\n"
    path = tmp_path / "plan.csv"
    path.write_text(header + "A,1,0,10,20,0,30,0\nA,,1,10,20,0,30,0\nA,2,2,10,20,0,30,0\n")
    plan = load_capture_plan(path, robot, None)
    assert [t.key for t in plan.touches] == [("A", "1", 1), ("A", "1", 2), ("A", "2", 1)]
    assert plan.touches[0].axis_plate is None and plan.touches[0].tilt_deg is None
    path.write_text("placement,hole,touch,j1,j2,j3,j4,j5,j6\nA,1,1,0,10,20,0,30,0\n"
                    "A,1,1,1,10,20,0,30,0\n")
    with pytest.raises(DataError, match=r"line 3.*planned twice \(also line 2\)"):
        load_capture_plan(path, robot, None)
    path.write_text("placement,hole,touch,j1,j2,j3,j4,j5,j6\nA,1,1.5,0,10,20,0,30,0\n")
    with pytest.raises(DataError, match="not a positive whole number"):
        load_capture_plan(path, robot, None)
    path.write_text("placement,hole,touch,j1,j2,j3,j4,j5,j6\nZ,1,1,0,10,20,0,30,0\n")
    with pytest.raises(DataError, match="placement 'Z' is not in the plate file"):
        load_capture_plan(path, robot, load_plate(PLATE_PATH))
