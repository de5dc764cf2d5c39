"""Linearised leave-out (optcal.identify.downdate): exact for the linearised problem, close to
full refits, and the fast leave-one-hole-out equal to the one through refitted robots."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.hole_spacing import leave_one_hole_out
from optcal.identify import identify
from optcal.identify.holdout import Holdout
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import simulated


@pytest.fixture(scope="module")
def fitted():
    nominal = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    truth, _, meas = simulated(nominal, plate, 11)
    result = identify(nominal, meas, plate, loss="squared", keep_outliers=True,
                      validation=False)
    return nominal, plate, meas, result


def _dense_step(problem, outcome, keep):
    """One Gauss-Newton step from the solution on the rows ``keep``, every unknown (the
    corrections and the nuisance) in one dense system: the linearised problem solved."""
    r, Jx, Jn = problem.linearise(outcome.x)
    m, nn = problem.n_free, problem.n_nuisance
    J = np.zeros((len(r), 3, m + nn))
    J[:, :, :m] = Jx
    col = m
    for o, s, jn in zip(problem.observations, problem.observations.spans, Jn, strict=True):
        for g in range(o.n_groups):
            rows = np.arange(s.start, s.stop)[o.group == g]
            J[rows, :, col:col + o.n_local] = jn[o.group == g]
            col += o.n_local
    J, r = J[keep].reshape(-1, m + nn), r[keep].reshape(-1)
    prior = np.zeros(m + nn)
    prior[:m] = outcome.prior_sigma ** 2 * problem.prior_precision
    H = J.T @ J + np.diag(prior)
    g = J.T @ r + prior * outcome.x
    return outcome.x[:m] - np.linalg.solve(H, g)[:m]


def test_downdate_is_the_linearised_problem_solved(fitted):
    _, _, meas, result = fitted
    holdout = Holdout(*result.fit_state)
    problem, outcome = result.fit_state
    placement = meas.placement[problem.rows]
    hole = meas.hole[problem.rows]
    # at the solution: the linearised problem of all rows takes no step
    assert np.abs(_dense_step(problem, outcome, placement != "")
                  - outcome.x[:problem.n_free]).max() < 1e-3
    for held in ((hole == "3") & (placement == "A"), (hole == "2") & (placement == "B"),
                 np.arange(len(hole)) == 3):
        down = holdout.downdates.without(held)
        dense = _dense_step(problem, outcome, ~held)
        moved = np.abs(holdout.downdates.Jx @ (down - outcome.x[:problem.n_free])).max()
        assert moved > 1e-3  # mm: leaving the rows out moves the model
        assert np.abs(holdout.downdates.Jx @ (down - dense)).max() < 1e-9 * max(moved, 1.0)


def test_downdate_is_close_to_a_full_refit(fitted):
    nominal, plate, meas, result = fitted
    holdout = Holdout(*result.fit_state)
    full = sphere_positions(result.robot, meas.q)
    for hole in ("1", "5"):
        held = np.flatnonzero((meas.placement == "A") & (meas.hole == hole))
        keep = np.setdiff1d(np.arange(len(meas)), held)
        refit = identify(nominal, meas.subset(keep), plate, loss="squared",
                         keep_outliers=True, validation=False)
        exact = sphere_positions(refit.robot, meas.q)
        fast = holdout.points_without(held, np.arange(len(meas)))
        change = np.abs(exact - full).max()
        assert change > 1e-4  # holding a hole out does move the model
        assert np.abs(fast - exact).max() < 0.05 * change


def test_fast_leave_one_hole_out_equals_the_refit_route(fitted):
    _, plate, meas, result = fitted
    holdout = Holdout(*result.fit_state)
    fast = leave_one_hole_out(meas, plate, points=holdout.points_without_each)
    problem = holdout.problem
    helds = [np.flatnonzero((problem.meas.placement[problem.rows] == "A")
                            & (problem.meas.hole[problem.rows] == h)) for h in "1234"]
    each = holdout.downdates.without_each(helds)
    for h, held in enumerate(helds):
        np.testing.assert_allclose(each[h], holdout.downdates.without(held), atol=1e-9)
    slow = leave_one_hole_out(meas, plate, holdout.refit)
    assert fast.refits == slow.refits == 12
    for a, b in zip(fast.entries, slow.entries, strict=True):
        assert a.pair.key == b.pair.key
        # linear prediction of the positions against FK of the downdated robot
        assert a.pair.third_mm == pytest.approx(b.pair.third_mm, abs=1e-3)
    with pytest.raises(ValueError):
        leave_one_hole_out(meas, plate)
