"""planning.confirm: one simulated calibration per seed, for a plan and an operator's hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.alignment import position_error
from optcal.model.kinematics import model_for
from planning.confirm import (
    off_orientation,
    operator_trial,
    plan_trial,
    run_trials,
    workspace_configurations,
)
from planning.shopfloor import ShopFloor


def test_off_orientation_turns_each_touch_and_keeps_it_seated(industrial, plate):
    from optcal.simulate import simulate_touches

    exp = simulate_touches(industrial, plate, np.random.default_rng(0), touches=3,
                           placements=["A"], seat_noise=0.0, joint_noise=0.0)
    plan = {("A", h): exp.q_true[exp.hole == h] for h in plate.hole_ids}
    off = off_orientation(industrial, plan, 3.0, np.random.default_rng(1))
    model, p = model_for(industrial), industrial.parameters()
    for key, q in plan.items():
        assert np.abs(model.position(off[key], p) - model.position(q, p)).max() < 1e-6
        R0, R1 = model.pose(q, p)[:, :3, :3], model.pose(off[key], p)[:, :3, :3]
        angle = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", R0, R1) - 1) / 2,
                                             -1, 1)))
        assert np.allclose(angle, 3.0, atol=1e-6)
    assert off_orientation(industrial, plan, 0.0, np.random.default_rng(1)) is plan


def test_a_trial_is_a_function_of_its_seed(industrial, plate):
    from optcal.simulate import simulate_touches

    exp = simulate_touches(industrial, plate, np.random.default_rng(4), touches=4,
                           seat_noise=0.0, joint_noise=0.0)
    plan = {(pl, h): exp.q_true[(exp.placement == pl) & (exp.hole == h)]
            for pl in plate.placements for h in plate.hole_ids}
    q = workspace_configurations(industrial)[:100]
    kw = dict(nominal=industrial, plate=plate, plan=plan, shop=ShopFloor(), q_score=q)
    errors = run_trials(plan_trial, [3, 4, 3], **kw)
    assert errors[0] == errors[2] and errors[0] != errors[1]
    assert np.all(errors < 1.0)  # calibrated: the nominal is off by millimetres
    assert position_error(industrial, industrial, q) == pytest.approx(0.0, abs=1e-9)
    done = []
    run_trials(plan_trial, [5], progress=lambda k, n: done.append((k, n)), **kw)
    assert done == [(1, 1)]
    # the same trials on optcal.study's local processes: the same numbers, in seed order
    from optcal.study.engines import LocalProcesses

    on_processes = run_trials(plan_trial, [4, 3], engine=LocalProcesses(2), **kw)
    assert on_processes.tolist() == [errors[1], errors[0]]


@pytest.mark.slow
def test_an_operator_trial_is_worse_than_the_plan(industrial, plate):
    """The default plan against an operator's hand on the same true robots (few seeds: the
    benchmark has 128)."""
    from planning.plan import make_plan

    res = make_plan(industrial, plate, candidates=40, seed=0, random_plans=2,
                    operator_plans=2)
    q = workspace_configurations(industrial)
    kw = dict(nominal=industrial, plate=plate, shop=res.shop, q_score=q)
    planned = run_trials(plan_trial, range(6), plan=res.plan_dict(), **kw)
    operator = run_trials(operator_trial, range(6), touches=5, **kw)
    assert np.median(planned) < np.median(operator)
    # the prediction is what the simulation finds, within its scatter
    assert 0.5 < np.median(planned) / res.indices["pred_median_mm"] < 2.0
    assert math.isfinite(res.indices["pred_std_mm"])
