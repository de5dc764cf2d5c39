"""planning.plan and ``optcal plan``: the plan file, the plan document, closing the loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from optcal.files.measurements import load_measurements
from optcal.model.kinematics import model_for
from planning.confirm import plan_trial, run_trials, workspace_configurations
from planning.plan import make_plan, random_selections
from planning.result import touches_by_hole
from planning.shopfloor import ShopFloor
from tests.conftest import PLATE_PATH, robot_path


@pytest.fixture(scope="module")
def small_plan():
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot

    robot = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    return make_plan(robot, plate, touches=5, candidates=40, seed=3, random_plans=6)


def test_plan_touches_reach_their_points(small_plan):
    res = small_plan
    robot, plate, c = res.robot, res.plate, res.candidates
    assert len(res.selection) == 60
    pos = model_for(robot).position(res.q, robot.parameters())
    assert np.abs(pos - c.seated[c.group[res.selection]]).max() < 0.01
    lo, hi = robot.joint_limits()
    assert np.all(res.q >= lo) and np.all(res.q <= hi)
    assert c.tilt[res.selection].max() <= plate.max_tilt + 1e-9
    counts = np.bincount(c.group[res.selection])
    assert np.all(counts == 5)


def test_schema_c_and_prediction(small_plan):
    d = small_plan.to_dict()
    for key in ("touches", "indices", "relaxation", "timing_s", "joint_names", "noise_mm"):
        assert key in d
    assert len(d["touches"]) == 60 and len(d["touches"][0]["q"]) == 6
    json.dumps(d)
    plan, rand, oper = (d["indices"][k] for k in ("plan", "random", "operator"))
    assert d["criterion"] == "I" and d["design_calibration"] == "plate pattern"
    assert plan["pred_std_mm"] < rand["median"]["pred_std_mm"]
    assert plan["pred_std_mm"] < 0.8 * oper["median"]["pred_std_mm"]
    # the design's criterion is the predicted squared error over noise^2
    assert np.isclose(d["noise_mm"] * np.sqrt(d["relaxation"]["exchanged"]),
                      plan["pred_std_design_mm"], rtol=1e-9)
    r = d["relaxation"]
    assert r["exchanged"] <= r["rounded"] + 1e-9
    assert r["bound"] <= r["exchanged"] + 1e-9 and r["gap"] >= -1e-9  # over ALL candidates
    assert 0.0 <= r["error_gap"] < 0.05
    assert d["candidates_per_hole"] == 40 and d["extra_candidates_per_hole"] > 0
    b = d["branches"]
    assert b["plan_branches"] >= 1 and np.isfinite(b["single_branch_value"])


def test_random_plans_come_from_the_uniform_candidates(small_plan):
    c = small_plan.candidates
    assert not c.is_uniform.all()  # the planner had extra rim candidates
    for sel in random_selections(c, 5, 10, np.random.default_rng(0)):
        assert c.is_uniform[sel].all() and np.all(np.bincount(c.group[sel]) == 5)


def test_plan_csv_round_trips(small_plan, tmp_path):
    path = tmp_path / "plan.csv"
    small_plan.write_csv(path)
    meas = load_measurements(path, small_plan.robot, small_plan.plate)
    assert np.abs(meas.q - small_plan.q).max() < 1e-14  # exact floats (deg <-> rad aside)
    text = path.read_text().splitlines()[0]
    for col in ("tilt_deg", "axis_x", "axis_y", "axis_z"):
        assert col in text


@pytest.fixture(scope="module")
def hole_points_plan():
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot

    robot = load_robot(robot_path("industrial6r"))
    return make_plan(robot, load_plate(PLATE_PATH), touches=5, criterion="D", candidates=30,
                     seed=4, random_plans=4, operator_plans=4, calibration="hole points",
                     orientation_error_deg=0.0, approach_mm=None, joint_noise_deg=0.0)


def test_a_plan_for_hole_points_stays_possible(hole_points_plan, small_plan):
    res = hole_points_plan
    d = res.to_dict()
    assert d["design_calibration"] == "hole points" and d["criterion"] == "D"
    assert d["shop_floor"]["orientation_error_deg"] == 0.0
    assert d["relaxation"]["exchanged"] >= d["relaxation"]["rounded"] - 1e-9  # D: maximise
    assert d["relaxation"]["bound"] >= d["relaxation"]["exchanged"] - 1e-9
    # hole points cannot see the scale of an all-revolute arm: one parameter fewer
    assert len(res.free_names) == len(small_plan.free_names) - 1


@pytest.mark.slow
def test_closing_the_loop_beats_random(small_plan):
    """Simulate touches at the planned orientations on true robots, identify with the
    plate pattern, compare with random feasible plans of the same size on the same truths."""
    res = small_plan
    c = res.candidates
    # touched as planned (no operator's orientation error: test_planning_confirm has it)
    kw = dict(nominal=res.robot, plate=res.plate, shop=ShopFloor(orientation_error_deg=0.0),
              q_score=workspace_configurations(res.robot))
    planned = run_trials(plan_trial, range(6), plan=res.plan_dict(), **kw)
    selections = random_selections(c, 5, 6, np.random.default_rng(11))
    randoms = [plan_trial(seed, plan=touches_by_hole(c, sel), **kw)
               for seed, sel in enumerate(selections)]
    # calibrated as predicted: the median of the 6 over the planner's predicted median within
    # the 99 % bootstrap interval of a median of 6 from 30 measured trials (0.67-1.63)
    assert 0.67 < np.median(planned) / res.indices["pred_median_mm"] < 1.63
    assert np.median(planned) < np.median(randoms)


def test_cli_plan_then_simulate(cli, tmp_path):
    out, js = tmp_path / "plan.csv", tmp_path / "plan.json"
    proc = cli("plan", robot_path("ur5"), PLATE_PATH, "--out", out, "--candidates", "30",
               "--json", js, "--random-plans", "3", "--seed", "2")
    assert proc.returncode == 0, proc.stderr
    assert "predicted error (mm)" in proc.stdout and "relaxation" in proc.stdout
    assert json.loads(js.read_text())["touches_per_hole"] == 5
    data, truth = tmp_path / "data.csv", tmp_path / "true.yaml"
    proc = cli("simulate", robot_path("ur5"), PLATE_PATH, "--out", data, "--truth", truth,
               "--plan", out)
    assert proc.returncode == 0, proc.stderr
    assert len(data.read_text().splitlines()) == 61


def test_cli_plan_bad_input(cli, tmp_path):
    proc = cli("plan", robot_path("ur5"), PLATE_PATH, "--out", tmp_path / "p.csv",
               "--touches", "0")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "p.csv").exists()


def test_cli_defaults_and_the_design_options(cli, tmp_path):
    base = ["plan", robot_path("paper-p5r"), PLATE_PATH, "--candidates", "12",
            "--random-plans", "2"]
    js = tmp_path / "plan.json"
    proc = cli(*base, "--out", tmp_path / "a.csv", "--json", js, "--pattern",
               "--region=-100:500,-300:300,0:250", "--joint-decimals", "2",
               "--orientation-error", "2")
    assert proc.returncode == 0, proc.stderr
    d = json.loads(js.read_text())
    assert d["criterion"] == "I" and d["design_calibration"] == "plate pattern"
    assert d["region"]["box"] == [[-100.0, 500.0], [-300.0, 300.0], [0.0, 250.0]]
    assert d["shop_floor"]["joint_decimals"] == 2
    assert d["shop_floor"]["orientation_error_deg"] == 2.0
    assert len(d["error_map"]["std_mm"]) == d["region"]["configurations"]
    assert "an operator's hand" in proc.stdout
    assert "of the design criterion as an error" in proc.stdout
    proc = cli(*base, "--out", tmp_path / "b.csv", "--json", js, "--hole-points")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(js.read_text())["design_calibration"] == "hole points"
    for bad in (["--pattern", "--hole-points"], ["--joint-decimals", "-1"],
                ["--orientation-error", "-2"], ["--region=1:0,0:1,0:1"],
                ["--region", str(tmp_path / "nothing.csv")]):
        proc = cli(*base, "--out", tmp_path / "c.csv", *bad)
        assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1, bad
        assert not (tmp_path / "c.csv").exists()


def test_cli_plan_writes_none_of_its_files_when_one_fails(cli, tmp_path):
    # the plan file cannot be written (a folder of that name): neither are the others
    (tmp_path / "plan.csv").mkdir()
    pdf, js = tmp_path / "plan.pdf", tmp_path / "plan.json"
    proc = cli("plan", robot_path("industrial6r"), PLATE_PATH, "--out", tmp_path / "plan.csv",
               "--report", pdf, "--json", js, "--candidates", "12", "--random-plans", "2")
    assert proc.returncode == 2 and "is a folder" in proc.stderr, proc.stderr
    assert not pdf.exists() and not js.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv"]  # no temporary left


def test_cli_plan_warns_in_one_line(cli, tmp_path):
    # placement B moved to the edge of the reach: some holes have fewer feasible candidates
    text = PLATE_PATH.read_text().replace("B: {xyz: [350, 50, 100]", "B: {xyz: [500, 50, 100]")
    plate = tmp_path / "far.yaml"
    plate.write_text(text)
    js = tmp_path / "plan.json"
    proc = cli("plan", robot_path("industrial6r"), plate, "--out", tmp_path / "plan.csv",
               "--candidates", "12", "--random-plans", "2", "--json", js)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines and all(line.startswith("optcal plan: warning: placement B hole ")
                         for line in lines), proc.stderr
    assert "UserWarning" not in proc.stderr and ".py:" not in proc.stderr
    assert json.loads(js.read_text())["warnings"] == [
        line.removeprefix("optcal plan: warning: ") for line in lines]


def test_cli_plan_refuses_a_hole_with_fewer_orientations_than_touches(cli, tmp_path):
    # placement B at the edge of the reach: hole 6 has 3 feasible orientations of 40
    text = PLATE_PATH.read_text().replace("B: {xyz: [350, 50, 100]", "B: {xyz: [540, 50, 100]")
    plate = tmp_path / "far.yaml"
    plate.write_text(text)
    proc = cli("plan", robot_path("industrial6r"), plate, "--out", tmp_path / "plan.csv",
               "--candidates", "40", "--random-plans", "2")
    assert proc.returncode == 2, proc.stderr
    error = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(error) == 1 and "placement B: only 3 feasible stylus orientations for 5 " \
        "touches" in error[0] and "internal error" not in proc.stderr, proc.stderr
    assert not (tmp_path / "plan.csv").exists()


def test_cli_point_plan_writes_both_files_or_neither(cli, tmp_path):
    (tmp_path / "p.json").mkdir()  # the JSON cannot be written: nor is the plan
    proc = cli("plan", robot_path("industrial6r"), "--points", "5", "--candidates", "50",
               "--random-plans", "2", "--out", tmp_path / "p.csv", "--json", tmp_path / "p.json")
    assert proc.returncode == 2 and "is a folder" in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.json"]
