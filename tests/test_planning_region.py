"""planning.region: the box or the application's targets the I criterion averages over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.exceptions import DataError, PlanningError
from optcal.files.measurements import measurements_frame, write_table
from optcal.model.kinematics import model_for
from optcal.simulate import random_configurations
from planning.region import REGION_TILT_DEG, box_region, box_text, parse_box, region_of

BOX = "250:450,-200:200,50:250"

def in_box(box: np.ndarray, xyz: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """True (N,) where the points (N, 3) lie in the box (3, 2) shrunk by ``margin`` mm."""
    return np.all((xyz >= box[:, 0] + margin) & (xyz <= box[:, 1] - margin), axis=1)



def test_parse_box():
    assert np.allclose(parse_box("-800:800,-1:1.5e2,0:10"),
                       [[-800, 800], [-1, 150], [0, 10]])
    assert parse_box("work/targets.csv") is None
    with pytest.raises(DataError, match="lower to a higher"):
        parse_box("10:0,0:1,0:1")
    assert box_text(parse_box(BOX)) == BOX


def test_box_region_reaches_points_in_the_box_tool_down(industrial):
    region = box_region(industrial, parse_box(BOX), np.random.default_rng(0), samples=60)
    assert len(region.q) == 60 and region.is_box and region.tried >= 60
    model, p = model_for(industrial), industrial.parameters()
    assert np.abs(model.position(region.q, p) - region.points).max() < 1e-6
    assert np.all(in_box(region.box, region.points))
    down = model.pose(region.q, p)[:, :3, :3] @ industrial.tool_axis_unit()
    assert np.degrees(np.arccos(-down[:, 2])).max() <= REGION_TILT_DEG + 1e-6
    lo, hi = industrial.joint_limits()
    assert np.all(region.q >= lo) and np.all(region.q <= hi)
    again = box_region(industrial, parse_box(BOX), np.random.default_rng(0), samples=60)
    assert np.array_equal(again.q, region.q)  # seeded


def test_a_box_out_of_reach_is_an_error(industrial):
    with pytest.raises(PlanningError, match="out of reach"):
        box_region(industrial, parse_box("3000:3100,0:100,0:100"), np.random.default_rng(0),
                   samples=30, rounds=1)


def test_targets_file_is_the_region(industrial, tmp_path):
    q = random_configurations(industrial, 12, np.random.default_rng(1))
    path = tmp_path / "targets.csv"
    write_table(measurements_frame(industrial, ["A"] * 12, [""] * 12, range(1, 13), q)
                .drop(columns=["hole"]), path)
    region = region_of(industrial, str(path), np.random.default_rng(0))
    assert not region.is_box and np.allclose(region.q, q, atol=1e-12)
    assert np.all(in_box(region.box, region.points, margin=-1e-9))
    assert region.to_dict()["configurations"] == 12
    with pytest.raises(DataError, match="neither a box"):
        region_of(industrial, str(tmp_path / "missing.csv"), np.random.default_rng(0))


def test_the_region_changes_what_the_plan_aims_at(industrial, plate):
    """The I criterion over a region: the predicted error there is what the design
    minimises, and it is smaller than over the whole workspace."""
    from planning.plan import make_plan

    region = box_region(industrial, parse_box(BOX), np.random.default_rng(0), samples=80)
    res = make_plan(industrial, plate, candidates=20, seed=1, random_plans=3,
                    operator_plans=3, region=region)
    assert res.error_map["over"] == "region" and len(res.error_map["std_mm"]) == 80
    assert res.indices["pred_std_region_pattern_mm"] < \
        res.indices["pred_std_workspace_pattern_mm"]
    assert math.isclose(res.indices["pred_std_design_mm"],
                        res.noise_mm * math.sqrt(res.design.exchanged), rel_tol=1e-9)
    per_point = np.asarray(res.error_map["std_mm"])
    assert np.sqrt(np.mean(per_point ** 2)) == pytest.approx(
        res.indices["pred_std_design_mm"], rel=1e-6)
