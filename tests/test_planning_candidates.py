"""planning.candidates: feasibility of every candidate, the guard."""

from __future__ import annotations

import math

import numpy as np
import pytest

from optcal.files.plate import Placement
from optcal.model.kinematics import model_for
from optcal.simulate import tilt_of
from planning.candidates import (
    CandidateOptions,
    generate_candidates,
    moving_frames,
    plate_guard,
)


def test_candidates_are_feasible(robot, plate, rng):
    cand = generate_candidates(robot, plate, 20, rng)
    uni = cand.is_uniform
    assert np.bincount(cand.group[uni]).min() == 20  # the uniform ones
    assert np.bincount(cand.group[~uni]).max() <= 20  # the extra rim ones
    band = math.radians(CandidateOptions().rim_band_deg)
    assert (~uni).sum() > 0 and cand.tilt[~uni].min() >= plate.max_tilt - band - 1e-9
    seated = cand.seated[cand.group]
    pos = model_for(robot).position(cand.q, robot.parameters())
    assert np.abs(pos - seated).max() < 0.01
    lo, hi = robot.joint_limits()
    assert np.all(cand.q >= lo) and np.all(cand.q <= hi)
    assert cand.tilt.max() <= plate.max_tilt + 1e-9
    for name in plate.placements:
        rows = cand.placement == name
        assert np.allclose(tilt_of(plate, name, cand.direction[rows]), cand.tilt[rows])
        assert plate_guard(robot, plate, name, cand.q[rows]).all()
    assert cand.singular_ratio.min() >= CandidateOptions().min_singular_ratio


def test_guard_rejects_a_plate_above_the_arm(industrial, plate, rng):
    cand = generate_candidates(industrial, plate, 5, rng, placements=["A"])
    raised = dict(plate.placements)
    a = raised["A"]
    raised["A"] = Placement("A", (a.xyz[0], a.xyz[1], a.xyz[2] + 2000.0), a.rpy)
    from dataclasses import replace

    high = replace(plate, placements=raised)
    assert not plate_guard(industrial, high, "A", cand.q).any()
    # a plate far below everything: nothing over it is below it
    raised["A"] = Placement("A", (a.xyz[0], a.xyz[1], a.xyz[2] - 5000.0), a.rpy)
    assert plate_guard(industrial, replace(plate, placements=raised), "A", cand.q).all()


def test_base_fixed_frames_are_not_judged(industrial):
    mask = moving_frames(industrial)
    # base, frame 1 (d1 along the first axis) and frame 2 (a2 = d2 = 0) stay put
    assert not mask[:3].any()
    assert mask[3:].all()


def test_no_candidate_raises(industrial, plate, rng):
    from dataclasses import replace

    from optcal.exceptions import PlanningError

    far = dict(plate.placements)
    far["A"] = Placement("A", (5000.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(PlanningError):
        generate_candidates(industrial, replace(plate, placements=far), 5, rng,
                            placements=["A"],
                            options=CandidateOptions(discovery_samples=4, max_rounds=1))
    assert math.isfinite(plate.max_tilt)


def test_no_extra_rim_candidates(industrial, plate, rng):
    cand = generate_candidates(industrial, plate, 10, rng, placements=["A"],
                               options=CandidateOptions(extra=0.0))
    assert cand.is_uniform.all() and np.bincount(cand.group).min() == 10
