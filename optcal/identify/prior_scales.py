"""The prior's scales estimated from the data: evidence (marginal likelihood) maximisation.

Each group of parameters (``optcal.model.priors.PRIOR_GROUPS``: joint lengths, joint angles,
tool, compliances, harmonics) shares one prior 1-sigma ``s_g``; a free parameter whose column
also carries redundant ones (``d4`` for ``d2 + d3 + d4``, a tool offset for a wrist angle
times its lever) has the prior variance of that sum: its own ``s_g^2`` plus each redundant
parameter's coefficient squared times its group's (a parameter of the robot's model: not the
beta of a row that does not declare it, ``modelled``). On the fit linearised at the
variables reached, with the nuisance (placement and instrument poses) projected out, the
corrections ``delta`` (internal units) see ``y = A delta + e``, ``e ~ N(0, sigma^2)`` per
component, ``delta_i ~ N(0, s_g(i)^2)``; the log evidence of the scales is, up to a constant,

    0.5 g^T H^-1 g / sigma^4 - 0.5 log det H - sum_i log s_g(i),
    H = A^T A / sigma^2 + diag(1 / s^2),  g = A^T y,  y = A delta_hat - r_hat.

It is maximised by MacKay's fixed point (``s_g^2 <- s_g^2 sum_i w_ig mu_i^2 / v_i^2 /
sum_i w_ig gamma_i / v_i``, ``v_i`` the prior variance of parameter i, ``w_ig`` its share of
group g, ``mu`` the posterior mean, ``gamma_i = 1 - Sigma_ii / v_i``), within
``GROUP_RANGES``: an m x m Cholesky per iteration, cheap beside a fit. A group
the data do not inform (fewer than ``MIN_EFFECTIVE`` well-determined parameters,
``gamma_g = sum (1 - Sigma_ii / s^2)``) keeps its starting size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular

from optcal.identify.identifiability import Reason
from optcal.identify.problem import thin_rows
from optcal.model.kinematics import row_points
from optcal.model.priors import GROUP_RANGES, GROUP_UNITS, PRIOR_GROUPS, prior_groups

MIN_EFFECTIVE = 0.5  # a group with fewer well-determined parameters keeps its start
MAX_ITER = 50  # fixed-point iterations at most
LOG_TOL = 0.005  # the fixed point ends when no group's log s^2 moves more than this


@dataclass(frozen=True)
class PriorScales:
    """Estimated 1-sigma per group (internal units), the start's, the effective number of
    parameters the data determine in each group, and the free parameters' group (m,)."""

    sigma: dict[str, float]
    start: dict[str, float]
    effective: dict[str, float]
    kept_start: tuple[str, ...]
    group: np.ndarray
    per_parameter: np.ndarray  # (m,) 1-sigma of each free parameter, internal units

    def precision(self, problem) -> np.ndarray:
        """The problem's ``prior_precision`` (m,) with these scales on the estimated groups."""
        out = np.array(problem.prior_precision, dtype=float)
        rows = self.group >= 0
        out[rows] = (problem.scales[rows] / self.per_parameter[rows]) ** 2
        return out

    def to_dict(self) -> dict:
        """Per group: the scale chosen and the start (display units: mm, deg, deg/Nm), the
        effective number of parameters, and why."""
        out = {}
        for name, value in self.sigma.items():
            show = math.degrees if GROUP_UNITS[name] != "mm" else float
            out[name] = {"sigma": show(value), "start": show(self.start[name]),
                         "unit": GROUP_UNITS[name], "effective": self.effective[name],
                         "why": "not informed by these data: kept at its start"
                         if name in self.kept_start else "evidence maximum"}
        return out


def modelled(robot, layout) -> np.ndarray:
    """(P,) bool: the parameters the robot's model has, every one but the beta of a row that
    does not declare it (zero and not an error of the robot: four MDH parameters describe
    a joint whose axis is not parallel to the previous one)."""
    out = np.ones(len(layout), dtype=bool)
    for i, joint in enumerate(robot.joints, start=1):
        if not joint.beta_declared and joint.beta == 0.0:
            out[layout.row(i).start + 4] = False
    return out


def linear_system(problem, x: np.ndarray, weights: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A^T A`` (m, m) and ``A^T y`` (m,) of the used rows' linearisation at x, nuisance
    projected out, A in internal units (mm per mm / rad / rad per N m); and how each
    redundant parameter (fixed, its effect carried by free ones) maps onto the free ones
    (m, P: least-squares coefficients, zero columns for the others)."""
    used = np.asarray(weights) > 0
    thin = np.zeros(len(used), dtype=bool)
    thin[thin_rows(problem.observations.row_groups())] = True
    part = used & thin  # a large problem's evidence from an even subset, its sums scaled up
    scale = used.sum() / max(part.sum(), 1)
    basis = problem._basis(None)
    pos, Jp = row_points(problem.robot, problem.q[part], problem.parameters_of(x),
                         *problem.row_sides(part), layout=problem.layout,
                         basis=None if basis is None else basis[part])
    targets = problem.targets(x)
    redundant = np.array([r is Reason.REDUNDANT for r in problem.identifiability.reasons])
    extra = np.flatnonzero(redundant & modelled(problem.robot, problem.layout))
    stacked = np.zeros((len(used), 3, problem.n_free + extra.size + 1))
    stacked[part] = np.concatenate([Jp[:, :, problem.free], Jp[:, :, extra],
                                    (pos - targets[part])[:, :, None]], axis=2)
    E = problem.observations.eliminate(stacked, targets, part)
    E = E.reshape(-1, E.shape[-1])
    m = problem.n_free
    A, R, r_hat = E[:, :m], E[:, m:-1], E[:, -1]
    delta = problem.scales * np.asarray(x)[:m]
    G = A.T @ A
    fold = np.zeros((m, len(problem.layout)))
    if extra.size:
        fold[:, extra] = np.linalg.lstsq(A, R, rcond=None)[0]
    return scale * G, scale * (G @ delta - A.T @ r_hat), fold


def log_evidence(G: np.ndarray, g: np.ndarray, sigma: float, s: np.ndarray,
                 variances: bool = False) -> tuple[float, np.ndarray | None]:
    """The log evidence (up to a constant) of prior 1-sigmas ``s`` (m,; inf: no prior) and,
    with ``variances``, the posterior variances (m,)."""
    prior = np.where(np.isfinite(s), 1.0 / np.square(s), 0.0)
    H = G / sigma ** 2 + np.diag(prior)
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    Hs = H / np.outer(d, d)  # scaled for a well-conditioned Cholesky
    Hs.flat[::len(s) + 1] += 1e-12
    try:
        L = cholesky(Hs, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return -math.inf, None if not variances else np.full(len(s), np.inf)
    z = solve_triangular(L, g / d, lower=True, check_finite=False)
    logdet = 2.0 * float(np.log(np.diag(L)).sum()) + 2.0 * float(np.log(d).sum())
    finite = np.isfinite(s)
    value = 0.5 * float(z @ z) / sigma ** 4 - 0.5 * logdet - float(np.log(s[finite]).sum())
    if not variances:
        return value, None
    Linv = solve_triangular(L, np.eye(len(s)), lower=True, check_finite=False)
    return value, np.einsum("ij,ij->j", Linv, Linv) / d ** 2


def posterior(G: np.ndarray, g: np.ndarray, sigma: float, s: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """The posterior mean (m,) and variances (m,) of the corrections under prior 1-sigmas
    ``s`` (m,; inf: no prior)."""
    prior = np.where(np.isfinite(s), 1.0 / np.square(s), 0.0)
    H = G / sigma ** 2 + np.diag(prior)
    d = np.sqrt(np.maximum(np.diag(H), 1e-300))
    Hs = H / np.outer(d, d)
    Hs.flat[::len(s) + 1] += 1e-12
    L = cholesky(Hs, lower=True, check_finite=False)
    Linv = solve_triangular(L, np.eye(len(s)), lower=True, check_finite=False)
    mean = (Linv.T @ (Linv @ (g / d))) / d / sigma ** 2
    return mean, np.einsum("ij,ij->j", Linv, Linv) / d ** 2


def estimate(problem, x: np.ndarray, weights: np.ndarray, sigma: float,
             start: PriorScales | None = None) -> PriorScales | None:
    """The evidence-maximising scales of the problem's estimated groups at variables x, noise
    ``sigma`` (mm per axis); None when no free parameter belongs to an estimated group."""
    group_all = prior_groups(problem.robot, problem.layout, problem.options.prior)
    group = group_all[problem.free]
    names = [n for k, n in enumerate(PRIOR_GROUPS) if np.any(group == k)]
    if not names or not sigma > 0:
        return None
    with np.errstate(divide="ignore"):
        s = np.where(problem.prior_precision > 0,
                     problem.scales / np.sqrt(problem.prior_precision), np.inf)
    begin = {n: float(np.median(s[group == PRIOR_GROUPS.index(n)])) for n in names}
    current = dict(begin if start is None else {n: start.sigma.get(n, begin[n])
                                                for n in names})
    G, g, fold = linear_system(problem, x, weights)
    # the prior variance of a free parameter: its own group's, plus that of each redundant
    # parameter its column carries (coefficient squared times that parameter's group's)
    weight = np.zeros((len(group), len(PRIOR_GROUPS)))
    estimated = group >= 0
    weight[np.flatnonzero(estimated), group[estimated]] = 1.0
    for j in np.flatnonzero(np.any(fold != 0.0, axis=0) & (group_all >= 0)):
        weight[estimated, group_all[j]] += fold[estimated, j] ** 2

    def vector(values: dict[str, float]) -> np.ndarray:
        variance = np.zeros(len(PRIOR_GROUPS))
        for n, v in values.items():
            variance[PRIOR_GROUPS.index(n)] = v * v
        out = s.copy()
        out[estimated] = np.sqrt(weight[estimated] @ variance)
        return out

    own = [PRIOR_GROUPS.index(n) for n in names]
    t = np.array([current[n] ** 2 for n in names])
    lo, hi = (np.array([GROUP_RANGES[n][k] ** 2 for n in names]) for k in (0, 1))
    W = weight[estimated][:, own]
    for _ in range(MAX_ITER):  # MacKay's fixed point, t_g = s_g^2
        sv = vector(dict(zip(names, np.sqrt(t), strict=True)))
        mu, variance = posterior(G, g, sigma, sv)
        v = sv[estimated] ** 2
        gamma = np.clip(1.0 - variance[estimated] / v, 0.0, 1.0)
        num = W.T @ (mu[estimated] ** 2 / v ** 2)
        den = W.T @ (gamma / v)
        new = np.where(den > 1e-12 * (W.T @ (1.0 / v)), t * num / np.maximum(den, 1e-300), t)
        new = np.clip(new, lo, hi)
        step = float(np.abs(np.log(new / t)).max())
        t = new
        if step < LOG_TOL:
            break
    current = {n: float(math.sqrt(v)) for n, v in zip(names, t, strict=True)}
    per_parameter = vector(current)
    _, variance = posterior(G, g, sigma, per_parameter)
    effective, kept = {}, []
    for n in names:
        rows = group == PRIOR_GROUPS.index(n)
        effective[n] = float(np.sum(1.0 - np.clip(variance[rows] / per_parameter[rows] ** 2,
                                                  0, 1)))
        if effective[n] < MIN_EFFECTIVE:
            current[n], _ = begin[n], kept.append(n)
    return PriorScales(sigma=current, start=begin, effective=effective, kept_start=tuple(kept),
                       group=group, per_parameter=vector(current))


def changed(a: PriorScales | None, b: PriorScales | None, tol: float = 0.1) -> bool:
    """Whether two estimates differ by more than ``tol`` in the log of any group's scale."""
    if a is None or b is None:
        return a is not b
    return any(abs(math.log(b.sigma[n] / a.sigma[n])) > tol for n in b.sigma)
