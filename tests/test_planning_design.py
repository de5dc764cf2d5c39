"""planning.design: relaxation bound, rounding, exchange (low rank == explicit)."""

from __future__ import annotations

import numpy as np
import pytest

from planning.design import (
    Criterion,
    SwapState,
    _scores_explicit,
    build_relaxation,
    criterion_value,
    design,
    exchange,
    linear_bound,
    round_weights,
    scores_woodbury,
)
from planning.information import GroupBlocks
from tests.test_planning_information import nuisance


def _blocks(rng, holes=3, per=12, m=6):
    J = rng.normal(size=(holes * per, 3, m))
    hole = np.repeat(np.arange(holes), per)
    D, group = nuisance("hole point", np.zeros((holes * per, 3)),
                                  np.full(holes * per, "A"), hole.astype(str))
    return GroupBlocks.build(J, D, group), group


@pytest.mark.parametrize("criterion", list(Criterion))
def test_bound_exchanged_rounded(rng, criterion):
    blocks, hole = _blocks(rng)
    gram = np.eye(6) + 0.3 * np.ones((6, 6))
    res = design(blocks, hole, 4, criterion, gram=gram, keep=None, relax="cvxpy")
    assert res.status.startswith("optimal")
    assert len(res.selection) == 12 and len(set(res.selection.tolist())) == 12
    sign = 1.0 if criterion.maximise else -1.0
    tol = 1e-4 * max(1.0, abs(res.bound))
    assert sign * (res.bound - res.exchanged) >= -tol  # the bound holds
    assert sign * (res.exchanged - res.rounded) >= -1e-12  # exchange never worsens
    w = np.zeros(len(hole))
    w[res.selection] = 1.0
    assert np.isclose(criterion_value(blocks.information(w), criterion, gram), res.exchanged)


@pytest.mark.parametrize("criterion", list(Criterion))
def test_bound_over_all_candidates_holds_when_screened(rng, criterion):
    blocks, hole = _blocks(rng, holes=3, per=14)
    gram = np.eye(6) + 0.3 * np.ones((6, 6))
    full = design(blocks, hole, 4, criterion, gram=gram, keep=None, relax="cvxpy")
    screened = design(blocks, hole, 4, criterion, gram=gram, keep=6, relax="cvxpy")
    assert screened.screened == 18 and full.screened == 42
    sign = 1.0 if criterion.maximise else -1.0
    tol = 1e-4 * max(1.0, abs(full.bound))
    # the linear bound at the screened relaxation's weights bounds the relaxation over ALL
    assert sign * (screened.bound_all - full.bound) >= -tol
    assert screened.gap >= -1e-6
    # ... so every plan: random ones and the two designs
    for _ in range(20):
        sel = np.concatenate([rng.choice(np.flatnonzero(hole == h), 4, replace=False)
                              for h in range(3)])
        w = np.zeros(len(hole))
        w[sel] = 1.0
        value = criterion_value(blocks.information(w), criterion, gram)
        assert sign * (screened.bound_all - value) >= -tol
    # at ANY feasible weights (here the uniform design) it is a bound too
    uniform = np.full(len(hole), 4 / 14)
    lb = linear_bound(blocks, hole, uniform, 4, criterion, gram)
    assert sign * (lb - full.bound) >= -tol


def test_exchange_improves_a_bad_start(rng):
    blocks, hole = _blocks(rng)
    start = round_weights(-np.arange(len(hole), dtype=float), hole, 4, np.zeros((36, 3)))
    w = np.zeros(36)
    w[start] = 1.0
    before = criterion_value(blocks.information(w), Criterion.D)
    ex = exchange(blocks, hole, start, 4, Criterion.D)
    assert ex.value > before + 0.1 and ex.swaps > 0


@pytest.mark.parametrize("kind", ["hole point", "plate pose", "whitened"])
@pytest.mark.parametrize("criterion", list(Criterion))
def test_lowrank_scores_equal_explicit(rng, criterion, kind):
    holes, per, m = 6, 10, 7
    J = rng.normal(size=(holes * per, 3, m))
    hole = np.repeat(np.arange(holes), per)
    placement = np.where(hole < 3, "A", "B")
    points = rng.normal(scale=50.0, size=(holes, 3))[hole]
    D, group = nuisance("plate pose" if kind == "plate pose" else "hole point", points,
                        placement, hole.astype(str))
    if kind == "whitened":  # per-touch noise whitening: D_i no longer I3
        W = np.eye(3) + 0.3 * rng.normal(size=(holes * per, 3, 3))
        J, D = W @ J, W @ D
    blocks = GroupBlocks.build(J, D, group)
    sel = np.concatenate([np.arange(h * per, h * per + 3) for h in range(holes)])
    w = np.zeros(len(hole))
    w[sel] = 1.0
    M = blocks.information(w)
    old = 11  # hole 1 (placement A)
    cands = np.arange(13, 20)
    gram = np.cov(rng.normal(size=(m, 30)))
    T = np.linalg.qr(rng.normal(size=(m, m)))[0] * 1.5
    state = SwapState.of(blocks, sel)
    fast = scores_woodbury(blocks, state, old, cands, criterion, gram, T)
    members = sel[group[sel] == group[old]]
    slow = _scores_explicit(blocks, M, members, old, cands, criterion, gram, T)
    assert np.all(np.isfinite(slow))
    assert np.allclose(fast, slow, rtol=1e-8, atol=1e-9)


def test_min_angle_is_kept(rng):
    blocks, hole = _blocks(rng)
    direction = rng.normal(size=(36, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    res = design(blocks, hole, 3, Criterion.D, direction=direction, min_angle=0.5, keep=None)
    for h in range(3):
        d = direction[[i for i in res.selection if hole[i] == h]]
        cos = d @ d.T
        assert np.all(cos[~np.eye(3, dtype=bool)] <= np.cos(0.5) + 1e-12)


def test_relaxation_is_a_printable_cvxpy_problem(rng):
    import cvxpy as cp

    blocks, hole = _blocks(rng)
    relax = build_relaxation(blocks, hole, 4, Criterion.D)
    assert isinstance(relax.problem, cp.Problem)
    assert "log_det" in str(relax.problem)


@pytest.mark.parametrize("criterion", [Criterion.D, Criterion.A, Criterion.I])
def test_frank_wolfe_bounds_the_relaxation_closely(rng, criterion):
    """The default relaxation (Frank-Wolfe over every candidate) gives a valid bound (on the
    right side of cvxpy's optimum over every candidate) within a few percent of it."""
    blocks, hole = _blocks(rng, holes=3, per=14)
    gram = np.eye(6) + 0.3 * np.ones((6, 6))
    exact = design(blocks, hole, 4, criterion, gram=gram, keep=None, relax="cvxpy")
    fw = design(blocks, hole, 4, criterion, gram=gram)
    assert fw.status == "frank-wolfe" and fw.screened == len(hole) and fw.fw_steps > 0
    sign = 1.0 if criterion.maximise else -1.0
    assert sign * (fw.bound_all - exact.bound) >= -1e-6 * max(1.0, abs(exact.bound))
    if criterion is Criterion.D:
        assert fw.bound_all - exact.bound < 0.05  # log det
    else:
        assert (exact.bound - fw.bound_all) / exact.bound < 0.05
    assert sign * (fw.bound_all - fw.exchanged) >= -1e-9 and fw.gap >= -1e-9
