"""The fit without some of its rows, in one linearised step: leave-one-out at linear cost.

At the fit's solution ``z* = [x*; nu*]`` the Gauss-Newton model of the objective is
``H = sum_i J_i^T K_i J_i (+ prior)`` with gradient ``g = sum_i J_i^T K_i r_i (+ prior)``
(``g`` ~ 0 at the optimum). Without the rows R the model is ``H - H_R``, ``g - g_R`` and the
step ``-(H - H_R)^-1 (g - g_R)`` from ``z*`` is the solution of the linearised problem
without them: exact for the linearised problem, and within its curvature of a full refit
(tested against refits).

The nuisance of every group is eliminated by its Schur complement, kept per group: removing
rows changes only the groups they belong to (a hole of hole points; the placement of a plate
pattern or an instrument set-up), whose complements are recomputed from their remaining
rows; a group left without rows drops out. One downdate costs a few small solves and an
m x m one, whatever the size of the data.
"""

from __future__ import annotations

import numpy as np

from optcal.identify.losses import curvature
from optcal.identify.outcome import FitOutcome
from optcal.identify.problem import IdentificationProblem
from optcal.observations import group_rows

EPS = 1e-12


class Downdates:
    """The Gauss-Newton model of a fit at its solution, and the fit without given rows."""

    def __init__(self, problem: IdentificationProblem, outcome: FitOutcome):
        self.problem, self.x = problem, np.asarray(outcome.x, dtype=float)
        m = problem.n_free
        r, Jx, Jn = problem.linearise(self.x)
        self.points = problem.probe_points(problem.parameters_of(self.x))  # (N, 3) mm
        w = np.asarray(outcome.weights, dtype=float)
        self.used = w > 0
        K, K3, grad = curvature(problem.options.loss, r, w, outcome.loss_scale, unit=False)
        if K3 is None:
            K3 = K[:, :, None] * np.eye(3)
        self.Jx, self.K3, self.grad = Jx, K3, grad
        self.KJx = K3 @ Jx  # (N, 3, m)
        self.Hxx = np.einsum("nki,nkj->ij", Jx, self.KJx)
        self.gx = np.einsum("nki,nk->i", Jx, grad)
        prior = outcome.prior_sigma ** 2 * problem.prior_precision  # as the fit weighed it
        self.Hxx.flat[::m + 1] += prior
        self.gx += prior * self.x[:m]
        # per row: its observation's index and group, and the group's offset in the blocks
        self.groups: list[tuple[int, int, np.ndarray]] = []  # (observation, group, rows)
        self.block_of_row = np.empty(problem.n_touches, dtype=int)
        self.Jn = list(Jn)  # per observation (N_o, 3, l)
        self.start = [s.start for s in problem.observations.spans]
        self.sums = []  # per block: (Hxn, Hnn, gn) over all its rows
        for k, (o, s) in enumerate(zip(problem.observations, problem.observations.spans,
                                       strict=True)):
            for g, local in zip(np.unique(o.group), group_rows(o.group), strict=True):
                rows = s.start + local
                self.block_of_row[rows] = len(self.groups)
                self.groups.append((k, int(g), rows))
                self.sums.append(self._sums(k, rows))
        self.schur = [self._complement(*sums) for sums in self.sums]
        self.S = self.Hxx - sum((c[0] for c in self.schur), np.zeros((m, m)))
        self.b = self.gx - sum((c[1] for c in self.schur), np.zeros(m))

    def _sums(self, k: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sum Jn^T K Jx (l, m), sum Jn^T K Jn (l, l), sum Jn^T grad (l,)) over the rows (of
        observation k)."""
        Jn = self.Jn[k][rows - self.start[k]]  # (r, 3, l)
        return (np.einsum("nkl,nkj->lj", Jn, self.KJx[rows]),
                np.einsum("nkl,nkj->lj", Jn, self.K3[rows] @ Jn),
                np.einsum("nkl,nk->l", Jn, self.grad[rows]))

    def _complement(self, Hxn: np.ndarray, Hnn: np.ndarray, gn: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The Schur complement (m, m) of a group's nuisance and its right-hand side (m,)."""
        if not np.any(Hnn):
            m = self.problem.n_free
            return np.zeros((m, m)), np.zeros(m)
        try:  # positive definite: solved as it is (exact for the linearised problem)
            np.linalg.cholesky(Hnn)
        except np.linalg.LinAlgError:  # a group left with too few rows for its nuisance
            Hnn = Hnn + EPS * max(np.trace(Hnn), 1.0) * np.eye(len(Hnn))
        Y = np.linalg.solve(Hnn, np.column_stack([Hxn, gn]))
        return Hxn.T @ Y[:, :-1], Hxn.T @ Y[:, -1]

    def without(self, held: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """The variables' corrections part (m,) of the fit without the rows ``held`` (indices
        into the problem's rows or a bool mask over them). Costs in proportion to the rows
        held out, whatever the size of the data. ``extra`` (m,): a precision added to the
        prior of the corrections (zero mean, in the objective's scale; large values pin a
        correction at zero, negative ones widen the prior)."""
        held = np.asarray(held)
        rows = np.flatnonzero(held) if held.dtype == bool else held.astype(int)
        if rows.size == 0 and extra is None:
            return self.x[:self.problem.n_free].copy()
        S, b = self.reduced(rows)
        if extra is not None:
            S.flat[::len(S) + 1] += extra
            b += extra * self.x[:self.problem.n_free]
        return self.x[:self.problem.n_free] - np.linalg.solve(S, b)

    def reduced(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reduced Gauss-Newton system (S (m, m), b (m,)) of the fit without the problem
        rows ``rows`` (indices): its step is ``-S^-1 b``."""
        S, b = self.S.copy(), self.b.copy()
        if rows.size == 0:
            return S, b
        S -= np.einsum("nki,nkj->ij", self.Jx[rows], self.KJx[rows])
        b -= np.einsum("nki,nk->i", self.Jx[rows], self.grad[rows])
        blocks = self.block_of_row[rows]
        for block in np.unique(blocks):
            k, _, members = self.groups[block]
            gone = rows[blocks == block]
            if gone.size == members.size:
                new = self._complement(*(np.zeros_like(v) for v in self.sums[block]))
            else:
                removed = self._sums(k, gone)
                new = self._complement(*(full - part for full, part in
                                         zip(self.sums[block], removed, strict=True)))
            old = self.schur[block]
            S += old[0] - new[0]
            b += old[1] - new[1]
        return S, b

    def without_each(self, helds: list[np.ndarray]) -> np.ndarray:
        """``without`` for many row sets at once (H, m): each set (indices into the problem's
        rows) within one group, which keeps some rows (a hole of a placement, say); others
        go through ``without``. Batched: a few array operations whatever the number of
        sets."""
        m = self.problem.n_free
        out = np.empty((len(helds), m))
        single, rows_all, lengths = [], [], []
        for h, held in enumerate(helds):
            held = np.asarray(held, dtype=int)
            blocks = self.block_of_row[held] if held.size else np.zeros(0, int)
            if held.size and np.all(blocks == blocks[0]) and \
                    held.size < self.groups[blocks[0]][2].size:
                single.append(h)
                rows_all.append(held)
                lengths.append(held.size)
            else:
                out[h] = self.without(held)
        if not single:
            return out
        rows = np.concatenate(rows_all)
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        block = self.block_of_row[rows[starts]]
        A = np.add.reduceat(np.einsum("nki,nkj->nij", self.Jx[rows], self.KJx[rows]), starts)
        c = np.add.reduceat(np.einsum("nki,nk->ni", self.Jx[rows], self.grad[rows]), starts)
        S = self.S[None] - A
        b = self.b[None] - c
        for k in np.unique([self.groups[g][0] for g in block]):  # per observation kind
            sel = np.flatnonzero([self.groups[g][0] == k for g in block])
            mine = np.concatenate([rows_all[j] for j in sel])
            cuts = np.concatenate([[0], np.cumsum([lengths[j] for j in sel])[:-1]])
            Jn = self.Jn[k][mine - self.start[k]]
            Hxn = np.add.reduceat(np.einsum("nkl,nkj->nlj", Jn, self.KJx[mine]), cuts)
            Hnn = np.add.reduceat(np.einsum("nkl,nkj->nlj", Jn, self.K3[mine] @ Jn), cuts)
            gn = np.add.reduceat(np.einsum("nkl,nk->nl", Jn, self.grad[mine]), cuts)
            groups = block[sel]
            Hxn = np.stack([self.sums[g][0] for g in groups]) - Hxn
            Hnn = np.stack([self.sums[g][1] for g in groups]) - Hnn
            gn = np.stack([self.sums[g][2] for g in groups]) - gn
            ev = np.linalg.eigvalsh(Hnn)
            weak = ev[:, 0] <= 1e-13 * np.maximum(ev[:, -1], 1e-300)  # too few rows left
            Hnn[weak] += EPS * np.maximum(np.trace(Hnn[weak], axis1=1, axis2=2), 1.0)[
                :, None, None] * np.eye(Hnn.shape[-1])
            Y = np.linalg.solve(Hnn, np.concatenate([Hxn, gn[:, :, None]], axis=2))
            HxnT = Hxn.transpose(0, 2, 1)
            new_S, new_b = HxnT @ Y[:, :, :-1], (HxnT @ Y[:, :, -1:])[:, :, 0]
            old_S = np.stack([self.schur[g][0] for g in groups])
            old_b = np.stack([self.schur[g][1] for g in groups])
            S[sel] += old_S - new_S
            b[sel] += old_b - new_b
        out[single] = self.x[:m] - np.linalg.solve(S, b[:, :, None])[:, :, 0]
        return out

    def deleted_residuals(self, rows: np.ndarray) -> np.ndarray:
        """Distances (k,) mm of the problem rows ``rows`` from their targets when neither the
        model nor their group's nuisance saw them: the fit without each (one downdate), its
        group's nuisance fitted to the group's other rows. A row the fit absorbed (a touch
        off where the model can bend) stands out here as it does not in its residual."""
        problem = self.problem
        m = problem.n_free
        rows = np.asarray(rows, dtype=int)
        steps = self.without_each([np.array([k]) for k in rows]) - self.x[:m]
        out = np.empty(len(rows))
        for j, (k, step) in enumerate(zip(rows, steps, strict=True)):
            o_index, _, members = self.groups[self.block_of_row[k]]
            o, start = problem.observations.observations[o_index], self.start[o_index]
            points = self.points[members] + self.Jx[members] @ step
            used = self.used[members] & (members != k)
            targets = o.subset(members - start).fitted_targets(points, used)
            at = int(np.flatnonzero(members == k)[0])
            out[j] = float(np.linalg.norm(points[at] - targets[at]))
        return out
