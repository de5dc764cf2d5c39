"""The shop floor in planning: joint readings rounded as a pendant shows them, the
operator's orientation error, approaches within reach."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.files.measurements import load_measurements
from optcal.simulate import quantise_readings, simulate_touches
from tests.conftest import PLATE_PATH, robot_path


def test_quantise_readings_rounds_in_the_file_units(industrial, rng):
    q = rng.uniform(-1.0, 1.0, (50, industrial.n_joints))
    out = quantise_readings(industrial, q, 2)
    deg = np.degrees(out)
    assert np.abs(deg - np.round(deg, 2)).max() < 1e-9
    assert np.abs(np.degrees(out - q)).max() <= 0.005 + 1e-12
    assert quantise_readings(industrial, q, None) is q


def test_simulate_touches_rounds_the_recorded_readings(industrial, plate, rng):
    exp = simulate_touches(industrial, plate, rng, touches=2, placements=["A"],
                           joint_decimals=1)
    deg = np.degrees(exp.q_recorded)
    assert np.abs(deg - np.round(deg, 1)).max() < 1e-9
    err = np.degrees(exp.q_recorded - exp.q_true)
    assert 0.01 < np.abs(err).max() <= 0.05 + 0.01  # rounding (0.05) plus 0.002 deg noise


def test_cli_simulate_joint_decimals(cli, tmp_path):
    data, truth = tmp_path / "d.csv", tmp_path / "t.yaml"
    proc = cli("simulate", robot_path("ur5"), PLATE_PATH, "--out", data, "--truth", truth,
               "--touches", "2", "--joint-decimals", "2")
    assert proc.returncode == 0, proc.stderr
    row = data.read_text().splitlines()[1].split(",")
    assert all(len(v.split(".")[-1]) <= 2 for v in row[3:])  # the pendant's text
    from optcal.model.robot import load_robot

    meas = load_measurements(data, load_robot(robot_path("ur5")))
    deg = np.degrees(meas.q)
    assert np.abs(deg - np.round(deg, 2)).max() < 1e-9
    proc = cli("simulate", robot_path("ur5"), PLATE_PATH, "--out", tmp_path / "e.csv",
               "--truth", tmp_path / "u.yaml", "--joint-decimals", "-1")
    assert proc.returncode != 0 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "e.csv").exists()


# --------------------------------------------------------------------- the model
def test_joint_sigmas_add_the_rounding_in_the_file_units():
    import math

    from optcal.model.robot import load_robot
    from planning.shopfloor import ShopFloor
    from tests.conftest import any_robot_path

    robot = load_robot(robot_path("industrial6r"))  # degrees
    plain = ShopFloor(joint_noise=0.002).joint_sigmas(robot)
    assert np.allclose(plain, math.radians(0.002))
    rounded = ShopFloor(joint_noise=0.002, joint_decimals=2).joint_sigmas(robot)
    assert np.allclose(rounded, math.radians(math.hypot(0.002, 0.01 / math.sqrt(12))))
    rad = load_robot(any_robot_path("mixed_prismatic"))  # radians, a prismatic joint (mm)
    s = ShopFloor(joint_noise=0.0, joint_decimals=3).joint_sigmas(rad)
    assert np.allclose(s, 0.001 / math.sqrt(12))  # rad and mm alike: the file's units


def test_orientation_draws_turn_the_flange_and_keep_the_sphere(industrial, rng):
    import math

    from optcal.model.kinematics import model_for
    from optcal.simulate import random_configurations
    from planning.shopfloor import ShopFloor

    q = random_configurations(industrial, 20, rng)
    shop = ShopFloor(orientation_error_deg=3.0)
    qs = shop.orientation_draws(industrial, q, draws=5)
    assert qs.shape == (5, 20, 6)
    model, p = model_for(industrial), industrial.parameters()
    R0 = model.pose(q, p)[:, :3, :3]
    for qd in qs:
        R = model.pose(qd, p)[:, :3, :3]
        angle = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", R, R0) - 1) / 2, -1, 1)))
        ok = np.abs(angle - 3.0) < 0.3  # first order: the angle, away from singularities
        assert ok.mean() >= 0.75 and abs(np.median(angle) - 3.0) < 0.1
        moved = np.linalg.norm(model.position(qd, p) - model.position(q, p), axis=1)
        assert np.median(moved) < 2.0 * 500 * math.radians(3.0) ** 2  # second order only
    assert ShopFloor(orientation_error_deg=0.0).orientation_draws(industrial, q).shape == \
        (1, 20, 6)


def test_covariance_is_the_inverse_information_without_joint_errors(industrial, plate, rng):
    from optcal.simulate import simulate_touches
    from planning.plan import Calibration, InformationModel
    from planning.shopfloor import ShopFloor

    exp = simulate_touches(industrial, plate, rng, touches=4, seat_noise=0.0, joint_noise=0.0)
    args = (exp.q_true, exp.placement, exp.hole, exp.seated_true)
    for joint_noise in (0.0, 0.002):
        shop = ShopFloor(joint_noise=joint_noise, orientation_error_deg=0.0)
        model = InformationModel.build(industrial, plate, Calibration.PLATE_PATTERN, *args,
                                       shop=shop, q_plate=exp.q_true)
        M, V = model.information(*args), model.covariance(*args)
        if joint_noise == 0.0:
            assert np.allclose(V, np.linalg.inv(M), rtol=1e-6, atol=1e-9)
        else:  # least squares is less efficient than weighing each touch by its noise
            gram = model.predictor.gram_criterion
            assert np.trace(gram @ V) > np.trace(gram @ np.linalg.inv(M)) * (1 + 1e-6)
        assert model.expected_std(*args) == \
            pytest.approx(0.01 * np.sqrt(np.trace(model.predictor.gram_criterion @ V)))


# --------------------------------------------------------------------- approaches
def test_candidates_are_drivable_as_optcal_program_drives_them(industrial, plate):
    from optcal.programs.touches import approach_configurations
    from planning.candidates import CandidateOptions, drivable, generate_candidates

    cand = generate_candidates(industrial, plate, 20, np.random.default_rng(2),
                               options=CandidateOptions(approach_mm=20.0))
    assert approach_configurations(industrial, cand.q, 20.0).reachable.mean() > 0.99
    free = generate_candidates(industrial, plate, 20, np.random.default_rng(2),
                               options=CandidateOptions(approach_mm=None))
    fast = drivable(industrial, free.q, 20.0)
    exact = approach_configurations(industrial, free.q, 20.0).reachable
    assert (fast == exact).mean() > 0.98  # the same rule, a faster solve


def test_tilt_margin_keeps_the_candidates_inside_the_cap(industrial, plate):
    import math

    from planning.candidates import CandidateOptions, generate_candidates

    cand = generate_candidates(industrial, plate, 15, np.random.default_rng(3),
                               options=CandidateOptions(tilt_margin_deg=5.0))
    assert np.degrees(cand.tilt.max()) <= math.degrees(plate.max_tilt) - 5.0 + 1e-9


def _default_plan(cli, tmp_path, name):
    out = tmp_path / f"{name}.csv"
    proc = cli("plan", robot_path(name), PLATE_PATH, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["industrial6r", "ur5"])
def test_optcal_program_accepts_the_default_plans(cli, tmp_path, name):
    """The default plan of every bundled 6R robot drives with a 20 mm approach (before
    3 of industrial6r's 60 touches near full reach had none)."""
    plan = _default_plan(cli, tmp_path, name)
    proc = cli("program", plan, robot_path(name), "--format", "krl", "--out",
               tmp_path / "touches.src", "--approach", "20")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "touches.src").read_text().count("PTP {") == 3 * 60


@pytest.mark.slow
def test_the_default_plan_of_the_prismatic_robot_has_its_approaches(cli, tmp_path):
    """paper-p5r has a prismatic joint, which no program format drives: its planned
    touches' approaches are what optcal program would check (planned_touches)."""
    from optcal.model.robot import load_robot
    from optcal.programs.touches import planned_touches

    robot = load_robot(robot_path("paper-p5r"))
    plan = load_measurements(_default_plan(cli, tmp_path, "paper-p5r"), robot)
    assert len(planned_touches(robot, plan, 20.0)) == 60
