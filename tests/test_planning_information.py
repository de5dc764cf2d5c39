"""planning.information: Schur elimination against brute force, indices, prediction."""

from __future__ import annotations

import numpy as np

from optcal.model.transforms import skew
from optcal.observations import HolePoints, InstrumentPoints
from planning.information import (
    GroupBlocks,
    observability,
    rigid_free_jacobians,
)


def nuisance(kind, points, placement, hole):
    """(D, group) of touches at world points: each hole's point, or one pose per placement."""
    obs = (HolePoints.of(placement, hole, points) if kind == "hole point"
           else InstrumentPoints.of(placement, points, points))
    return obs.directions(obs.targets(obs.nuisance0)), obs.group


def _brute(J, D, group):
    """Stack every touch with its group's nuisance columns and eliminate by projection."""
    N, _, m = J.shape
    groups = np.unique(group)
    k = D.shape[2]
    big = np.zeros((3 * N, m + k * len(groups)))
    for i in range(N):
        big[3 * i:3 * i + 3, :m] = J[i]
        g = int(np.searchsorted(groups, group[i]))
        big[3 * i:3 * i + 3, m + k * g:m + k * (g + 1)] = D[i]
    Jp, Dn = big[:, :m], big[:, m:]
    P = np.eye(3 * N) - Dn @ np.linalg.pinv(Dn)
    return Jp.T @ P @ Jp


def test_hole_point_schur_equals_brute_force(rng):
    J = rng.normal(size=(15, 3, 7))
    hole = np.repeat(np.array(["1", "2", "3"]), 5)
    D, group = nuisance("hole point", rng.normal(size=(15, 3)),
                                  np.full(15, "A"), hole)
    assert np.allclose(GroupBlocks.build(J, D, group).information(), _brute(J, D, group),
                       atol=1e-10)


def test_plate_pose_schur_equals_brute_force(rng):
    J = rng.normal(size=(24, 3, 9))
    points = np.repeat(rng.normal(size=(6, 3)) * 50.0, 4, axis=0)
    placement = np.array(["A"] * 12 + ["B"] * 12)
    hole = np.tile(np.repeat(["1", "2", "3"], 4), 2)
    D, group = nuisance("plate pose", points, placement, hole)
    assert D.shape == (24, 3, 6) and len(np.unique(group)) == 2
    assert np.allclose(GroupBlocks.build(J, D, group).information(), _brute(J, D, group), atol=1e-8)


def test_weights_select_touches(rng):
    J = rng.normal(size=(10, 3, 4))
    D, group = nuisance("hole point", np.zeros((10, 3)),
                                  np.full(10, "A"), np.repeat(["1", "2"], 5))
    blocks = GroupBlocks.build(J, D, group)
    w = np.zeros(10)
    w[[0, 1, 2, 5, 6, 7]] = 1.0
    rows = w > 0
    assert np.allclose(blocks.information(w), GroupBlocks.build(J[rows], D[rows],
                                                                     group[rows]).information())


def test_observability_indices():
    s = np.array([4.0, 2.0, 1.0])
    M = np.diag(s ** 2)
    out = observability(M, 4)
    assert np.isclose(out["O1"], 2.0 / 2.0)
    assert np.isclose(out["O2"], 0.25) and np.isclose(out["O3"], 1.0)
    assert np.isclose(out["O4"], 0.25) and np.isclose(out["O5"], 1.0 / 1.75)
    assert np.isclose(out["log_det"], np.log(64.0))


def test_rigid_motion_is_removed(rng):
    x = rng.normal(size=(30, 3)) * 100.0
    # columns that are pure rigid motions of the points: no predicted error
    rigid = np.concatenate([np.broadcast_to(np.eye(3), (30, 3, 3)), -skew(x)], axis=2)
    assert np.abs(rigid_free_jacobians(rigid, x)).max() < 1e-8
    other = rigid_free_jacobians(rng.normal(size=(30, 3, 2)), x)
    assert np.einsum("ski,ski->", other, other) / len(other) > 0.1
