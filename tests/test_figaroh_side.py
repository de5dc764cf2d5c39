"""benchmarks/figaroh_side.py: the simulated tracker data (always) and FIGAROH's calibration
(only with the 'figaroh' extra installed: pip install -e '.[figaroh]')."""

from __future__ import annotations

import functools
import importlib.metadata
import importlib.util
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from optcal.exceptions import ModelError
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from tests.conftest import robot_path

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmarks" / "figaroh_side.py"
_spec = importlib.util.spec_from_file_location("figaroh_side", BENCHMARK)
side = importlib.util.module_from_spec(_spec)
sys.modules["figaroh_side"] = side  # dataclasses look their module up there
_spec.loader.exec_module(side)


@pytest.fixture(scope="module")
def robot():
    return load_robot(robot_path("industrial6r"))


def seen_from(T: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    return (p_world - T[:3, 3]) @ T[:3, :3]


def test_noise_free_points_are_the_true_points_in_each_tracker_frame(robot):
    data = side.simulate_tracker_data(robot, np.random.default_rng(3), setups=3, poses=25,
                                      noise_mm=0.0)
    assert data.q.shape == (75, 6) and data.points_mm.shape == (75, 3)
    assert list(dict.fromkeys(data.setup.tolist())) == ["T1", "T2", "T3"]
    assert all(np.sum(data.setup == label) == 25 for label in ("T1", "T2", "T3"))
    p_true = sphere_positions(data.truth, data.q)
    assert np.all(p_true[:, 2] > side.MIN_PROBE_HEIGHT_MM)
    assert not np.allclose(sphere_positions(robot, data.q), p_true, atol=0.1)  # perturbed
    lo, hi = robot.joint_limits()
    assert np.all((data.q >= lo) & (data.q <= hi))
    for label, T in data.T_world_instrument.items():
        rows = data.setup == label
        np.testing.assert_allclose(data.points_mm[rows], seen_from(T, p_true[rows]),
                                   atol=1e-9)
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        assert side.TRACKER_DISTANCE_MM[0] <= math.hypot(*T[:2, 3]) <= \
            side.TRACKER_DISTANCE_MM[1]


def test_noise_has_the_asked_size_per_axis(robot):
    data = side.simulate_tracker_data(robot, np.random.default_rng(4), setups=1, poses=3000,
                                      noise_mm=0.02)
    T = data.T_world_instrument["T1"]
    residual = data.points_mm - seen_from(T, sphere_positions(data.truth, data.q))
    assert np.std(residual, axis=0) == pytest.approx([0.02] * 3, rel=0.06)
    assert np.abs(np.mean(residual, axis=0)).max() < 0.002


def test_same_seed_same_data_other_seed_other_data(robot):
    a, b, c = (side.simulate_tracker_data(robot, np.random.default_rng(s), poses=10)
               for s in (5, 5, 6))
    np.testing.assert_array_equal(a.points_mm, b.points_mm)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.allclose(a.q, c.q)


def test_registered_rows_put_every_setup_into_the_first_frame(robot):
    data = side.simulate_tracker_data(robot, np.random.default_rng(7), setups=2, poses=20,
                                      noise_mm=0.0)
    rows, points = side.figaroh_rows(data.points_mm, data.setup, side.SetupHandling.REGISTERED,
                                     data.T_world_instrument)
    np.testing.assert_array_equal(rows, np.arange(40))
    expected = seen_from(data.T_world_instrument["T1"], sphere_positions(data.truth, data.q))
    np.testing.assert_allclose(points, expected, atol=1e-9)
    rows, points = side.figaroh_rows(data.points_mm, data.setup, side.SetupHandling.FIRST_ONLY,
                                     None)
    np.testing.assert_array_equal(rows, np.arange(20))
    np.testing.assert_array_equal(points, data.points_mm[:20])
    with pytest.raises(ModelError, match="instrument poses"):
        side.figaroh_rows(data.points_mm, data.setup, side.SetupHandling.REGISTERED, None)


def test_tracker_frame_has_the_contract_columns_in_file_units(robot):
    data = side.simulate_tracker_data(robot, np.random.default_rng(8), poses=5)
    frame = side.tracker_frame(robot, data)
    assert list(frame.columns) == ["placement", "x", "y", "z", *robot.joint_names]
    np.testing.assert_allclose(frame[list(robot.joint_names)].to_numpy(),
                               np.degrees(data.q))  # industrial6r's file is in degrees
    np.testing.assert_array_equal(frame[["x", "y", "z"]].to_numpy(), data.points_mm)


def test_bad_arguments_and_method_names_are_model_errors(robot):
    with pytest.raises(ModelError):
        side.simulate_tracker_data(robot, np.random.default_rng(0), setups=0)
    with pytest.raises(ModelError):
        side.simulate_tracker_data(robot, np.random.default_rng(0), noise_mm=-1.0)
    with pytest.raises(ModelError, match="unknown FIGAROH method"):
        side.figaroh_estimation("newton")
    priors = side.figaroh_estimation("map", "industrial")["priors"]
    assert priors == {"translation": 5e-4, "rotation": pytest.approx(math.radians(0.1)),
                      "joint_offset": pytest.approx(math.radians(0.1))}


def test_evaluate_is_zero_for_the_truth_moved_rigidly(robot):
    rng = np.random.default_rng(9)
    truth = side.perturb_robot(robot, rng)
    q = side.evaluation_configurations(robot, rng, 50)
    R = side.random_rotation(rng)

    def moved(qq):
        return sphere_positions(truth, qq) @ R.T + [100.0, -20.0, 3.0]

    assert side.evaluate(truth, moved, q).max < 1e-9
    nominal = side.evaluate(truth, lambda qq: sphere_positions(robot, qq), q)
    assert 0.1 < nominal.rms < nominal.max


# --------------------------------------------------------------------- with the extra
def figaroh_installed() -> bool:
    try:
        importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return False
    return importlib.util.find_spec("figaroh") is not None


def needs_figaroh(test):
    """A test of the FIGAROH half: FIGAROH and example-robot-data are in the test extra, so
    a missing one is a failure, not a skip."""
    def run(*args, **kwargs):
        assert figaroh_installed(), "pip install '.[test]' installs figaroh and " \
            "example-robot-data"
        return test(*args, **kwargs)
    return functools.wraps(test)(run)


@pytest.fixture(scope="module")
def ur10(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ur10")
    return side.import_ur10(folder)


@needs_figaroh
def test_imported_ur10_agrees_with_pinocchio_and_has_the_probe_offset(ur10):
    robot, urdf = ur10
    assert robot.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                                 "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    assert side.fk_difference(robot, urdf, np.random.default_rng(1)) < 1e-9
    np.testing.assert_allclose(robot.tool_xyz, (40.0, -25.0, 92.2 + 110.0), atol=1e-6)


@needs_figaroh
def test_figaroh_recovers_a_noise_free_truth(ur10):
    robot, urdf = ur10
    data = side.simulate_tracker_data(robot, np.random.default_rng(2), setups=2, poses=30,
                                      noise_mm=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = side.calibrate_with_figaroh(urdf, data.q, data.points_mm, data.setup,
                                             estimation={"method": "excitation"})
    assert result.converged and result.status == "CALIBRATED"
    assert result.rows == 30 and result.handling is side.SetupHandling.FIRST_ONLY
    assert result.rmse_mm < 1e-4
    assert 0.0 < result.seconds and set(result.stage_seconds) >= {"initialize", "solve"}
    assert {"base_px", "pEEx_1"} <= set(result.parameters)
    q_eval = side.evaluation_configurations(robot, np.random.default_rng(3), 100)
    assert side.evaluate(data.truth, result.positions, q_eval).rms < 1e-3
    nominal = side.evaluate(data.truth, lambda q: sphere_positions(robot, q), q_eval)
    assert nominal.rms > 0.5


def make_row(model, given, rms, seconds):
    return side.Row(0, model, given, None, side.Accuracy(rms, 2 * rms), seconds, seconds, None)


def test_judge_compares_with_figaroh_s_most_accurate_method(capsys):
    registered = "80 pts, all, true registration"
    rows = [make_row("FIGAROH excitation", registered, 0.010, 2.0),
            make_row("FIGAROH map", registered, 0.012, 1.0),
            make_row("FIGAROH map", "40 pts, set-up T1 only", 0.020, 1.0)]
    assert not side.judge(rows, side.SetupHandling.REGISTERED)  # no optcal row: a miss
    assert "not judged (a miss)" in capsys.readouterr().out
    fast_and_good = rows + [make_row("optcal", "80 pts, all set-ups", 0.010, 0.2)]
    assert side.judge(fast_and_good, side.SetupHandling.REGISTERED)
    out = capsys.readouterr().out
    assert "FIGAROH excitation" in out and "PASS" in out and "10.0x" in out
    worse = rows + [make_row("optcal", "80 pts, all set-ups", 0.011, 0.1)]
    assert not side.judge(worse, side.SetupHandling.REGISTERED)
    assert not side.judge(worse, side.SetupHandling.FIRST_ONLY)  # no optcal row on T1 alone
    first = worse + [make_row("optcal", "40 pts, set-up T1 only", 0.011, 0.1)]
    assert side.judge(first, side.SetupHandling.FIRST_ONLY)  # 0.011 <= 0.020, 10x faster
    slow = rows + [make_row("optcal", "80 pts, all set-ups", 0.005, 0.5)]
    assert not side.judge(slow, side.SetupHandling.REGISTERED)


def test_optcal_row_times_and_scores_the_fit_it_is_given(robot):
    data = side.simulate_tracker_data(robot, np.random.default_rng(10), poses=10)
    q_eval = side.evaluation_configurations(robot, np.random.default_rng(11), 30)
    seen = []

    def fit(nominal, d):
        seen.append(len(d.setup))
        return (lambda q: sphere_positions(d.truth, q)), 0.25

    rows = side.optcal_rows(10, robot, data, q_eval, fit)
    assert [r.given for r in rows] == ["10 pts, set-up T1 only", "20 pts, all set-ups"]
    assert seen == [10, 20]
    assert all(r.model == "optcal" and r.seconds == 0.25 and r.accuracy.max < 1e-9
               for r in rows)


def test_judge_leaves_out_a_method_figaroh_failed_with(capsys):
    registered = "80 pts, all, true registration"
    failed = side.Row(0, "FIGAROH map_cv", registered, None,
                      side.Accuracy(math.nan, math.nan), None, None, False, "refused")
    rows = [failed, make_row("FIGAROH excitation", registered, 0.010, 2.0),
            make_row("optcal", "80 pts, all set-ups", 0.009, 0.1)]
    assert side.judge(rows, side.SetupHandling.REGISTERED)
    assert "against FIGAROH excitation" in capsys.readouterr().out
    assert not side.judge([failed, rows[2]], side.SetupHandling.REGISTERED)  # nothing to beat
    assert "FIGAROH failed with every method" in capsys.readouterr().out
