"""Checks of captured touches (optcal.capture.checks): readings of the simulated true robot at
the plan's touches, some deliberately wrong."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.capture.checks import (
    FIT_MIN_TOUCHES,
    FLOOR_MM,
    FlagKind,
    Reading,
    Stage,
    check_readings,
)
from optcal.capture.plan import load_capture_plan
from optcal.capture.sources import MisSeat, SimulatedSource
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot


@pytest.fixture(scope="module")
def setup(capture_files):
    robot, plate = load_robot(capture_files.robot), load_plate(capture_files.plate)
    plan = load_capture_plan(capture_files.plan, robot, plate)
    truth = load_robot(capture_files.truth)
    return robot, plate, plan, truth


def readings_of(setup, misseats=(), seed=0):
    robot, plate, plan, truth = setup
    source = SimulatedSource(truth, robot, plate, seed=seed, misseats=misseats)
    return [Reading(t.placement, t.hole, t.touch, t.index, source.read(t, 0))
            for t in plan.touches]


@pytest.fixture(scope="module")
def clean(setup):
    return readings_of(setup)


def test_clean_touches_raise_no_flag(setup, clean):
    robot, plate, _, _ = setup
    report = check_readings(robot, plate, clean)
    assert report.flags == {}
    assert report.fitted == ("A", "B") and report.model is not None
    assert report.limit_mm == pytest.approx(FLOOR_MM)  # 5 sigma of 0.02 mm is below it
    early = check_readings(robot, plate, clean[:FIT_MIN_TOUCHES - 1])
    assert early.model is None and "quick fit starts" in early.note and early.flags == {}
    again = check_readings(robot, plate, list(reversed(clean)))  # order of arrival: no matter
    assert again.flags == {} and again.limit_mm == report.limit_mm


@pytest.mark.parametrize("key", [("A", "2", 3), ("A", "5", 4), ("B", "1", 1), ("B", "6", 5)])
def test_a_touch_one_mm_off_is_flagged_by_the_fit(setup, key):
    robot, plate, _, _ = setup
    readings = readings_of(setup, (MisSeat(key, 1.0),))
    report = check_readings(robot, plate, readings)
    assert list(report.flags) == [key]
    flag = report.flags[key]
    assert flag.kind is FlagKind.BAD_SEAT and flag.stage is Stage.FIT
    assert 0.8 < flag.distance_mm < 1.2 and flag.limit_mm == pytest.approx(FLOOR_MM)
    assert f"hole {key[1]}" in flag.reason and "not seated" in flag.reason
    assert flag.to_dict()["touch"] == key[2]


def test_a_touch_recorded_under_the_wrong_hole_names_the_right_one(setup, clean):
    robot, plate, _, _ = setup
    readings = list(clean)
    k = next(i for i, r in enumerate(readings) if r.key == ("A", "2", 3))
    hole3 = next(r for r in readings if r.key == ("A", "3", 1))
    readings[k] = Reading("A", "2", 3, readings[k].order, hole3.q)
    report = check_readings(robot, plate, readings)
    flag = report.flags[("A", "2", 3)]
    assert list(report.flags) == [("A", "2", 3)]
    assert flag.kind is FlagKind.WRONG_HOLE and flag.better_hole == "3"
    assert "probably recorded under the wrong hole" in flag.reason
    assert flag.distance_mm == pytest.approx(60.0, abs=1.0)  # holes 2 and 3: 60 mm apart
    # before the quick fit the nominal model sees it too
    early = [r for r in readings if r.placement == "A"][:8]
    early[-1] = Reading("A", "1", 9, 99, hole3.q)  # hole 3's reading as a touch of hole 1
    coarse = check_readings(robot, plate, early)
    assert coarse.model is None
    flag = coarse.flags[("A", "1", 9)]
    assert flag.stage is Stage.COARSE and flag.kind is FlagKind.WRONG_HOLE
    assert flag.better_hole == "3"


def test_a_mistyped_reading_is_flagged_on_the_nominal(setup, clean):
    robot, plate, _, _ = setup
    readings = clean[:6]
    q = readings[4].q.copy()
    q[1] += np.radians(5.0)  # 5 deg off on j2: a wrong digit
    readings[4] = Reading(readings[4].placement, readings[4].hole, readings[4].touch,
                          readings[4].order, q)
    report = check_readings(robot, plate, readings)
    assert list(report.flags) == [readings[4].key]
    flag = report.flags[readings[4].key]
    assert flag.stage is Stage.COARSE and flag.kind is FlagKind.BAD_SEAT
    assert flag.distance_mm > 20 and "mistyped" in flag.reason


def test_without_the_plate_each_hole_is_its_own_check(setup):
    robot, _, _, _ = setup
    key = ("B", "4", 3)
    readings = readings_of(setup, (MisSeat(key, 1.0),), seed=1)
    report = check_readings(robot, None, readings)
    assert list(report.flags) == [key] and report.flags[key].stage is Stage.FIT
    # two touches of a hole that disagree: the later one is flagged, not both
    two = [r for r in readings if r.key[:2] != ("B", "4") or r.touch in (1, 3)]
    report = check_readings(robot, None, two)
    assert [k for k in report.flags if k[:2] == ("B", "4")] == [key]
