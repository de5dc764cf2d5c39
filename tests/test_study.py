"""Monte Carlo studies: the same JSON bit for bit serially, on local processes and on Dask
(also when a worker is killed mid-study), the command line end to end, the report, the
prediction, the seeds and the summaries."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from optcal.exceptions import OptcalError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from optcal.study import (
    Arm,
    PlannedTouches,
    StudyResult,
    StudySettings,
    Task,
    TrialOutcome,
    distribution,
    load_plan,
    make_spec,
    one_branch,
    run_study,
    run_task,
    trial_rng,
)
from optcal.study.engines import LocalProcesses, Serial, make_engine
from optcal.study.trial import recorded_touches
from tests.conftest import PLATE_PATH, REPO, robot_path, run_cli
from tests.pdf_tools import ink_in_side_margins, page_texts, render_pages

TRIALS = 8
ROBOT = robot_path("industrial6r")


@pytest.fixture(scope="session")
def small_plan(tmp_path_factory) -> tuple[Path, Path]:
    """A 36-touch plan (3 per hole) of the industrial arm and its JSON (indices)."""
    folder = tmp_path_factory.mktemp("study_plan")
    plan, doc = folder / "plan.csv", folder / "plan.json"
    proc = run_cli("plan", ROBOT, PLATE_PATH, "--out", plan, "--json", doc, "--touches", "3",
                   "--candidates", "30", "--random-plans", "1")
    assert proc.returncode == 0, proc.stderr
    return plan, doc


@pytest.fixture(scope="module")
def setup(small_plan):
    """The study the CLI runs for ``optcal study ROBOT PLATE plan.csv`` (defaults)."""
    from planning.study import predicted_for

    robot, plate = load_robot(ROBOT), load_plate(PLATE_PATH)
    plan, rows = load_plan(small_plan[0], robot, plate)
    settings = StudySettings()
    arms = [Arm("plan", "plan.csv", PlannedTouches(plan), str(small_plan[0]))]
    spec = make_spec(robot, plate, arms, settings, seed=0)
    return spec, {"plan": predicted_for(robot, plate, rows, settings)}


def as_json(result: StudyResult) -> str:
    from optcal.files.io_utils import to_plain

    return json.dumps(to_plain(result.to_dict()), indent=2) + "\n"


@pytest.fixture(scope="module")
def serial_json(setup) -> str:
    spec, predicted = setup
    return as_json(run_study(spec, TRIALS, Serial(), predicted=predicted))


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as c:
        yield c


# --------------------------------------------------------------------- the figures
def test_serial_study_has_the_contract_layout_and_sane_numbers(serial_json):
    doc = json.loads(serial_json)
    assert doc["trials"] == TRIALS
    assert set(doc) >= {"trials", "plan", "predicted"}
    plan = doc["plan"]
    assert plan["completed"] == TRIALS and plan["failed"] == []
    for figure in ("workspace_rms", "plate_rms", "spacing_mean"):
        d = plan[figure]
        assert set(d) == {"median", "p10", "p90", "mean"}
        values = np.array(plan["values"][figure])
        assert len(values) == TRIALS
        assert d["p10"] <= d["median"] <= d["p90"]
        assert d["median"] == pytest.approx(float(np.median(values)), abs=0)
        assert d["mean"] == pytest.approx(float(values.mean()), rel=1e-15)
    # the hole-spacing error after calibration: the 99 % bootstrap interval of a median of 8
    # from 64 measured trials (0.0141-0.0221 mm; seating noise 0.01 mm)
    assert 0.014 < plan["spacing_mean"]["median"] < 0.0221
    pred = doc["predicted"]
    # the median of 8 trials over the predicted median: within the 99 % bootstrap interval of
    # that ratio from 64 measured trials (workspace 0.71-1.80, plate 0.75-1.23)
    for figure, (low, high) in (("workspace_rms", (0.7, 1.8)), ("plate_rms", (0.75, 1.23))):
        ratio = plan[figure]["median"] / pred[figure]["median"]
        assert low < ratio < high, (figure, ratio)
    for key in ("host", "time", "engine", "worker"):
        assert key not in serial_json


def test_a_trial_depends_only_on_the_seed_and_its_index(setup, serial_json):
    spec, _ = setup
    values = json.loads(serial_json)["plan"]["values"]
    outcome = run_task(spec, Task(0, 5))  # alone, out of order, in a warm process
    assert outcome.workspace_rms == values["workspace_rms"][5]
    assert outcome.plate_rms == values["plate_rms"][5]
    assert outcome.spacing_mean == values["spacing_mean"][5]


def test_trial_seeds_are_spawned_from_the_study_seed():
    children = np.random.SeedSequence(7).spawn(4)
    for k, child in enumerate(children):
        for part, grandchild in enumerate(child.spawn(3)):
            expected = np.random.default_rng(grandchild).random(3)
            assert np.array_equal(trial_rng(7, k, part).random(3), expected)
    per_arm = np.random.SeedSequence(7).spawn(4)[2].spawn(3)[1].spawn(2)[1]
    assert np.array_equal(trial_rng(7, 2, 1, arm=1).random(3),
                          np.random.default_rng(per_arm).random(3))


# --------------------------------------------------------------------- engines
@pytest.mark.slow
def test_two_local_processes_give_the_same_json_even_when_one_is_killed(setup, serial_json):
    import multiprocessing

    spec, predicted = setup
    before = {p.pid for p in multiprocessing.active_children()}
    killed = []

    def kill_one(done, total):
        if done == 1 and not killed:
            pool = [p for p in multiprocessing.active_children() if p.pid not in before]
            os.kill(pool[0].pid, signal.SIGKILL)
            killed.append(pool[0].pid)

    result = run_study(spec, TRIALS, LocalProcesses(2), progress=kill_one,
                       predicted=predicted)
    assert killed
    assert as_json(result) == serial_json


def test_dask_local_cluster_gives_the_same_json(setup, serial_json, cluster):
    from optcal.study.engines import DaskCluster

    spec, predicted = setup
    result = run_study(spec, TRIALS, DaskCluster(cluster.scheduler_address),
                       predicted=predicted)
    assert as_json(result) == serial_json


@pytest.mark.slow
def test_killing_a_dask_worker_mid_study_still_completes_every_trial(setup, serial_json,
                                                                     cluster):
    from distributed import Client

    from optcal.study.engines import DaskCluster

    spec, predicted = setup
    with Client(cluster.scheduler_address, set_as_default=False) as client:
        pids = client.run(os.getpid)
    killed = []

    def kill_one(done, total):
        if done == 1 and not killed:
            pid = sorted(pids.values())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    result = run_study(spec, TRIALS, DaskCluster(cluster.scheduler_address),
                       progress=kill_one, predicted=predicted)
    assert killed
    assert as_json(result) == serial_json
    with Client(cluster.scheduler_address, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=60)
        assert killed[0] not in client.run(os.getpid).values()  # it was really lost


def test_missing_distributed_is_a_one_line_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(OptcalError, match=r"pip install 'optcal\[distributed\]'"):
        make_engine(scheduler="tcp://127.0.0.1:8786")
    code = ("import sys; sys.modules['distributed'] = None; from optcal.cli import main; "
            f"raise SystemExit(main(['study', {str(ROBOT)!r}, {str(PLATE_PATH)!r}, "
            "'plan.csv', '--scheduler', 'tcp://127.0.0.1:8786']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "distributed" in lines[0], proc.stderr


def test_engine_choice_and_bad_engine_flags():
    assert isinstance(make_engine(workers=1), Serial)
    assert make_engine(workers=3) == LocalProcesses(3)
    with pytest.raises(OptcalError, match="at least 1"):
        make_engine(workers=0)
    with pytest.raises(OptcalError, match="tcp://HOST:PORT"):
        make_engine(scheduler="localhost:8786")
    with pytest.raises(OptcalError, match="exclude each other"):
        make_engine(workers=2, scheduler="tcp://127.0.0.1:8786")


def test_the_code_path_is_imposed_on_the_worker(setup, monkeypatch):
    from dataclasses import replace

    from optcal.model import compiled
    from optcal.study import trial

    spec, _ = setup
    monkeypatch.setenv("OPTCAL_JIT", "1")
    monkeypatch.setattr(trial, "_PROBED", False)
    no_jit = replace(spec, jit=False, arms=spec.arms)
    monkeypatch.setattr(compiled, "compiler", lambda: None)
    with pytest.raises(OptcalError, match="no C compiler"):
        Serial().run(replace(spec, jit=True), [Task(0, 0)])
    outcome = run_task(no_jit, Task(0, 1))  # runs in the virtual machine, no compiler asked
    assert os.environ["OPTCAL_JIT"] == "0" and outcome.ok


# --------------------------------------------------------------------- the command line
def test_cli_end_to_end_with_report(small_plan, serial_json, tmp_path):
    plan, _ = small_plan
    out, pdf = tmp_path / "study.json", tmp_path / "study.pdf"
    proc = run_cli("study", ROBOT, PLATE_PATH, plan, "--trials", str(TRIALS), "--workers",
                   "2", "--json", out, "--report", pdf)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text() == serial_json  # the command = the library = serial
    doc = json.loads(serial_json)
    median = doc["plan"]["workspace_rms"]["median"]
    assert f"{median:.4f}" in proc.stdout
    assert "predicted vs confirmed" in proc.stdout
    pngs = render_pages(pdf, tmp_path / "png")
    assert 1 <= len(pngs) <= 4
    assert not any(ink_in_side_margins(p) for p in pngs)
    text = " ".join(page_texts(pdf))
    for figure in ("workspace_rms", "plate_rms", "spacing_mean"):
        assert f"{doc['plan'][figure]['p90']:.4f}" in text
    assert f"{doc['predicted']['workspace_rms']['median']:.4f}" in text
    assert "Predicted against confirmed" in text and "2 local processes" in text


def test_cli_bad_input_is_one_line_and_writes_nothing(small_plan, tmp_path):
    plan, _ = small_plan
    out = tmp_path / "study.json"
    for extra in (["--trials", "0"], ["--seat-noise", "-1"], ["--workers", "0"],
                  ["--joint-decimals", "-2"], ["--scheduler", "nowhere"]):
        proc = run_cli("study", ROBOT, PLATE_PATH, plan, "--json", out, *extra)
        assert proc.returncode == 2, extra
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("placement,hole,j1\nA,1,0\n")
    proc = run_cli("study", ROBOT, PLATE_PATH, bad, "--json", out)
    assert proc.returncode == 2 and "j2" in proc.stderr
    assert not out.exists()


# --------------------------------------------------------------------- pieces
def test_alternatives_touch_as_they_say(setup):
    spec, _ = setup
    robot, plate = spec.robot, spec.plate
    plan = spec.arms[0].touching.plan
    settings = StudySettings(joint_decimals=2)
    truth = robot
    rng = np.random.default_rng(3)
    meas = recorded_touches(robot, truth, plate, PlannedTouches(plan), settings, rng)
    q_file = robot.to_file_units(meas.q)
    assert np.allclose(q_file, np.round(q_file, 2), atol=1e-9, rtol=0)
    planned = np.concatenate(list(plan.values()))
    assert len(meas) == len(planned)
    assert np.abs(q_file - robot.to_file_units(planned)).max() < 0.02  # nominal = truth
    alt = one_branch(plan, plate)
    assert alt.touches == 3 and alt.placements == ("A", "B")
    meas = recorded_touches(robot, truth, plate, alt, StudySettings(), rng)
    assert len(meas) == 36 and not np.allclose(robot.to_file_units(meas.q),
                                               np.round(robot.to_file_units(meas.q), 2))


def test_prediction_matches_the_planners_indices(small_plan):
    from planning.study import predicted_errors

    plan_csv, plan_json = small_plan
    robot, plate = load_robot(ROBOT), load_plate(PLATE_PATH)
    _, rows = load_plan(plan_csv, robot, plate)
    indices = json.loads(plan_json.read_text())["indices"]["plan"]
    # the plan's own figures at its noise (0.01 mm, 0.002 deg), before the operator's
    # orientation error: the planned touches' covariance as optcal identify fits them
    pred = predicted_errors(robot, plate, rows.q, rows.placement, rows.hole, 0.01, 0.002)
    assert pred["workspace_rms"]["rms"] == pytest.approx(indices["pred_std_planned_mm"],
                                                         rel=1e-6)
    assert pred["workspace_rms"]["median"] == pytest.approx(indices["pred_median_mm"],
                                                            rel=1e-6)
    ws = pred["workspace_rms"]
    assert ws["p10"] < ws["median"] < ws["p90"] and ws["mean"] <= ws["rms"]
    exact = predicted_errors(robot, plate, rows.q, rows.placement, rows.hole, 0.01, 0.0)
    assert exact["workspace_rms"]["median"] < ws["median"]  # joint noise weighs in
    rounded = predicted_errors(robot, plate, rows.q, rows.placement, rows.hole, 0.01, 0.002,
                               joint_decimals=2)
    assert rounded["workspace_rms"]["median"] > ws["median"]  # and so does the rounding


def test_summaries_leave_failed_trials_out(setup):
    spec, _ = setup
    outcomes = tuple(TrialOutcome(0, k, workspace_rms=float(k), plate_rms=2.0 * k,
                                  spacing_mean=0.5) for k in range(4)) \
        + (TrialOutcome(0, 4, error="hole 3: unreachable"),)
    result = StudyResult(spec, 5, outcomes, {"plan": None})
    block = result.to_dict()["plan"]
    assert block["completed"] == 4
    assert block["failed"] == [{"trial": 4, "reason": "hole 3: unreachable"}]
    assert block["workspace_rms"] == {"median": 1.5, "p10": 0.30000000000000004,
                                      "p90": 2.7, "mean": 1.5}
    assert block["values"]["plate_rms"] == [0.0, 2.0, 4.0, 6.0, None]
    assert distribution([None]) == dict.fromkeys(("median", "p10", "p90", "mean"))
    assert "1 failed" in result.table()


def test_random_plans_draw_a_new_plan_per_trial_on_every_branch(setup):
    from planning.study import random_plans

    spec, _ = setup
    robot, plate = spec.robot, spec.plate
    plan = spec.arms[0].touching.plan
    alt = random_plans(robot, plate, plan, seed=0, candidates=20)
    assert set(alt.counts) == set(plan) and set(alt.counts.values()) == {3}
    assert all(len(rows) >= 3 for rows in alt.pool.values())
    from planning.candidates import branch_labels

    labels = set(branch_labels(robot, np.concatenate(list(alt.pool.values()))).astype(str))
    assert len(labels) >= 2  # more than one arm branch in the population
    first = recorded_touches(robot, robot, plate, alt, StudySettings(seat_noise_mm=0.0,
                                                                      joint_noise=0.0),
                             np.random.default_rng(1))
    second = recorded_touches(robot, robot, plate, alt, StudySettings(seat_noise_mm=0.0,
                                                                       joint_noise=0.0),
                              np.random.default_rng(2))
    assert len(first) == len(second) == 36
    assert not np.allclose(first.q, second.q)
    pooled = np.concatenate(list(alt.pool.values()))
    # touches at pool rows: the nominal (here the truth) reproduces them
    nearest = np.abs(first.q[:, None, :] - pooled[None]).max(axis=2).min(axis=1)
    assert nearest.max() < 1e-6


def test_cli_against_another_plan(small_plan, tmp_path):
    plan, _ = small_plan
    out = tmp_path / "study.json"
    proc = run_cli("study", ROBOT, PLATE_PATH, plan, "--trials", "1", "--workers", "1",
                   "--against", plan, "--joint-decimals", "3", "--json", out)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["against"]["kind"] == "plan" and doc["against"]["completed"] == 1
    assert doc["against"]["predicted"] == doc["predicted"]  # the same plan
    assert doc["settings"]["joint_decimals"] == 3
    # the same true robot, independent touch noise: close, not equal
    a, b = doc["plan"]["values"]["plate_rms"][0], doc["against"]["values"]["plate_rms"][0]
    assert a != b and abs(a - b) < 0.5 * a


def test_cli_region_scores_every_calibration_there(small_plan, tmp_path):
    """--region adds the region's RMS error (each trial, its distribution, the prediction
    over the same configurations) to the table, STUDY.json and the report."""
    plan, _ = small_plan
    out, pdf = tmp_path / "study.json", tmp_path / "study.pdf"
    proc = run_cli("study", ROBOT, PLATE_PATH, plan, "--trials", "2", "--workers", "1",
                   "--region=80:670,-400:290,-10:400", "--json", out, "--report", pdf)
    assert proc.returncode == 0, proc.stderr
    assert "region RMS" in proc.stdout
    doc = json.loads(out.read_text())
    region = doc["settings"]["region"]
    assert region["source"] == "box" and region["configurations"] >= 20
    values = doc["plan"]["values"]["region_rms"]
    assert len(values) == 2 and all(0.0 < v < 1.0 for v in values)
    assert doc["plan"]["region_rms"]["median"] == pytest.approx(float(np.median(values)))
    predicted = doc["predicted"]["region_rms"]["median"]
    assert 0.2 < doc["plan"]["region_rms"]["median"] / predicted < 5.0
    assert pdf.read_bytes().startswith(b"%PDF")
    # without --region: no region figure anywhere
    plain = tmp_path / "plain.json"
    assert run_cli("study", ROBOT, PLATE_PATH, plan, "--trials", "1", "--workers", "1",
                   "--json", plain).returncode == 0
    doc = json.loads(plain.read_text())
    assert "region_rms" not in doc["plan"] and "region" not in doc["settings"]
    assert "region_rms" not in doc["predicted"]


def test_the_one_simulated_trial_recovers_a_noiseless_truth(industrial, plate):
    """simulate, calibrate, score: exact readings give the truth back (the score a rigid-
    aligned RMS, zero for the truth itself), and the nominal is millimetres off."""
    from optcal.alignment import position_error, workspace_configurations
    from optcal.simulate import perturb_robot
    from optcal.study.trial import OneBranch, simulated_trial

    rng = np.random.default_rng(11)
    truth = perturb_robot(industrial, rng)
    q = workspace_configurations(industrial, 50, np.random.default_rng(0))
    exact = StudySettings(seat_noise_mm=0.0, joint_noise=0.0)
    trial = simulated_trial(industrial, truth, plate, OneBranch(4, tuple(plate.placements)),
                            exact, rng, {"workspace": q})
    assert trial.errors["workspace"] == position_error(truth, trial.result.robot, q)
    assert trial.errors["workspace"] < 1e-4
    assert position_error(truth, industrial, q) > 0.1
    assert len(trial.meas) == 4 * len(plate.hole_ids) * len(plate.placements)


# --------------------------------------------------------------------- speed and resumption
def test_batched_touches_are_what_simulate_touches_makes(setup):
    from optcal.simulate import perturb_robot, simulate_touches
    from optcal.study.batch_sim import PlannedLayout, planned_readings

    spec, _ = setup
    nominal, plate = spec.robot, spec.plate
    plan = spec.arms[0].touching.plan
    truth = perturb_robot(nominal, np.random.default_rng(3))
    q = planned_readings(truth, PlannedLayout.of(nominal, plate, plan), 0.0, 0.0, None,
                         np.random.default_rng(4))
    exp = simulate_touches(truth, plate, np.random.default_rng(4), plan=plan,
                           nominal=nominal, seat_noise=0.0, joint_noise=0.0)
    assert q is not None and q.shape == exp.q_recorded.shape
    assert np.allclose(q, exp.q_recorded, atol=1e-9)


def test_a_touch_the_batch_misses_falls_back_to_simulate_touches(setup, monkeypatch):
    import optcal.study.batch_sim as batch_sim
    import optcal.study.trial as trial

    spec, _ = setup
    calls = []
    fallback = trial.recorded_touches
    monkeypatch.setattr(batch_sim, "planned_readings", lambda *a, **k: None)
    monkeypatch.setattr(trial, "recorded_touches",
                        lambda *a, **k: calls.append(1) or fallback(*a, **k))
    outcome = run_task(spec, Task(0, 3))
    assert calls == [1] and outcome.ok and 0 < outcome.plate_rms < 0.05


def test_one_branch_touches_are_seated_on_the_nominal_references_branch(setup):
    from optcal.model.kinematics import sphere_positions, stylus_directions
    from optcal.simulate import perturb_robot, tilt_of
    from optcal.study.batch_sim import BranchLayout, branch_readings

    spec, _ = setup
    nominal, plate = spec.robot, spec.plate
    layout = BranchLayout.of(nominal, plate, 3, ("A", "B"))
    assert len(layout.seated) == 3 * len(plate.hole_ids) * 2
    truth = perturb_robot(nominal, np.random.default_rng(3))
    q = branch_readings(truth, plate, layout, 0.0, 0.0, None, np.random.default_rng(4))
    assert q is not None and q.shape == (len(layout.seated), nominal.n_joints)
    assert np.abs(sphere_positions(truth, q) - layout.seated).max() < 1e-6
    for name, q_ref in layout.references.items():
        rows = layout.placement == name
        tilt = tilt_of(plate, name, stylus_directions(truth, q[rows]))
        assert tilt.max() <= plate.max_tilt + 1e-9 and np.ptp(tilt) > 0.01
        # one arm branch: the arm joints stay near the reference's (the wrist spins)
        assert np.abs(q[rows][:, :3] - q_ref[:3]).max() < 1.0


def test_a_one_branch_study_touches_in_batches_and_falls_back(setup, monkeypatch):
    import optcal.study.batch_sim as batch_sim
    import optcal.study.trial as trial

    spec, _ = setup
    arms = [spec.arms[0], Arm("against", "one branch", one_branch(
        spec.arms[0].touching.plan, spec.plate))]
    branch = make_spec(spec.robot, spec.plate, arms, spec.settings, seed=0)
    assert isinstance(branch.layouts[1], batch_sim.BranchLayout)
    calls = []
    fallback = trial.recorded_touches
    monkeypatch.setattr(trial, "recorded_touches",
                        lambda *a, **k: calls.append(1) or fallback(*a, **k))
    outcome = run_task(branch, Task(1, 2))
    assert calls == [] and outcome.ok and 0 < outcome.plate_rms < 0.05
    assert run_task(branch, Task(1, 2)) == outcome  # the same trial, the same figures
    monkeypatch.setattr(batch_sim, "branch_readings", lambda *a, **k: None)
    outcome = run_task(branch, Task(1, 2))
    assert calls == [1] and outcome.ok and 0 < outcome.plate_rms < 0.05


def test_trials_are_scored_at_one_sample_drawn_on_the_nominal(setup):
    from optcal.alignment import plate_configurations, workspace_configurations
    from optcal.study import score_rng
    from planning.study import PLATE_REGION_COUNT, PLATE_REGION_SEED

    spec, _ = setup
    sets = spec.score[0]
    assert set(sets) == {"workspace", "plate"}
    count = spec.settings.eval_count
    assert np.array_equal(sets["workspace"],
                          workspace_configurations(spec.robot, count, score_rng(0)))
    # the plate region the planner predicts over
    assert count == PLATE_REGION_COUNT
    assert np.array_equal(sets["plate"], plate_configurations(
        spec.robot, spec.plate, count, np.random.default_rng(PLATE_REGION_SEED)))


def test_chunks_cover_the_tasks_in_order():
    from optcal.study.engines import MAX_CHUNK, chunks

    tasks = list(range(203))
    parts = chunks(tasks, 2)
    assert [t for p in parts for t in p] == tasks
    assert max(map(len, parts)) <= MAX_CHUNK and len(parts) >= 8
    assert chunks([1, 2, 3], 4) == [(1,), (2,), (3,)]


def test_a_checkpoint_resumes_and_refuses_another_study(setup, serial_json, tmp_path):
    from dataclasses import replace

    from optcal.exceptions import DataError

    spec, predicted = setup
    ck = tmp_path / "study.ckpt"
    run_study(spec, TRIALS // 2, Serial(), checkpoint=ck)
    with open(ck, "ab") as fh:
        fh.write(b'{"arm": 0, "k": 9, "workspace')  # a torn last line (killed writing)
    ran = []
    result = run_study(spec, TRIALS, Serial(), predicted=predicted, checkpoint=ck,
                       progress=lambda done, total: ran.append(done))
    assert ran == list(range(TRIALS // 2 + 1, TRIALS + 1))  # only the missing half ran
    assert as_json(result) == serial_json
    assert len(ck.read_text().splitlines()) == 1 + TRIALS
    with pytest.raises(DataError, match="another study"):
        run_study(replace(spec, seed=1), TRIALS, Serial(), checkpoint=ck)


def test_a_study_killed_at_half_way_resumes_to_the_same_json(small_plan, tmp_path):
    import time

    trials = 80
    base = ["study", ROBOT, PLATE_PATH, small_plan[0], "--trials", str(trials),
            "--workers", "1"]
    whole = tmp_path / "whole.json"
    assert run_cli(*base, "--json", whole).returncode == 0
    ck, out = tmp_path / "study.ckpt", tmp_path / "resumed.json"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPTCAL_NO_PROGRESS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "optcal", *map(str, base), "--json",
                             str(out), "--checkpoint", str(ck)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if ck.exists() and ck.read_bytes().count(b"\n") > 1 + trials // 2:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL and not out.exists()
    recorded = ck.read_bytes().count(b"\n") - 1
    assert trials // 2 <= recorded < trials
    assert run_cli(*base, "--json", out, "--checkpoint", ck).returncode == 0
    assert out.read_text() == whole.read_text()


# --------------------------------------------------------------------- comparisons
@pytest.fixture(scope="module")
def paired(setup):
    """The plan against itself thinned to 2 touches per hole: 40 paired trials."""
    spec, _ = setup
    plan = spec.arms[0].touching.plan
    thin = {key: q[:2] for key, q in plan.items()}
    arms = [spec.arms[0], Arm("compare_1", "thin", PlannedTouches(thin))]
    both = make_spec(spec.robot, spec.plate, arms, spec.settings, seed=0)
    return both, run_study(both, 40, Serial())


def test_paired_interval_matches_a_bootstrap_of_the_trials(paired):
    spec, result = paired
    (pair,) = result.to_dict()["pairs"]
    assert (pair["a"], pair["b"]) == ("plan", "compare_1")
    for figure in ("workspace_rms", "plate_rms"):
        a, b = (np.array(result.values(k, figure)) for k in (0, 1))
        d = b - a
        got = pair[figure]
        assert got["trials"] == 40 and got["mean"] == pytest.approx(d.mean(), rel=1e-12)
        rng = np.random.default_rng(11)
        means = d[rng.integers(0, d.size, size=(4000, d.size))].mean(axis=1)
        low, high = np.percentile(means, [2.5, 97.5])
        width = got["ci95"][1] - got["ci95"][0]
        assert width == pytest.approx(got["width"])
        assert abs(got["ci95"][0] - low) < 0.12 * width, (figure, got, low, high)
        assert abs(got["ci95"][1] - high) < 0.12 * width, (figure, got, low, high)
    # the same true robots: the paired interval is narrower than the unpaired one
    a, b = (np.array(result.values(k, "plate_rms")) for k in (0, 1))
    unpaired = 2 * 1.96 * np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    assert pair["plate_rms"]["width"] < unpaired


def test_until_stops_when_the_interval_is_narrow_enough(paired):
    from optcal.study import run_until

    spec, result = paired
    loose = run_until(spec, 1.0, 40, Serial(), first=8)
    assert loose.trials == 8 and loose.to_dict()["until"] == {"width_mm": 1.0, "met": True}
    assert loose.values(1, "plate_rms") == result.values(1, "plate_rms")[:8]
    tight = run_until(spec, 1e-6, 20, Serial(), first=8)  # 8, 16, then 20: the maximum
    assert tight.trials == 20 and tight.to_dict()["until"]["met"] is False
    assert tight.values(0, "workspace_rms") == result.values(0, "workspace_rms")[:20]


def test_report_shows_the_pairs(paired, tmp_path):
    from optcal.files.io_utils import to_plain
    from optcal.reports.study import write_study_report

    _, result = paired
    doc = to_plain(result.to_dict())
    write_study_report(doc, tmp_path / "pairs.pdf")
    text = " ".join(page_texts(tmp_path / "pairs.pdf"))
    assert "Paired differences" in text and "thin - plan.csv" in text
    assert f"{doc['pairs'][0]['plate_rms']['ci95'][1]:.4f}" in text


def test_cli_compare_another_plate_and_plan(small_plan, tmp_path):
    plan, _ = small_plan
    out = tmp_path / "study.json"
    proc = run_cli("study", ROBOT, PLATE_PATH, plan, "--trials", "3", "--workers", "1",
                   "--compare", plan, f"{PLATE_PATH}:{plan}", "--json", out)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["compare_1"]["label"] == plan.name
    assert doc["compare_2"]["label"] == f"{PLATE_PATH.name}:{plan.name}"
    assert doc["compare_2"]["plate"] == doc["settings"]["plate"] and "plate" not in doc["plan"]
    assert [(p["a"], p["b"]) for p in doc["pairs"]] == [
        ("plan", "compare_1"), ("plan", "compare_2"), ("compare_1", "compare_2")]
    assert "paired differences" in proc.stdout
    bad = run_cli("study", ROBOT, PLATE_PATH, plan, "--until", "0", "--json", out)
    assert bad.returncode == 2 and "--until" in bad.stderr
