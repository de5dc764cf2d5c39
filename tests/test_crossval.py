"""The blocked held-out validation (optcal.identify.crossval) and the choices made by it
(optcal.identify.choices): folds, linearised scores against refits, coverage, the loss and
the joint terms on tracker data of one set-up."""

from __future__ import annotations

import math

import numpy as np

from optcal.files.measurements import make_measurements
from optcal.identify import identify
from optcal.identify.choices import DEFLECTION_DEG, physical_term_priors
from optcal.identify.crossval import CrossValidation, blocked_folds, coverage, kmeans, outside
from optcal.identify.downdate import Downdates
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, perturb_terms, simulate_points
from tests.conftest import robot_path
from tests.sim_data import simulated


def tracker(nominal, truth, seed=4, poses=120, setups=1, noise=0.02):
    rng = np.random.default_rng(seed)
    exp = simulate_points(truth, rng, poses=poses, instruments=setups, noise_mm=noise)
    return make_measurements(exp.q_recorded, placement=exp.placement,
                             point=exp.point_measured, touch=exp.touch, robot=nominal)


def test_folds_are_whole_placements_or_disjoint_joint_space_regions(industrial, plate):
    _, _, meas = simulated(industrial, plate, 1)
    result = identify(industrial, meas, plate, terms=())
    problem, outcome = result.fit_state
    folds = blocked_folds(problem, outcome.weights > 0)
    assert folds.kind == "placements" and len(folds) == len(set(meas.placement))
    one = meas.subset(np.flatnonzero(meas.placement == meas.placement[0]))
    single = identify(industrial, one, plate, terms=())
    problem, outcome = single.fit_state
    folds = blocked_folds(problem, outcome.weights > 0)
    assert folds.kind in ("joint-space regions", "holes by joint-space region")
    held = np.array(folds.held)
    assert np.all(held.sum(axis=0) == 1)  # every used row held out exactly once


def test_kmeans_separates_two_clusters():
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(0, 0.1, (20, 2)), rng.normal(5, 0.1, (30, 2))])
    labels = kmeans(points, 2)
    assert len(set(labels[:20])) == 1 and len(set(labels[20:])) == 1
    assert labels[0] != labels[-1]


def test_linearised_placement_scores_match_refits(industrial, plate):
    _, _, meas = simulated(industrial, plate, 2)
    result = identify(industrial, meas, plate, terms=())
    cv = CrossValidation(*result.fit_state)
    scores = cv.score()
    problem = result.fit_state[0]
    for f, (name, held) in enumerate(zip(cv.folds.names, cv.folds.held, strict=True)):
        keep = np.flatnonzero(meas.placement != name)
        refit = identify(industrial, meas.subset(keep), plate, terms=(), validation=False)
        rows = problem.rows[held]
        from optcal.model.kinematics import sphere_positions
        pos = sphere_positions(refit.robot, meas.q[rows])
        o = problem.observations.observations[0]
        targets = o.subset(np.flatnonzero(held)).fitted_targets(pos)
        exact = float(np.sqrt(np.mean(np.sum((pos - targets) ** 2, axis=1))))
        assert abs(scores.fold_rms[f] - exact) < 0.1 * exact + 1e-3, (name, exact)


def test_extra_precision_pins_a_correction_at_zero(industrial, plate):
    _, _, meas = simulated(industrial, plate, 3)
    result = identify(industrial, meas, plate, terms=())
    dd = Downdates(*result.fit_state)
    m = result.fit_state[0].n_free
    extra = np.zeros(m)
    extra[0] = 1e12
    pinned = dd.without(np.zeros(0, dtype=int), extra)
    assert abs(pinned[0]) < 1e-6 and np.any(np.abs(pinned[1:] - dd.x[1:m]) > 0)
    np.testing.assert_allclose(dd.without(np.zeros(0, dtype=int)), dd.x[:m])


def test_coverage_names_an_unvisited_branch_and_range():
    robot = load_robot(robot_path("ur5"))
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (50, 6))
    q[:, 2] = rng.uniform(0.3, 1.5, 50)  # elbow one side only
    cover = coverage(robot, q)
    assert cover["branches"]["elbow"]["negative"] == 0
    other = q.copy()
    other[:, 2] = -other[:, 2]
    beyond, reasons = outside(robot, cover, other)
    assert beyond.all() and any("elbow branch" in r for r in reasons)
    beyond, _ = outside(robot, cover, q)
    assert not beyond.any()


def test_terms_auto_runs_on_tracker_data_of_one_set_up():
    """Tracker data of one set-up: the joint terms were never chosen (no placement to hold
    out); now the joint-space folds choose them, and the result says where the data do not
    reach."""
    nominal = load_robot(robot_path("ur5"))
    rng = np.random.default_rng(7)
    truth = perturb_terms(perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL), rng,
                          math.radians(0.002), 0.0)
    meas = tracker(nominal, truth)
    auto = identify(nominal, meas)
    choice = auto.fit["choices"]["terms"]
    assert choice["folds"] == "joint-space regions"
    assert "compliance" in choice["chosen"], choice
    new = auto.validation["new_poses"]
    assert new["predicted_rms_mm"] > 0 and len(new["folds"]) >= 2
    assert "predicted on new poses" in auto.table()
    assert new["coverage"]["uncertainty"]["inside"]["mean_mm"] is not None


def test_a_wild_touch_stays_excluded_where_that_pays(industrial, plate):
    _, _, meas = simulated(industrial, plate, 4)
    from dataclasses import replace

    from optcal.model.kinematics import sphere_positions

    q = meas.q.copy()
    q[5, 1] += math.radians(0.5)  # one touch far off (several mm)
    bad = replace(meas, q=q)
    assert np.linalg.norm(sphere_positions(industrial, q[5:6]) -
                          sphere_positions(industrial, meas.q[5:6])) > 1.0
    result = identify(industrial, bad, plate, terms=())
    loss = result.fit["choices"]["loss"]
    assert loss["chosen"].endswith("excluded"), loss
    assert loss["excluded_touches"] and len(result.outliers) >= 1


def test_physical_priors_scale_compliance_from_the_link_masses():
    robot = load_robot(robot_path("ur5"))
    priors = physical_term_priors(robot)
    comp = [v for k, v in priors.items() if k.startswith("compliance")]
    assert comp and np.allclose(comp, comp[0])
    assert math.radians(DEFLECTION_DEG) / comp[0] > 10.0  # the largest gravity torque, N m
    assert all(math.isclose(v, math.radians(0.002)) for k, v in priors.items()
               if k.startswith(("hsin", "hcos")))


def test_a_fit_that_does_not_converge_says_what_to_change(industrial, plate):
    _, _, meas = simulated(industrial, plate, 5)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(industrial, meas, plate, terms=(), method="nlp", max_iter=1)
    note = next(w for w in result.warnings if "did not converge" in w)
    assert "--fix" in note and "--prior-class" in note


def test_a_prior_scale_candidate_is_scored_from_the_same_linearisation(industrial, plate):
    _, _, meas = simulated(industrial, plate, 6)
    result = identify(industrial, meas, plate, terms=())
    problem, outcome = result.fit_state
    cv = CrossValidation(problem, outcome)
    same = problem.scales / np.sqrt(problem.prior_precision)  # the fit's own prior
    np.testing.assert_allclose(cv.prior_change(same), 0.0, atol=1e-12)
    tight = cv.score(cv.prior_change(np.full(problem.n_free, 1e-4)))  # 0.1 um, 0.1 urad
    assert tight.rms > 2.0 * cv.score().rms  # pinned near the nominal: far worse held out
