"""Observations: targets, their Jacobians against finite differences, elimination against
brute force, and the bookkeeping of several kinds."""

from __future__ import annotations

import numpy as np
import pytest

from optcal.model.transforms import cayley, rot_z
from optcal.observations import HolePoints, InstrumentPoints, ObservationSet, PlatePattern


@pytest.fixture
def pattern(plate, rng):
    """Touches of both placements of the bundled plate, world points slightly scattered."""
    placement = np.array(["A"] * 12 + ["B"] * 12, dtype=object)
    hole = np.array([str(1 + k % 6) for k in range(24)], dtype=object)
    world = np.concatenate([plate.seated_points_world(p)[[int(h) - 1 for h in hole[:12]]]
                            for p in ("A", "B")])
    return PlatePattern.of(placement, hole, plate, world + 0.01 * rng.normal(size=(24, 3)))


def test_pattern_start_reproduces_the_placements(pattern, plate):
    targets = pattern.targets(pattern.nuisance0)
    for name in ("A", "B"):
        rows = pattern.placement == name
        expected = plate.seated_points_world(name)[[int(h) - 1 for h in pattern.hole[rows]]]
        assert np.abs(targets[rows] - expected).max() < 0.05


def test_target_jacobians_match_finite_differences(pattern, rng):
    nu = pattern.nuisance0 + np.concatenate([0.1 * rng.normal(size=(2, 3)),
                                             rng.normal(size=(2, 3))], axis=1)
    J = pattern.target_jacobian(nu)
    h = 1e-6
    for g in range(2):
        for k in range(6):
            step = np.zeros_like(nu)
            step[g, k] = h
            fd = (pattern.targets(nu + step) - pattern.targets(nu - step)) / (2 * h)
            rows = pattern.group == g
            assert np.abs(fd[rows] - J[rows, :, k]).max() < 1e-6
            assert np.abs(fd[~rows]).max() == 0.0  # a row depends on its own group only


def test_cayley_matches_its_casadi_form_and_is_a_rotation(rng):
    import casadi as ca

    from optcal.model.transforms import cayley_ca

    v = rng.normal(size=3)
    R = cayley(v)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-14) and np.linalg.det(R) == pytest.approx(1)
    sym = ca.SX.sym("v", 3)
    R_ca = ca.Function("R", [sym], [cayley_ca(sym)])(v)
    assert np.allclose(np.asarray(R_ca), R, atol=1e-14)


def test_hole_point_elimination_is_the_schur_complement(rng):
    placement = np.array(["A"] * 9, dtype=object)
    hole = np.array(["1", "1", "1", "2", "2", "2", "2", "3", "3"], dtype=object)
    obs = HolePoints.of(placement, hole, rng.normal(size=(9, 3)))
    J = rng.normal(size=(9, 3, 4))
    E = obs.eliminate(J, obs.targets(obs.nuisance0)).reshape(-1, 4)
    # brute force: the information of [J, D] with the points' block eliminated
    D = np.zeros((27, 9))
    for i, g in enumerate(obs.group):
        D[3 * i:3 * i + 3, 3 * g:3 * g + 3] = np.eye(3)
    Jf = J.reshape(-1, 4)
    schur = Jf.T @ Jf - Jf.T @ D @ np.linalg.solve(D.T @ D, D.T @ Jf)
    assert np.allclose(E.T @ E, schur, atol=1e-10)


def test_pose_elimination_removes_rigid_motions(rng):
    placement = np.array(["T1"] * 10 + ["T2"] * 10, dtype=object)
    measured = rng.normal(size=(20, 3)) * 300
    world = measured @ rot_z(0.3).T + 1000.0
    obs = InstrumentPoints.of(placement, measured, world)
    targets = obs.targets(obs.nuisance0)
    assert np.abs(targets - world).max() < 1e-9  # Kabsch start: exact for exact data
    for g in (0, 1):
        rows = obs.group == g
        w = targets[rows] - targets[rows].mean(axis=0)
        omega, t = rng.normal(size=3), rng.normal(size=3)
        J = np.zeros((20, 3, 2))
        J[rows, :, 0] = np.cross(omega, w) + t  # a rigid motion of group g
        J[:, :, 1] = rng.normal(size=(20, 3))
        out = obs.eliminate(J, targets)
        assert np.abs(out[..., 0]).max() < 1e-9 and np.abs(out[..., 1]).max() > 0.1


def test_protect_keeps_enough_rows_per_group(rng):
    obs = HolePoints.of(np.array(["A"] * 4, dtype=object),
                        np.array(["1", "1", "2", "2"], dtype=object), rng.normal(size=(4, 3)))
    excluded = obs.protect(np.array([True, True, True, False]), np.array([3.0, 1.0, 2, 0]))
    assert excluded.tolist() == [False, False, False, False]  # each hole keeps 2


def test_a_set_stacks_rows_and_nuisance(pattern, rng):
    holes = HolePoints.of(np.array(["C"] * 4, dtype=object),
                          np.array(["1", "1", "2", "2"], dtype=object), rng.normal(size=(4, 3)))
    both = ObservationSet((pattern, holes))
    assert both.n_rows == 28 and both.n_nuisance == 12 + 6
    assert both.spans == (slice(0, 24), slice(24, 28))
    assert both.nuisance_spans == (slice(0, 12), slice(12, 18))
    targets = both.targets(both.nuisance0())
    assert np.allclose(targets[24:], holes.targets(holes.nuisance0))
    assert both.row_groups().tolist() == pattern.group.tolist() + [2, 2, 3, 3]
    sub = both.subset(np.array([0, 5, 24, 27]))
    assert sub.n_rows == 4 and sub.n_nuisance == both.n_nuisance
    J = rng.normal(size=(28, 3, 5))
    used = np.ones(28, dtype=bool)
    used[[1, 2]] = False
    assert both.eliminate(J, targets, used).shape == (26, 3, 5)


def test_the_registry_names_each_kind_and_picks_the_touches_kind(plate):
    from optcal.observations import KINDS, kind_named, touch_kind

    assert [kind_named(k.kind) for k in KINDS] == list(KINDS)
    assert touch_kind(plate) is PlatePattern and touch_kind(None) is HolePoints
    with pytest.raises(KeyError, match="known: plate pattern, hole points"):
        kind_named("no such kind")
    from types import SimpleNamespace

    # a touch of a hole, a measured point, two 6D points, a plane touch
    rows = SimpleNamespace(is_point=np.array([False, True, True, True, False]),
                           has_orientation=np.array([False, False, True, False, False]),
                           is_hole=np.array([True, False, False, False, False]),
                           is_plane=np.array([False, False, False, False, True]),
                           plane=np.array(["", "", "", "", "table"], dtype=object),
                           placement=np.array(["A", "T", "U", "U", "A"], dtype=object))
    for plate_or_none in (plate, None):  # every row is claimed by exactly one kind
        taken = np.zeros(5, dtype=bool)
        for k in KINDS:
            claimed = k.claims(rows, plate_or_none) & ~taken
            taken |= claimed
        assert taken.all()


def test_holdout_groups_are_the_hole_the_placement_and_the_setup(pattern, rng):
    holes = HolePoints.of(np.array(["A"] * 4, dtype=object),
                          np.array(["1", "1", "2", "2"], dtype=object), rng.normal(size=(4, 3)))
    points = InstrumentPoints.of(np.array(["s1"] * 3 + ["s2"] * 3, dtype=object),
                                 rng.normal(size=(6, 3)), rng.normal(size=(6, 3)))
    assert (holes.holdout_unit, pattern.holdout_unit, points.holdout_unit) \
        == ("hole", "placement", "set-up")
    assert points.folds_within_groups and not holes.folds_within_groups
    labels = ObservationSet((holes, pattern, points)).holdout_groups()
    assert labels.tolist() == [0, 0, 1, 1] + (2 + pattern.group).tolist() + [4, 4, 4, 5, 5, 5]
