"""The staged robust fit shared by the iterative solvers (IPOPT and Gauss-Newton).

Stages: a first robust fit at a coarse loss scale (1 mm) from the nominal (on at most
``SUBSAMPLE_TOUCHES`` rows, every group kept: it only provides the noise scale and the start),
the noise estimate from its residuals, the fit at the noise's scale; then rows whose residual
stays above ``outlier_sigma`` times the robust noise are flagged, excluded (weight 0) and the
fit is repeated, until no new row is flagged. A row the fit bent the model to (its residual
merely large) is caught by its deleted residual: the fit and its group's nuisance without it
(``optcal.identify.downdate``), checked for the few rows above ``SUSPECT_SIGMA`` times the
noise. Each stage is solved by a ``StageSolver``:
``stage(problem, x0, weights, loss_scale, sigma, state) -> (FitStage, state)``, ``state``
being the solver's own warm-start information (IPOPT's multipliers, LM's damping).

With an estimated prior (class ``evidence``, the default) the prior's scales are estimated
(``optcal.identify.prior_scales``) after the first stage and again after each later one; a
stage is solved again (up to ``PRIOR_ROUNDS`` times) while they still move by more than 10 %.
The outcome carries them; ``fitted_problem`` is the problem with that prior.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from optcal.identify import prior_scales
from optcal.identify.downdate import Downdates
from optcal.identify.losses import Loss
from optcal.identify.outcome import FitOutcome, FitStage
from optcal.identify.problem import IdentificationProblem, thin_rows
from optcal.model.priors import resolved_class

COARSE_SCALE_MM = 1.0  # loss scale of the first fit, before the noise is known
NOISE_FLOOR_MM = 1e-4  # the loss scale never goes below huber_k times this
PRIOR_NOISE_FLOOR_MM = 1e-9  # the noise that weighs the prior (MAP) is at least this
NOISE_ROUNDS = 4  # a stage is solved again (up to this often) while the noise estimate it
#                   weighs the prior and scales the loss with falls by more than half
#                   (so the prior may stay weighed by an earlier stage's noise, up to twice
#                   the last's: on 60 simulated touches that stronger prior is what the noise
#                   of the joint readings, which lies in the parameters' own directions and
#                   which the residuals' figure understates, calls for; weighed by the last
#                   figure, ur5 went from 0.86x to 1.08x the best prior in hindsight)
OUTLIER_FLOOR_MM = 1e-3  # a row closer than this to its target is never an outlier
SUSPECT_SIGMA = 3.0  # rows above this times the noise are checked for having been absorbed
MAX_SUSPECTS = 10  # at most this many rows checked per stage
PRIOR_ROUNDS = 2  # a stage is solved again at most this often for the prior's scales


StageSolver = Callable[[IdentificationProblem, np.ndarray, np.ndarray, float, float, Any],
                       tuple[FitStage, Any]]


def residual_components(res: np.ndarray, dims: np.ndarray | None = None) -> np.ndarray:
    """The residuals' independent components: the 3 of each row, or of a row measured along
    one normal (``dims`` 1) its signed length (the sign of its largest component)."""
    if dims is None or np.all(dims == 3):
        return res.ravel()
    one = dims == 1
    big = np.abs(res[one]).argmax(axis=1)
    signed = np.linalg.norm(res[one], axis=1) * np.sign(res[one][np.arange(one.sum()), big])
    return np.concatenate([res[~one].ravel(), signed])


def robust_sigma(res: np.ndarray, used: np.ndarray, dof: int,
                 dims: np.ndarray | None = None) -> float:
    """Robust per-axis noise (mm): 1.4826 MAD of the residual components of the used rows
    (``residual_components``, ``dims`` (N,) each row's residual dimension), corrected for
    the fitted degrees of freedom."""
    comp = residual_components(res[used], None if dims is None else np.asarray(dims)[used])
    if comp.size == 0:
        return 0.0
    mad = 1.4826 * float(np.median(np.abs(comp - np.median(comp))))
    return mad * math.sqrt(comp.size / max(dof, 1))


def position_noise(problem: IdentificationProblem, res: np.ndarray, used: np.ndarray
                   ) -> float:
    """``robust_sigma`` of the used position rows (an orientation's rows, weighted to the
    same scale but with components that vanish to first order, left out), their share of
    the degrees of freedom."""
    used = np.asarray(used, dtype=bool)
    dims = problem.residual_dims
    dof = problem.noise_dof(int(used.sum()), used)
    positions = problem.observations.position_rows()
    if positions.all() or not (used & positions).any():
        return robust_sigma(res, used, dof, dims)
    share = float(np.sum(dims[used & positions])) / max(float(np.sum(dims[used])), 1.0)
    return robust_sigma(res, used & positions, max(int(round(dof * share)), 1), dims)


def loss_scale_of(problem: IdentificationProblem, sigma: float) -> float:
    """The loss scale (mm) at noise sigma: ``huber_k`` sigma (1 for the squared loss)."""
    opts = problem.options
    return opts.huber_k * sigma if opts.loss is not Loss.SQUARED else 1.0


def _outliers(problem: IdentificationProblem, res: np.ndarray, excluded: np.ndarray,
              sigma: float) -> np.ndarray:
    """The rows to exclude (N,) bool: those excluded so far and those now outlying, every
    group of every observation keeping enough rows."""
    norm = np.linalg.norm(res, axis=1)
    limit = max(problem.options.outlier_sigma * sigma * math.sqrt(3.0), OUTLIER_FLOOR_MM)
    out = excluded | (norm > limit)
    for o, s in zip(problem.observations, problem.observations.spans, strict=True):
        out[s] = o.protect(out[s], norm[s])
    return out


def _absorbed(problem: IdentificationProblem, res: np.ndarray, excluded: np.ndarray,
              sigma: float, outcome: FitOutcome) -> np.ndarray:
    """``excluded`` and the rows the fit absorbed: of the rows whose residual exceeds
    ``SUSPECT_SIGMA`` times the noise (at most ``MAX_SUSPECTS``, largest first), those whose
    deleted residual (``Downdates.deleted_residuals``: the fit and their group's nuisance
    without them) exceeds the outlier limit."""
    norm = np.linalg.norm(res, axis=1)
    suspect = np.flatnonzero(~excluded & (norm > SUSPECT_SIGMA * sigma * math.sqrt(3.0)))
    out = excluded.copy()
    if suspect.size == 0:
        return out
    suspect = suspect[np.argsort(-norm[suspect])][:MAX_SUSPECTS]
    deleted = Downdates(problem, outcome).deleted_residuals(suspect)
    limit = max(problem.options.outlier_sigma * sigma * math.sqrt(3.0), OUTLIER_FLOOR_MM)
    out[suspect[deleted > limit]] = True
    for o, s in zip(problem.observations, problem.observations.spans, strict=True):
        out[s] = o.protect(out[s], norm[s])
    return out


def estimates_prior(problem: IdentificationProblem) -> bool:
    """Whether the fit estimates the prior's scales (``optcal.model.priors``)."""
    return resolved_class(problem.robot, problem.options.prior_class).estimated \
        and bool(np.any(problem.prior_precision > 0))


def fitted_problem(problem: IdentificationProblem, outcome: FitOutcome
                   ) -> IdentificationProblem:
    """The problem with the prior the fit ended with (its estimated scales, if any)."""
    if outcome.prior_precision is None:
        return problem
    return replace(problem, prior_precision=outcome.prior_precision)


def staged_fit(problem: IdentificationProblem, stage: StageSolver, name: str, *,
               first: StageSolver | None = None, warm: StageSolver | None = None,
               first_state_reset: Callable[[Any], Any] | None = None) -> FitOutcome:
    """The staged robust fit with outlier exclusion (see the module docstring).

    ``stage`` solves every stage; ``first`` (default ``stage``) the coarse first one;
    ``warm`` (optional) runs before each later stage from its start, which then continues
    from ``warm``'s point; ``first_state_reset`` maps the first stage's state to the state the
    next ``stage`` starts with (when ``first`` is another solver)."""
    opts = problem.options
    N = problem.n_touches
    weights = np.ones(N)
    stages = []
    few = thin_rows(problem.observations.row_groups())
    coarse = problem if len(few) == N else problem.subproblem(few)
    first_stage = first or stage
    result, state = first_stage(coarse, problem.x0, np.ones(len(few)), COARSE_SCALE_MM,
                                COARSE_SCALE_MM, None)
    if first_state_reset is not None:
        state = first_state_reset(state)
    stages.append(result)
    x = result.x
    res = problem.residuals(x)
    noise = position_noise(problem, res, weights > 0)
    sigma = max(noise, NOISE_FLOOR_MM)
    refits = 0
    excluded = np.zeros(N, dtype=bool)
    original, scales = problem, None

    def solve_stage(problem, x, scale, prior_sigma, state):
        """One stage from ``x`` with the current weights: its result, the solver's state, the
        residuals and the noise they show."""
        result, state = stage(problem, x, weights, scale, prior_sigma, state)
        res, used = problem.residuals(result.x), weights > 0
        return result, state, res, position_noise(problem, res, used)

    if estimates_prior(problem):
        scales = prior_scales.estimate(original, x, weights, max(noise, PRIOR_NOISE_FLOOR_MM))
        if scales is not None:
            problem = replace(problem, prior_precision=scales.precision(original))
    while True:
        scale = loss_scale_of(problem, sigma)
        prior_sigma = max(noise, PRIOR_NOISE_FLOOR_MM)  # the prior's weight: the noise itself
        used_scale, used_prior = scale, prior_sigma  # what the last stage solved with
        if warm is not None:
            pre, _ = warm(problem, x, weights, scale, prior_sigma, 1e-6)
            stages.append(replace(pre, status="lm (warm start): " + pre.status))
            x = pre.x
        for _ in range(NOISE_ROUNDS):  # again while the noise estimate falls a lot
            result, state, res, noise = solve_stage(problem, x, scale, prior_sigma, state)
            used_scale, used_prior = scale, prior_sigma
            stages.append(result)
            x = result.x
            sigma = max(noise, NOISE_FLOOR_MM)
            if noise >= 0.5 * prior_sigma or prior_sigma <= PRIOR_NOISE_FLOOR_MM:
                break
            scale = loss_scale_of(problem, sigma)
            prior_sigma = max(noise, PRIOR_NOISE_FLOOR_MM)
        rounds = 0
        while scales is not None and rounds < PRIOR_ROUNDS:  # the scales at the new point
            again = prior_scales.estimate(original, x, weights,
                                          max(noise, PRIOR_NOISE_FLOOR_MM), start=scales)
            if again is None or not prior_scales.changed(scales, again):
                break  # the scales applied stand
            scales, rounds = again, rounds + 1
            problem = replace(problem, prior_precision=scales.precision(original))
            scale = loss_scale_of(problem, sigma)
            prior_sigma = max(noise, PRIOR_NOISE_FLOOR_MM)
            result, state, res, noise = solve_stage(problem, x, scale, prior_sigma, state)
            used_scale, used_prior = scale, prior_sigma
            stages.append(result)
            x = result.x
            sigma = max(noise, NOISE_FLOOR_MM)
        if opts.keep_outliers or refits >= opts.max_refits:
            break
        now = _outliers(problem, res, excluded, sigma)
        if not (now & ~excluded).any():
            now = _absorbed(problem, res, excluded, sigma, FitOutcome(
                x=x, weights=weights, sigma=sigma, loss_scale=used_scale, stages=(),
                refits=refits, solver_name=name, prior_sigma=used_prior,
                prior_precision=None if scales is None else problem.prior_precision))
        if not (now & ~excluded).any():
            break
        excluded = now
        weights = np.where(excluded, 0.0, 1.0)
        refits += 1
        if not (weights > 0).any():
            break
    return FitOutcome(x=x, weights=weights, sigma=sigma, loss_scale=used_scale,
                      stages=tuple(stages), refits=refits, solver_name=name,
                      prior_sigma=used_prior,
                      prior_precision=None if scales is None else problem.prior_precision,
                      prior_scales=None if scales is None else scales.to_dict())
