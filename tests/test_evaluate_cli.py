import json

import numpy as np
import pytest

from optcal.alignment import evaluate_models
from optcal.files.measurements import measurements_frame, write_table
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot, save_robot
from optcal.simulate import perturb_robot, simulate_touches
from tests.conftest import PLATE_PATH, robot_path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A nominal, a true robot, a 'model' halfway between them and simulated data."""
    folder = tmp_path_factory.mktemp("evaluate")
    nominal = load_robot(robot_path("ur5"))
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(6)
    truth = perturb_robot(nominal, rng)
    exp = simulate_touches(truth, plate, rng, seat_noise=0.0, joint_noise=0.0)
    half = nominal.with_parameters(0.5 * (nominal.parameters() + truth.parameters()))
    paths = {"truth": folder / "true.yaml", "half": folder / "half.yaml",
             "data": folder / "data.csv", "folder": folder}
    save_robot(truth, paths["truth"])
    save_robot(half, paths["half"])
    write_table(measurements_frame(nominal, exp.placement, exp.hole, exp.touch,
                                   exp.q_recorded), paths["data"])
    return nominal, truth, half, plate, paths


def test_evaluate_prints_and_writes_the_figures(cli, files):
    nominal, truth, half, plate, paths = files
    out = paths["folder"] / "figures.json"
    done = cli("evaluate", robot_path("ur5"), paths["truth"], paths["half"], "--plate",
               PLATE_PATH, "--data", paths["data"], "--json", out, "--seed", "4",
               "--count", "40")
    assert done.returncode == 0, done.stderr
    assert "workspace" in done.stdout and "plate" in done.stdout
    assert "hole spacing" in done.stdout
    doc = json.loads(out.read_text())
    # the same figures as the library, same seed
    ref = evaluate_models(nominal, truth, half, plate, np.random.default_rng(4), count=40)
    for region in ("workspace", "plate"):
        got, want = doc["regions"][region], ref.region(region)
        # (equal up to the deg/rad round trip of the robot files)
        assert got["model"]["rms_mm"] == pytest.approx(want.model_rms_mm, rel=1e-9)
        assert got["nominal"]["max_mm"] == pytest.approx(want.nominal_max_mm, rel=1e-9)
        # halfway between nominal and truth: about half the error
        assert 0.3 < want.model_rms_mm / want.nominal_rms_mm < 0.7
    summary = doc["validation"]["summary"]
    assert summary["before_third"]["mean"] > 0.05
    assert 0.2 < summary["after_mean"]["mean"] / summary["before_mean"]["mean"] < 0.8
    assert len(doc["validation"]["pairs"]) == 14
    assert doc["warnings"] == []


def test_truth_as_model_without_plate(cli, files):
    _, _, _, _, paths = files
    out = paths["folder"] / "bare.json"
    done = cli("evaluate", robot_path("ur5"), paths["truth"], paths["truth"], "--data",
               paths["data"], "--json", out, "--count", "30")
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert list(doc["regions"]) == ["workspace"]
    assert doc["regions"]["workspace"]["model"]["max_mm"] < 1e-9
    assert doc["regions"]["workspace"]["nominal"]["rms_mm"] > 0.1
    assert doc["validation"]["pairs"] == []
    assert "no plate" in done.stderr and "no plate" in doc["warnings"][0]


def test_bad_input_is_one_line_and_writes_nothing(cli, files):
    _, _, _, _, paths = files
    out = paths["folder"] / "never.json"
    done = cli("evaluate", robot_path("ur5"), paths["truth"], robot_path("paper-p5r"),
               "--json", out)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1
    assert "differ from those of the nominal robot" in done.stderr
    assert not out.exists()
    done = cli("evaluate", robot_path("ur5"), paths["folder"] / "missing.yaml",
               paths["truth"], "--json", out)
    assert done.returncode == 2 and "not found" in done.stderr
    assert not out.exists()


def test_help_lists_evaluate(cli):
    done = cli("--help")
    assert done.returncode == 0 and "evaluate" in done.stdout
    done = cli("evaluate", "--help")
    assert done.returncode == 0 and "--plate" in done.stdout and "--seed" in done.stdout
