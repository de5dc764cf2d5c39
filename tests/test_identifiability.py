"""Identifiability: which parameters a multi-hole data set identifies, and why not the rest."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.identify.identifiability import (
    Reason,
    analyse,
    characteristic_length,
    column_scales,
    eliminated_jacobian,
    observability_indices,
)
from optcal.model.kinematics import model_for, sphere_positions
from optcal.model.params import layout_for
from optcal.model.robot import load_robot
from optcal.observations import HolePoints, ObservationSet, PlatePattern
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches
from tests.conftest import PLATE_PATH, robot_path

_CACHE: dict[str, tuple] = {}


def dataset(name: str):
    """(nominal, truth, experiment, hole points) for a bundled robot, simulated once."""
    if name not in _CACHE:
        nominal = load_robot(robot_path(name))
        rng = np.random.default_rng(3)
        truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
        exp = simulate_touches(truth, load_plate(PLATE_PATH), rng)
        _CACHE[name] = (nominal, truth, exp, holes(nominal, exp, exp.q_recorded))
    return _CACHE[name]


def holes(nominal, exp, q):
    """The touches as hole points (one observation set)."""
    return ObservationSet((HolePoints.of(exp.placement, exp.hole,
                                         sphere_positions(nominal, q)),))


def reasons_of(res, reason):
    return {n for n, r in zip(res.names, res.reasons, strict=True) if r is reason}


def test_column_scales_put_angles_at_the_characteristic_length(industrial):
    L = characteristic_length(industrial)
    assert L == pytest.approx(290 + 270 + 70 + 302 + 72 + 110)
    s = column_scales(industrial)
    layout = layout_for(6)
    assert np.all(s[layout.is_angle()] == pytest.approx(1.0 / L))
    assert np.all(s[~layout.is_angle()] == 1.0)


def test_industrial_without_plate_loses_base_scale_and_the_natural_duplicates():
    nominal, _, exp, group = dataset("industrial6r")
    res = analyse(nominal, exp.q_recorded, group)
    # 4R + 2P + 6 for a full pose, minus the world pose (6), the tool orientation (3) and,
    # without a length reference, the scale (1): 24 + 6 - 6 - 3 - 1 = 20.
    assert res.rank == 20 and len(res.free) == 20
    assert not res.scale_observable
    base = {"base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw"}
    assert reasons_of(res, Reason.BASE) == base | {"alpha1", "a1", "theta1", "d1"}
    # beta where axes i, i+1 are not parallel; d2 where axes 2 and 3 are; tool duplicates.
    assert reasons_of(res, Reason.REDUNDANT) == {"beta1", "d2", "beta3", "beta4", "beta5",
                                                 "theta6", "d6", "beta6"}
    assert res.partner("d6") == "tool_z"
    assert res.partner("d2") == "d3"
    assert reasons_of(res, Reason.SCALE) == {"d4"}  # the longest nominal length
    assert "beta2" in res.free_names and "a2" in res.free_names
    # the singular values show the gap at the rank
    sv = res.singular_values
    assert sv[19] > 1e-6 * sv[0] and sv[20] < 1e-12 * sv[0]


def test_plate_pattern_gives_the_length_reference():
    nominal, _, exp, group = dataset("industrial6r")
    pattern = PlatePattern.of(exp.placement, exp.hole, load_plate(PLATE_PATH),
                              sphere_positions(nominal, exp.q_recorded))
    res = analyse(nominal, exp.q_recorded, ObservationSet((pattern,)))
    assert res.scale_observable and res.rank == 21
    assert reasons_of(res, Reason.SCALE) == set()
    assert "d4" in res.free_names


@pytest.mark.parametrize("name, rank", [("ur5", 20), ("paper-p5r", 19)])
def test_other_robots(name, rank):
    nominal, _, exp, group = dataset(name)
    res = analyse(nominal, exp.q_recorded, group)
    assert res.rank == rank
    assert {"base_x", "base_yaw", "theta1"} <= reasons_of(res, Reason.BASE)
    if name == "paper-p5r":  # the prismatic lift moves within a hole's touches
        assert res.scale_observable and not reasons_of(res, Reason.SCALE)
        assert "d1" not in res.free_names  # the lift's offset is a translation of the world
    else:
        assert not res.scale_observable and len(reasons_of(res, Reason.SCALE)) == 1
        assert {"d2", "d3"} <= reasons_of(res, Reason.REDUNDANT)  # axes 2, 3, 4 parallel


def test_rank_does_not_depend_on_the_residuals():
    nominal, truth, exp, group = dataset("industrial6r")
    noisy = analyse(nominal, exp.q_recorded, group)
    exact_holes = holes(nominal, exp, exp.q_true)  # touches that coincide on the truth
    exact = analyse(nominal, exp.q_true, exact_holes)
    at_truth = analyse(nominal, exp.q_true, exact_holes, at=truth.parameters())
    assert noisy.reasons == exact.reasons == at_truth.reasons
    # the exact nominal hides what the perturbed point shows (probe on the last axis)
    at_nominal = analyse(nominal, exp.q_recorded, group, at=nominal.parameters())
    assert at_nominal.rank < noisy.rank


def test_user_fixed_and_free():
    nominal, _, exp, group = dataset("industrial6r")
    res = analyse(nominal, exp.q_recorded, group, fixed=["a2"], free=["beta3"])
    assert res.reason("a2") is Reason.USER_FIXED
    assert "beta3" in res.free_names
    assert "a2" not in res.free_names
    with pytest.raises(Exception, match="unknown parameter"):
        analyse(nominal, exp.q_recorded, group, fixed=["nope"])


def test_not_excited_when_every_touch_repeats_one_configuration():
    nominal, _, exp, group = dataset("industrial6r")
    labels = group.observations[0].group
    first = {g: k for k, g in reversed(list(enumerate(labels)))}
    q = exp.q_recorded[[first[g] for g in labels]]
    res = analyse(nominal, q, holes(nominal, exp, q))
    assert res.rank == 0 and len(res.free) == 0
    assert reasons_of(res, Reason.NOT_EXCITED) >= {"a2", "tool_x", "theta5"}


def test_eliminated_jacobian_is_scaled():
    nominal, _, exp, group = dataset("industrial6r")
    A = eliminated_jacobian(nominal, exp.q_recorded, group, nominal.parameters())
    J = model_for(nominal).jacobian_p(exp.q_recorded, nominal.parameters())
    E = group.observations[0].eliminate(J, np.zeros((len(J), 3))).reshape(-1, 39)
    assert np.allclose(A, E * column_scales(nominal))


def test_observability_indices():
    o = observability_indices(np.array([4.0, 2.0, 1.0]), n_touches=4)
    assert o["O1"] == pytest.approx(2.0 / 2.0)
    assert o["O2"] == pytest.approx(0.25) and o["O3"] == 1.0 and o["O4"] == 0.25
    assert o["O5"] == pytest.approx(1.0 / 1.75)
    # a zero singular value: a rank-deficient Jacobian has no observability
    assert set(observability_indices(np.array([4.0, 0.0]), 4).values()) == {0.0}


def test_analysis_is_fast():
    import time

    nominal, _, exp, group = dataset("industrial6r")
    analyse(nominal, exp.q_recorded, group)
    t0 = time.perf_counter()
    analyse(nominal, exp.q_recorded, group)
    assert time.perf_counter() - t0 < 0.5


def test_pivoted_qr_matches_lapack():
    """The numpy pivoted QR of the tiers chooses as LAPACK's dgeqp3 does (same pivots and
    |diag R|), rank-deficient and tiny columns included."""
    import scipy.linalg

    from optcal.identify.identifiability import pivoted_qr

    rng = np.random.default_rng(0)
    for shape in ((40, 12), (12, 40), (30, 30), (5, 1)):
        M = rng.normal(size=shape)
        if shape[1] > 3:
            M[:, 3] = 2 * M[:, 1] + M[:, 2]
            M[:, 0] *= 1e-9
        diag, piv = pivoted_qr(M)
        _, R, P = scipy.linalg.qr(M, mode="economic", pivoting=True)
        np.testing.assert_array_equal(piv, P)
        np.testing.assert_allclose(diag, np.abs(np.diag(R)), atol=1e-12)
