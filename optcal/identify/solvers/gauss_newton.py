"""The second solver: bounded Gauss-Newton / Levenberg-Marquardt with OSQP steps.

It minimises exactly the objective of the IPOPT path (same variables, loss, weights, prior
and bounds). At the current point the residuals are linearised (exact Jacobians, all rows in
one call: ``IdentificationProblem.linearise``) and the loss is replaced by its quadratic model:
its exact gradient and its exact curvature w.r.t. the residuals ``K_i`` (per component for the
squared and pseudo-Huber losses, a 3 x 3 block per row for soft-L1), the residuals' second
derivatives dropped (Gauss-Newton); the step minimises the damped model

    sum_i [g_i^T J_i dz + 1/2 dz^T J_i^T K_i J_i dz] + 1/2 lambda dz^T D dz
    s.t.  box on the corrections.

The nuisance unknowns of each observation (hole points, placement or instrument poses) are
unbounded, so they are eliminated exactly by their Schur complement, group by group (one
``_Block`` per observation); what remains is an m-variable box-constrained least-squares QP.
When its unconstrained minimiser already lies in the box it is the QP's solution; otherwise
the QP is solved by OSQP (polished). ``lambda`` follows Nielsen's rule.

Speed (60 touches take about a millisecond): the sphere Jacobian runs compiled to C
(``optcal.model.kinematics.SphereJacobian``); the rows are sorted by group, so the per-group sums
are one small matrix product (``numpy.add.reduceat`` for large data); hole points enter the
residuals linearly and are eliminated undamped, so one Schur complement serves every damping
tried at a point; the iteration stops when the model's predicted decrease (lambda small) is at
round-off level, without a confirming evaluation; and a robust loss started away from its
solution (median |r| / s above FAR_U) first runs Gauss-Newton on the squared loss, whose steps
are the good ones there, then continues with the robust loss from that point.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from optcal.identify.assemble import assemble_result
from optcal.identify.fit import fitted_problem, staged_fit
from optcal.identify.losses import Loss, curvature
from optcal.identify.outcome import FitStage
from optcal.identify.problem import IdentificationProblem
from optcal.identify.result import IdentificationResult
from optcal.observations import Observation

log = logging.getLogger(__name__)

MAX_ITER = 100
STEP_TOL = 1e-10  # mm (scaled units): a step this small ends the iteration
COST_TOL = 1e-13  # relative decrease of the objective that ends the iteration
PREDICTED_TOL = 1e-11  # relative predicted decrease (lambda small) that ends it unevaluated
LAMBDA_CONVERGED = 1e-6  # damping at most this (relative) for the stops above
LAMBDA0 = 1e-5  # first damping, relative to the mean curvature of the corrections
LAMBDA_DROP = 0.01  # smallest factor of lambda after a good step (Nielsen uses 1/3)
LAMBDA_NEXT_MAX = 0.1  # the damping handed to the next stage is at most this
FAR_U = 0.3  # robust loss: median |r|/s above this at the start -> squared-loss phase first
#             (the exact robust curvature there is well below its value near the solution,
#             and Newton steps on it overshoot: 20-40 evaluations, and once another minimum)
SQUARED_PHASE_TOL = 1e-2  # relative predicted decrease that ends the squared-loss phase
ONEHOT_MAX = 200_000  # groups x rows up to which group sums are a dense matrix product
COARSE_COST_TOL = 1e-6  # relative (predicted) decrease ending a warm start before IPOPT


# --------------------------------------------------------------------- group sums
class GroupSums:
    """Sums over the groups of rows sorted by group (``group`` (N,) non-decreasing)."""

    def __init__(self, group: np.ndarray):
        g = np.asarray(group)
        self.starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]])) \
            if len(g) else np.zeros(0, dtype=int)
        self.counts = np.diff(np.append(self.starts, len(g))).astype(float)  # (G,)
        self._onehot = None
        G = len(self.starts)
        if G * len(g) <= ONEHOT_MAX:
            rank = np.cumsum(np.concatenate([[0], g[1:] != g[:-1]])) if len(g) else g
            self._onehot = np.zeros((G, len(g)))
            self._onehot[rank, np.arange(len(g))] = 1.0

    def products(self, Jn: np.ndarray, KJx: np.ndarray, KJn: np.ndarray, grad: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per group, ``sum Jn^T KJx`` (G, l, m), ``sum Jn^T KJn`` (G, l, l) and
        ``sum Jn^T grad`` (G, l) over its rows (one matrix product per group)."""
        l, m = Jn.shape[2], KJx.shape[2]
        ends = np.append(self.starts[1:], len(Jn))
        Hxn, Hnn, gn = (np.empty((len(self.starts),) + shape)
                        for shape in ((l, m), (l, l), (l,)))
        for g, (a, b) in enumerate(zip(self.starts, ends, strict=True)):
            A = Jn[a:b].reshape(-1, l).T  # (l, 3k)
            Hxn[g] = A @ KJx[a:b].reshape(-1, m)
            Hnn[g] = A @ KJn[a:b].reshape(-1, l)
            gn[g] = A @ grad[a:b].reshape(-1)
        return Hxn, Hnn, gn

    def __call__(self, a: np.ndarray) -> np.ndarray:
        """Sums (G, ...) over each group's rows of a (N, ...)."""
        if self._onehot is None:
            return np.add.reduceat(a, self.starts, axis=0)
        return (self._onehot @ a.reshape(len(a), -1)).reshape((-1,) + a.shape[1:])


class Linearisation:
    """The problem's rows with the group sums of each observation precomputed."""

    def __init__(self, problem: IdentificationProblem):
        self.problem = problem
        self.m = problem.n_free
        self.spans = problem.observations.spans
        self.sums = [GroupSums(o.group) for o in problem.observations]
        self.observations: tuple[Observation, ...] = problem.observations.observations

    def __call__(self, x: np.ndarray):
        return self.problem.linearise(x)


# --------------------------------------------------------------------- the QP step
def _solve_box_qp(S: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, bool]:
    """min 1/2 d^T S d + b^T d, lo <= d <= hi. Returns (d, used OSQP)."""
    try:  # Cholesky (S is positive definite but at round-off)
        L = np.linalg.cholesky(S)
        d = -np.linalg.solve(L.T, np.linalg.solve(L, b))
    except np.linalg.LinAlgError:
        d = -np.linalg.lstsq(S, b, rcond=None)[0]
    if (d >= lo).all() and (d <= hi).all():
        return d, False
    import osqp
    import scipy.sparse as sp

    scale = np.sqrt(np.maximum(np.diag(S), 1e-300))  # Jacobi scaling for ADMM
    Ss = S / np.outer(scale, scale)
    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(np.triu(Ss)), q=b / scale, A=sp.identity(len(b),
                 format="csc"), l=lo * scale, u=hi * scale, eps_abs=1e-12, eps_rel=1e-12,
                 polishing=True, verbose=False, max_iter=50000)
    out = solver.solve(raise_error=False)
    d = np.asarray(out.x, dtype=float) / scale
    return np.clip(d, lo, hi), True


class _Block:
    """One observation's nuisance in the Gauss-Newton model at a point, eliminated by its
    Schur complement: ``YtY`` (m, m), ``Yty`` (m,), ``yy`` for the reduced model and
    ``back(dx)`` for the nuisance step.

    Hole points (target = the group's point, a diagonal curvature) have diagonal blocks. With
    the squared loss the model is exact in them (the residuals are linear in the points), so
    they are eliminated undamped (the step is Levenberg-Marquardt's on the corrections alone,
    and the Schur complement does not depend on the damping); with a robust loss, and for
    poses (rotations), the nuisance is damped like the corrections (else a bad undamped
    point step could leave the iteration with no step to shrink)."""

    def __init__(self, obs: Observation, sums: GroupSums, KJx, K, K3, grad_r, Jn,
                 exact: bool):
        self.diagonal = obs.identity_nuisance and K3 is None
        self.m = KJx.shape[2]
        if self.diagonal:  # Jn = -I: Hxn and gn kept with the sign of Jn left out
            self.Hxn = sums(KJx)  # (G, 3, m)
            self.Hnn = sums(K) if K is not None else np.repeat(sums.counts[:, None], 3,
                                                                axis=1)
            self.gn = sums(grad_r)
            floor = 1e-12 * float(self.Hnn.max()) + 1e-300 if self.Hnn.size else 1e-300
            self.dn_diag = np.maximum(self.Hnn, floor)
            self.exact = exact
            if exact:
                self.eliminate(0.0)
            return
        self.exact = False
        if K3 is not None:
            KJn = K3 @ Jn
        else:
            KJn = Jn if K is None else K[:, :, None] * Jn
        self.Hxn, self.Hnn, self.gn = sums.products(Jn, KJx, KJn, grad_r)
        self.dn_diag = np.maximum(np.einsum("gii->gi", self.Hnn), 1e-12)  # (G, l)

    @property
    def damped(self) -> bool:
        return not self.exact

    def _set(self, Y: np.ndarray, y: np.ndarray, Linv: np.ndarray) -> None:
        Yf = Y.reshape(-1, self.m)
        self.Y, self.y, self.Linv = Y, y, Linv
        self.YtY = Yf.T @ Yf
        self.Yty = Yf.T @ y.ravel()
        self.yy = float(y.ravel() @ y.ravel())

    def eliminate(self, lam: float) -> None:
        """The Schur complement of the nuisance block damped by lam (Hnn_d = L L^T per group:
        Y = L^-1 Hxn, y = L^-1 gn; diagonal blocks with the sign of Jn left out)."""
        if self.diagonal:
            Linv = 1.0 / np.sqrt(self.dn_diag * (1.0 + lam))
            self._set(self.Hxn * Linv[:, :, None], self.gn * Linv, Linv)
            return
        l = self.Hnn.shape[1]
        eye = np.eye(l)
        Hnn = self.Hnn + (lam * self.dn_diag)[:, :, None] * eye
        Hnn += 1e-12 * np.trace(Hnn, axis1=1, axis2=2)[:, None, None] * eye
        Linv = np.linalg.inv(np.linalg.cholesky(Hnn))  # (G, l, l)
        self._set(Linv @ self.Hxn, (Linv @ self.gn[:, :, None])[:, :, 0], Linv)

    def back(self, dx: np.ndarray) -> np.ndarray:
        """The nuisance step (G * l,) for the correction step dx:
        dn = -Hnn_d^-1 (gn + Hxn dx) = -L^-T (y + Y dx)."""
        z = self.y + self.Y @ dx
        if self.diagonal:
            return (z * self.Linv).ravel()
        return -(self.Linv.transpose(0, 2, 1) @ z[:, :, None])[:, :, 0].ravel()


class _Model:
    """The Gauss-Newton model at one point: gradient and Hessian of the corrections, every
    observation's nuisance eliminated, for any damping ``lam``."""

    def __init__(self, lin: Linearisation, loss: Loss, r, Jx, Jn, x, w, s, prior,
                 unit: bool = False):
        m, N = lin.m, len(r)
        K, K3, grad_r = curvature(loss, r, w, s, unit)
        A = Jx.reshape(3 * N, m)
        if K3 is not None:
            KJx = K3 @ Jx  # (N, 3, m)
        else:
            KJx = Jx if K is None else K[:, :, None] * Jx
        self.Hxx = A.T @ KJx.reshape(3 * N, m)
        self.gx = A.T @ grad_r.reshape(3 * N)
        if prior is not None:
            self.Hxx.flat[::m + 1] += prior
            self.gx += prior * x[:m]
        exact = loss is Loss.SQUARED
        self.blocks = [
            _Block(o, sums, KJx[sp], None if K is None else K[sp],
                   None if K3 is None else K3[sp], grad_r[sp], jn, exact)
            for o, sums, sp, jn in zip(lin.observations, lin.sums, lin.spans, Jn,
                                       strict=True)]
        # Levenberg damping, uniform in the scaled corrections (weak directions at the
        # nominal, e.g. a probe on the last axis, are held back until the model is good).
        self.dx_diag = max(float(self.Hxx.flat[::m + 1].sum()) / m, 1e-12)
        self.m = m

    def step(self, lam: float, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, bool]:
        """(step over all variables, predicted decrease, used OSQP) at damping lam."""
        S, b, yy = self.Hxx.copy(), self.gx.copy(), 0.0
        for block in self.blocks:
            if block.damped:
                block.eliminate(lam)
            S -= block.YtY
            b -= block.Yty
            yy += block.yy
        S.flat[::self.m + 1] += lam * self.dx_diag
        dx, used_qp = _solve_box_qp(S, b, lo, hi)
        dn = [block.back(dx) for block in self.blocks]
        bdx = float(b @ dx)
        # predicted decrease of the model; at the unconstrained minimiser
        # b.dx + dx.S.dx / 2 = b.dx / 2
        if used_qp:
            predicted = 0.5 * yy - (bdx + 0.5 * float(dx @ S @ dx))
        else:
            predicted = 0.5 * (yy - bdx)
        return np.concatenate([dx] + dn), predicted, used_qp


# --------------------------------------------------------------------- the iteration
def _objective(loss: Loss, r: np.ndarray, x: np.ndarray, w: np.ndarray, s: float,
               prior: np.ndarray | None, unit: bool = False) -> float:
    if loss is Loss.SQUARED:
        fit = 0.5 * (float(np.vdot(r, r)) if unit else float(np.einsum("i,ij,ij->", w, r, r)))
    elif loss is Loss.HUBER and unit:
        fit = s * s * (float(np.sqrt(1.0 + (r * r) / (s * s)).sum()) - r.size)
    else:
        fit = float(np.dot(w, s * s * loss.rho(r / s)))
    if prior is None:
        return fit
    xm = x[:len(prior)]
    return fit + 0.5 * float(prior @ (xm * xm))


def lm_stage(problem: IdentificationProblem, x0: np.ndarray, weights: np.ndarray,
             loss_scale: float, sigma: float, lam=None, cost_tol: float = COST_TOL
             ) -> tuple[FitStage, float]:
    """One stage of the fit (a ``optcal.identify.fit.StageSolver``; the state is the damping).

    ``cost_tol``: the relative decrease of the objective below which a (nearly undamped)
    step ends the iteration, and at least the relative predicted decrease that ends it
    unevaluated; the Gauss-Newton stages before IPOPT use a looser one, as IPOPT finishes
    from their point (from a point converged to round-off IPOPT's line search found no
    decrease to make and took 12 iterations instead of 3)."""
    t0 = time.perf_counter()
    loss = problem.options.loss
    m = problem.n_free
    prior = sigma ** 2 * problem.prior_precision
    if not prior.any():
        prior = None
    x = np.array(x0, dtype=float)
    x[:m] = np.clip(x[:m], problem.lbx[:m], problem.ubx[:m])
    s = float(loss_scale)
    lin = Linearisation(problem)
    w = np.asarray(weights, dtype=float)
    r, Jx, Jn = lin(x)
    unit = bool(np.all(w == 1.0))
    phase = loss
    if loss is not Loss.SQUARED:
        used = w > 0
        if used.any() and np.median(np.abs(r[used])) > FAR_U * s:
            phase = Loss.SQUARED
    cost = _objective(phase, r, x, w, s, prior, unit)
    lam_lm, nu = (LAMBDA0 if lam is None else float(lam)), 2.0
    status, success, iterations, evaluations, qp_calls = "max_iter", False, 0, 1, 0
    lam_used = lam_lm
    lo_x, hi_x = problem.lbx[:m], problem.ubx[:m]
    predicted_tol = max(PREDICTED_TOL, cost_tol)
    debug = log.isEnabledFor(logging.DEBUG)
    for _ in range(problem.options.max_iter or MAX_ITER):
        iterations += 1
        model = _Model(lin, phase, r, Jx, Jn, x, w, s, prior, unit)
        lo, hi = lo_x - x[:m], hi_x - x[:m]
        step_tol = STEP_TOL * (1.0 + float(np.abs(x).max()))
        while True:
            step, predicted, used_qp = model.step(lam_lm, lo, hi)
            qp_calls += int(used_qp)
            small = float(np.abs(step).max()) <= step_tol
            tol = SQUARED_PHASE_TOL if phase is not loss else predicted_tol
            if lam_lm <= LAMBDA_CONVERGED and (predicted <= tol * cost or small):
                accepted, decrease = False, 0.0  # at the minimum: nothing left to gain
                break
            x_new = x + step
            r_new, Jx_new, Jn_new = lin(x_new)
            evaluations += 1
            cost_new = _objective(phase, r_new, x_new, w, s, prior, unit)
            if debug:
                log.debug("lm %s: lambda %.1e, step %.2e, predicted %.3e, actual %.3e, "
                          "cost %.9g", phase.value, lam_lm, np.max(np.abs(step)), predicted,
                          cost - cost_new, cost_new)
            if cost_new <= cost:
                rho_ratio = (cost - cost_new) / predicted if predicted > 0 else 1.0
                lam_used = lam_lm
                lam_lm *= max(LAMBDA_DROP, 1.0 - (2.0 * rho_ratio - 1.0) ** 3)
                lam_lm = max(lam_lm, 1e-15)
                nu = 2.0
                decrease = cost - cost_new
                x, r, Jx, Jn, cost = x_new, r_new, Jx_new, Jn_new, cost_new
                accepted = True
                break
            lam_lm *= nu
            nu *= 2.0
            if lam_lm > 1e16:  # no decrease even for a tiny step: a minimum up to round-off
                accepted = False
                break
        done = (not accepted or small or (decrease <= cost_tol * max(cost, 1e-300)
                                          and lam_used <= 1e-2))
        if done and phase is not loss:  # the squared-loss phase is over: the robust loss
            phase = loss
            cost = _objective(phase, r, x, w, s, prior, unit)
            lam_lm, nu = max(lam_lm, 1e-6), 2.0
            continue
        if done:
            status, success = "converged", True
            break
    stage = FitStage(x=x, status=status + (f" ({qp_calls} OSQP steps)" if qp_calls else ""),
                     success=success, iterations=iterations, time_s=time.perf_counter() - t0,
                     objective=cost)
    log.debug("lm_stage: %d iterations, %d evaluations", iterations, evaluations)
    return stage, min(max(lam_used, 1e-12), LAMBDA_NEXT_MAX)  # the next stage's damping


def warm_stage(problem, x0, weights, loss_scale, sigma, lam=None):
    """Gauss-Newton steps to the coarse tolerance COARSE_COST_TOL (before IPOPT)."""
    return lm_stage(problem, x0, weights, loss_scale, sigma, lam, cost_tol=COARSE_COST_TOL)


class GaussNewtonSolver:
    """The Gauss-Newton / Levenberg-Marquardt path with OSQP steps (``method='lm'``)."""

    name = "lm-osqp"

    def fit(self, problem: IdentificationProblem):
        """The staged robust fit by Gauss-Newton stages."""
        return staged_fit(problem, lm_stage, self.name)

    def solve(self, problem: IdentificationProblem) -> IdentificationResult:
        t0 = time.perf_counter()
        outcome = self.fit(problem)
        return assemble_result(fitted_problem(problem, outcome), outcome,
                               time.perf_counter() - t0)
