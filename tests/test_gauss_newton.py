"""The Gauss-Newton / LM path: its Jacobians (against finite differences), its solution
(against IPOPT), the same with the compiled sphere Jacobian and the virtual machine, its
robust-loss continuation and its iteration counts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.identify import build_problem, make_options
from optcal.identify.solvers.gauss_newton import lm_stage
from optcal.identify.solvers.ipopt import ipopt_stage
from optcal.model.kinematics import SphereJacobian, model_for
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, random_configurations
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import simulated

_PROBLEMS: dict[tuple, object] = {}


def problem_of(plate: bool, loss: str = "squared", preset=ErrorPreset.INDUSTRIAL,
               name="industrial6r"):
    key = (plate, loss, preset, name)
    if key not in _PROBLEMS:
        nominal = load_robot(robot_path(name))
        pl = load_plate(PLATE_PATH)
        _, _, meas = simulated(nominal, pl, 7, preset)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _PROBLEMS[key] = build_problem(nominal, meas, pl if plate else None,
                                           make_options(loss=loss))
    return _PROBLEMS[key]


def _point(problem, rng):
    x = problem.x0.copy()
    m = len(problem.free)
    x[:m] += 0.05 * rng.normal(size=m)
    x[m:] += 0.01 * rng.normal(size=len(x) - m)
    return x


@pytest.mark.parametrize("plate", [False, True])
def test_jacobians_match_finite_differences(plate):
    problem = problem_of(plate)
    x = _point(problem, np.random.default_rng(1))
    r, Jx, Jn = problem.linearise(x)
    np.testing.assert_allclose(r, problem.residuals(x), atol=1e-9)
    m, h = len(problem.free), 1e-6
    for j in (0, m // 2, m - 1):  # corrections
        e = np.zeros_like(x)
        e[j] = h
        fd = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * h)
        np.testing.assert_allclose(Jx[:, :, j], fd, atol=1e-6)
    # the nuisance variables of the first row's group
    obs = problem.observations.observations[0]
    g, local = obs.group[0], obs.n_local
    rows = obs.group == g
    for j in range(local):
        e = np.zeros_like(x)
        e[m + local * g + j] = h
        fd = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * h)
        np.testing.assert_allclose(Jn[0][rows, :, j], fd[rows], atol=1e-6)


@pytest.mark.parametrize("plate", [False, True])
def test_compiled_and_virtual_machine_agree_to_round_off(plate, monkeypatch):
    problem = problem_of(plate, "huber")
    w = np.ones(problem.n_touches)
    model = model_for(problem.robot)
    assert SphereJacobian.of(model).compiled, "a C compiler is needed (apt-get install gcc)"
    fast, _ = lm_stage(problem, problem.x0, w, 0.03, 0.01)
    monkeypatch.setenv("OPTCAL_JIT", "0")
    monkeypatch.setattr(SphereJacobian, "_BY_MODEL", {})
    assert not SphereJacobian.of(model).compiled
    slow, _ = lm_stage(problem, problem.x0, w, 0.03, 0.01)
    assert fast.success and slow.success
    assert np.max(np.abs(fast.x - slow.x)) < 1e-9
    assert fast.objective == pytest.approx(slow.objective, rel=1e-12)


@pytest.mark.parametrize("loss,scale", [("squared", 1.0), ("huber", 0.03), ("soft_l1", 0.03)])
@pytest.mark.parametrize("plate", [False, True])
def test_same_optimum_as_ipopt_from_the_nominal(loss, scale, plate):
    """From the nominal start, at a robust scale of 3 sigma (the continuation through the
    squared loss is taken), to 1e-5 mm over the workspace, in few iterations."""
    problem = problem_of(plate, loss)
    w = np.ones(problem.n_touches)
    ours, _ = lm_stage(problem, problem.x0, w, scale, 0.01)
    ref, _ = ipopt_stage(problem, problem.x0, w, scale, 0.01)
    assert ours.success and ref.success
    assert ours.objective <= ref.objective * (1 + 1e-10)
    model = model_for(problem.robot)
    q = random_configurations(problem.robot, 200, np.random.default_rng(4))
    gap = np.linalg.norm(model.position(q, problem.parameters_of(ours.x))
                         - model.position(q, problem.parameters_of(ref.x)), axis=1)
    assert gap.max() < 1e-5
    assert ours.iterations <= 12


def test_paper_preset_from_far():
    problem = problem_of(True, "huber", ErrorPreset.PAPER, "paper-p5r")
    w = np.ones(problem.n_touches)
    ours, _ = lm_stage(problem, problem.x0, w, 1.0, 1.0)
    ref, _ = ipopt_stage(problem, problem.x0, w, 1.0, 1.0)
    assert ours.success
    assert ours.objective == pytest.approx(ref.objective, rel=1e-8)


@pytest.mark.parametrize("loss", ["squared", "huber"])
def test_a_hole_without_weight_keeps_its_point(loss):
    problem = problem_of(False, loss)
    w = np.ones(problem.n_touches)
    w[problem.observations.observations[0].group == 0] = 0.0
    stage, _ = lm_stage(problem, problem.x0, w, 0.03, 0.01)
    m = len(problem.free)
    assert stage.success and np.all(np.isfinite(stage.x))
    np.testing.assert_array_equal(stage.x[m:m + 3], problem.x0[m:m + 3])
