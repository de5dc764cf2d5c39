"""Checks of a fit: data that do not fit the robot file are named and refused, bad
placements are left out, degenerate data leave the model unchanged, and the verdict on
held-out placements."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from optcal.files.measurements import make_measurements, measurements_frame, write_table
from optcal.files.plate import load_plate
from optcal.identify import identify
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, random_configurations, simulate_touches
from tests.conftest import PLATE_PATH, SEED_TABLE, robot_path
from tests.sim_data import simulated


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def touches():
    nominal = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    truth, exp, meas = simulated(nominal, plate, 21, ErrorPreset.INDUSTRIAL)
    return nominal, plate, truth, exp, meas


def test_the_seed_table_on_another_robot_is_refused_with_a_diagnosis(cli, tmp_path):
    out = tmp_path / "cal.yaml"
    done = cli("identify", robot_path("paper-p5r"), SEED_TABLE, "--out", out)
    assert done.returncode == 2 and not out.exists()
    assert len(done.stderr.splitlines()) == 1
    assert "do not fit the robot file" in done.stderr and "--force" in done.stderr
    forced = cli("identify", robot_path("paper-p5r"), SEED_TABLE, "--out", out, "--force")
    assert forced.returncode == 0 and out.exists()


def test_radians_for_degrees_are_named(touches, tmp_path, cli):
    nominal, plate, _, exp, meas = touches
    data = tmp_path / "rad.csv"
    frame = measurements_frame(nominal, exp.placement, exp.hole, exp.touch, meas.q)
    for name in nominal.joint_names:  # the file says degrees; write radians
        frame[name] = np.radians(frame[name])
    write_table(frame, data)
    done = cli("identify", robot_path("industrial6r"), data, "--plate", PLATE_PATH,
               "--out", tmp_path / "cal.yaml")
    assert done.returncode == 2 and "look like radians" in done.stderr


def test_swapped_joint_columns_are_named(touches):
    nominal, plate, _, exp, meas = touches
    q = meas.q[:, [0, 2, 1, 3, 4, 5]]
    swapped = make_measurements(q, placement=meas.placement, hole=meas.hole, robot=nominal)
    result = quiet(identify, nominal, swapped, plate, validation=False)
    assert not result.writable
    assert "j2 and j3 look swapped" in result.refusal


def test_good_data_are_written(touches):
    nominal, plate, _, _, meas = touches
    result = quiet(identify, nominal, meas, plate)
    assert result.writable and result.assessment["mismatch"] is None
    assert result.assessment["predicted_better"] and result.assessment["shown_better"]
    lopo = result.validation["leave_one_placement_out"]
    assert [p["placement"] for p in lopo["placements"]] == ["A", "B"]
    assert lopo["held_out_rms_mm"] < 0.1 * lopo["nominal_rms_mm"]


def test_a_bad_placement_is_left_out_when_enough_others_remain(touches):
    nominal, plate, truth, _, _ = touches
    # three placements: the third's plate moved by 2 mm between touches (every row shifted
    # by its own random offset), so its residuals are far above the others'
    moved = load_plate(PLATE_PATH)
    rng = np.random.default_rng(3)
    exp = simulate_touches(truth, moved, rng, touches=5, nominal=nominal)
    exp2 = simulate_touches(truth, moved, rng, touches=5, nominal=nominal, placements=["A"])
    q = np.concatenate([exp.q_recorded, exp2.q_recorded
                        + np.radians(0.15) * rng.normal(size=exp2.q_recorded.shape)])
    placement = np.concatenate([exp.placement, np.full(len(exp2.q_recorded), "C")])
    hole = np.concatenate([exp.hole, exp2.hole])
    plate3 = load_plate(PLATE_PATH)
    plate3.placements["C"] = plate3.placements["A"]
    meas = make_measurements(q, placement=placement, hole=hole, robot=nominal)
    result = quiet(identify, nominal, meas, plate3)
    excluded = result.assessment["excluded_placements"]
    assert [e["placement"] for e in excluded] == ["C"]
    assert excluded[0]["rms_mm"] > 3 * excluded[0]["others_mm"]
    assert "C" not in result.data["placements"]
    assert any("placement C left out" in w for w in result.warnings)


def test_degenerate_touches_leave_the_model_unchanged(tmp_path, cli):
    nominal = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(3)
    truth = nominal.with_parameters(nominal.parameters() + 0.01 * rng.normal(size=39))
    exp = simulate_touches(truth, plate, rng, touches=1, nominal=nominal, seat_noise=0.0,
                           joint_noise=0.0)
    # five near-identical touches per hole: no orientation change, joint noise only
    q = np.repeat(exp.q_recorded, 5, axis=0) + np.radians(0.002) * rng.normal(size=(60, 6))
    frame = measurements_frame(nominal, np.repeat(exp.placement, 5), np.repeat(exp.hole, 5),
                               np.tile(np.arange(1, 6), 12), q)
    data, out, res = tmp_path / "d.csv", tmp_path / "cal.yaml", tmp_path / "r.json"
    write_table(frame, data)
    done = cli("identify", robot_path("industrial6r"), data, "--out", out, "--json", res)
    assert done.returncode == 0 and "nothing calibrated" in done.stdout
    written = load_robot(out)
    qw = random_configurations(nominal, 300, np.random.default_rng(0))
    moved = np.linalg.norm(sphere_positions(written, qw) - sphere_positions(nominal, qw),
                           axis=1)
    assert moved.max() < 1e-3
    assert json.loads(res.read_text())["solver"]["unchanged"]
