"""The IPOPT solver: the identification as a bounded nonlinear program through CasADi.

Variables ``x = [corrections (m, scaled); nuisance of each observation]``, bounds on the
corrections only. Objective ``sum_i w_i s^2 rho(r_i / s)`` (mm^2, the loss of
``optcal.identify.losses``) plus the prior ``sigma^2 / 2 sum prior_k x_k^2``. Each
observation's rows are one mapped per-row function of ``(q, x, nu_g, a_i, w, s)`` (its nuisance
``nu_g`` picked by a sparse selection matrix), with the sphere centre of
``optcal.model.kinematics.sphere_position_ca`` and the target of the observation. The Hessian of the
Lagrangian is given exactly (per-row Hessians w.r.t. ``[x; nu_g]`` assembled into dense x-x
and x-nuisance blocks and a block-diagonal nuisance block), or its Gauss-Newton part
(exact loss curvature times J^T J) for large data; the NLP is built once per problem shape
(robot, free set, loss, rows per group, Hessian kind) and kept.

The staged fit (``optcal.identify.fit``) runs its coarse first stage and a warm start before
each IPOPT stage by Gauss-Newton steps (``first_stage='lm'``, the default); above
``AUTO_LM_TOUCHES`` rows with ``hessian='auto'`` the whole fit goes to the Gauss-Newton path
(the same objective and optimum, linear in the data), which the result says.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from optcal.identify.assemble import assemble_result
from optcal.identify.fit import fitted_problem, staged_fit
from optcal.identify.options import FirstStage, Hessian
from optcal.identify.outcome import FitOutcome, FitStage
from optcal.identify.problem import IdentificationProblem
from optcal.identify.result import IdentificationResult
from optcal.identify.solvers.gauss_newton import GaussNewtonSolver, lm_stage, warm_stage
from optcal.model.kinematics import flange_chain_ca, sphere_position_ca
from optcal.observations import Observation

EXACT_HESSIAN_MAX_TOUCHES = 2000  # above: Gauss-Newton Hessian for IPOPT (hessian='auto')
AUTO_LM_TOUCHES = EXACT_HESSIAN_MAX_TOUCHES  # above (hessian='auto'): the LM path solves
MAX_ITER = 300  # IPOPT iterations per stage unless the options say otherwise


def exact_hessian(problem: IdentificationProblem) -> bool:
    """Whether IPOPT gets the exact Hessian of the Lagrangian or its Gauss-Newton part."""
    match problem.options.hessian:
        case Hessian.EXACT:
            return True
        case Hessian.GAUSS_NEWTON:
            return False
        case Hessian.AUTO:
            return problem.n_touches <= EXACT_HESSIAN_MAX_TOUCHES
    raise ValueError(problem.options.hessian)


def auto_lm(problem: IdentificationProblem) -> bool:
    """Whether method nlp is solved by the LM path: hessian 'auto' and more than
    AUTO_LM_TOUCHES rows (the IPOPT NLP is then not built at all)."""
    return problem.options.hessian is Hessian.AUTO and problem.n_touches > AUTO_LM_TOUCHES


# --------------------------------------------------------------------- per-row functions
def _row_functions(problem: IdentificationProblem, obs: Observation) -> dict[str, ca.Function]:
    """``loss(q, x, nu, a, w, s)`` of one row of ``obs`` and its Hessian w.r.t. [x; nu]
    (exact and Gauss-Newton), the fixed parameters' values built in."""
    robot, loss = problem.robot, problem.options.loss
    n, m = robot.n_joints, problem.n_free
    q, x = ca.SX.sym("q", n), ca.SX.sym("x", m)
    nu, a = ca.SX.sym("nu", obs.n_local), ca.SX.sym("a", obs.row_data().shape[1])
    w, s = ca.SX.sym("w"), ca.SX.sym("s")
    p = ca.SX(ca.DM(problem.p0))
    for j, k in enumerate(problem.free):
        p[int(k)] = float(problem.p0[k]) + float(problem.scales[j]) * x[j]
    types = tuple(jt.type for jt in robot.joints)
    side = sphere_position_ca(types, q, p)
    if obs.flange_rows:  # a flange vector in the robot side (an orientation's rows)
        side = obs.robot_side_ca(side, flange_chain_ca(types, q, p)[0], a)
    r = obs.residual_ca(side, nu, a)
    value = w * s * s * loss.rho_ca(r / s)
    z = ca.vertcat(x, nu)
    Jz = ca.jacobian(r, z)
    gn = w * ca.mtimes(Jz.T, ca.mtimes(loss.curvature_ca(r / s), Jz))
    names = ["q", "x", "nu", "a", "w", "s"]
    ins = [q, x, nu, a, w, s]
    return {"loss": ca.Function("row_loss", ins, [value], names, ["loss"]),
            "hess": ca.Function("row_hess", ins, [ca.hessian(value, z)[0]], names, ["H"]),
            "gn_hess": ca.Function("row_gn_hess", ins, [gn], names, ["H"])}


def _assemble_hessian(parts, m: int):
    """The NLP's Hessian over [x (m); nuisance of each observation] from per-row Hessians:
    ``parts`` are (H_local (k x kN_o), sel (G_o x N_o), n_local) per observation, k = m + l."""
    total = ca.MX(m, m)
    xn, nn = [], []
    for H_local, sel, local in parts:
        k = m + local
        groups, N = sel.shape
        flat = ca.reshape(H_local, k * k, N)
        total += ca.reshape(ca.mtimes(flat, ca.DM.ones(N, 1)), k, k)[:m, :m]
        per_group = ca.reshape(ca.mtimes(flat, sel.T), k, k * groups)
        cols = [j * k + m + i for j in range(groups) for i in range(local)]
        xn.append(per_group[:m, cols])
        B = per_group[m:, cols]
        nn.append(ca.diagcat(*[B[:, j * local:(j + 1) * local] for j in range(groups)]))
    H_xn = ca.horzcat(*xn)
    return ca.vertcat(ca.horzcat(total, H_xn), ca.horzcat(H_xn.T, ca.diagcat(*nn)))


# --------------------------------------------------------------------- the NLP
@dataclass(frozen=True)
class NLPSolver:
    """The CasADi NLP of one problem shape: ``nlp`` (x, p, f), ``solver`` (IPOPT) and
    ``warm_solver`` (IPOPT's warm start from a previous solution and its multipliers)."""

    nlp: dict
    solver: ca.Function
    warm_solver: ca.Function
    build_time_s: float


_NLP_CACHE: dict[tuple, NLPSolver] = {}


def _nlp_key(problem: IdentificationProblem) -> tuple:
    robot, opts = problem.robot, problem.options
    return (tuple(j.type for j in robot.joints), tuple(problem.p0.tolist()), opts.loss,
            exact_hessian(problem), tuple(problem.free.tolist()),
            tuple(problem.scales.tolist()), opts.max_iter or MAX_ITER, opts.tol,
            tuple((type(o).__name__, tuple(o.group.tolist()), o.n_groups,
                   o.row_data().shape[1])
                  for o in problem.observations))


def nlp_for(problem: IdentificationProblem) -> NLPSolver:
    """The (cached) IPOPT solver of the problem's shape."""
    key = _nlp_key(problem)
    cached = _NLP_CACHE.get(key)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    N, n, m = problem.n_touches, problem.robot.n_joints, problem.n_free
    hess_kind = "hess" if exact_hessian(problem) else "gn_hess"
    x_d = ca.MX.sym("x", m)
    Q, W, s = ca.MX.sym("q", n, N), ca.MX.sym("w", N), ca.MX.sym("s")
    prior = ca.MX.sym("prior", m)
    losses, parts, nuisance, local_params = [], [], [], []
    for o, span in zip(problem.observations, problem.observations.spans, strict=True):
        fun = _row_functions(problem, o)
        N_o = len(o)
        V = ca.MX.sym("nuisance", o.n_local, o.n_groups)
        A = ca.MX.sym("local", o.row_data().shape[1], N_o)
        sel = ca.DM(ca.Sparsity.triplet(o.n_groups, N_o, o.group.tolist(), list(range(N_o))),
                    [1.0] * N_o)
        Vt = ca.mtimes(V, sel)
        args = (Q[:, span.start:span.stop], x_d, Vt, A, W[span.start:span.stop].T, s)
        losses.append(ca.sum2(fun["loss"].map(N_o, "serial")(*args)))
        parts.append((fun[hess_kind].map(N_o, "serial")(*args), sel, o.n_local))
        nuisance.append(ca.vec(V))
        local_params.append(ca.vec(A))
    f = sum(losses[1:], losses[0]) + 0.5 * ca.dot(prior, x_d * x_d)
    xv = ca.vertcat(x_d, *nuisance)
    pv = ca.vertcat(ca.vec(Q), W, s, prior, *local_params)
    n_x = int(xv.numel())
    hess = _assemble_hessian(parts, m) + ca.diagcat(ca.diag(prior), ca.MX(n_x - m, n_x - m))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
    hess_lag = ca.Function("nlp_hess_l", [xv, pv, lam_f, lam_g], [ca.triu(lam_f * hess)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    nlp = {"x": xv, "p": pv, "f": f}
    opts = problem.options
    ipopt = {"print_level": 0, "sb": "yes", "tol": opts.tol, "max_iter": opts.max_iter or MAX_ITER,
             "acceptable_tol": 1e-6, "acceptable_obj_change_tol": 1e-14, "acceptable_iter": 2,
             "mu_strategy": "adaptive", "hessian_approximation": "exact"}
    solver = ca.nlpsol("identify", "ipopt", nlp, {"hess_lag": hess_lag, "print_time": False,
                                                  "ipopt": ipopt})
    # Later stages start at the previous solution with its multipliers: a small barrier
    # parameter and no push away from the bounds (IPOPT's warm start).
    warm = dict(ipopt, warm_start_init_point="yes", mu_init=1e-8, mu_strategy="monotone",
                warm_start_bound_push=1e-9, warm_start_mult_bound_push=1e-9)
    warm_solver = ca.nlpsol("identify_warm", "ipopt", nlp, {
        "hess_lag": hess_lag, "print_time": False, "ipopt": warm})
    out = NLPSolver(nlp=nlp, solver=solver, warm_solver=warm_solver,
                    build_time_s=time.perf_counter() - t0)
    if len(_NLP_CACHE) > 32:
        _NLP_CACHE.clear()
    _NLP_CACHE[key] = out
    return out


def nlp_parameters(problem: IdentificationProblem, weights: np.ndarray, loss_scale: float,
                   sigma: float) -> np.ndarray:
    """The NLP's parameter vector for row weights (N,), loss scale and noise (mm)."""
    parts = [problem.q.ravel(), np.asarray(weights, dtype=float), [loss_scale],
             sigma ** 2 * problem.prior_precision]
    parts += [o.row_data().ravel() for o in problem.observations]
    return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])


def ipopt_stage(problem: IdentificationProblem, x0: np.ndarray, weights: np.ndarray,
                loss_scale: float, sigma: float, lam_x0: np.ndarray | None = None
                ) -> tuple[FitStage, np.ndarray]:
    """One stage solved by IPOPT (a ``StageSolver``; the state is IPOPT's bound
    multipliers, for a warm start)."""
    nlp = nlp_for(problem)
    args = {"x0": x0, "p": nlp_parameters(problem, weights, loss_scale, sigma),
            "lbx": problem.lbx, "ubx": problem.ubx}
    solver = nlp.solver
    if lam_x0 is not None:
        args["lam_x0"] = lam_x0
        solver = nlp.warm_solver
    t0 = time.perf_counter()
    sol = solver(**args)
    stats = solver.stats()
    if lam_x0 is not None and not stats.get("success"):  # the warm start failed: cold
        args.pop("lam_x0")
        sol = nlp.solver(**args)
        stats = nlp.solver.stats()
    elapsed = time.perf_counter() - t0
    stage = FitStage(x=np.asarray(sol["x"]).ravel(), status=str(stats.get("return_status")),
                     success=bool(stats.get("success")),
                     iterations=int(stats.get("iter_count", 0)), time_s=elapsed,
                     objective=float(sol["f"]))
    return stage, np.asarray(sol["lam_x"]).ravel()


def _gauss_newton_first(problem, x0, weights, loss_scale, sigma, state):
    stage, lam = lm_stage(problem, x0, weights, loss_scale, sigma, state)
    return replace(stage, status="lm: " + stage.status), lam


class IpoptSolver:
    """IPOPT through CasADi (``method='nlp'``)."""

    name = "ipopt"

    def fit(self, problem: IdentificationProblem) -> FitOutcome:
        """The staged robust fit, its stages by IPOPT (see the module docstring)."""
        if problem.layout.term_joints:
            outcome = GaussNewtonSolver().fit(problem)
            return replace(outcome, choice=(
                "lm-osqp chosen: a model with joint terms is fitted by the Gauss-Newton path "
                "(the same objective)"))
        if auto_lm(problem):
            outcome = GaussNewtonSolver().fit(problem)
            return replace(outcome, choice=(
                f"lm-osqp chosen automatically: {problem.n_touches} rows > "
                f"{AUTO_LM_TOUCHES} with method nlp and hessian 'auto' (the same objective "
                "and optimum; hessian='gauss-newton' or 'exact' keeps IPOPT)"))
        if problem.options.first_stage is FirstStage.LM:
            # IPOPT's warm start from the Gauss-Newton point: no active bound expected
            return staged_fit(problem, ipopt_stage, self.name, first=_gauss_newton_first,
                              warm=warm_stage,
                              first_state_reset=lambda _: np.zeros(len(problem.x0)))
        return staged_fit(problem, ipopt_stage, self.name)

    def solve(self, problem: IdentificationProblem) -> IdentificationResult:
        t0 = time.perf_counter()
        outcome = self.fit(problem)
        return assemble_result(fitted_problem(problem, outcome), outcome,
                               time.perf_counter() - t0)
