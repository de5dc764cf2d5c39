"""Calibration from instrument (laser tracker) points, alone and mixed with touches: the
truth recovered, the two solver paths agreeing, the held-out points, the commands."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from optcal.alignment import aligned_errors
from optcal.files.measurements import make_measurements, measurements_frame
from optcal.files.plate import load_plate
from optcal.identify import build_problem, identify
from optcal.model.kinematics import sphere_positions
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations, simulate_points
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import simulated


def tracker(nominal, seed=4, noise=0.02, joint_noise=0.0, poses=40, setups=2):
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    exp = simulate_points(truth, rng, poses=poses, instruments=setups, noise_mm=noise,
                          joint_noise=joint_noise)
    meas = make_measurements(exp.q_recorded, placement=exp.placement,
                             point=exp.point_measured, touch=exp.touch, robot=nominal)
    return truth, exp, meas


def workspace_rms(model, truth, seed=0):
    q = random_configurations(truth, 300, np.random.default_rng(seed))
    e = aligned_errors(sphere_positions(model, q), sphere_positions(truth, q))
    return float(np.sqrt(np.mean(e ** 2)))


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def test_zero_noise_points_recover_the_truth(industrial):
    truth, _, meas = tracker(industrial, noise=0.0)
    result = quiet(identify, industrial, meas, validation=False)
    assert result.scale_observable  # measured distances are a length reference
    assert workspace_rms(result.robot, truth) < 1e-6
    problem = quiet(build_problem, industrial, meas)
    assert [o.kind for o in problem.observations] == ["instrument points"]
    assert problem.n_nuisance == 12  # one pose per set-up


@pytest.mark.parametrize("method", ["nlp", "lm"])
def test_noisy_points_calibrate_and_the_paths_agree(industrial, method):
    truth, _, meas = tracker(industrial)
    result = quiet(identify, industrial, meas, method=method)
    nominal_rms, model_rms = workspace_rms(industrial, truth), workspace_rms(result.robot, truth)
    assert model_rms < nominal_rms / 20
    held = result.validation["held_out_points"]
    assert held["points"] == 80 and held["folds"] == 5
    assert held["in_sample_rms_mm"] < held["rms_mm"] < 5 * held["in_sample_rms_mm"]
    other = quiet(identify, industrial, meas, method="lm" if method == "nlp" else "nlp",
                  validation=False)
    assert workspace_rms(result.robot, other.robot) < 1e-4


def test_a_wild_point_is_an_outlier(industrial):
    truth, exp, meas = tracker(industrial, seed=5)
    point = meas.point.copy()
    point[7] += [1.5, 0.0, 0.0]
    bad = make_measurements(meas.q, placement=meas.placement, point=point, touch=meas.touch,
                            robot=industrial)
    result = quiet(identify, industrial, bad, validation=False)
    assert [o["line"] for o in result.outliers] == [int(bad.lines[7])]
    assert "measured point" in " ".join(result.warnings)


def test_touches_and_points_calibrate_jointly(industrial):
    plate = load_plate(PLATE_PATH)
    truth, exp_t, meas_t = simulated(industrial, plate, 8, ErrorPreset.INDUSTRIAL)
    rng = np.random.default_rng(9)
    pts = simulate_points(truth, rng, poses=20, instruments=1, noise_mm=0.02)
    both = make_measurements(np.concatenate([meas_t.q, pts.q_recorded]),
                             placement=np.concatenate([meas_t.placement, pts.placement]),
                             hole=np.concatenate([meas_t.hole, [""] * 20]),
                             point=np.concatenate([np.full((len(meas_t), 3), np.nan),
                                                   pts.point_measured]), robot=industrial)
    problem = quiet(build_problem, industrial, both, plate)
    assert [o.kind for o in problem.observations] == ["plate pattern", "instrument points"]
    result = quiet(identify, industrial, both, plate)
    assert result.data["points"] == 20 and result.data["holes"] == 12
    touches_only = quiet(identify, industrial, meas_t, plate, validation=False)
    assert workspace_rms(result.robot, truth) < workspace_rms(touches_only.robot, truth)
    assert result.validation["pairs"]  # the hole spacing is still judged on the touches


def test_plan_simulate_identify_a_tracker_calibration(tmp_path, cli):
    robot = robot_path("ur5")
    plan, data, true = tmp_path / "plan.csv", tmp_path / "data.csv", tmp_path / "true.yaml"
    done = cli("plan", robot, "--points", "12", "--setups", "2", "--candidates", "60",
               "--random-plans", "2", "--out", plan, "--json", tmp_path / "plan.json")
    assert done.returncode == 0, done.stderr
    assert json.loads((tmp_path / "plan.json").read_text())["kind"] == "instrument points"
    done = cli("simulate", robot, "--plan", plan, "--out", data, "--truth", true)
    assert done.returncode == 0, done.stderr
    header = data.read_text().splitlines()[0].split(",")
    assert header[:2] == ["placement", "touch"] and header[-3:] == ["x", "y", "z"]
    out = tmp_path / "cal.yaml"
    done = cli("identify", robot, data, "--out", out, "--truth", true, "--json",
               tmp_path / "result.json", "--report", tmp_path / "report.pdf")
    assert done.returncode == 0, done.stderr
    doc = json.loads((tmp_path / "result.json").read_text())
    assert doc["data"]["points"] == 24 and doc["validation"]["held_out_points"]["points"] == 24
    assert doc["truth"]["model"]["rms_mm"] < doc["truth"]["nominal"]["rms_mm"] / 10
    assert "24 instrument points" in done.stdout
    both = cli("plan", robot, PLATE_PATH, "--points", "12", "--out", plan)
    assert both.returncode == 2 and "not both" in both.stderr


def test_frame_round_trip_of_points(industrial):
    truth, exp, meas = tracker(industrial, poses=5, setups=1)
    xyz = {axis: exp.point_measured[:, k] for k, axis in enumerate("xyz")}
    frame = measurements_frame(industrial, exp.placement, [""] * 5, exp.touch, exp.q_recorded,
                               extra=xyz)
    assert list(frame.columns[-3:]) == ["x", "y", "z"] and len(frame) == 5
