"""The second solver path: bounded Gauss-Newton / Levenberg-Marquardt with OSQP steps.

It minimises exactly the objective of the NLP of ``optcal.identify`` (same variables, loss,
weights, prior and bounds), by iteratively reweighted Gauss-Newton: at the current point the
robust loss is replaced by the weighted least squares with weights ``rho'(u)/u`` (same
gradient), the residuals are linearised (exact CasADi Jacobians, one mapped call for all
touches), and the step minimises the damped model

    1/2 sum_i |W_i^(1/2) (r_i + J_i dz)|^2 + 1/2 lambda dz^T diag(H) dz  s.t.  box on x.

The nuisance unknowns (hole points or placement poses) are unbounded, so they are eliminated
exactly by their Schur complement; what remains is an m-variable box-constrained
least-squares QP. When its unconstrained minimiser already lies in the box it is the QP's
solution; otherwise the QP is solved by OSQP (polished). ``lambda`` follows Nielsen's rule.
"""

from __future__ import annotations

import time

import numpy as np

from optcal.buffered import buffered
from optcal.identify import FitStage, IdentificationProblem, Loss, touch_functions_for

MAX_ITER = 100
STEP_TOL = 1e-10  # mm (scaled units): a step this small ends the iteration
COST_TOL = 1e-13  # relative decrease of the objective that ends the iteration
LAMBDA0 = 1e-1
LAMBDA_DROP = 0.03  # smallest factor of lambda after a good step (Nielsen uses 1/3)


def _weights(loss: Loss, r: np.ndarray, s: float, w: np.ndarray) -> np.ndarray:
    """(N, 3) IRLS weights w_i rho'(u)/u, u = r / s (times r: the loss gradient)."""
    return w[:, None] * loss.weight(r / s)


def _objective(problem: IdentificationProblem, r: np.ndarray, x: np.ndarray, w: np.ndarray,
               s: float, prior: np.ndarray) -> float:
    loss = problem.options.loss
    m = len(problem.free)
    return float(np.sum(w * s * s * loss.rho(r / s)) + 0.5 * np.dot(prior, x[:m] ** 2))


def linearise(problem: IdentificationProblem, x: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (N, 3), their Jacobians w.r.t. the corrections (N, 3, m) and w.r.t. each
    touch's own nuisance variables (N, 3, l), l = 3 (hole point) or 6 (pose: v, t)."""
    N, m = problem.n_touches, len(problem.free)
    xd = x[:m]
    fun = touch_functions_for(problem)
    if not problem.uses_plate:
        r, Jx = buffered(fun["point_res_jac"], N)(problem.q, xd, problem.points_of(x))
        Jn = np.broadcast_to(-np.eye(3), (N, 3, 3))
    else:
        poses = x[m:].reshape(-1, 6)[problem.placement_index]
        r, Jx, Jv = buffered(fun["pose_res_jac"], N)(problem.q, xd, poses[:, :3],
                                                     poses[:, 3:], problem.plate_points)
        Jv = Jv.reshape(N, 3, 3).transpose(0, 2, 1)  # (N, columns, rows) -> (N, rows, cols)
        Jn = np.concatenate([Jv, np.broadcast_to(-np.eye(3), (N, 3, 3))], axis=2)
    Jx = Jx.reshape(N, m, 3).transpose(0, 2, 1)
    return r, Jx, np.ascontiguousarray(Jn)



def _solve_box_qp(S: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
                  ) -> tuple[np.ndarray, bool]:
    """min 1/2 d^T S d + b^T d, lo <= d <= hi. Returns (d, used OSQP)."""
    try:
        d = -np.linalg.solve(S, b)
    except np.linalg.LinAlgError:
        d = -np.linalg.lstsq(S, b, rcond=None)[0]
    if np.all(d >= lo) and np.all(d <= hi):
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


def lm_stage(problem: IdentificationProblem, x0: np.ndarray, weights: np.ndarray,
             loss_scale: float, sigma: float, lam=None, cost_tol: float = COST_TOL
             ) -> tuple[FitStage, float]:
    """One stage of the fit (the interface of ``optcal.identify.fit``'s stage solver).

    ``cost_tol``: the relative decrease of the objective below which a (nearly undamped)
    step ends the iteration; the coarse first stage of method nlp uses a looser one, as IPOPT
    finishes from its point."""
    t0 = time.perf_counter()
    opts = problem.options
    loss = opts.loss
    m = len(problem.free)
    prior = sigma ** 2 * problem.prior_precision
    x = np.array(x0, dtype=float)
    x[:m] = np.clip(x[:m], problem.lbx[:m], problem.ubx[:m])
    s = float(loss_scale)
    w_touch = np.asarray(weights, dtype=float)
    group = problem.placement_index if problem.uses_plate else problem.group
    G = len(problem.placements) if problem.uses_plate else len(problem.hole_keys)
    import scipy.sparse as sp

    summer = sp.csr_matrix((np.ones(len(group)), (group, np.arange(len(group)))),
                           shape=(G, len(group)))  # sums touches per hole / placement
    points = not problem.uses_plate
    r, Jx, Jn = linearise(problem, x)
    cost = _objective(problem, r, x, w_touch, s, prior)
    lam_lm, nu = (LAMBDA0 if lam is None else float(lam)), 2.0
    status, success, iterations, qp_calls = "max_iter", False, 0, 0
    lam_used = lam_lm
    for _ in range(MAX_ITER):
        iterations += 1
        grad_r = _weights(loss, r, s, w_touch) * r  # (N, 3) d loss / d r
        K = w_touch[:, None] * loss.curvature(r / s)  # (N, 3) loss curvature
        KJx = K[:, :, None] * Jx
        KJn = K[:, :, None] * Jn
        N = len(r)
        Hxx = KJx.reshape(3 * N, m).T @ Jx.reshape(3 * N, m) + np.diag(prior)
        gx = Jx.reshape(3 * N, m).T @ grad_r.reshape(3 * N) + prior * x[:m]
        l = Jn.shape[2]
        if points:  # Jn = -I: the nuisance block is diagonal per hole
            Hxn = -(summer @ KJx.transpose(0, 2, 1).reshape(N, m * 3)).reshape(G, m, 3)
            Hnn_diag = summer @ K  # (G, 3)
            gn = -(summer @ grad_r)
        else:
            Hxn = (summer @ np.matmul(KJx.transpose(0, 2, 1), Jn).reshape(N, m * l)
                   ).reshape(G, m, l)
            Hnn = (summer @ np.matmul(KJn.transpose(0, 2, 1), Jn).reshape(N, l * l)
                   ).reshape(G, l, l)
            Hnn_diag = np.einsum("gii->gi", Hnn)
            gn = summer @ np.matmul(Jn.transpose(0, 2, 1), grad_r[:, :, None])[:, :, 0]
        Hxn_flat = Hxn.transpose(1, 0, 2).reshape(m, G * l)
        # Levenberg damping, uniform in the scaled corrections (weak directions at the
        # nominal, e.g. a probe on the last axis, are held back until the model is good).
        dx_diag = np.full(m, max(float(np.mean(np.diag(Hxx))), 1e-12))
        dn_diag = np.maximum(Hnn_diag, 1e-12)
        while True:
            Hxx_d = Hxx + lam_lm * np.diag(dx_diag)
            if points:
                Dd = Hnn_diag + lam_lm * dn_diag
                Dd = Dd + 1e-12 * np.sum(Dd, axis=1, keepdims=True)
                inv_d = 1.0 / Dd  # (G, 3)
                HxnInv = Hxn * inv_d[:, None, :]
                inv_gn = inv_d * gn
            else:
                Hnn_d = Hnn + lam_lm * dn_diag[:, :, None] * np.eye(l)
                Hnn_d = Hnn_d + 1e-12 * np.trace(Hnn_d, axis1=1, axis2=2)[:, None, None] \
                    * np.eye(l)
                inv = np.linalg.inv(Hnn_d)
                HxnInv = np.matmul(Hxn, inv)
                inv_gn = np.matmul(inv, gn[:, :, None])[:, :, 0]
            HxnInv_flat = HxnInv.transpose(1, 0, 2).reshape(m, G * l)
            S = Hxx_d - HxnInv_flat @ Hxn_flat.T
            S = 0.5 * (S + S.T)
            b = gx - HxnInv_flat @ gn.ravel()
            lo = problem.lbx[:m] - x[:m]
            hi = problem.ubx[:m] - x[:m]
            dx, used_qp = _solve_box_qp(S, b, lo, hi)
            qp_calls += int(used_qp)
            # dn = -Hnn^-1 (gn + Hxn^T dx), per hole / placement
            dn = -inv_gn - np.matmul(dx, HxnInv)
            step = np.concatenate([dx, dn.ravel()])
            # decrease of the (damped) model, nuisance minimised out
            predicted = -(b @ dx + 0.5 * dx @ S @ dx) + 0.5 * float(np.sum(gn * inv_gn))
            x_new = x + step
            r_new, Jx_new, Jn_new = linearise(problem, x_new)
            cost_new = _objective(problem, r_new, x_new, w_touch, s, prior)
            small = np.max(np.abs(step)) <= STEP_TOL * (1.0 + np.max(np.abs(x)))
            if cost_new <= cost or small:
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
        if not accepted or small or (decrease <= cost_tol * max(cost, 1e-300)
                                     and lam_used <= 1e-2):
            status, success = "converged", True
            break
    stage = FitStage(x=x, status=status + (f" ({qp_calls} OSQP steps)" if qp_calls else ""),
                     success=success, iterations=iterations, time_s=time.perf_counter() - t0,
                     objective=cost)
    return stage, min(max(lam_used, 1e-12), LAMBDA0)  # the next stage's first damping
