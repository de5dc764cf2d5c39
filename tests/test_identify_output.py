"""What ``optcal identify`` says, in the terminal, the result JSON and the PDF report, follows
the data at hand: touches on one and on several plate placements, laser-tracker points only
(IPA's real UR10 series B), a hybrid file, the seed paper's method, a fit stopped at its
iteration limit."""

from __future__ import annotations

import json
import time
import warnings

import numpy as np
import pytest

from optcal.files.measurements import load_measurements
from optcal.files.plate import load_plate
from optcal.identify import identify
from optcal.identify.result import held_out_verdict
from optcal.model.robot import load_robot
from optcal.reports.identify import identify_report_bytes
from tests.conftest import PLATE_PATH, REPO, robot_path, run_cli
from tests.pdf_tools import page_texts

ROBOT = robot_path("industrial6r")
IPA = REPO / "datasets" / "ipa_ur10"
IPA_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")


class Run:
    """One ``optcal identify`` run: its process, result document and report pages."""

    def __init__(self, folder, robot, data, *extra):
        self.out, self.json, self.pdf = (folder / n for n in ("cal.yaml", "r.json", "r.pdf"))
        self.proc = run_cli("identify", str(robot), str(data), "--out", str(self.out),
                            "--json", str(self.json), "--report", str(self.pdf), *extra)
        assert self.proc.returncode == 0, self.proc.stderr
        self.doc = json.loads(self.json.read_text())
        self.pages = page_texts(self.pdf)
        self.text = " ".join(self.pages)


def _simulated(folder, *extra) -> str:
    data = folder / "d.csv"
    done = run_cli("simulate", str(ROBOT), str(PLATE_PATH), "--out", str(data), "--truth",
                   str(folder / "t.yaml"), "--seed", "2", *extra)
    assert done.returncode == 0, done.stderr
    return data


def ipa_series_b(path) -> None:
    """IPA's series B as a measurement file: one tracker set-up T1, points in mm, joints in
    degrees (the robot file's unit)."""
    import pandas as pd

    raw = pd.read_csv(IPA / "Series_B" / "measurements_joint_configurations.csv", sep=";",
                      decimal=",")
    frame = pd.DataFrame({"placement": "T1", "x": raw["measurement_x"],
                          "y": raw["measurement_y"], "z": raw["measurement_z"]})
    for joint in IPA_JOINTS:
        frame[joint] = np.degrees(raw[joint])
    frame.to_csv(path, index=False)


@pytest.fixture(scope="module")
def two_placements(tmp_path_factory):
    folder = tmp_path_factory.mktemp("two")
    return Run(folder, ROBOT, _simulated(folder), "--plate", str(PLATE_PATH))


@pytest.fixture(scope="module")
def one_placement(tmp_path_factory):
    folder = tmp_path_factory.mktemp("one")
    return Run(folder, ROBOT, _simulated(folder, "--placements", "A"), "--plate",
               str(PLATE_PATH))


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tracker")
    ipa_series_b(folder / "b.csv")
    return Run(folder, IPA / "ur10.yaml", folder / "b.csv")


@pytest.fixture(scope="module")
def hybrid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hybrid")
    return Run(folder, ROBOT, _simulated(folder, "--points", "20"), "--plate",
               str(PLATE_PATH))


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    folder = tmp_path_factory.mktemp("paper")
    return Run(folder, ROBOT, _simulated(folder), "--plate", str(PLATE_PATH), "--method",
               "paper")


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    folder = tmp_path_factory.mktemp("stopped")
    return Run(folder, ROBOT, _simulated(folder), "--plate", str(PLATE_PATH), "--max-iter",
               "2")


# ----------------------------------------------------------------- touches
def test_two_placements_headline_follows_the_data(two_placements):
    run = two_placements
    cover = run.pages[0]
    assert "60 touches of 12 holes at 2 plate placements (A, B)" in cover
    assert "one placement only" not in run.text and "one plate placement" not in run.text
    assert "Leave one placement out (each plate placement predicted" in cover
    assert "at 2 plate placements (A, B)" in run.proc.stdout.splitlines()[0]
    data = run.doc["data"]
    assert data["plate_placements"] == ["A", "B"] and data["setups"] == []
    assert data["rows"] == data["touches"] == 60 and data["points"] == 0
    assert run.doc["assessment"]["notes"] == [] and run.doc["converged"] is True
    assert run.doc["plate"]["used_pattern"] is True


def test_one_placement_says_so(one_placement):
    run = one_placement
    cover = run.pages[0]
    assert "30 touches of 6 holes at 1 plate placement (A)" in cover
    assert "calibrated from one plate placement only" in cover
    assert "Leave one placement out" not in cover
    assert "one plate placement only" in run.proc.stdout


def test_fitted_placement_poses_in_json_pdf_and_terminal(two_placements):
    poses = two_placements.doc["poses"]
    assert [(p["placement"], p["kind"], p["rows"]) for p in poses] == [
        ("A", "plate placement", 30), ("B", "plate placement", 30)]
    plate = load_plate(PLATE_PATH)
    for p in poses:  # near the plate file's rough placements (the robot is a few mm off)
        given = plate.placements[p["placement"]]
        assert np.allclose(p["xyz_mm"], given.xyz, atol=5.0)
        assert np.allclose(p["rpy_deg"], np.degrees(given.rpy), atol=1.0)
        assert f"{p['xyz_mm'][0]:.3f}" in two_placements.text
    assert "fitted pose of plate placement A (30 rows)" in two_placements.proc.stdout


def test_prior_spread_is_named_for_what_it_is(two_placements):
    text = two_placements.text
    assert "prior_workspace_mm" not in text and "plate_mm" not in text
    assert "the prior's spread ('evidence'), over the workspace" in text
    assert "the spread the prior assumes before the fit, not this robot's measured error" \
        in text
    assert "the prior, its scales estimated from these data, expects a robot" in \
        two_placements.proc.stdout


# ----------------------------------------------------------------- method paper
def test_paper_method_does_not_claim_the_pattern(paper):
    assert paper.doc["plate"]["used_pattern"] is False
    assert "known hole pattern not used in the fit" in paper.pages[0]
    assert "one placement only" not in paper.text and "one plate placement" not in paper.text
    assert "no leave-one-placement-out figure (method paper" in paper.pages[0]
    assert "minimum-norm step may shrink the robot" in paper.pages[0]


# ----------------------------------------------------------------- the iteration limit
def test_a_fit_stopped_at_its_limit_is_a_warning_everywhere(stopped):
    run = stopped
    assert run.doc["converged"] is False and run.doc["solver"]["success"] is False
    assert "did not converge" in run.doc["warnings"][0]
    warning = [line for line in run.proc.stderr.splitlines() if "did not converge" in line]
    assert len(warning) == 1 and "--max-iter" in warning[0]
    assert "NOT CONVERGED" in run.pages[0] and "--max-iter" in run.pages[0]
    assert "did not converge" in run.proc.stdout


def test_max_iter_option_reaches_the_solver(industrial, plate):
    from tests.sim_data import simulated

    _, _, meas = simulated(industrial, plate, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(industrial, meas, plate, max_iter=2, validation=False)
    assert not result.converged and result.to_dict()["converged"] is False
    assert all(s["iterations"] <= 2 for s in result.solver["stages"])
    assert "iteration limit" in result.warnings[0]


def test_an_unvalidated_fit_claims_no_single_placement(industrial, plate):
    """Without the validation figures (the demo used to identify so, then validate) the
    verdict says nothing about placements it did not look at."""
    from tests.sim_data import simulated

    _, _, meas = simulated(industrial, plate, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(industrial, meas, plate, validation=False)
    assert result.assessment["notes"] == []
    assert not any("one plate placement" in w for w in result.warnings)


# ----------------------------------------------------------------- tracker points only
def test_tracker_points_speak_of_points_and_set_ups(tracker):
    run = tracker
    first = run.proc.stdout.splitlines()[0]
    assert "1495 instrument points of 1 instrument set-up (T1)" in first
    for word in ("touches", "plate region", "hole"):
        assert word not in run.proc.stdout, word
    assert "calibrated from one instrument set-up only" in run.proc.stdout
    assert "optcal plan --points N --setups K" in run.proc.stdout
    assert "optcal plan --placements" not in run.proc.stdout
    assert "1495 instrument points of 1 instrument set-up (T1)" in run.pages[0]
    for words in ("touches", "Touch scatter", "None", "- mm", "hole", "plate", "Plate",
                  "far above"):
        assert words not in run.text, words
    data = run.doc["data"]
    assert data["points"] == data["rows"] == 1495 and data["touches"] == 0
    assert data["setups"] == ["T1"] and data["plate_placements"] == []


def test_tracker_report_is_short_and_holds_the_set_up_pose(tracker):
    assert len(tracker.pages) <= 8
    (pose,) = tracker.doc["poses"]
    assert pose["placement"] == "T1" and pose["kind"] == "instrument set-up"
    assert pose["rows"] == 1495 and len(pose["xyz_mm"]) == 3 and len(pose["rpy_deg"]) == 3
    assert "Fitted instrument set-up poses" in tracker.text
    assert f"{pose['xyz_mm'][1]:.3f}" in tracker.text
    assert "of 1495; the result file holds every row" in tracker.text


def test_held_out_points_are_judged_against_the_folds_spread(tracker):
    held = tracker.doc["validation"]["held_out_points"]
    assert len(held["fold_rms_mm"]) == held["folds"] == 5
    # 0.447 against 0.4415 mm on 1495 points: within the folds' spread, not "far above"
    assert "in line with the fitted figure" in tracker.pages[0]
    far = dict(held, rms_mm=1.5 * held["in_sample_rms_mm"])
    assert "beyond 2 standard errors" in held_out_verdict(far)


def test_report_takes_under_two_seconds(tracker):
    identify_report_bytes(tracker.doc)  # imports and font caches warm
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        identify_report_bytes(tracker.doc)
        best = min(best, time.perf_counter() - t0)
    print(f"report of 1495 points: {best:.2f} s")
    assert best < 2.0


def test_two_tracker_set_ups_are_held_out_in_turn(tmp_path):
    data = tmp_path / "p.csv"
    done = run_cli("simulate", str(ROBOT), "--points", "40", "--instruments", "2", "--out",
                   str(data), "--truth", str(tmp_path / "t.yaml"), "--seed", "3")
    assert done.returncode == 0, done.stderr
    run = Run(tmp_path, ROBOT, data)
    assert "80 instrument points of 2 instrument set-ups (T1, T2)" in run.pages[0]
    assert "Leave one set-up out (each instrument set-up predicted" in run.pages[0]
    assert "leave one set-up out: RMS" in run.proc.stdout
    assert "set-up only" not in run.pages[0] and run.doc["assessment"]["notes"] == []
    assert [p["placement"] for p in run.doc["poses"]] == ["T1", "T2"]


# ----------------------------------------------------------------- hybrid
def test_hybrid_names_both_kinds(hybrid):
    both = ("60 touches of 12 holes at 2 plate placements (A, B) and 20 instrument points "
            "of 1 instrument set-up (T1)")
    assert both in hybrid.proc.stdout.splitlines()[0] and both in hybrid.pages[0]
    assert "hole touches and instrument points" in hybrid.pages[0]
    assert "at the touched and measured configurations" in hybrid.proc.stdout
    kinds = [(p["placement"], p["kind"]) for p in hybrid.doc["poses"]]
    assert kinds == [("A", "plate placement"), ("B", "plate placement"),
                     ("T1", "instrument set-up")]
    assert hybrid.doc["data"]["setups"] == ["T1"]
    assert "plate placement or instrument set-up" in hybrid.pages[0]


# ----------------------------------------------------------------- writing
def test_a_failed_write_leaves_no_file(tmp_path):
    data = _simulated(tmp_path)
    out, pdf = tmp_path / "cal.yaml", tmp_path / "r.pdf"
    done = run_cli("identify", str(ROBOT), str(data), "--out", str(out), "--plate",
                   str(PLATE_PATH), "--report", str(pdf), "--json",
                   str(data / "r.json"))  # a folder that is a file: the last write fails
    assert done.returncode != 0 and len(done.stderr.strip().splitlines()) == 1
    assert not out.exists() and not pdf.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_nothing_calibrated_is_the_first_line(tmp_path):
    from optcal.files.measurements import measurements_frame, write_table
    from optcal.simulate import simulate_touches

    nominal, plate = load_robot(ROBOT), load_plate(PLATE_PATH)
    rng = np.random.default_rng(3)
    exp = simulate_touches(nominal, plate, rng, touches=1, nominal=nominal, seat_noise=0.0,
                           joint_noise=0.0)
    q = np.repeat(exp.q_recorded, 5, axis=0) + np.radians(0.002) * rng.normal(size=(60, 6))
    frame = measurements_frame(nominal, np.repeat(exp.placement, 5), np.repeat(exp.hole, 5),
                               np.tile(np.arange(1, 6), 12), q)
    data, out = tmp_path / "d.csv", tmp_path / "cal.yaml"
    write_table(frame, data)
    done = run_cli("identify", str(ROBOT), str(data), "--out", str(out))
    assert done.returncode == 0
    assert done.stdout.splitlines()[0].startswith("WARNING: nothing calibrated")
    assert "nothing calibrated" in done.stderr
    assert load_robot(out).calibration["unchanged"]
    assert load_measurements(data, nominal) is not None and out.exists()
