"""Every default model choice made by the held-out validation, the candidates side by side.

A choice is a list of candidate settings, each scored by the blocked folds of
``optcal.identify.crossval`` from one linearisation of the fit (an extra prior precision on
the corrections, the row weights and the loss), so a candidate costs a few small solves,
not a fit. The candidate with the lowest "predicted on new poses" RMS is chosen, except
that a candidate must beat the default of its choice (the simpler model; the touches within
a wide threshold kept)
by ``MIN_GAIN`` of its RMS and by the folds' standard error of the difference to displace
it: where the validation cannot tell them apart, the default stays. The chosen setting is
then fitted for real (``fit``); the choice and every candidate's figures go into
``result.fit["choices"]``.

Another choice plugs in as a list of ``Candidate`` (label, the options its fit takes, and
its linearised form: ``extra`` from ``CrossValidation.pinning`` or ``prior_change`` for a
prior scale, ``weights``, ``loss``), ranked by ``rank`` and picked by ``pick``.

Choices:

- ``loss``, only where the fit excluded touches: the exclusion as fitted (robust loss, rows
  beyond ``outlier_sigma`` times the residual scale the data show), every touch kept with
  the robust loss, every touch kept with the squared loss, and where it differs the
  exclusion beyond ``WIDE_OUTLIER_SIGMA`` times that scale; scored on the rows every
  candidate uses. The default keeps a touch within ``WIDE_OUTLIER_SIGMA`` times the scale
  (it stays excluded only where that pays on held-out data) and excludes one beyond it (a
  touch that far off belongs to no distribution the data show: kept only where keeping
  pays). The excluded and the kept touches are named.
- ``terms``: joint-term families (``optcal.model.joint_terms``: compliance under gravity,
  for a robot with link masses; first- and second-harmonic joint errors), every subset,
  each with the
  physical prior of ``physical_term_priors``: a family is on and shrunk to the size real
  drives have, not all or nothing, and kept only where it pays on held-out poses.

Physical priors of the joint terms (1 sigma, overridden by ``--prior``):

- harmonic, first and second: ``HARMONIC_SIGMA_DEG`` (2 mdeg) on every sine and cosine
  coefficient: the few-millidegree eccentricity (once a turn) or ellipticity (twice) of a
  gear or encoder stage;
- compliance, every joint: ``DEFLECTION_DEG / tau_max`` with ``tau_max`` the largest
  gravity torque (N m) the link masses put on any joint over random configurations within
  the limits: a deflection of ``DEFLECTION_DEG`` (0.07 deg) of the most loaded joint at its
  full gravity load, the other drives as stiff per N m (a wrist drive is smaller but carries
  a small fraction of its rating); for the UR10 it gives 0.0005 deg/Nm, for the Panda
  0.0012 deg/Nm. Scaling each joint by its own largest torque instead gave the wrists
  priors 30-50 times wider, which fit the session and not the next.

The prior sizes are not chosen by the in-session validation: within one session wider
priors always predict the session's own held-out poses better and another session worse
(``benchmarks/ipa_ur10.py`` shows it). They were set on MUKCa's panda_3 and IPA's series B.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.identify.crossval import CrossValidation, Scores, surfaces
from optcal.identify.downdate import Downdates
from optcal.identify.identifiability import column_scales
from optcal.identify.losses import Loss
from optcal.identify.options import IdentifyOptions
from optcal.identify.outcome import FitOutcome
from optcal.identify.problem import IdentificationProblem, thin_rows
from optcal.identify.result import IdentificationResult
from optcal.model.joint_terms import TermFamily, term_basis, term_names
from optcal.model.params import TERM_PARAMS
from optcal.model.priors import prior_sigmas
from optcal.model.robot import Robot

WIDE_OUTLIER_SIGMA = 8.0  # the wider exclusion threshold a candidate tries
MIN_GAIN = 0.01  # relative drop of the predicted RMS a candidate needs to displace the default
TERMS_SE = 2.0  # standard errors by which joint terms must beat the simpler model (the loss: 1)
SIGNAL_MIN = 2.0  # joint terms are scored only where they explain this many times the noise
HARMONIC_SIGMA_DEG = 0.002
DEFLECTION_DEG = 0.07
TAU_FLOOR_NM = 1.0  # torques below this do not scale a compliance prior up further
TORQUE_SAMPLES = 500
SURFACE_GAIN = 0.2  # plane touches alone: held-out surfaces this much flatter than nominal
FLAT_RATIO = 2.0  # with other data: surfaces flat within this times their per-axis noise
SURFACE_SE = 2.0  # with other data: held-out surfaces worse by this many standard errors
MIN_SURFACES_SE = 3  # surfaces needed for a standard error of the held-out comparison

Fit = Callable[[Robot, Measurements, Plate | None, IdentifyOptions], IdentificationResult]


_PRIORS: dict[int, tuple[Robot, dict[str, float]]] = {}  # id(robot) -> (robot, priors)


def physical_term_priors(robot: Robot) -> dict[str, float]:
    """The 1-sigma (rad, rad per N m) of every joint term of the robot (module docstring)."""
    known = _PRIORS.get(id(robot))
    if known is None or known[0] is not robot:
        if len(_PRIORS) > 64:
            _PRIORS.clear()
        known = _PRIORS[id(robot)] = (robot, _physical_term_priors(robot))
    return dict(known[1])


def _physical_term_priors(robot: Robot) -> dict[str, float]:
    from optcal.simulate import random_configurations

    out = {}
    joints = robot.term_joints
    if not joints:
        return out
    harmonic = math.radians(HARMONIC_SIGMA_DEG)
    for name in term_names(robot, (TermFamily.HARMONIC, TermFamily.HARMONIC2)):
        out[name] = harmonic
    if robot.has_inertials:
        q = random_configurations(robot, TORQUE_SAMPLES, np.random.default_rng(0))
        tau = float(np.abs(term_basis(robot, q)[:, :, 0]).max())
        for j in joints:
            out[f"compliance{j}"] = math.radians(DEFLECTION_DEG) / max(tau, TAU_FLOOR_NM)
    return out


def with_physical_priors(robot: Robot, opts: IdentifyOptions) -> IdentifyOptions:
    """The options with the joint terms' physical priors under the user's own (none with
    the prior class ``none``)."""
    if opts.prior_class == "none":
        return opts
    return replace(opts, prior={**physical_term_priors(robot), **dict(opts.prior)})


@dataclass(frozen=True)
class Candidate:
    """One setting of a choice: its label, the options a fit of it takes, and how the
    linearised validation sees it (extra prior precision, row weights, loss)."""

    label: str
    options: IdentifyOptions
    extra: np.ndarray | None = None
    weights: np.ndarray | None = None
    loss: Loss | None = None


def _validation(problem, outcome: FitOutcome, c: Candidate, folds) -> CrossValidation:
    """The cross-validation of a candidate, linearised at the fit's solution."""
    if c.loss is not None and c.loss is not problem.options.loss:
        problem = replace(problem, options=replace(problem.options, loss=c.loss))
        outcome = replace(outcome, loss_scale=1.0 if c.loss is Loss.SQUARED
                          else outcome.loss_scale)
    if c.weights is not None:
        outcome = replace(outcome, weights=np.asarray(c.weights, dtype=float))
    return CrossValidation(problem, outcome, folds)


def rank(problem, outcome: FitOutcome, candidates: list[Candidate],
         scored: np.ndarray | None = None) -> tuple[list[Scores | None], object]:
    """Each candidate's held-out scores (same folds, same scored rows) and the folds."""
    base = CrossValidation(problem, outcome)
    if base.folds is None:
        return [None] * len(candidates), None
    out = []
    for c in candidates:
        cv = base if c.loss is None and c.weights is None else _validation(
            problem, outcome, c, base.folds)
        out.append(cv.score(c.extra, scored))
    return out, base.folds


def pick(scores: list[Scores | None], default: int = 0,
         smaller: Callable[[int, int], bool] | None = None, z: float = 1.0
         ) -> tuple[int, str]:
    """(index, why) of the chosen candidate: the lowest predicted RMS among those that beat
    the default (and, with ``smaller(i, j)``: j is a simpler model than i, every simpler
    one) by ``MIN_GAIN`` and by the standard error of the folds' paired difference."""
    def beats(i: int, j: int) -> bool:
        a, b = scores[i], scores[j]
        if a is None or b is None or not math.isfinite(a.rms) or not math.isfinite(b.rms):
            return False
        diff = a.fold_rms - b.fold_rms
        diff = diff[np.isfinite(diff)]
        se = float(np.std(diff, ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else 0.0
        return a.rms <= (1.0 - MIN_GAIN) * b.rms and b.rms - a.rms > z * se

    best = default
    for i, s in enumerate(scores):
        if i == default or s is None:
            continue
        rivals = [default] + ([j for j in range(len(scores)) if j != i and smaller(i, j)]
                              if smaller else [])
        if all(beats(i, j) for j in set(rivals)) and s.rms < scores[best].rms:
            best = i
    if scores[default] is None:
        return default, "no held-out folds: the default stays"
    if best == default:
        return default, (f"no candidate predicts new poses {MIN_GAIN:.0%} and {z:g} standard "
                         "error(s) better than the default")
    return best, (f"predicts new poses {scores[best].rms:.3g} mm against the default's "
                  f"{scores[default].rms:.3g} mm")


def choice_doc(candidates: list[Candidate], scores, chosen: int, why: str, folds, **extra
               ) -> dict:
    """A choice for the result: its candidates' figures, the chosen one, why, the folds."""
    return {"candidates": [{"label": c.label,
                            "predicted_rms_mm": None if s is None else s.rms,
                            "spread_mm": None if s is None else s.spread}
                           for c, s in zip(candidates, scores, strict=True)],
            "chosen": candidates[chosen].label, "reason": why,
            "folds": None if folds is None else folds.kind, **extra}


# --------------------------------------------------------------------- the loss
def _row_nouns(problem) -> tuple[str, str]:
    """What the rows are, for people: ('touch', 'touch(es)'), ('point', 'point(s)') or
    ('row', 'row(s)') for data of both kinds."""
    units = {o.holdout_unit for o in problem.observations}
    noun = "point" if units == {"set-up"} else "touch" if "set-up" not in units else "row"
    return noun, {"touch": "touch(es)", "point": "point(s)", "row": "row(s)"}[noun]


def choose_loss(robot: Robot, meas: Measurements, plate: Plate | None, opts: IdentifyOptions,
                result: IdentificationResult, fit: Fit
                ) -> tuple[IdentificationResult, IdentifyOptions, dict | None]:
    """(result, options, choice) of the loss and the touches' exclusion (module docstring);
    nothing to choose (None) when the fit excluded no row or the user kept them."""
    if result.fit_state is None or opts.keep_outliers:
        return result, opts, None
    problem, outcome = result.fit_state
    excluded = outcome.weights <= 0
    if not excluded.any():
        return result, opts, None
    sigma = float(outcome.sigma)
    ones = np.ones(problem.n_touches)
    row, rows = _row_nouns(problem)
    candidates = [
        Candidate(f"{opts.loss.value}, {int(excluded.sum())} {rows} beyond "
                  f"{opts.outlier_sigma:g} x the residual scale ({sigma:.3g} mm) excluded",
                  opts),
        Candidate(f"{opts.loss.value}, every {row} kept", replace(opts, keep_outliers=True),
                  weights=ones),
        Candidate(f"squared, every {row} kept", replace(opts, keep_outliers=True,
                                                      loss=Loss.SQUARED),
                  weights=ones, loss=Loss.SQUARED)]
    norm = np.linalg.norm(problem.residuals(outcome.x), axis=1)
    far = excluded & (norm > WIDE_OUTLIER_SIGMA * sigma * math.sqrt(3.0))
    if far.any() and far.sum() < excluded.sum():  # a wider threshold excludes fewer: index 3
        candidates.append(Candidate(
            f"{opts.loss.value}, {int(far.sum())} {rows} beyond {WIDE_OUTLIER_SIGMA:g} x "
            "the residual scale excluded", replace(opts, outlier_sigma=WIDE_OUTLIER_SIGMA),
            weights=np.where(far, 0.0, 1.0)))
    scores, folds = rank(problem, outcome, candidates, scored=~excluded)
    # the default keeps what lies within the wide threshold and excludes what lies beyond
    default = 0 if far.sum() == excluded.sum() else 3 if far.any() else 1
    chosen, why = pick(scores, default=default)
    dropped = {0: excluded, 3: far}.get(chosen, np.zeros_like(excluded))

    def named(rows: np.ndarray) -> list[str]:
        meas = problem.meas
        return [f"{meas.placement[problem.rows[k]]}/{meas.hole[problem.rows[k]]}"
                f" line {int(meas.lines[problem.rows[k]])}" if meas.lines is not None
                else str(int(problem.rows[k])) for k in np.flatnonzero(rows)]

    doc = choice_doc(candidates, scores, chosen, why, folds,
               excluded_touches=named(excluded & dropped),
               kept_touches=named(excluded & ~dropped))
    if chosen == 0:
        return result, opts, doc
    new_opts = candidates[chosen].options
    return fit(robot, meas, plate, new_opts), new_opts, doc


# --------------------------------------------------------------------- joint terms
def with_terms(problem: IdentificationProblem, outcome: FitOutcome, families,
               opts: IdentifyOptions):
    """The geometric fit's problem and outcome extended by the term families (their
    parameters free at zero with their priors, the geometric ones as fitted: what the
    fitted geometry leaves free stays free, what it fixed stays fixed), for scoring the
    families from one linearisation; None when no term parameter applies."""
    robot = problem.robot
    layout = robot.layout(terms=True)
    at = {n: k for k, n in enumerate(layout.names)}
    geo_free = [at[problem.layout.names[k]] for k in problem.free]
    term = [at[n] for n in term_names(robot, families) if n in at]
    basis = term_basis(robot, problem.q)
    if not term or basis.size == 0:
        return None
    free = np.array(geo_free + term, dtype=int)
    scales = column_scales(robot, layout)[free]
    sigma = prior_sigmas(robot, overrides=opts.prior, tolerance=opts.prior_class,
                         layout=layout)
    precision = np.zeros(len(free)) if sigma is None else (scales / sigma[free]) ** 2
    m_geo = problem.n_free
    x = np.concatenate([outcome.x[:m_geo], np.zeros(len(term)), outcome.x[m_geo:]])
    n_nu = problem.n_nuisance
    bound = np.full(len(free), np.inf)
    extended = replace(problem, layout=layout, basis=basis, free=free, scales=scales,
                       p0=robot.parameters(terms=True), bound_internal=bound,
                       lbx=np.full(len(free) + n_nu, -np.inf),
                       ubx=np.full(len(free) + n_nu, np.inf),
                       x0=np.concatenate([np.zeros(len(free)), problem.x0[m_geo:]]),
                       prior_precision=precision,
                       options=replace(problem.options, terms=tuple(families)))
    extended_names = tuple(layout.names[k] for k in free)
    return extended, replace(outcome, x=x), extended_names


def signal(dd: Downdates, k: int, sigma: float) -> float | None:
    """The drop of the objective (linearised, at the fit ``dd``, on its rows: at most about
    ``SUBSAMPLE_TOUCHES``) that freeing its last ``k`` parameters (the joint terms) brings
    beyond refitting the others, over what noise of per-axis ``sigma`` (mm) brings with as
    many parameters (``k sigma^2``, whatever the number of rows): below 1 the terms have
    nothing to explain. None without the noise."""
    if k <= 0 or not sigma > 0:
        return None
    S, b = dd.reduced(np.zeros(0, dtype=int))
    m = len(b)
    try:
        drop = float(b @ np.linalg.solve(S, b))
        g = m - k  # the others alone: the Schur complement's leading block
        drop_others = float(b[:g] @ np.linalg.solve(S[:g, :g], b[:g])) if g else 0.0
    except np.linalg.LinAlgError:
        return None
    return max(drop - drop_others, 0.0) / (k * sigma ** 2)


def choose_families(robot: Robot, meas: Measurements, plate: Plate | None,
                    opts: IdentifyOptions, result: IdentificationResult, fit: Fit
                    ) -> tuple[IdentificationResult, dict, IdentifyOptions]:
    """(result, choice, the chosen model's options) of the joint-term families (module
    docstring), from the geometric fit ``result``: every subset scored from one
    linearisation of the fit with every family (``with_terms``), the chosen one fitted."""
    geometric = replace(opts, terms=(), choose_terms=False)
    families = [TermFamily(f) for f in opts.terms]
    skipped = []
    if TermFamily.COMPLIANCE in families and not robot.has_inertials:
        families.remove(TermFamily.COMPLIANCE)
        skipped.append("compliance: the robot file has no link masses")
    doc: dict = {"asked": [f.value for f in opts.terms], "skipped": skipped,
                 "min_gain": MIN_GAIN}
    extended = None  # the signal is judged on at most about SUBSAMPLE_TOUCHES rows
    geo_problem, geo_outcome = result.fit_state if result.fit_state else (None, None)
    if geo_problem is not None and families:
        few = thin_rows(geo_problem.observations.row_groups())
        sub = geo_problem if len(few) == geo_problem.n_touches else geo_problem.subproblem(few)
        extended = with_terms(sub, replace(geo_outcome, weights=geo_outcome.weights[few]),
                              families, opts)
    if extended is None:
        return result, {**doc, "chosen": "geometry only", "candidates": [],
                        "reason": "no joint-term family applies to this robot"}, geometric
    gain = signal(Downdates(*extended[:2]), len(extended[2]) - geo_problem.n_free,
                  geo_outcome.sigma)
    doc["signal"] = gain
    if gain is not None and gain < SIGNAL_MIN:
        return result, {**doc, "chosen": "geometry only", "candidates": [],
                        "reason": f"no joint-term signal: with every family the fit would "
                                  f"explain {gain:.2g} times what noise explains with as many "
                                  "parameters"}, geometric
    if len(few) < geo_problem.n_touches:
        extended = with_terms(geo_problem, geo_outcome, families, opts)
    problem, outcome, names = extended
    subsets = [s for size in range(len(families) + 1)
               for s in itertools.combinations(families, size)]
    cv = CrossValidation(problem, outcome)
    candidates = []
    for subset in subsets:
        off = term_names(robot, [f for f in families if f not in subset])
        label = "+".join(f.value for f in subset) or "geometry only"
        candidates.append(Candidate(label, replace(opts, terms=subset, choose_terms=False),
                                    extra=cv.pinning(tuple(off), names)))
    scores = cv.scores([c.extra for c in candidates])

    def smaller(i: int, j: int) -> bool:
        return set(subsets[j]) < set(subsets[i])

    chosen, why = pick(scores, default=0, smaller=smaller, z=TERMS_SE)
    doc.update(choice_doc(candidates, scores, chosen, why, cv.folds))
    doc["priors"] = {k: math.degrees(v) for k, v in opts.prior.items()
                     if k.startswith(TERM_PARAMS)}
    doc["prior_unit"] = "deg (harmonic), deg per N m (compliance)"
    if chosen == 0:
        return result, doc, geometric
    return fit(robot, meas, plate, candidates[chosen].options), doc, \
        candidates[chosen].options


# --------------------------------------------------------------------- plane touches
def plane_flatness(problem: IdentificationProblem, outcome: FitOutcome) -> tuple[float, float]:
    """(the other data's noise, the plane touches' RMS distance from their planes), mm per
    residual dimension: every plane touch of the fit, those its loss left out too (the
    rim of a bowl is what a robust loss flags first), against the used position rows of
    the other data (an orientation's rows left out, a weighted row divided by its weight),
    each row counted by its residual's dimensions (3 for a point, 1 along a normal)."""
    obs = problem.observations
    res = problem.residuals(outcome.x)
    scale = obs.probe_scale()
    sq = np.sum(res ** 2, axis=1) / np.where(scale > 0, scale, 1.0) ** 2
    dims = problem.residual_dims
    planes = problem.meas.plane[problem.rows] != ""
    others = (outcome.weights > 0) & ~planes & obs.position_rows()
    noise = math.sqrt(float(np.sum(sq[others])) / max(float(np.sum(dims[others])), 1.0))
    on_planes = math.sqrt(float(np.sum(sq[planes])) / max(float(np.sum(dims[planes])), 1.0))
    return noise, on_planes


def surfaces_worse(figure: dict) -> tuple[bool, float | None]:
    """(held-out surfaces predicted worse with the plane touches than without them by more
    than ``SURFACE_SE`` standard errors, that standard error in mm^2 (None under
    ``MIN_SURFACES_SE`` surfaces: not judged, False)): the mean over the surfaces of
    held^2 - without^2 against its standard error over the surfaces. A surface held out is
    predicted from the others: one surface's touches inform the model mostly near that
    surface, so a few surfaces predict each other no better than the other data does
    even where their touches help; only a clear loss says the planes taught the model
    something that does not hold."""
    pairs = [(s["held_out_rms_mm"], s["without_planes_rms_mm"]) for s in figure["surfaces"]
             if s["held_out_rms_mm"] is not None and s["without_planes_rms_mm"] is not None]
    if len(pairs) < MIN_SURFACES_SE:
        return False, None
    d = np.array([h * h - b * b for h, b in pairs])
    se = float(np.std(d, ddof=1) / math.sqrt(len(d)))
    return bool(float(np.mean(d)) > SURFACE_SE * se), se


def choose_planes(robot: Robot, meas: Measurements, plate: Plate | None,
                  opts: IdentifyOptions, result: IdentificationResult, fit: Fit
                  ) -> tuple[IdentificationResult, Measurements, dict | None]:
    """(result, data, choice): plane touches kept only where whole surfaces held out
    (``optcal.identify.crossval.surfaces``) support them.

    With other data (touches of holes, instrument points) the plane touches stay when the
    fit leaves them within ``FLAT_RATIO`` times the other rows' noise off their planes
    (``plane_flatness``: a face that is not flat cannot be fitted flat, and what the
    kinematics absorb of its shape is no robot error) and the surfaces held out are not
    predicted clearly worse than by the fit without plane data (``surfaces_worse``);
    otherwise they are dropped and the rest fitted again. Plane touches alone must predict
    held-out surfaces ``SURFACE_GAIN`` flatter than the nominal does; otherwise the choice
    says ``refused`` (the result is then not written, ``optcal.identify.checks.assess``)."""
    if result.fit_state is None or not np.any(meas.is_plane):
        return result, meas, None
    problem, outcome = result.fit_state
    figure = surfaces(problem, outcome)
    if figure is None or figure["held_out_rms_mm"] is None:
        return result, meas, None
    used = outcome.weights > 0
    plane_rows = problem.meas.plane[problem.rows] != ""
    others = used & ~plane_rows
    held, base = figure["held_out_rms_mm"], figure["without_planes_rms_mm"]
    base_label = ("without plane touches" if figure["baseline"] != "the nominal"
                  else "the nominal")
    choice = dict(figure, dropped_rows=0, refused=False, candidates=[
        {"label": "with plane touches", "predicted_rms_mm": held, "spread_mm": None},
        {"label": base_label, "predicted_rms_mm": base, "spread_mm": None}])
    if others.any():
        noise, on_planes = plane_flatness(problem, outcome)
        flat = on_planes <= FLAT_RATIO * noise
        worse, se = surfaces_worse(figure)
        choice.update(other_noise_mm=noise, plane_residual_mm=on_planes, flat=bool(flat),
                      surfaces_worse=worse, surfaces_se_mm2=se,
                      kept=bool(flat and not worse))
        if choice["kept"]:
            choice.update(chosen="with plane touches", reason=(
                f"fitted, {on_planes:.3g} mm RMS off their planes, within {FLAT_RATIO:g} x "
                f"the other rows' {noise:.3g} mm; held-out surfaces {held:.3g} mm, "
                f"{base:.3g} mm without plane touches"))
            return result, meas, choice
        why = ("the surfaces are not flat within the other touches' noise (the fit leaves "
               f"them {on_planes:.3g} mm RMS off their planes, the other rows "
               f"{noise:.3g} mm per axis)" if not flat else
               f"held-out surfaces are predicted worse with them ({held:.3g} mm against "
               f"{base:.3g} mm, by more than {SURFACE_SE:g} standard errors)")
        keep = np.flatnonzero(~np.asarray(meas.is_plane, dtype=bool))
        choice.update(dropped_rows=int(len(meas) - len(keep)),
                      why=f"plane touches left out of the fit: {why}",
                      chosen="without plane touches", reason=why)
        return fit(robot, meas.subset(keep), plate, opts), meas.subset(keep), choice
    kept = held < (1.0 - SURFACE_GAIN) * base
    choice.update(kept=bool(kept), refused=not kept,
                  chosen="with plane touches" if kept else "refused",
                  reason=f"held-out surfaces {held:.3g} mm RMS off their planes, "
                         f"{base:.3g} mm by the nominal")
    if not kept:
        choice["why"] = (f"plane touches alone: held-out surfaces are predicted "
                         f"{held:.3g} mm RMS off their planes, against {base:.3g} mm by the "
                         f"nominal, not {100 * SURFACE_GAIN:.0f} % better: faces that are "
                         "not flat (a table is a shallow bowl) would be absorbed into the "
                         "kinematics")
    return result, meas, choice
