"""What the orientation of 6D rows does in a fit: the position/orientation weighting (the
rows' sigma columns, or variance components estimated from the residuals, iterated; how
much the orientations then weigh against the positions chosen by the blocked held-out
validation of positions, ``choose_orientation_weight``), the orientation residuals, and
what the orientations add (the parameters only they make identifiable, the position
uncertainty with and without them)."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np

from optcal.defaults import ORIENTATION_NOISE_DEG, POINT_NOISE_MM
from optcal.exceptions import UnidentifiableError
from optcal.files.measurements import Measurements
from optcal.identify.options import IdentifyOptions

WEIGHTING_ROUNDS = 3  # variance-component rounds at most (lambda moves by < 1 % after two)
WEIGHTING_SETTLED = 0.02  # a round whose noise figures moved by less than this is the last
POSITION_FLOOR_MM = 1e-3  # residual sigmas below these floors weigh as the floors: data
ORIENTATION_FLOOR_DEG = 1e-4  # fitted to numerical noise keep a sane ratio (573 mm per rad)
WEIGHT_FACTORS = (1.0, 3.0, 10.0, 30.0, 100.0, 1000.0)  # orientation sigma x its noise
# The default a candidate must beat: positions first, the orientations' estimated noise
# weighted as 10 times itself. Within one session a 6D probe's orientation residuals hold
# that session's systematic error (the target's mounting, the tracker's own rotation), which
# folds of the same session share, so they favour the orientations' full weight; on the
# shared IPA UR10 (series B and C, the only 6D data here, so this is not a held-out figure)
# full weight fitted on one series costs the other 1.02-1.20x in positions, 10 times none.
POSITIONS_FIRST = 10.0


def has_orientations(meas: Measurements) -> bool:
    return bool(np.any(meas.has_orientation))


def without_orientations(meas: Measurements) -> Measurements:
    """The same rows with their orientations (and orientation sigmas) left out."""
    sigma = meas.sigma.copy()
    sigma[:, 3:] = np.nan
    return replace(meas, rotation=np.full_like(meas.rotation, np.nan), sigma=sigma)


def _quick(opts: IdentifyOptions, noise: tuple[float, float] | None) -> IdentifyOptions:
    return replace(opts, terms=(), choose_terms=False, choose_loss=False,
                   orientation_noise=noise)


def _squares(problem, x: np.ndarray, used: np.ndarray):
    """Per used row: (position residual^2 per residual dimension mm^2 (3, or 1 for a row
    measured along a normal), its own sigma^2), and per orientation (error^2 / 3 rad^2, its
    own sigma^2), the rows' weights taken out."""
    pos = problem.probe_points(problem.parameters_of(x))
    p_sq, p_own, r_sq, r_own = [], [], [], []
    for o, v, s in zip(problem.observations, problem.observations.parts(problem.nuisance_of(x)),
                       problem.observations.spans, strict=True):
        rows = o.position_rows() & used[s]
        scale = np.where(o.probe_scale() > 0, o.probe_scale(), 1.0)
        r = o.residuals(v, pos[s]) / scale[:, None]
        p_sq.append(np.sum(r[rows] ** 2, axis=1) / o.residual_dims()[rows])
        p_own.append(o.instrument_sigmas()[0][rows] ** 2)
        r_sq.append(np.radians(o.rotation_errors_deg(pos[s], v, used[s])) ** 2 / 3.0)
        r_own.append(o.rotation_sigmas(used[s]) ** 2)
    return tuple(np.concatenate(a) for a in (p_sq, p_own, r_sq, r_own))


def residual_sigmas(problem, x: np.ndarray, used: np.ndarray | None = None
                    ) -> tuple[float, float]:
    """(position sigma per axis, mm; orientation sigma per axis, rad) of a fit's used rows:
    the RMS position residual and the RMS orientation error over sqrt(3), each row's weight
    taken out."""
    used = np.ones(problem.n_touches, dtype=bool) if used is None else np.asarray(used)
    p_sq, _, r_sq, _ = _squares(problem, x, used)
    return (math.sqrt(float(np.mean(p_sq))) if p_sq.size else math.nan,
            math.sqrt(float(np.mean(r_sq))) if r_sq.size else math.nan)


def unexplained_noise(problem, x: np.ndarray, used: np.ndarray) -> tuple[float, float]:
    """(position mm, orientation rad) per-axis noise beyond the rows' own sigmas: the mean
    of residual^2 / 3 minus own sigma^2 (variance components), at least the floors."""
    p_sq, p_own, r_sq, r_own = _squares(problem, x, used)
    tau_p = math.sqrt(max(float(np.mean(p_sq - p_own)), 0.0)) if p_sq.size else math.nan
    tau_r = math.sqrt(max(float(np.mean(r_sq - r_own)), 0.0)) if r_sq.size else math.nan
    return max(tau_p, POSITION_FLOOR_MM), max(tau_r, math.radians(ORIENTATION_FLOOR_DEG))


def weighting(robot, meas: Measurements, plate, opts: IdentifyOptions
              ) -> tuple[IdentifyOptions, dict | None]:
    """(options with ``orientation_noise`` set, the weighting section) for data with 6D
    rows: each row weighted by its own sigma columns (where given) combined with the noise
    they do not explain, per axis for positions (mm) and orientations (rad), estimated by
    variance components: quick geometry fits, each round's residuals giving the next
    round's noise."""
    from optcal.identify import build_problem

    if not has_orientations(meas):
        return opts, None
    rows = meas.is_point & np.isin(meas.placement, meas.placement[meas.has_orientation])
    own = {"position": bool(np.isfinite(meas.sigma[rows, :3]).any()),
           "orientation": bool(np.isfinite(meas.sigma[rows, 3:]).any())}
    if opts.orientation_noise is not None:
        mm, rad = opts.orientation_noise
        return opts, {"source": "given", "noise_position_mm": float(mm),
                      "noise_orientation_deg": math.degrees(rad), "rows_sigmas": own}
    # the first round from the instrument defaults (a start: the rows' weights only need the
    # right order of magnitude; without any, the robust stages have no scale to start from)
    noise, history, state = (POINT_NOISE_MM, math.radians(ORIENTATION_NOISE_DEG)), [], None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(WEIGHTING_ROUNDS):
            try:
                problem = build_problem(robot, meas, plate, _quick(opts, noise))
            except UnidentifiableError:
                return opts, None
            if state is not None and len(state[1].x) == len(problem.x0):  # warm start: only
                problem = replace(problem, x0=state[1].x)  # the rows' weights changed
            state = _fit(problem)
            before = noise if history else None  # the defaults are a start, not a round
            noise = unexplained_noise(state[0], state[1].x, state[1].weights > 0)
            if not all(math.isfinite(v) for v in noise):
                return opts, None
            history.append({"noise_position_mm": noise[0],
                            "noise_orientation_deg": math.degrees(noise[1])})
            if before is not None and all(abs(n / b - 1.0) < WEIGHTING_SETTLED
                                          for n, b in zip(noise, before, strict=True)):
                break
    if opts.orientation_sigma_factor is not None:
        factor, choice = float(opts.orientation_sigma_factor), None
        if not (math.isfinite(factor) and factor > 0):
            from optcal.exceptions import ModelError
            raise ModelError(f"the orientation weight must be a positive number, got {factor}")
    else:
        setups = len(set(meas.placement[meas.has_orientation].tolist()))
        factor, choice = choose_orientation_weight(opts, state, setups)
    used = (noise[0], noise[1] * factor)
    return replace(opts, orientation_noise=used), {
        "source": "estimated", "noise_position_mm": noise[0],
        "noise_orientation_deg": math.degrees(noise[1]),
        "orientation_sigma_factor": factor,
        "factor_source": "given" if choice is None else "chosen",
        "weighted_orientation_deg": math.degrees(used[1]),
        "lambda_mm_per_rad": used[0] / used[1], "rows_sigmas": own, "rounds": history,
        "choice": choice,
        "definition": "each 6D row weighted by 1 / sqrt(own sigma^2 + noise^2), per axis, "
                      "for its position and its orientation; the noise beyond the rows' own "
                      "sigma columns (the model's error) by variance components: geometry "
                      "fits, each round's residuals (mean residual^2 minus own sigma^2) "
                      "giving the next round's noise; the orientation's noise then weighted "
                      "as orientation_sigma_factor times itself, the factor given "
                      "(--orientation-weight) or chosen by the blocked held-out validation "
                      "of the positions (fit.choices.orientation_weight)"}


def _factor_label(f: float) -> str:
    return f"{f:g} x" + (" (variance components)" if f == 1.0 else
                         " (positions first)" if f == POSITIONS_FIRST else
                         " (about positions only)" if f == max(WEIGHT_FACTORS) else "")


def _fit(problem):
    """(problem with its fitted prior, outcome) of the staged fit alone (no result)."""
    from optcal.identify.fit import fitted_problem
    from optcal.identify.solvers import solver_for

    outcome = solver_for(problem.options.method).fit(problem)
    return fitted_problem(problem, outcome), outcome


def choose_orientation_weight(opts: IdentifyOptions, state, setups: int
                              ) -> tuple[float, dict | None]:
    """(factor, choice) of how much the orientations weigh: their estimated noise weighted
    as each of ``WEIGHT_FACTORS`` times itself, scored by the blocked "predicted on new
    poses" validation of the positions (``optcal.identify.choices.rank``: whole set-ups, or
    regions of the joint space within one, held out), all from one linearisation: the last
    variance-component round's geometry fit ``state`` (problem, outcome), whose noise moved
    by less than ``WEIGHTING_SETTLED`` (a factor f scales the orientation rows' weights by
    1 / f^2). ``POSITIONS_FIRST`` stays unless, with 6D rows from two or more ``setups``
    (whole set-ups held out), another predicts the held-out positions better
    (``optcal.identify.choices.pick``); with one set-up it stays."""
    from optcal.identify.choices import Candidate, choice_doc, pick, rank

    problem, outcome = state
    ori = ~problem.observations.position_rows()
    w = np.asarray(outcome.weights, dtype=float)
    candidates = [Candidate(_factor_label(f), replace(opts, orientation_sigma_factor=f),
                            weights=np.where(ori, w / f ** 2, w)) for f in WEIGHT_FACTORS]
    scores, folds = rank(problem, outcome, candidates, scored=(w > 0) & ~ori)
    default = WEIGHT_FACTORS.index(POSITIONS_FIRST)
    if setups < 2:
        chosen = default
        why = (f"positions first ({POSITIONS_FIRST:g} x): one set-up of 6D rows, whose "
               "held-out folds share its session's orientation error, so they cannot tell "
               "how the orientations' weight carries to other sessions (the candidates' "
               "figures are shown, not used)")
    else:
        chosen, why = pick(scores, default=default)
    return WEIGHT_FACTORS[chosen], choice_doc(
        candidates, scores, chosen, why, folds, factors=list(WEIGHT_FACTORS),
        on="the positions of the held-out folds (the orientations weighted as each factor "
           "times their estimated noise)")


def choose_families_on_positions(robot, meas: Measurements, plate, opts: IdentifyOptions,
                                 first: IdentifyOptions, result, fit):
    """(result, choice, options) of the joint-term families for data with 6D rows, chosen
    on the positions alone (``optcal.identify.choices.choose_families``: the held-out
    position figure of each family, the orientations left out of the choice, since
    orientation residuals a family fits within one session need not carry to others), the
    chosen families then fitted to the 6D rows (``result``: their geometric fit)."""
    from optcal.identify.choices import choose_families

    alone = without_orientations(meas)
    _, doc, final = choose_families(robot, alone, plate, opts, fit(robot, alone, plate, first),
                                    fit)
    doc = {**doc, "on": "the positions alone (the orientations left out of the choice)"}
    if not final.terms:
        return result, doc, final
    return fit(robot, meas, plate, final), doc, final


def orientation_section(result, weighting_doc: dict | None) -> dict | None:
    """The result's ``orientation`` figures: residuals of the 6D rows' positions (mm) and
    orientations (deg) before and after, the weighting, and the fitted target rotation of
    every set-up (rx, ry, rz deg, ``Rx Ry Rz``)."""
    from optcal.model.transforms import rotation_to_euler_xyz

    if result.fit_state is None or weighting_doc is None:
        return None
    problem, outcome = result.fit_state
    used = outcome.weights > 0
    out = {"weighting": weighting_doc}
    for label, x in (("before", problem.x0), ("after", outcome.x)):
        pos = problem.probe_points(problem.parameters_of(x))
        angles, setups = [], []
        for o, v, s in zip(problem.observations,
                           problem.observations.parts(problem.nuisance_of(x)),
                           problem.observations.spans, strict=True):
            a = o.rotation_errors_deg(pos[s], v, used[s])
            angles.append(a)
            if label == "after" and a.size:  # one target rotation, shared by the set-ups
                setups.append({"placement": ", ".join(o.setups), "target_rotation_rxyz_deg": [
                    math.degrees(c) for c in rotation_to_euler_xyz(o.target_rotation(v))]})
        a = np.concatenate(angles)
        out[f"orientation_rms_{label}_deg"] = float(np.sqrt(np.mean(a ** 2))) if a.size \
            else None
        out[f"orientation_max_{label}_deg"] = float(a.max()) if a.size else None
        if label == "after":
            out["rows"] = int(a.size)
            out["target_rotation"] = setups
    sp, sr = residual_sigmas(problem, outcome.x, used)
    out["position_sigma_after_mm"] = sp
    out["orientation_sigma_after_deg"] = math.degrees(sr)
    return out


def what_orientation_adds(robot, meas: Measurements, plate, opts: IdentifyOptions,
                          result) -> dict | None:
    """The parameters identifiable only with the orientations, and the predicted position
    uncertainty (workspace and near the data, mean 1-sigma mm) with and without them: the
    same data's positions fitted alone (a geometry fit each, the options otherwise the
    same)."""
    from optcal.identify import build_problem, solve

    if result.fit_state is None or not has_orientations(meas):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            alone = solve(build_problem(robot, without_orientations(meas), plate,
                                        _quick(opts, None)))
        except UnidentifiableError as exc:
            alone = None
            why = exc.why
        both = result if not result.fit_state[0].options.terms else solve(  # a geometry fit
            build_problem(robot, meas, plate, _quick(opts, opts.orientation_noise)))
    free_both = set(both.free_names)
    free_alone = set() if alone is None else set(alone.free_names)

    def spread(r) -> dict | None:
        u = (r.uncertainty or {}) if r is not None else {}
        if not u.get("workspace_mm"):
            return None
        return {"workspace_mean_mm": u["workspace_mm"]["mean"],
                "near_data_mean_mm": u["plate_mm"]["mean"]}

    out = {"identifiable_only_with_orientation": sorted(free_both - free_alone),
           "identifiable_only_without": sorted(free_alone - free_both),
           "n_identified": {"positions_only": len(free_alone), "with_orientation": len(free_both)},
           "uncertainty": {"positions_only": spread(alone), "with_orientation": spread(both)},
           "definition": "geometry-only fits of the same rows, with and without the "
                         "orientations"}
    if alone is None:
        out["positions_only_note"] = why
    return out
