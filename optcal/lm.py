"""The second solver path: bounded Gauss-Newton / Levenberg-Marquardt with OSQP steps.

It minimises exactly the objective of the NLP of ``optcal.identify`` (same variables, loss,
weights, prior and bounds). At the current point the residuals are linearised (exact CasADi
Jacobians, all touches in one call) and the loss is replaced by its quadratic model: its
exact gradient and its exact curvature w.r.t. the residuals ``K_i`` (per component for the
squared and pseudo-Huber losses, a 3 x 3 block per touch for soft-L1), the residuals'
second derivatives dropped (Gauss-Newton); the step minimises the damped model

    sum_i [g_i^T J_i dz + 1/2 dz^T J_i^T K_i J_i dz] + 1/2 lambda dz^T D dz
    s.t.  box on the corrections.

The nuisance unknowns (hole points or placement poses) are unbounded, so they are eliminated
exactly by their Schur complement; what remains is an m-variable box-constrained
least-squares QP. When its unconstrained minimiser already lies in the box it is the QP's
solution; otherwise the QP is solved by OSQP (polished). ``lambda`` follows Nielsen's rule.

Speed (60 touches take about a millisecond): the residuals and their Jacobian w.r.t. the
free corrections (``res_jac_t`` of ``optcal.identify.touch_functions``, the fixed
parameters' values built in) run compiled to C (``optcal.compiled``; the same function in
the CasADi virtual machine when compilation is off or fails); the touches are sorted by
hole / placement once, so the per-hole sums are one small matrix product
(``numpy.add.reduceat`` for large data); hole points enter the residuals linearly and are
eliminated undamped, so one Schur complement serves every damping tried at a point; the
iteration stops when the model's predicted decrease (lambda small) is at round-off level,
without a confirming evaluation; and a robust loss started away from its solution (median
|r| / s above FAR_U) first runs Gauss-Newton on the squared loss, whose steps are the good
ones there, then continues with the robust loss from that point (the minimiser is the
robust loss's either way).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from scipy.linalg import lapack

from optcal.buffered import buffered
from optcal.identify import (
    FitStage,
    IdentificationProblem,
    Loss,
    touch_functions_for,
)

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
ONEHOT_MAX = 200_000  # groups x touches up to which group sums are a dense matrix product


# --------------------------------------------------------------------- evaluation
class Linearisation:
    """Residuals and Jacobians of a problem's touches, sorted by hole / placement.

    ``order`` (N,) the problem's touch indices in sorted order, ``starts`` (G,) the first
    sorted row of each group (hole, or placement with the plate), ``compiled`` whether the
    compiled Jacobian is used."""

    def __init__(self, problem: IdentificationProblem):
        from optcal.compiled import compiled_for

        self.problem = problem
        group = problem.placement_index if problem.uses_plate else problem.group
        self.order = np.argsort(group, kind="stable")
        g = group[self.order]
        self.starts = np.flatnonzero(np.concatenate([[True], g[1:] != g[:-1]]))
        self.counts = np.repeat(np.diff(np.append(self.starts, len(g)))[:, None], 3,
                                axis=1).astype(float)  # (G, 3) touches per group
        self.counts_isqrt = 1.0 / np.sqrt(self.counts)
        self.group = g
        G = len(self.starts)
        # per-group sums: a one-hot matrix product when small, else numpy.add.reduceat
        self._onehot = None
        if G * len(g) <= ONEHOT_MAX:
            rank = np.cumsum(np.concatenate([[0], g[1:] != g[:-1]]))  # group number 0..G-1
            self._onehot = np.zeros((G, len(g)))
            self._onehot[rank, np.arange(len(g))] = 1.0
        self.q = np.ascontiguousarray(problem.q[self.order])
        self.m = m = len(problem.free)
        self.plate_points = (None if problem.plate_points is None
                             else problem.plate_points[self.order])
        self.fun = touch_functions_for(problem)["pose_res_jac_t" if problem.uses_plate
                                                else "res_jac_t"]
        self.jac = compiled_for(self.fun, shared=(1,))
        self.compiled = self.jac is not None
        N = len(self.q)
        self._eye = np.broadcast_to(-np.eye(3), (N, 3, 3))
        self.local = 6 if problem.uses_plate else 3
        self._shape = (N, 3, m)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals r (N, 3), d r / d corrections (N, 3, m) and d r_i / d (its group's
        nuisance variables) (N, 3, l), l = 3 (point: -I) or 6 (pose: v, t), sorted."""
        problem, m = self.problem, self.m
        call = self.jac if self.compiled else buffered(self.fun, len(self.q))
        if problem.uses_plate:
            poses = x[m:].reshape(-1, 6)[self.group]
            r, J, JvT = call(self.q, x[:m], poses[:, :3], poses[:, 3:], self.plate_points)
            Jn = np.concatenate([JvT.reshape(-1, 3, 3), self._eye], axis=2)
        else:
            r, J = call(self.q, x[:m], x[m:].reshape(-1, 3)[self.group])
            Jn = self._eye
        return r, J.reshape(self._shape), Jn

    def group_sum(self, a: np.ndarray) -> np.ndarray:
        """Sums (G, ...) over each group's rows of a (N, ...) in sorted order."""
        if self._onehot is None:
            return np.add.reduceat(a, self.starts, axis=0)
        return (self._onehot @ a.reshape(len(a), -1)).reshape((-1,) + a.shape[1:])


def linearise(problem: IdentificationProblem, x: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (N, 3), their Jacobians w.r.t. the corrections (N, 3, m) and w.r.t. each
    touch's own nuisance variables (N, 3, l), l = 3 (hole point) or 6 (pose: v, t), in the
    problem's touch order."""
    lin = Linearisation(problem)
    back = np.argsort(lin.order)
    return tuple(a[back] for a in lin(np.asarray(x, dtype=float)))


# --------------------------------------------------------------------- the QP step
def _solve_box_qp(S: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, bool]:
    """min 1/2 d^T S d + b^T d, lo <= d <= hi. Returns (d, used OSQP)."""
    _, d, info = lapack.dposv(S, b)  # Cholesky (S is positive definite but at round-off)
    if info != 0:
        d = np.linalg.lstsq(S, b, rcond=None)[0]
    d = -d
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


class _Model:
    """The Gauss-Newton model at one point: gradient and Hessian blocks, nuisance
    eliminated per group, for any damping ``lam``. With hole points the nuisance block of a
    hole is diagonal (``Jn = -I``) and is kept as its diagonal (G, 3)."""

    def __init__(self, lin: Linearisation, loss: Loss, r, Jx, Jn, x, w, s, prior,
                 unit: bool = False):
        m, N = lin.m, len(r)
        # the loss curvature: K (N, 3) per component (None: all 1), or K3 (N, 3, 3) per touch
        K = K3 = None
        match loss:
            case Loss.SQUARED if unit:  # all weights 1
                K, grad_r = None, r  # K = 1
            case Loss.SQUARED:
                K = np.repeat(w[:, None], 3, axis=1)
                grad_r = K * r  # (N, 3) d loss / d r
            case Loss.HUBER:  # s^2 (sqrt(1 + u^2) - 1) per component
                v = 1.0 + (r * r) / (s * s)
                K = 1.0 / np.sqrt(v)  # the IRLS weight rho'(u) / u
                if not unit:
                    K *= w[:, None]
                grad_r = K * r
                K /= v  # the curvature (1 + u^2)^-3/2
            case Loss.SOFT_L1:  # s^2 (sqrt(1 + |u|^2) - 1): Hessian c (I - u u^T / (1 + z))
                u = r / s
                z = np.sum(u * u, axis=1)
                c = w / np.sqrt(1.0 + z)
                grad_r = c[:, None] * r
                K3 = c[:, None, None] * (np.eye(3) - u[:, :, None] * u[:, None, :]
                                         / (1.0 + z)[:, None, None])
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
        self.diagonal = not lin.problem.uses_plate and K3 is None
        if K is None and K3 is None and not self.diagonal:
            K = np.ones_like(r)
        if self.diagonal:  # Jn = -I and a diagonal curvature: diagonal nuisance blocks
            # (Hxn and gn with the sign of Jn left out: -Hxn and -gn; see step)
            self.Hxn = lin.group_sum(KJx)  # (G, 3, m)
            self.Hnn = (lin.counts if K is None  # (G, 3): the diagonal
                        else lin.group_sum(K))
            self.gn = lin.group_sum(grad_r)
        else:
            if K3 is None:
                K3 = K[:, :, None] * np.eye(3)
            JnT = Jn.transpose(0, 2, 1)
            self.Hxn = lin.group_sum(JnT @ KJx)  # (G, l, m)
            self.Hnn = lin.group_sum(JnT @ (K3 @ Jn))  # (G, l, l)
            self.gn = lin.group_sum((JnT @ grad_r[:, :, None])[:, :, 0])
            self.dn_diag = np.maximum(np.einsum("gii->gi", self.Hnn), 1e-12)  # (G, l)
        # Levenberg damping, uniform in the scaled corrections (weak directions at the
        # nominal, e.g. a probe on the last axis, are held back until the model is good).
        self.dx_diag = max(float(self.Hxx.flat[::m + 1].sum()) / m, 1e-12)
        self.m = m
        # Hole points enter the residuals linearly: they are eliminated undamped (the step
        # is Levenberg-Marquardt's on the corrections alone), so the Schur complement does
        # not depend on lambda. Placement poses (rotations) are damped like the corrections.
        self.damp_nuisance = not self.diagonal
        if self.diagonal:  # undamped: Hnn_d = Hnn (a hole without weight: no step)
            self._eliminate_diagonal(lin.counts_isqrt if K is None else 1.0 / np.sqrt(
                np.maximum(self.Hnn, 1e-12 * float(self.Hnn.max()) + 1e-300)))

    def _eliminate_diagonal(self, Linv: np.ndarray) -> None:
        """``_eliminate`` for diagonal nuisance blocks, given Hnn^-1/2 (G, 3)."""
        Y = self.Hxn * Linv[:, :, None]
        y = self.gn * Linv
        Yf = Y.reshape(-1, self.m)
        self.S = self.Hxx - Yf.T @ Yf
        self.b = self.gx - Yf.T @ y.ravel()
        self.Linv, self.Y, self.y = Linv, Y, y
        self.yy = float(y.ravel() @ y.ravel())

    def _eliminate(self, lam: float) -> None:
        """The Schur complement S (m, m) and b (m,) of the nuisance block damped by lam,
        with Hnn_d = L L^T per group: Y = L^-1 Hxn, y = L^-1 gn, S = Hxx - Y^T Y."""
        m = self.m
        l = self.Hnn.shape[1]
        eye = np.eye(l)
        Hnn = self.Hnn + (lam * self.dn_diag)[:, :, None] * eye
        Hnn += 1e-12 * np.trace(Hnn, axis1=1, axis2=2)[:, None, None] * eye
        Linv = np.linalg.inv(np.linalg.cholesky(Hnn))  # (G, l, l)
        Y = Linv @ self.Hxn
        y = (Linv @ self.gn[:, :, None])[:, :, 0]
        Yf = Y.reshape(-1, m)
        self.S = self.Hxx - Yf.T @ Yf
        self.b = self.gx - Yf.T @ y.ravel()
        self.Linv, self.Y, self.y = Linv, Y, y
        self.yy = float(y.ravel() @ y.ravel())

    def step(self, lam: float, lo: np.ndarray, hi: np.ndarray
             ) -> tuple[np.ndarray, float, bool]:
        """(step over all variables, predicted decrease, used OSQP) at damping lam."""
        if self.damp_nuisance:
            self._eliminate(lam)
        S = self.S.copy()
        S.flat[::self.m + 1] += lam * self.dx_diag
        b = self.b
        dx, used_qp = _solve_box_qp(S, b, lo, hi)
        z = self.y + self.Y @ dx  # dn = -Hnn_d^-1 (gn + Hxn dx) = -L^-T z, per group
        if self.diagonal:  # Hxn, gn held with the opposite sign
            dn = z * self.Linv
        else:
            dn = -(self.Linv.transpose(0, 2, 1) @ z[:, :, None])[:, :, 0]
        # predicted decrease of the model; at the unconstrained minimiser
        # b.dx + dx.S.dx / 2 = b.dx / 2
        bdx = float(b @ dx)
        if used_qp:
            predicted = 0.5 * self.yy - (bdx + 0.5 * float(dx @ S @ dx))
        else:
            predicted = 0.5 * (self.yy - bdx)
        return np.concatenate([dx, dn.ravel()]), predicted, used_qp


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
    """One stage of the fit (the interface of ``optcal.identify.fit``'s stage solver).

    ``cost_tol``: the relative decrease of the objective below which a (nearly undamped)
    step ends the iteration, and at least the relative predicted decrease that ends it
    unevaluated; the Gauss-Newton stages of method nlp use a looser one, as IPOPT finishes
    from their point (from a point converged to round-off IPOPT's line search found no
    decrease to make and took 12 iterations instead of 3)."""
    t0 = time.perf_counter()
    loss = problem.options.loss
    m = len(problem.free)
    prior = sigma ** 2 * problem.prior_precision
    if not prior.any():
        prior = None
    x = np.array(x0, dtype=float)
    x[:m] = np.clip(x[:m], problem.lbx[:m], problem.ubx[:m])
    s = float(loss_scale)
    lin = Linearisation(problem)
    w = np.asarray(weights, dtype=float)[lin.order]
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
    for _ in range(MAX_ITER):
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
    log.debug("lm_stage: %d iterations, %d evaluations, compiled %s", iterations,
              evaluations, lin.compiled)
    return stage, min(max(lam_used, 1e-12), LAMBDA_NEXT_MAX)  # the next stage's damping
