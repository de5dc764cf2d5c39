"""``optcal demo``: every file written, PDFs with pages, printed headlines = the files."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from optcal.commands.demo import FILES, _robot_path
from optcal.compensate import base_frame_parameters, load_targets
from optcal.exceptions import DataError
from optcal.files.measurements import load_measurements
from optcal.files.plate import load_plate
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.robot import load_robot

from .conftest import PLATE_PATH, robot_path, run_cli

pytestmark = pytest.mark.slow  # the whole workflow, several times

NUM = r"([0-9]+\.[0-9]+)"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo run once, from a fresh folder with the default --out (reports/)."""
    cwd = tmp_path_factory.mktemp("demo")
    proc = run_cli("demo", "--seed", "3", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return cwd / "reports", proc.stdout


def _numbers(pattern: str, text: str) -> list[float]:
    match = re.search(pattern, text)
    assert match, f"no line matching {pattern!r} in:\n{text}"
    return [float(v) for v in match.groups()]


def test_every_file_is_written_and_listed(demo):
    out, stdout = demo
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        assert str(out / name).endswith(name) and name in stdout
    assert str(out.resolve()) in stdout


def test_pdfs_have_pages_with_the_headline(demo):
    from pypdf import PdfReader

    out, _ = demo
    result = json.loads((out / "result.json").read_text())
    ident = PdfReader(str(out / "identify_report.pdf"))
    plan = PdfReader(str(out / "plan_report.pdf"))
    assert len(ident.pages) >= 3 and len(plan.pages) >= 2
    cover = " ".join((ident.pages[0].extract_text() or "").split())
    from optcal.reports.identify import mm

    spacing = result["validation"]["summary"]
    for key in ("before_third", "after_third"):  # the cover shows the result's numbers
        assert f"mean {mm(spacing[key]['mean'])} mm" in cover, (key, cover)
    assert mm(result["truth"]["model"]["rms_mm"]) in cover


def test_identify_headline_matches_result_json(demo):
    out, stdout = demo
    result = json.loads((out / "result.json").read_text())
    spacing = result["validation"]["summary"]
    b_mean, a_mean, b_max, a_max = _numbers(
        rf"hole-spacing error .*: mean {NUM} -> {NUM} mm, max {NUM} -> {NUM} mm", stdout)
    assert b_mean == pytest.approx(spacing["before_third"]["mean"], abs=6e-5)
    assert a_mean == pytest.approx(spacing["after_third"]["mean"], abs=6e-5)
    assert b_max == pytest.approx(spacing["before_third"]["max"], abs=6e-5)
    assert a_max == pytest.approx(spacing["after_third"]["max"], abs=6e-5)
    nom, cal, cal_max = _numbers(
        rf"error vs the true robot after rigid alignment \(plate region\): RMS {NUM} -> {NUM}"
        rf" mm \(max {NUM} mm\)", stdout)
    assert nom == pytest.approx(result["truth"]["nominal"]["rms_mm"], abs=6e-5)
    assert cal == pytest.approx(result["truth"]["model"]["rms_mm"], abs=6e-5)
    assert cal_max == pytest.approx(result["truth"]["model"]["max_mm"], abs=6e-5)
    # and the calibration worked: the seed paper's figure and the truth both far better
    assert a_mean < 0.05 and a_max < 0.1 and b_mean > 10 * a_mean
    assert cal < nom / 20
    assert result["plate"]["used_pattern"] and result["solver"]["success"]
    assert result["data"]["touches"] == 60


def test_identification_is_optcal_identify_on_the_same_files(demo, tmp_path):
    """One path: the demo's headline follows its two placements, and its verdict is the one
    ``optcal identify`` gives on the demo's own files."""
    from tests.pdf_tools import page_texts

    out, stdout = demo
    cover = page_texts(out / "identify_report.pdf")[0]
    assert "60 touches of 12 holes at 2 plate placements (A, B)" in cover
    assert "one placement only" not in cover and "one plate placement" not in cover
    assert "Leave one placement out (each plate placement predicted" in cover
    assert "at 2 plate placements (A, B)" in stdout and "leave one placement out" in stdout
    demo_doc = json.loads((out / "result.json").read_text())
    summary = json.loads((out / "demo.json").read_text())["identify"]
    assert summary["shown_better"] is True and summary["converged"] is True
    assert demo_doc["assessment"]["shown_better"] is True
    res = tmp_path / "r.json"
    done = run_cli("identify", str(robot_path("industrial6r")), str(out / "data.csv"),
                   "--plate", str(PLATE_PATH), "--out", str(tmp_path / "cal.yaml"), "--json",
                   str(res), "--seed", "3")
    assert done.returncode == 0, done.stderr
    doc = json.loads(res.read_text())
    for key in ("predicted_better", "shown_better", "notes", "reasons"):
        assert doc["assessment"][key] == demo_doc["assessment"][key], key
    assert doc["validation"]["leave_one_placement_out"] == \
        demo_doc["validation"]["leave_one_placement_out"]
    assert doc["parameters"] == demo_doc["parameters"]


def test_files_chain(demo):
    """The plan is the data's touch list; the calibrated file is the result's robot."""
    out, _ = demo
    nominal = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    plan = load_measurements(out / "plan.csv", nominal, plate)
    data = load_measurements(out / "data.csv", nominal, plate)
    assert list(plan.hole) == list(data.hole) and list(plan.placement) == list(data.placement)
    assert len(data.q) == 60
    result = json.loads((out / "result.json").read_text())
    calibrated = load_robot(out / "calibrated.yaml")
    p = {d["name"]: d["calibrated"] for d in result["parameters"]}
    assert calibrated.joints[2].a == pytest.approx(p["a3"], abs=1e-12)
    truth = load_robot(out / "true.yaml")
    assert truth.name == "industrial6r-true"


def test_compensation_headline_from_the_files(demo):
    out, stdout = demo
    nominal = load_robot(robot_path("industrial6r"))
    calibrated = load_robot(out / "calibrated.yaml")
    truth = load_robot(out / "true.yaml")
    targets = load_targets(out / "targets.csv", nominal)
    commands = load_targets(out / "commands.csv", nominal)
    assert len(targets.q) == 12
    # exact in the model: p_cal(q_cmd) = p_nom(q_target), base frames
    intended = model_for(nominal).position(targets.q, base_frame_parameters(nominal))
    reached = model_for(calibrated).position(commands.q, base_frame_parameters(calibrated))
    assert np.abs(reached - intended).max() < 1e-6
    # on the true robot, in the model's frame after the rigid alignment over the touches
    from optcal.alignment import best_rigid_transform

    data = load_measurements(out / "data.csv", nominal)
    align = best_rigid_transform(sphere_positions(truth, data.q), model_for(calibrated).position(
        data.q, base_frame_parameters(calibrated)))
    before = np.linalg.norm(align.apply(sphere_positions(truth, targets.q)) - intended, axis=1)
    after = np.linalg.norm(align.apply(sphere_positions(truth, commands.q)) - intended, axis=1)
    b_mean, a_mean, b_max, a_max = _numbers(
        rf"true robot off the intended point: mean {NUM} -> {NUM} mm, max {NUM} -> {NUM} mm",
        stdout)
    assert b_mean == pytest.approx(before.mean(), abs=6e-5)
    assert a_mean == pytest.approx(after.mean(), abs=6e-5)
    assert b_max == pytest.approx(before.max(), abs=6e-5)
    assert a_max == pytest.approx(after.max(), abs=6e-5)
    result = json.loads((out / "result.json").read_text())
    assert a_max < 2 * result["truth"]["model"]["max_mm"] + 0.01
    assert b_mean > 20 * a_mean
    summary = json.loads((out / "demo.json").read_text())
    assert summary["compensate"]["true_after_mm"]["max"] == pytest.approx(after.max(),
                                                                           abs=1e-9)
    assert summary["seed"] == 3


def test_plan_headline_matches_plan(demo):
    from tests.pdf_tools import page_texts

    out, stdout = demo
    summary = json.loads((out / "demo.json").read_text())
    pred, rand = _numbers(rf"Predicted error over the workspace: {NUM} mm .*median of 10 "
                          rf"random plans {NUM} mm", stdout)
    assert pred == pytest.approx(summary["plan"]["pred_std_mm"], rel=1e-3)
    assert rand == pytest.approx(summary["plan"]["random_median_pred_std_mm"], rel=1e-3)
    assert pred < rand  # the optimised plan predicts better than the random ones
    # the plan report's cover gives the same sentence, word for word
    line = next(t for t in stdout.splitlines() if t.startswith("[1/4] plan"))
    sentence = line[line.index("Predicted error"):]
    assert sentence in page_texts(out / "plan_report.pdf")[0]


def test_robot_argument(tmp_path):
    assert _robot_path("ur5") == robot_path("ur5")
    own = tmp_path / "mine.yaml"
    own.write_text(robot_path("paper-p5r").read_text())
    assert _robot_path(str(own)) == own
    with pytest.raises(DataError, match="bundled"):
        _robot_path("no-such-robot")


def test_bad_robot_is_one_line_error(tmp_path):
    proc = run_cli("demo", "--robot", "no-such-robot", "--out", tmp_path / "r")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "no-such-robot" in proc.stderr
    assert not (tmp_path / "r").exists()


def test_same_seed_same_files(demo, tmp_path):
    """A second run with the same seed writes the same plan, data and calibrated robot."""
    out, _ = demo
    proc = run_cli("demo", "--seed", "3", "--out", tmp_path / "again")
    assert proc.returncode == 0, proc.stderr
    for name in ("plan.csv", "data.csv", "targets.csv"):
        assert (tmp_path / "again" / name).read_text() == (out / name).read_text(), name
    assert np.array_equal(load_robot(tmp_path / "again" / "true.yaml").parameters(),
                          load_robot(out / "true.yaml").parameters())
    first = json.loads((out / "result.json").read_text())
    second = json.loads((tmp_path / "again" / "result.json").read_text())
    a = np.array([p["calibrated"] for p in first["parameters"]])
    b = np.array([p["calibrated"] for p in second["parameters"]])
    assert np.abs(a - b).max() < 1e-9
