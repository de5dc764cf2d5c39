"""Second pass of planning: shoulder branches, joint noise in the information, designs for
a calibration with the plate pattern, the unscreened relaxation's bound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.simulate import random_configurations, sample_directions
from planning.candidates import _dedupe, branch_labels, frame_from_axis
from planning.candidates import solve_poses as _solve
from planning.plan import make_plan, noise_whitening
from tests.conftest import PLATE_PATH, robot_path


def test_ur5_labels_tell_all_eight_ik_solutions_apart():
    robot = load_robot(robot_path("ur5"))
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(4)
    d, s = sample_directions(plate, "A", 1, rng)
    R = frame_from_axis(robot.tool_axis_unit(), d, s)
    point = plate.seated_points_world("A")[:1]
    starts = 48
    q, ok = _solve(robot, np.repeat(point, starts, 0), np.repeat(R, starts, 0),
                   random_configurations(robot, starts, rng), rounds=20)
    rows = np.flatnonzero(ok)
    rows = rows[_dedupe(q[rows], np.zeros(len(rows), int), robot.revolute_mask)]
    assert len(rows) == 8  # the UR5's eight solutions of one pose
    labels = branch_labels(robot, q[rows])
    assert len(set(labels)) == 8
    assert {lab.split()[0][-1] for lab in labels} == {"f", "b"}  # shoulder front / back


def test_noise_whitening(industrial, rng):
    q = random_configurations(industrial, 5, rng)
    p = industrial.parameters()
    assert np.allclose(noise_whitening(industrial, q, p, 0.01, 0.0), np.eye(3))
    W = noise_whitening(industrial, q, p, 0.01, 0.002)
    Jq = model_for(industrial).jacobian_q(q, p) * math.radians(0.002)
    cov = 1e-4 * np.eye(3) + Jq @ Jq.transpose(0, 2, 1)
    assert np.allclose(W @ cov @ W.transpose(0, 2, 1), 1e-4 * np.eye(3), atol=1e-12)
    # the joint noise at the sphere is larger than the seating noise on this arm
    assert np.all(np.linalg.eigvalsh(cov).max(axis=1) > 2e-4)


@pytest.fixture(scope="module")
def pattern_plans():
    robot = load_robot(robot_path("paper-p5r"))
    plate = load_plate(PLATE_PATH)
    kw = dict(touches=5, candidates=25, seed=1, random_plans=8, criterion="I",
              joint_noise_deg=0.002)
    return (make_plan(robot, plate, calibration="hole points", **kw),
            make_plan(robot, plate, calibration="plate pattern", screen_keep=None, **kw))


@pytest.mark.slow
def test_pattern_design_minimises_the_pattern_error(pattern_plans):
    hole, pattern = pattern_plans
    key = "plate_pattern_workspace_mm"
    assert pattern.indices[key] <= hole.indices[key] * (1 + 1e-6)
    assert pattern.indices[key] < 0.75 * pattern.random_indices["median"][key]
    d = pattern.design
    # unscreened: the relaxation's optimum bounds (from below) the plan's exact value
    assert d.screened == len(pattern.candidates)
    assert d.bound <= d.exchanged * (1 + 1e-4)
    assert d.exchanged == pytest.approx(
        (pattern.indices[key] / pattern.noise_mm) ** 2, rel=1e-6)
    out = pattern.to_dict()
    assert out["design_calibration"] == "plate pattern" and out["joint_noise_deg"] == 0.002


def test_cli_pattern_and_joint_noise(cli, tmp_path):
    proc = cli("plan", robot_path("paper-p5r"), PLATE_PATH, "--out", tmp_path / "p.csv",
               "--candidates", "15", "--random-plans", "3", "--criterion", "I", "--pattern",
               "--joint-noise", "0.002")
    assert proc.returncode == 0, proc.stderr
    assert "relaxation (I)" in proc.stdout
    bad = cli("plan", robot_path("paper-p5r"), PLATE_PATH, "--out", tmp_path / "q.csv",
              "--joint-noise", "-1")
    assert bad.returncode == 2 and "--joint-noise" in bad.stderr


def test_batched_criterion_values_equal_the_single_ones(rng):
    from planning.design import Criterion, criterion_value, criterion_values

    A = rng.normal(size=(6, 5, 9))
    Mc = A @ A.transpose(0, 2, 1)
    G = np.cov(rng.normal(size=(5, 20)))
    T = 2.0 * np.linalg.qr(rng.normal(size=(5, 5)))[0]
    for c in Criterion:
        single = [criterion_value(x, c, G, T) for x in Mc]
        assert np.allclose(criterion_values(Mc, c, G, T), single, rtol=1e-10, atol=1e-12)


def test_schur_gradient_matches_finite_differences(rng):
    from planning.design import schur_gradient
    from planning.information import GroupBlocks

    J = rng.normal(size=(12, 3, 5))
    D = rng.normal(size=(12, 3, 6))
    blocks = GroupBlocks.build(J, D, np.repeat([0, 1], 6))
    w = rng.uniform(0.5, 1.0, 12)
    X = np.cov(rng.normal(size=(5, 9)))
    fd = []
    for i in range(12):
        e = np.zeros(12)
        e[i] = 1e-6
        fd.append((np.trace(X @ blocks.information(w + e))
                   - np.trace(X @ blocks.information(w - e))) / 2e-6)
    assert np.allclose(schur_gradient(blocks, w, X), fd, rtol=1e-6, atol=1e-6)
