"""``optcal identify`` end to end: files, the result JSON, errors, the seed table."""

from __future__ import annotations

import json
import math

import numpy as np

from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import simulated

SEED_TABLE = robot_path("paper-p5r").parents[1] / "examples" / "seed_table1.csv"


def _simulate(tmp_path, cli, robot="industrial6r", seed=2):
    data, true = tmp_path / "d.csv", tmp_path / "t.yaml"
    out = cli("simulate", robot_path(robot), PLATE_PATH, "--out", data, "--truth", true,
              "--seed", seed)
    assert out.returncode == 0, out.stderr
    return data, true


def test_identify_with_plate_writes_robot_and_schema_b_json(tmp_path, cli):
    data, true = _simulate(tmp_path, cli)
    out, res = tmp_path / "cal.yaml", tmp_path / "r.json"
    run = cli("identify", robot_path("industrial6r"), data, "--out", out, "--plate",
              PLATE_PATH, "--json", res, "--truth", true)
    assert run.returncode == 0, run.stderr
    assert "identified 21 of 39" in run.stdout and "leave one hole out" in run.stdout
    # the prior's figure is its allowance, not the nominal's error on this robot
    assert "the prior's:" not in run.stdout and "not this robot's measured error" in run.stdout
    cal = load_robot(out)
    assert cal.calibration["method"] == "lm" and cal.calibration["scale_observable"]
    assert "d2" in cal.calibration["fixed"]
    d = json.loads(res.read_text())
    assert d["method"] == "lm" and d["plate"]["used_pattern"] is True
    assert d["robot"]["file"].endswith("industrial6r.yaml") and d["data"]["touches"] == 60
    assert d["truth"]["model"]["rms_mm"] < d["truth"]["nominal"]["rms_mm"] / 20
    assert d["validation"]["summary"]["after_third"]["max"] < 0.1
    # the calibrated file holds the identified values exactly
    a3 = next(p for p in d["parameters"] if p["name"] == "a3")
    assert cal.joints[2].a == a3["calibrated"]
    assert list(tmp_path.glob(".*.tmp")) == []


def test_identify_without_plate_says_the_scale_is_not_observable(tmp_path, cli):
    data, _ = _simulate(tmp_path, cli)
    out = tmp_path / "cal.yaml"
    run = cli("identify", robot_path("industrial6r"), data, "--out", out, "--method", "lm",
              "--fix", "a2", "--bound", "a3=0.01", "--keep-outliers")
    assert run.returncode == 0, run.stderr
    assert "scale is not observable" in run.stderr and "NOT observable" in run.stdout
    cal = load_robot(out)
    assert cal.calibration["method"] == "lm"
    assert "a2" in cal.calibration["fixed"] and "user" in cal.calibration["fixed"]["a2"]
    assert abs(cal.joints[2].a - 270.0) <= 0.01 + 1e-9


def test_bad_input_writes_nothing(tmp_path, cli):
    data, _ = _simulate(tmp_path, cli)
    out, res = tmp_path / "cal.yaml", tmp_path / "r.json"
    for extra in (["--bound", "zz=1"], ["--fix", "nope"], ["--bound", "a3=-1"],
                  ["--bound", "a3"]):
        run = cli("identify", robot_path("industrial6r"), data, "--out", out, "--json", res,
                  *extra)
        assert run.returncode == 2, run.stdout
        assert len(run.stderr.strip().splitlines()) == 1
        assert not out.exists() and not res.exists()


def test_seed_table_through_the_cli(tmp_path, cli):
    """The paper's own table does not fit the bundled paper-p5r (not the paper's geometry):
    refused with the reason and nothing written; --force writes it, every line kept."""
    out, res = tmp_path / "cal.yaml", tmp_path / "r.json"
    run = cli("identify", robot_path("paper-p5r"), SEED_TABLE, "--out", out, "--json", res)
    assert run.returncode == 2, run.stdout
    assert "do not fit the robot file" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
    assert not out.exists() and not res.exists()
    run = cli("identify", robot_path("paper-p5r"), SEED_TABLE, "--out", out, "--json", res,
              "--force")
    assert run.returncode == 0, run.stderr
    d = json.loads(res.read_text())
    assert d["data"]["touches"] == 30 and d["data"]["placements"] == ["A"]
    assert d["fit"]["rms_after_mm"] < d["fit"]["rms_before_mm"]
    lines = [t["line"] for t in d["touches"]]
    assert lines == list(range(2, 32))


def test_seed_like_simulated_table_through_the_cli(tmp_path, cli):
    nominal = load_robot(robot_path("paper-p5r"))
    from optcal.files.plate import load_plate

    truth, exp, meas = simulated(nominal, load_plate(PLATE_PATH), 8, ErrorPreset.PAPER)
    rows = np.flatnonzero(meas.placement == "B")
    frame = meas.table.iloc[rows][["hole", "touch", *nominal.joint_names]].copy()
    frame.loc[frame["touch"] != "1", "hole"] = ""
    data = tmp_path / "seed_like.csv"
    data.write_text(frame.to_csv(index=False))
    out, res = tmp_path / "cal.yaml", tmp_path / "r.json"
    run = cli("identify", robot_path("paper-p5r"), data, "--out", out, "--json", res)
    assert run.returncode == 0, run.stderr
    d = json.loads(res.read_text())
    assert d["identifiability"]["scale_observable"] is True
    assert d["fit"]["rms_after_mm"] < 0.05 < d["fit"]["rms_before_mm"]
    assert math.isfinite(d["uncertainty"]["plate_mm"]["mean"])


def test_report_without_the_report_module_is_a_clear_error(tmp_path, cli):
    import importlib.util

    if importlib.util.find_spec("optcal.reports.identify") is not None:
        return  # the deliver branch's report writer is present: covered by its own tests
    data, _ = _simulate(tmp_path, cli)
    out = tmp_path / "cal.yaml"
    run = cli("identify", robot_path("industrial6r"), data, "--out", out, "--report",
              tmp_path / "r.pdf")
    assert run.returncode == 2 and "report_identify" in run.stderr
    assert not out.exists()


def test_paper_method_through_the_cli(tmp_path, cli):
    data, true = _simulate(tmp_path, cli)
    out, res = tmp_path / "cal.yaml", tmp_path / "r.json"
    run = cli("identify", robot_path("industrial6r"), data, "--out", out, "--plate", PLATE_PATH,
              "--method", "paper", "--json", res, "--truth", true)
    assert run.returncode == 0, run.stderr
    assert "paper's method" in run.stdout
    d = json.loads(res.read_text())
    assert d["method"] == "paper" and d["solver"]["iterations"] == 1
    # on an all-revolute robot the paper's step shrinks the robot: far from the truth
    assert d["truth"]["model"]["rms_mm"] > d["truth"]["nominal"]["rms_mm"]
    assert load_robot(out).calibration["method"] == "paper"
