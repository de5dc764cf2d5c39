"""Choosing exactly K touches per hole: convex relaxation, rounding, exchange.

Relaxation (cvxpy): a weight ``w_i`` in [0, 1] per candidate, ``sum w = K`` over each hole's
candidates. For an elimination group g (a hole of hole points, a placement of the plate pattern)
``A_g(w) = sum w_i J_i^T J_i``, ``B_g(w) = sum w_i J_i^T D_i``, ``C_g(w) = sum w_i D_i^T D_i``
are linear in w, and ``S_g <= A_g - B_g C_g^-1 B_g^T`` is the linear matrix inequality
``[[A_g(w) - S_g, B_g(w)], [B_g(w)^T, C_g(w)]] >> 0`` (one symmetric ``S_g`` per group; with
HOLE_POINT ``C_g = K I``). The information is ``M = sum_g S_g`` and the objective is

- D: maximise ``log_det(M)``;  A: minimise ``trace(M^-1)`` (``matrix_frac(I, M)``);
- E: maximise ``lambda_min(M)``;  I: minimise ``trace(Gram M^-1)`` (``matrix_frac(L, M)``
  with ``Gram = L L^T``), the mean predicted variance over the workspace.

For binary weights the LMI is exact, so the relaxation's optimum bounds every plan: for D and
E from above, for A and I from below. The relaxation is solved on a screen of candidates per
hole (those of a first exchanged plan and those of most promising criterion gradient near
it); ``planning.bounds`` turns its weights into a bound over EVERY candidate (the objective
is concave / convex in w, so its linearisation bounds it; the Frank-Wolfe gap), tightened by
Frank-Wolfe steps over every candidate from there, which is the bound reported. With
``Sites`` (candidate plate placements, ``planning.placements``) the relaxation also chooses
the sites. The weights are rounded (the K largest per hole, keeping a minimum angle
between touches when asked), then refined by an exchange algorithm (Fedorov / DETMAX style:
swap one touch of one hole for the candidate that improves the exact criterion most, until
no swap helps). A swap changes the full information of the parameters and nuisances by
``V Sigma V^T`` (rank 2r, r = 3 rows per touch, 3 per orientation when the information
averages the operator's orientation error), so every candidate of a hole is scored at once,
for any nuisance, by the determinant lemma / Woodbury identity on 2r x 2r matrices
(``scores_woodbury``).

Values are those of the information built from the scaled Jacobians (``planning.information``).
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field

import numpy as np

from optcal.exceptions import ModelError, PlanningError
from planning.bounds import (  # noqa: F401 (re-exported)
    Sites,
    frank_wolfe,
    gradient_weight,
    linear_bound,
    schur_gradient,
    uniform_weights,
)
from planning.criteria import (  # noqa: F401 (re-exported: the criteria of a design)
    Criterion,
    criterion_value,
    criterion_values,
    error_gap,
    gap_of,
    need_gram,
    score,
)
from planning.information import GroupBlocks


# --------------------------------------------------------------------- relaxation
def whiten(blocks: GroupBlocks, hole: np.ndarray, K: int, sites: Sites | None = None
           ) -> tuple[GroupBlocks, np.ndarray]:
    """Blocks in whitened coordinates ``theta = T theta'`` with ``T = M_u^(-1/2)``, ``M_u`` the
    information of the uniform design (weight K / n_h on every candidate of hole h, spread
    over the sites), so that the relaxation is well conditioned; returns (blocks, T)."""
    vals, vecs = np.linalg.eigh(blocks.information(uniform_weights(hole, K, sites)))
    if vals[0] <= vals[-1] * 1e-14:
        raise PlanningError(None, "the candidates cannot identify the chosen parameters "
                            "(their pooled information is singular)")
    T = vecs / np.sqrt(vals)
    return blocks.transformed(T), T


@dataclass(frozen=True)
class Relaxation:
    """The pose-selection relaxation, built and not yet solved: ``problem`` is a
    cvxpy.Problem you can print; ``w`` the weights (one per candidate), ``S`` the per-group
    information variables (whitened coordinates, ``T`` the whitening)."""

    problem: object
    w: object
    S: tuple
    criterion: Criterion
    T: np.ndarray
    scale: float = 1.0  # criterion value = problem value * scale (A, I)
    u: object = None  # the sites' weights (with Sites)


def build_relaxation(blocks: GroupBlocks, hole: np.ndarray, K: int, criterion: Criterion,
                     gram: np.ndarray | None = None, T: np.ndarray | None = None,
                     sites: Sites | None = None) -> Relaxation:
    """Build the relaxation for candidates with information ``blocks`` (elimination groups
    in ``blocks.group``; whitened by ``T`` when given) and cardinality groups ``hole`` (N,):
    K touches per hole; with ``sites``, K touches per hole of each of ``sites.count`` sites
    (a weight u_j in [0, 1] per site, sum u = count, w_i <= u_j, K u_j per hole of site j).
    ``gram`` (original coordinates) is needed for the I criterion."""
    import cvxpy as cp

    N, m, k = blocks.JD.shape
    hole = np.asarray(hole)
    T = np.eye(m) if T is None else T
    w = cp.Variable(N, name="w")
    cons = [w >= 0, w <= 1]
    u = None
    if sites is not None:
        u = cp.Variable(sites.n_sites, name="u")
        cons += [u >= 0, u <= 1, cp.sum(u) == sites.count, w <= u[sites.site]]
    for h in np.unique(hole):
        rows = np.flatnonzero(hole == h)
        cons.append(cp.sum(w[rows]) == (K if u is None else K * u[sites.site[rows[0]]]))
    S = []
    scale = 1.0
    for g in np.unique(blocks.group):
        rows = np.flatnonzero(blocks.group == g)
        wg = w[rows]
        A = cp.reshape(blocks.JJ[rows].reshape(len(rows), m * m).T @ wg, (m, m), order="C")
        B = cp.reshape(blocks.JD[rows].reshape(len(rows), m * k).T @ wg, (m, k), order="C")
        C = cp.reshape(blocks.DD[rows].reshape(len(rows), k * k).T @ wg, (k, k), order="C")
        Sg = cp.Variable((m, m), symmetric=True, name=f"S_{g}")
        lmi = cp.bmat([[A - Sg, B], [B.T, C]])
        cons.append(0.5 * (lmi + lmi.T) >> 0)
        S.append(Sg)
    M = cp.sum(S) if len(S) > 1 else S[0]
    match criterion:
        case Criterion.D:
            objective = cp.Maximize(cp.log_det(M))
        case Criterion.E:
            # lambda_min(T^-T M T^-1) >= t  <=>  M >> t T^T T; with T^T T divided by its
            # largest eigenvalue q, t is relative to the uniform design's lambda_min (order
            # one for the solver); the value is t / q
            t = cp.Variable(name="t")
            Q = 0.5 * (T.T @ T + (T.T @ T).T)
            q = float(np.linalg.eigvalsh(Q)[-1])
            cons.append(M - t * (Q / q) >> 0)
            objective = cp.Maximize(t)
            scale = 1.0 / q
        case Criterion.A | Criterion.I:
            if criterion is Criterion.A:
                X = T.T
            else:
                G = need_gram(gram)
                vals, vecs = np.linalg.eigh(0.5 * (G + G.T))
                X = T.T @ (vecs * np.sqrt(np.maximum(vals, 0.0)))
            # trace(X^T M^-1 X), divided by its value at the uniform design (M = I in the
            # whitened coordinates) so that the solver sees a value of order one
            scale = float(np.sum(X ** 2))
            objective = cp.Minimize(cp.matrix_frac(X / math.sqrt(scale), M))
        case _:
            raise ModelError(criterion)
    return Relaxation(cp.Problem(objective, cons), w, tuple(S), criterion, T, scale, u)


def screen_for(blocks: GroupBlocks, hole: np.ndarray, K: int, keep: int,
               criterion: Criterion, gram: np.ndarray | None = None,
               T: np.ndarray | None = None, selection: np.ndarray | None = None
               ) -> np.ndarray:
    """Indices of ``keep`` candidates per hole for the relaxation: those of a plan
    ``selection`` (K per hole, optional) and the ones whose criterion gradient is the most
    promising at the design half-way between that plan and the uniform design (the uniform
    design without a plan). Any nuisance; blocks whitened by ``T``."""
    hole = np.asarray(hole)
    T = np.eye(blocks.JJ.shape[1]) if T is None else T
    w = uniform_weights(hole, K)
    if selection is not None:
        plan = np.zeros(len(hole))
        plan[np.asarray(selection, dtype=int)] = 1.0
        w = 0.5 * (w + plan)
    g = schur_gradient(blocks, w, gradient_weight(blocks, w, criterion, gram, T))
    g = g if criterion.maximise else -g
    if selection is not None:
        g[np.asarray(selection, dtype=int)] = np.inf
    out = []
    for h in np.unique(hole):
        rows = np.flatnonzero(hole == h)
        out.append(rows[np.argsort(-g[rows], kind="stable")[:keep]])
    return np.sort(np.concatenate(out))


def solve_relaxation(relax: Relaxation, solver: str = "CLARABEL") -> tuple[np.ndarray, float,
                                                                           str]:
    """Solve; returns (weights (N,), bound in the criterion's natural units, status)."""
    import cvxpy as cp

    # CLARABEL: equilibration stalls on these LMIs (off); one thread (its two-thread
    # factorisation is no faster on these sizes and much slower on a shared machine)
    options = ({"max_iter": 60, "equilibrate_enable": False, "tol_gap_abs": 1e-6,
                "tol_gap_rel": 1e-6, "tol_feas": 1e-7, "max_threads": 1}
               if solver == "CLARABEL" else {})
    try:
        relax.problem.solve(solver=solver, **options)
    except cp.error.SolverError:
        try:
            relax.problem.solve(solver="SCS", max_iters=3000, eps=1e-5)
        except cp.error.SolverError:
            return np.zeros(relax.w.shape[0]), math.nan, "solver_error"
    status = str(relax.problem.status)
    if relax.w.value is None:
        return np.zeros(relax.w.shape[0]), math.nan, status
    value = float(relax.problem.value) * relax.scale
    if relax.criterion is Criterion.D:
        value -= 2.0 * float(np.linalg.slogdet(relax.T)[1])
    return np.clip(np.asarray(relax.w.value, dtype=float), 0.0, 1.0), value, status


# --------------------------------------------------------------------- rounding
def _angle_ok(direction: np.ndarray, chosen: list[int], i: int, min_angle: float) -> bool:
    if min_angle <= 0 or not chosen:
        return True
    cosines = direction[chosen] @ direction[i]
    return bool(np.all(cosines <= math.cos(min_angle) + 1e-12))


def round_weights(w: np.ndarray, hole: np.ndarray, K: int, direction: np.ndarray,
                  min_angle: float = 0.0) -> np.ndarray:
    """The K candidates of largest weight per hole (at least ``min_angle`` rad apart when
    possible); returns candidate indices, K per hole, in hole order."""
    out = []
    for h in np.unique(hole):
        rows = np.flatnonzero(hole == h)
        order = rows[np.argsort(-w[rows], kind="stable")]
        chosen: list[int] = []
        for i in order:
            if _angle_ok(direction, chosen, i, min_angle):
                chosen.append(int(i))
            if len(chosen) == K:
                break
        for i in order:  # angle impossible: fill up with the next largest
            if len(chosen) == K:
                break
            if i not in chosen:
                chosen.append(int(i))
        out += chosen
    return np.array(out, dtype=int)


# --------------------------------------------------------------------- exchange
@dataclass(frozen=True)
class SwapState:
    """What scoring a swap needs about the current plan (whitened coordinates): the
    information ``M`` and its inverse ``P``, and per elimination group ``g`` the nuisance
    block ``C_g = sum D_i^T D_i``, its inverse and ``Q_g = C_g^-1 B_g^T`` (k x m)."""

    M: np.ndarray
    P: np.ndarray
    logdet_M: float
    C: dict
    C_inv: dict
    logdet_C: dict
    Q: dict

    @classmethod
    def of(cls, blocks: GroupBlocks, selection: np.ndarray) -> SwapState | None:
        """The state of the plan ``selection``; None when M or a group's C is singular
        (the exchange then recomputes Schur complements explicitly)."""
        sel = np.asarray(selection, dtype=int)
        C, C_inv, logdet_C, Q = {}, {}, {}, {}
        M = np.zeros(blocks.JJ.shape[1:])
        for g in np.unique(blocks.group[sel]):
            rows = sel[blocks.group[sel] == g]
            A, B, Cg = blocks.JJ[rows].sum(0), blocks.JD[rows].sum(0), blocks.DD[rows].sum(0)
            sign, ld = np.linalg.slogdet(Cg)
            if sign <= 0 or np.linalg.cond(Cg) > 1e12:
                return None
            Ci = np.linalg.inv(Cg)
            C[g], C_inv[g], logdet_C[g], Q[g] = Cg, Ci, ld, Ci @ B.T
            M += A - B @ Ci @ B.T
        M = 0.5 * (M + M.T)
        sign, ld = np.linalg.slogdet(M)
        if sign <= 0:
            return None
        return cls(M, np.linalg.inv(M), float(ld), C, C_inv, logdet_C, Q)


FIRST_SWEEPS = 3  # sweeps of the exchange before the relaxation (it only picks the screen)


def scores_woodbury(blocks: GroupBlocks, state: SwapState, old: int, cands: np.ndarray,
                     criterion: Criterion, gram: np.ndarray | None, T: np.ndarray
                     ) -> np.ndarray:
    """Criterion (natural units) after swapping touch ``old`` for each of ``cands`` (all in
    ``old``'s elimination group), for any nuisance, from 2r x 2r matrices per candidate
    (r the rows of a touch's J and D: 3, or 3 per orientation the information averages).

    With ``F`` the full information of the parameters and every group's nuisance, a swap is
    ``F' = F + V Sigma V^T``, ``V = [[J_new^T, J_old^T], [D_new^T, D_old^T]]``, ``Sigma =
    diag(I_r, -I_r)``, and ``M^-1`` is the parameter block of ``F^-1``. With ``E_i = J_i -
    D_i Q_g`` (the touch's Jacobian after the group's nuisance fit), ``Z = V^T F^-1 V =
    E P E^T + D C_g^-1 D^T``; then ``det M' = det M det(I + Sigma Z) det C_g / det C_g'``
    and ``M'^-1 = P - R (Sigma + Z)^-1 R^T`` with ``R = P E^T`` (Woodbury)."""
    g = blocks.group[old]
    Jn, Dn = blocks.J[cands], blocks.D[cands]
    r = Jn.shape[1]
    sigma = np.concatenate([np.ones(r), -np.ones(r)])
    eye = np.eye(2 * r)
    Q, Ci, P = state.Q[g], state.C_inv[g], state.P
    c = len(cands)
    E = np.concatenate([Jn - Dn @ Q, np.broadcast_to(blocks.J[old] - blocks.D[old] @ Q,
                                                     (c,) + Jn.shape[1:])], axis=1)
    Dd = np.concatenate([Dn, np.broadcast_to(blocks.D[old], (c,) + Dn.shape[1:])], axis=1)
    R = P @ E.transpose(0, 2, 1)  # (c, m, 6)
    Z = E @ R + Dd @ Ci @ Dd.transpose(0, 2, 1)
    Z = 0.5 * (Z + Z.transpose(0, 2, 1))
    sign, logdet_q = np.linalg.slogdet(eye + sigma[:, None] * Z)
    C2 = state.C[g] + blocks.DD[cands] - blocks.DD[old]
    sign_c, logdet_c2 = np.linalg.slogdet(C2)
    ok = (sign > 0) & (sign_c > 0)
    logdet_M2 = state.logdet_M + logdet_q + state.logdet_C[g] - logdet_c2
    ok &= logdet_M2 > state.logdet_M - 60.0  # (a numerically singular M')
    match criterion:
        case Criterion.D:
            return np.where(ok, logdet_M2 - 2.0 * np.linalg.slogdet(T)[1], -np.inf)
        case Criterion.A | Criterion.I:
            G = np.eye(len(P)) if criterion is Criterion.A else need_gram(gram)
            H = T.T @ G @ T
            S = np.diag(sigma)[None] + Z
            PHP = P @ H @ P
            X = np.linalg.solve(np.where(ok[:, None, None], S, eye),
                                E @ PHP @ E.transpose(0, 2, 1))
            vals = float(np.trace(H @ P)) - np.einsum("cii->c", X)
            return np.where(ok, vals, np.inf)
        case Criterion.E:
            S = np.where(ok[:, None, None], np.diag(sigma)[None] + Z, eye)
            P2 = P[None] - R @ np.linalg.solve(S, R.transpose(0, 2, 1))
            Po = T[None] @ P2 @ T.T[None]  # the inverse information, original coordinates
            top = np.linalg.eigvalsh(0.5 * (Po + Po.transpose(0, 2, 1)))[:, -1]
            return np.where(ok & (top > 0), 1.0 / np.where(top > 0, top, 1.0), -np.inf)
    raise ModelError(criterion)


def _scores_explicit(blocks: GroupBlocks, M: np.ndarray, members: np.ndarray, old: int,
                     cands: np.ndarray, criterion: Criterion, gram: np.ndarray | None,
                     T: np.ndarray) -> np.ndarray:
    """Criterion for swapping ``old`` for each of ``cands`` in its elimination group by
    recomputing the group's Schur complement (any nuisance)."""
    A = blocks.JJ[members].sum(0)
    B = blocks.JD[members].sum(0)
    C = blocks.DD[members].sum(0)
    S_old = A - B @ np.linalg.pinv(C, hermitian=True) @ B.T
    A2 = A[None] - blocks.JJ[old] + blocks.JJ[cands]
    B2 = B[None] - blocks.JD[old] + blocks.JD[cands]
    C2 = C[None] - blocks.DD[old] + blocks.DD[cands]
    S2 = A2 - B2 @ np.linalg.pinv(C2, hermitian=True) @ B2.transpose(0, 2, 1)
    return criterion_values(M[None] - S_old + S2, criterion, gram, T)


@dataclass(frozen=True)
class ExchangeResult:
    selection: np.ndarray
    value: float
    swaps: int
    sweeps: int
    history: tuple[float, ...] = field(default=())


def exchange(blocks: GroupBlocks, hole: np.ndarray, selection: np.ndarray, K: int,
             criterion: Criterion, gram: np.ndarray | None = None,
             direction: np.ndarray | None = None, min_angle: float = 0.0,
             max_sweeps: int = 30, rtol: float = 1e-9, lowrank: bool | None = None,
             T: np.ndarray | None = None) -> ExchangeResult:
    """Refine a plan (``selection``: K candidate indices per hole) by single swaps.

    ``lowrank`` (default: when the blocks keep J and D and every hole lies in one
    elimination group) scores all of a hole's candidates at once by the Woodbury /
    determinant-lemma update of ``scores_woodbury``; otherwise (or where a group's nuisance
    block is singular) the group's Schur complement is recomputed for every candidate. Each
    sweep visits every touch of every hole once and makes the best improving swap for it.
    """
    hole = np.asarray(hole)
    T = np.eye(blocks.JJ.shape[1]) if T is None else T
    sel = [int(i) for i in selection]
    if lowrank is None:
        lowrank = blocks.J is not None and blocks.D is not None and all(
            len(np.unique(blocks.group[hole == h])) == 1 for h in np.unique(hole))
    weights = np.zeros(len(hole))
    weights[sel] = 1.0
    M = blocks.information(weights)
    value = criterion_value(M, criterion, gram, T)
    state = SwapState.of(blocks, np.array(sel)) if lowrank else None
    history = [value]
    swaps = 0
    sweeps = 0
    direction = np.zeros((len(hole), 3)) if direction is None else direction
    while sweeps < max_sweeps:
        sweeps += 1
        improved = False
        for h in np.unique(hole):
            rows = np.flatnonzero(hole == h)
            for pos in range(len(sel)):
                old = sel[pos]
                if hole[old] != h:
                    continue
                others = [i for i in sel if hole[i] == h and i != old]
                allowed = ~np.isin(rows, sel)
                if min_angle > 0 and others:
                    cos = direction[rows] @ direction[others].T
                    allowed &= np.all(cos <= math.cos(min_angle) + 1e-12, axis=1)
                cands = rows[allowed]
                if cands.size == 0:
                    continue
                if state is not None:
                    vals = scores_woodbury(blocks, state, old, cands, criterion, gram, T)
                else:
                    g = blocks.group[old]
                    members = np.array([i for i in sel if blocks.group[i] == g])
                    vals = _scores_explicit(blocks, M, members, old, cands, criterion,
                                            gram, T)
                scores = vals if criterion.maximise else -vals
                best = int(np.argmax(scores))
                if scores[best] > score(value, criterion) + rtol * max(1.0, abs(value)):
                    sel[pos] = int(cands[best])
                    weights[old], weights[cands[best]] = 0.0, 1.0
                    state = SwapState.of(blocks, np.array(sel)) if lowrank else None
                    M = blocks.information(weights) if state is None else state.M
                    value = criterion_value(M, criterion, gram, T)
                    swaps += 1
                    improved = True
        history.append(value)
        if not improved:
            break
    return ExchangeResult(np.array(sel, dtype=int), value, swaps, sweeps, tuple(history))


# --------------------------------------------------------------------- together
@dataclass(frozen=True)
class DesignResult:
    """The chosen candidates (K per hole) and the figures of the relaxation.

    ``bound`` the relaxation's optimum over the screened candidates (``screened`` of them);
    ``bound_all`` a bound over EVERY candidate (the best of ``linear_bound`` at the
    relaxation's weights, ``frank_wolfe`` steps from them over every candidate, and the
    relaxation itself when nothing was screened), so that it bounds every plan
    (``bound_linear`` the first of these alone, ``fw_steps`` the steps); ``rounded`` and
    ``exchanged`` the exact criterion of the rounded relaxation and of the final plan
    (natural units); ``gap`` = the final plan's
    distance from ``bound_all`` (D: log det units; others relative; >= 0): how close to
    optimal the plan is at worst. ``first`` the value of the exchange run before the
    relaxation (from the gradient screen), which chose the screened candidates.
    """

    selection: np.ndarray
    criterion: Criterion
    bound: float
    rounded: float
    exchanged: float
    gap: float
    status: str
    weights: np.ndarray
    exchange: ExchangeResult
    bound_all: float
    screened: int
    timing_s: dict
    first: float = math.nan
    bound_linear: float = math.nan
    fw_steps: int = 0

    @property
    def error_gap(self) -> float:
        """For I: the plan's predicted error above the bound's, as a fraction of it."""
        return error_gap(self.bound_all, self.exchanged) if self.criterion is Criterion.I \
            else math.nan

    def to_dict(self) -> dict:
        return {"criterion": self.criterion.value, "bound": self.bound_all,
                "bound_screened": self.bound, "bound_linear": self.bound_linear,
                "frank_wolfe_steps": self.fw_steps, "screened_candidates": self.screened,
                "rounded": self.rounded, "exchanged": self.exchanged, "gap": self.gap,
                "error_gap": self.error_gap, "first_exchange": self.first,
                "status": self.status, "swaps": self.exchange.swaps,
                "sweeps": self.exchange.sweeps}


class Relax(enum.Enum):
    """How the relaxation is solved."""

    FRANK_WOLFE = "frank-wolfe"  # over every candidate, from the first plan (fast)
    CVXPY = "cvxpy"  # the cvxpy problem on a screen of candidates, then Frank-Wolfe steps


def design(blocks: GroupBlocks, hole: np.ndarray, K: int, criterion: Criterion = Criterion.D,
           gram: np.ndarray | None = None, direction: np.ndarray | None = None,
           min_angle: float = 0.0, solver: str = "CLARABEL", keep: int | None = 15,
           fw_steps: int = 40, relax: Relax | str | None = None) -> DesignResult:
    """A first plan, the relaxation and its bound, rounding and exchange: K per hole.

    1. A first plan: the K candidates per hole of most promising criterion gradient at the
       uniform design, refined by the exchange over every candidate.
    2. The relaxation. ``Relax.FRANK_WOLFE`` (the default, except for E): ``fw_steps``
       Frank-Wolfe steps over every candidate from half-way between the uniform design and
       the first plan; every step's linearisation bounds every plan (``planning.bounds``).
       ``Relax.CVXPY`` (the default for E, whose objective is not smooth): the cvxpy problem
       (``build_relaxation``) on ``keep`` candidates per hole (None: all), the first plan's
       and those of most promising gradient half-way between it and the uniform design; its
       optimum bounds the plans of those candidates, and ``linear_bound`` at its weights
       tightened by Frank-Wolfe steps bounds every plan of every candidate.
    3. The weights rounded (the K largest per hole) and refined by the exchange; the better
       of this plan and the first one is returned.
    """
    hole = np.asarray(hole)
    for h in np.unique(hole):
        if (hole == h).sum() < K:
            raise PlanningError(str(h), f"only {(hole == h).sum()} candidates for {K} touches")
    relax = Relax(relax) if relax is not None else (
        Relax.CVXPY if criterion is Criterion.E else Relax.FRANK_WOLFE)
    t0 = time.perf_counter()
    blocks, T = whiten(blocks, hole, K)
    N = len(hole)
    direction = np.zeros((N, 3)) if direction is None else direction
    start = screen_for(blocks, hole, K, K, criterion, gram, T)
    first = exchange(blocks, hole, round_weights(np.isin(np.arange(N), start).astype(float),
                                                 hole, K, direction, min_angle),
                     K, criterion, gram, direction, min_angle, T=T,
                     max_sweeps=FIRST_SWEEPS)
    t1 = time.perf_counter()
    match relax:
        case Relax.FRANK_WOLFE:
            vertex_w = np.zeros(N)
            vertex_w[first.selection] = 1.0
            fw = frank_wolfe(blocks, hole, 0.5 * (uniform_weights(hole, K) + vertex_w), K,
                             criterion, gram, T, steps=fw_steps)
            w, bound, bound_all, bound_linear, status, sub = (
                fw.weights, fw.bound, fw.bound, math.nan, "frank-wolfe", np.arange(N))
            steps = fw.steps
        case Relax.CVXPY:
            w, bound, bound_all, bound_linear, status, sub, steps = _cvxpy_relaxation(
                blocks, hole, K, criterion, gram, T, first, keep, solver, fw_steps)
        case _:
            raise ModelError(relax)
    t2 = time.perf_counter()
    rounded_sel = round_weights(w, hole, K, direction, min_angle)
    weights = np.zeros(N)
    weights[rounded_sel] = 1.0
    rounded = criterion_value(blocks.information(weights), criterion, gram, T)
    ex = exchange(blocks, hole, rounded_sel, K, criterion, gram, direction, min_angle, T=T)
    if score(first.value, criterion) > score(ex.value, criterion):
        ex = first
    t3 = time.perf_counter()
    return DesignResult(selection=ex.selection, criterion=criterion, bound=bound,
                        rounded=rounded, exchanged=ex.value,
                        gap=gap_of(bound_all, ex.value, criterion), status=status, weights=w,
                        exchange=ex, bound_all=bound_all, screened=len(sub),
                        timing_s={"first_plan": t1 - t0, "relaxation": t2 - t1,
                                  "exchange": t3 - t2}, first=first.value,
                        bound_linear=bound_linear, fw_steps=steps)


def _cvxpy_relaxation(blocks, hole, K, criterion, gram, T, first, keep, solver, fw_steps):
    """``Relax.CVXPY`` of ``design``: (weights, bound on the screen, bound over every
    candidate, the linear bound alone, status, the screen, Frank-Wolfe steps)."""
    N = len(hole)
    if keep is None or keep >= N:
        sub = np.arange(N)
    else:
        sub = screen_for(blocks, hole, K, max(keep, K), criterion, gram, T, first.selection)
    relax = build_relaxation(blocks.subset(sub), hole[sub], K, criterion, gram, T)
    w_sub, bound, status = solve_relaxation(relax, solver)
    w = np.zeros(N)
    w[sub] = w_sub
    for h in np.unique(hole):  # exactly K per hole (solver accuracy) for the linear bound
        rows = hole == h
        if w[rows].sum() > 0:
            w[rows] = np.clip(w[rows] * K / w[rows].sum(), 0.0, 1.0)
    bound_all = bound_linear = math.nan
    steps = 0
    if math.isfinite(bound):
        bound_linear = linear_bound(blocks, hole, w, K, criterion, gram, T)
        fw = frank_wolfe(blocks, hole, w, K, criterion, gram, T, steps=fw_steps)
        bound_all, steps = fw.bound, fw.steps
        if len(sub) == N:
            bound_all = min(bound_all, bound) if criterion.maximise else max(bound_all, bound)
    return w, bound, bound_all, bound_linear, status, sub, steps
