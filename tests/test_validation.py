import warnings

import numpy as np
import pytest

from optcal.hole_spacing import (
    ValidationWarning,
    hole_centres,
    leave_one_hole_out,
    spacing_figures,
    validate,
)
from optcal.identify.paper_method import identify_paper
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from tests.conftest import robot_path
from tests.sim_data import simulated


@pytest.fixture(scope="module")
def exact(plate_module):
    """paper-p5r, industrial errors, zero noise: the truth sees the spacing exactly."""
    nominal = load_robot(robot_path("paper-p5r"))
    truth, exp, meas = simulated(nominal, plate_module, 21, seat_noise=0.0, joint_noise=0.0)
    return nominal, truth, meas


@pytest.fixture(scope="module")
def plate_module():
    from optcal.files.plate import load_plate
    from tests.conftest import PLATE_PATH
    return load_plate(PLATE_PATH)


def test_truth_sees_the_spacing_exactly_and_the_nominal_does_not(exact, plate_module):
    nominal, truth, meas = exact
    result = validate(nominal, truth, meas, plate_module)
    doc = result.to_dict()
    assert len(doc["pairs"]) == 2 * 7  # 7 adjacent pairs per placement
    assert {(p["hole_a"], p["hole_b"]) for p in doc["pairs"]} == {
        ("1", "2"), ("2", "3"), ("4", "5"), ("5", "6"), ("1", "4"), ("2", "5"), ("3", "6")}
    for row in doc["pairs"]:
        assert row["spacing_mm"] in (40.0, 60.0)
        assert row["after_third_mm"] < 1e-6 and row["after_mean_mm"] < 1e-6
    s = doc["summary"]
    assert s["after_third"]["max"] < 1e-6
    assert s["before_third"]["mean"] > 0.05 and s["before_mean"]["mean"] > 0.05
    assert s["before_third"]["max"] >= s["before_third"]["mean"]
    assert s["leave_one_out_after"] is None
    assert "1-2" in result.table()


def test_figure_is_computed_as_the_paper_does(exact, plate_module):
    nominal, _, meas = exact
    figures = spacing_figures(nominal, meas, plate_module)
    pair = next(p for p in figures.pairs if p.key == ("B", "2", "5"))
    pos = sphere_positions(nominal, meas.q)
    rows_2 = np.flatnonzero((meas.placement == "B") & (meas.hole == "2"))
    rows_5 = np.flatnonzero((meas.placement == "B") & (meas.hole == "5"))
    third = np.linalg.norm(pos[rows_5[2]] - pos[rows_2[2]])
    mean = np.linalg.norm(pos[rows_5].mean(0) - pos[rows_2].mean(0))
    assert pair.spacing_mm == 40.0
    assert pair.third_mm == pytest.approx(abs(third - 40.0), abs=1e-12)
    assert pair.mean_mm == pytest.approx(abs(mean - 40.0), abs=1e-12)
    assert figures.third.mean == pytest.approx(np.mean([p.third_mm for p in figures.pairs]))


def test_touch_order_and_holes_with_few_touches(exact, plate_module):
    nominal, _, meas = exact
    pos = sphere_positions(nominal, meas.q)
    # shuffled rows: the 3rd touch is found by its touch number
    order = np.random.default_rng(0).permutation(len(meas))
    shuffled = hole_centres(nominal, meas.subset(order))
    plain = hole_centres(nominal, meas)
    for key in plain:
        assert np.abs(shuffled[key][0] - plain[key][0]).max() < 1e-9
        assert np.abs(shuffled[key][1] - plain[key][1]).max() < 1e-9
    # a hole touched twice: its last touch stands for the 3rd
    rows = np.flatnonzero((meas.placement == "A") & (meas.hole == "3"))
    keep = np.setdiff1d(np.arange(len(meas)), rows[2:])
    few = hole_centres(nominal, meas.subset(keep))
    assert np.abs(few[("A", "3")][0] - pos[rows[1]]).max() < 1e-12
    assert np.abs(few[("A", "3")][1] - pos[rows[:2]].mean(0)).max() < 1e-12


def test_missing_holes_and_no_plate_warn(exact, plate_module):
    nominal, truth, meas = exact
    keep = np.flatnonzero(~((meas.placement == "A") & (meas.hole == "2")))
    with pytest.warns(ValidationWarning, match="2-3"):
        result = validate(nominal, truth, meas.subset(keep), plate_module)
    keys = {p.key for p in result.after.pairs}
    assert len(keys) == 14 - 3  # 1-2, 2-3, 2-5 of A are gone
    assert ("A", "1", "2") not in keys and ("B", "1", "2") in keys
    assert any("2-5" in w for w in result.warnings)
    with pytest.warns(ValidationWarning, match="no plate"):
        bare = validate(nominal, truth, meas, None)
    doc = bare.to_dict()
    assert doc["pairs"] == []
    assert doc["summary"]["after_third"] == {"mean": None, "max": None}
    assert bare.warnings


def test_leave_one_hole_out_refits_without_each_hole(plate_module):
    nominal = load_robot(robot_path("paper-p5r"))
    truth, _, meas = simulated(nominal, plate_module, 5)
    seen = []

    def refit(held_rows):
        keep = np.setdiff1d(np.arange(len(meas)), held_rows)
        subset = meas.subset(keep)
        held = set(zip(meas.placement, meas.hole, strict=True)) - \
            set(zip(subset.placement, subset.hole, strict=True))
        seen.append(held)
        assert len(subset) == len(meas) - 5
        return identify_paper(nominal, subset).robot

    loo = leave_one_hole_out(meas, plate_module, refit)
    assert loo.refits == 12 and len(seen) == 12
    assert all(len(h) == 1 for h in seen) and len(set().union(*seen)) == 12
    # every pair appears once per held-out hole of it
    assert len(loo.entries) == 2 * 14
    full = identify_paper(nominal, meas).robot
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = validate(nominal, full, meas, plate_module, leave_one_out=loo)
    s = result.to_dict()["summary"]
    # the paper method's fit does not use the spacing, so holding a hole out changes
    # little; both are far better than the nominal
    assert s["leave_one_out_after"]["mean"] < 0.2 * s["before_third"]["mean"]
    assert s["leave_one_out_after"]["mean"] < 3 * s["after_third"]["mean"] + 0.02
    row = result.to_dict()["pairs"][0]
    assert row["leave_one_out_third_mm"] is not None
    # a refit that ignores the data (the nominal) gives the nominal's figures
    same = leave_one_hole_out(meas, plate_module, lambda held_rows: nominal)
    before = {p.key: p.third_mm for p in result.before.pairs}
    for entry in same.entries:
        assert entry.pair.third_mm == pytest.approx(before[entry.pair.key], abs=1e-12)
