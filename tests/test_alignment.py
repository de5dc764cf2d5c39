import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from optcal.alignment import (
    aligned_errors,
    best_rigid_transform,
    evaluate_models,
    plate_configurations,
    rms,
    scoring_sample,
)
from optcal.exceptions import ModelError
from optcal.model.kinematics import sphere_positions, stylus_directions
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, tilt_of
from tests.conftest import robot_path


def test_recovers_a_known_rigid_motion(rng):
    source = rng.normal(scale=300.0, size=(50, 3))
    R = Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix()
    t = np.array([10.0, -250.0, 37.5])
    found = best_rigid_transform(source, source @ R.T + t)
    assert np.abs(found.R - R).max() < 1e-12
    assert np.abs(found.t - t).max() < 1e-9
    assert aligned_errors(source, source @ R.T + t).max() < 1e-9


def test_matches_an_independent_solver_and_is_a_proper_rotation(rng):
    source = rng.normal(scale=100.0, size=(40, 3))
    target = source @ Rotation.random(random_state=3).as_matrix().T + rng.normal(size=(40, 3))
    found = best_rigid_transform(source, target)
    assert np.linalg.det(found.R) == pytest.approx(1.0, abs=1e-12)
    # scipy's Wahba solver on the centred sets solves the same problem
    ref, _ = Rotation.align_vectors(target - target.mean(0), source - source.mean(0))
    assert np.abs(found.R - ref.as_matrix()).max() < 1e-9
    cost = np.sum((found.apply(source) - target) ** 2)
    for _ in range(5):  # any other rigid motion is worse
        dR = Rotation.from_rotvec(1e-3 * rng.normal(size=3)).as_matrix()
        moved = (source @ found.R.T) @ dR.T + found.t + 1e-2 * rng.normal(size=3)
        assert np.sum((moved - target) ** 2) > cost
    # a mirrored set is not matched by a reflection
    mirrored = source * np.array([1.0, 1.0, -1.0])
    assert np.linalg.det(best_rigid_transform(source, mirrored).R) == pytest.approx(1.0)
    assert aligned_errors(source, mirrored).max() > 1.0


def test_rejects_bad_point_sets():
    with pytest.raises(ModelError):
        best_rigid_transform(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(ModelError):
        best_rigid_transform(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ModelError):
        best_rigid_transform(np.full((4, 3), np.nan), np.zeros((4, 3)))


@pytest.fixture(scope="module")
def robots():
    nominal = load_robot(robot_path("industrial6r"))
    truth = perturb_robot(nominal, np.random.default_rng(4), ErrorPreset.INDUSTRIAL)
    return nominal, truth


def test_truth_and_rigidly_moved_truth_have_no_error(robots, plate):
    nominal, truth = robots
    moved = truth.with_parameters(np.concatenate([
        truth.parameters(include_base=False), [40.0, -7.0, 3.0, 0.05, -0.02, 0.3]]))
    evaluation = evaluate_models(nominal, truth, moved, plate, np.random.default_rng(1),
                                 count=60)
    assert [r.region for r in evaluation.regions] == ["workspace", "plate"]
    for region in evaluation.regions:
        assert region.model_rms_mm < 1e-9 and region.model_max_mm < 1e-9
        assert region.nominal_rms_mm > 0.1
        assert region.nominal_max_mm >= region.nominal_rms_mm
        assert region.count >= 55
    assert "tilt cone" in evaluation.region("plate").description
    assert evaluation.to_dict()["plate"]["model"]["rms_mm"] < 1e-9


def test_figures_match_a_direct_computation_and_repeat_with_the_seed(robots):
    nominal, truth = robots
    first = evaluate_models(nominal, truth, nominal, None, np.random.default_rng(9), count=80)
    again = evaluate_models(nominal, truth, nominal, None, np.random.default_rng(9), count=80)
    assert first == again
    ws = first.region("workspace")
    assert ws.model_rms_mm == ws.nominal_rms_mm
    q = np.random.default_rng(9)
    from optcal.simulate import random_configurations
    qs = random_configurations(truth, 80, q)
    errors = aligned_errors(sphere_positions(nominal, qs), sphere_positions(truth, qs))
    assert ws.nominal_rms_mm == pytest.approx(rms(errors), rel=1e-12)
    assert ws.nominal_max_mm == pytest.approx(errors.max(), rel=1e-12)
    # alignment matters: without it the error is larger (the errors include a rigid part)
    raw = np.linalg.norm(sphere_positions(nominal, qs) - sphere_positions(truth, qs), axis=1)
    assert rms(raw) > ws.nominal_rms_mm


def test_plate_configurations_seat_the_probe_within_the_tilt_cone(robots, plate):
    _, truth = robots
    q = plate_configurations(truth, plate, 24, np.random.default_rng(2))
    assert len(q) == 24
    lo, hi = truth.joint_limits()
    assert np.all(q >= lo - 1e-12) and np.all(q <= hi + 1e-12)
    pos = sphere_positions(truth, q)
    for k, name in enumerate(plate.placements):
        rows = slice(12 * k, 12 * k + 12)
        seated = plate.seated_points_world(name)
        assert np.abs(pos[rows] - np.tile(seated, (2, 1))).max() < 1e-6
        tilt = tilt_of(plate, name, stylus_directions(truth, q[rows]))
        assert tilt.max() <= plate.max_tilt + 1e-9
        assert np.ptp(tilt) > math.radians(2)


def test_structures_must_match(robots):
    nominal, truth = robots
    other = load_robot(robot_path("paper-p5r"))
    with pytest.raises(ModelError):
        evaluate_models(nominal, truth, other)


def _one_problem_at_a_time(solve_ik):
    """``solve_ik`` solving each of its problems in a call of its own (the reference the
    batched calls must reproduce)."""
    from optcal.model.ik import IKSolution

    def solve(model, p, target_pos, q0, lo, hi, target_rot=None, **options):
        parts = [solve_ik(model, p, target_pos[k:k + 1], q0[k:k + 1], lo, hi,
                          target_rot=None if target_rot is None else target_rot[k:k + 1],
                          **options) for k in range(len(q0))]
        return IKSolution(*(np.concatenate([getattr(s, f) for s in parts])
                            for f in ("q", "position_error", "orientation_error", "converged",
                                      "within_limits")),
                          iterations=max(s.iterations for s in parts))
    return solve


def test_scoring_sample_solved_in_batches_equals_one_configuration_at_a_time(
        robots, plate, monkeypatch):
    import optcal.simulate

    nominal, _ = robots
    batched = scoring_sample(nominal, plate, 12, np.random.default_rng(4))
    monkeypatch.setattr(optcal.simulate, "solve_ik",
                        _one_problem_at_a_time(optcal.simulate.solve_ik))
    alone = scoring_sample(nominal, plate, 12, np.random.default_rng(4))
    assert batched.keys() == alone.keys()
    for name in batched:
        assert batched[name].shape == alone[name].shape
        assert np.abs(sphere_positions(nominal, batched[name])
                      - sphere_positions(nominal, alone[name])).max() < 1e-6
