"""Identification: the parameter corrections that make the data agree with the robot model.

Build apart from solve: ``build_problem(robot, meas, plate, options)`` returns an inspectable
``IdentificationProblem`` (``optcal.identify.problem``: the observations, the identifiable
set, bounds, start); ``solve(problem)`` fits it with the solver of its method
(``optcal.identify.solvers``: IPOPT, Gauss-Newton/OSQP, the seed paper's step) and returns an
``IdentificationResult`` (``optcal.identify.result``); ``identify(robot, meas, plate=None,
**options)`` does both, then adds the validation figures and, for simulations, the errors
against the truth.

The package's modules, in the order they depend on each other: ``losses``, ``options``,
``problem`` (below everything that solves), ``fit`` (the staged robust fit), ``result`` and
``assemble`` (the result of a fit), ``solvers``, ``downdate`` and ``crossval`` (the fit
without some rows; the blocked held-out validation, "predicted on new poses"), ``choices``
(every default model choice made by that validation), ``payload`` (the tool's mass where
the robot file does not give it); this module drives them.
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from dataclasses import replace

import numpy as np

from optcal.alignment import evaluate_models
from optcal.exceptions import UnidentifiableError
from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.hole_spacing import ValidationWarning, leave_one_hole_out, validate
from optcal.identify import orientation
from optcal.identify.assemble import NOT_INFORMED, unchanged_result
from optcal.identify.checks import (
    MIN_PLACEMENTS_LEFT,
    assess,
    bad_placements,
    diagnose_mismatch,
)
from optcal.identify.choices import (
    choose_families,
    choose_loss,
    choose_planes,
    with_physical_priors,
)
from optcal.identify.crossval import new_poses
from optcal.identify.holdout import Holdout
from optcal.identify.losses import Loss
from optcal.identify.options import FirstStage, Hessian, IdentifyOptions, Method, make_options
from optcal.identify.payload import choose_payload
from optcal.identify.problem import IdentificationProblem, build_problem
from optcal.identify.result import IdentificationResult, ParameterEstimate
from optcal.identify.solvers import solver_for
from optcal.model.robot import Robot

__all__ = ["FirstStage", "Hessian", "IdentificationProblem", "IdentificationResult",
           "IdentifyOptions", "Loss", "Method", "ParameterEstimate", "add_truth",
           "add_validation", "build_problem", "identify", "make_options", "solve"]


def solve(problem: IdentificationProblem) -> IdentificationResult:
    """Fit the problem with the solver of its options' method."""
    return solver_for(problem.options.method).solve(problem)


_BLAS = None


def one_blas_thread():
    """A context with BLAS/LAPACK limited to one thread. The dense algebra here is on tall,
    thin matrices (at most a few 10k x 40): threads give nothing, and on a busy machine
    OpenBLAS's threads made an SVD or QR 10x slower (0.03 s single-threaded against 0.3-0.5 s
    for a 30000 x 20 SVD on 2 loaded cores)."""
    global _BLAS
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - a declared dependency
        return contextlib.nullcontext()
    # made again when modules were imported since (scipy brings its own OpenBLAS)
    if _BLAS is None or _BLAS[0] != len(sys.modules):
        _BLAS = (len(sys.modules), ThreadpoolController())
    return _BLAS[1].limit(limits=1, user_api="blas")


def identify(robot: Robot, meas: Measurements, plate: Plate | None = None, *,
             validation: bool = True, leave_one_out: bool = False, truth: Robot | None = None,
             progress=None, **options) -> IdentificationResult:
    """Identify the parameter corrections of ``robot`` from the rows of ``meas``.

    Keywords are the fields of ``IdentifyOptions`` (``method='lm'|'nlp'|'paper'``,
    ``loss``, ``bounds``, ``fixed``, ``free``, ``keep_outliers``, ``prior``, ``terms``: the
    joint-term families fitted with the geometry, ``optcal.model.joint_terms``; with
    ``choose_terms=True`` kept only where the held-out validation shows they pay,
    ``optcal.identify.choices``; by default every family that applies, so chosen, with
    physical priors; with compliance and a robot file without the tool's mass, that mass
    identified where it pays, ``optcal.identify.payload``; the loss and the touches'
    exclusion are chosen the same way, and plane touches are kept only where whole surfaces
    held out support them, ``choose_planes``, ...),
    plus ``validation`` (the hole-spacing figures, ``optcal.hole_spacing``, and the
    blocked held-out validation, ``optcal.identify.crossval``), ``leave_one_out`` (with the
    plate: refit without each hole in turn), ``truth`` (a true robot, for simulations:
    errors after rigid alignment, ``optcal.alignment``) and ``progress`` (called as
    ``progress(done, total)`` while validating).
    Returns an ``IdentificationResult`` (``.robot`` the calibrated robot).
    """
    opts = make_options(**default_terms(robot, options))
    if opts.terms:
        opts = with_physical_priors(robot, opts)
    with one_blas_thread():
        opts, weighting_doc = orientation.weighting(robot, meas, plate, opts)
        first = replace(opts, terms=()) if opts.choose_terms else opts
        result = fit_informed(robot, meas, plate, first)
        mismatch, excluded = None, []
        choices = {}
        if result.fit_state is not None and opts.method is not Method.PAPER:
            mismatch = diagnose_mismatch(robot, meas, plate, first, result)
            if mismatch is None:
                result, meas, excluded = without_bad_placements(robot, meas, plate, first,
                                                                result)
            if mismatch is None and opts.choose_planes:
                result, meas, choices["planes"] = choose_planes(robot, meas, plate, first,
                                                                result, fit_informed)
            if mismatch is None and opts.choose_loss:
                result, first, choices["loss"] = choose_loss(robot, meas, plate, first,
                                                             result, fit_informed)
                opts = replace(opts, loss=first.loss, keep_outliers=first.keep_outliers,
                               outlier_sigma=first.outlier_sigma)
            if mismatch is None and opts.choose_terms and opts.terms and weighting_doc:
                result, choices["terms"], final = orientation.choose_families_on_positions(
                    robot, meas, plate, opts, first, result, fit_informed)
            elif mismatch is None and opts.choose_terms and opts.terms:
                result, choices["terms"], final = choose_families(robot, meas, plate, opts,
                                                                  result, fit_informed)
                if opts.choose_loss and choices.get("loss") is None:  # terms excluded touches
                    result, _, choices["loss"] = choose_loss(robot, meas, plate, final,
                                                             result, fit_informed)
            else:
                final = opts
            if mismatch is None:
                result, choices["payload"] = choose_payload(robot, meas, plate, final, result,
                                                            fit_informed)
        if weighting_doc:
            choices["orientation_weight"] = weighting_doc.get("choice")
        choices = {k: v for k, v in choices.items() if v is not None}
        if choices:
            result = result.with_sections(fit={**result.fit, "choices": choices})
        section = orientation.orientation_section(result, weighting_doc)
        if section is not None:
            section["adds"] = orientation.what_orientation_adds(robot, meas, plate, opts,
                                                                result)
            result = result.with_sections(fit={**result.fit, "orientation": section})
        if validation:
            result = add_validation(result, meas, plate, leave_one_out, progress=progress)
        verdict = assess(result)
        if mismatch is not None:
            verdict["reasons"].insert(0, mismatch)
            verdict["writable"] = False
        verdict.update(mismatch=mismatch, excluded_placements=excluded)
        notes = [n for n in ([mismatch] if mismatch else []) + verdict["notes"]]
        notes += [f"placement {e['placement']} left out: its residual RMS is "
                  f"{e['rms_mm']:.3g} mm against {e['others_mm']:.3g} mm for the others (a "
                  "loose probe or a plate that moved?)" for e in excluded]
        result = result.with_sections(assessment=verdict, warnings=tuple(dict.fromkeys(
            result.warnings + tuple(notes))))
        if truth is not None:
            result = add_truth(result, truth, plate, seed=opts.seed)
    return result


def default_terms(robot: Robot, options: dict) -> dict:
    """The options with the default joint terms where none are asked for: compliance (with
    link masses) and the first harmonic, each kept where it pays on held-out poses
    (``--terms auto``; the second harmonic only when asked for); none for the seed paper's
    method."""
    if "terms" in options or "choose_terms" in options or \
            str(getattr(options.get("method"), "value", options.get("method"))) == "paper":
        return options
    families = ["harmonic"] + (["compliance"] if robot.has_inertials else [])
    return {**options, "terms": tuple(families) if robot.term_joints else (),
            "choose_terms": bool(robot.term_joints)}


def fit_informed(robot: Robot, meas: Measurements, plate: Plate | None,
                 opts: IdentifyOptions) -> IdentificationResult:
    """Solve, then fix at their prior the parameters these data do not inform (posterior
    variance above ``NOT_INFORMED`` times the prior's) and solve again; data that can
    calibrate nothing leave the model unchanged, with the reason."""
    try:
        problem = build_problem(robot, meas, plate, opts)
    except UnidentifiableError as exc:
        return unchanged_result(robot, meas, plate, opts, exc.why)
    result = solve(problem)
    weak = tuple(p.name for p in result.parameters
                 if p.informed is not None and p.informed < 1.0 - NOT_INFORMED)
    if not weak:
        return result
    try:
        problem = build_problem(robot, meas, plate, opts, not_informed=weak)
    except UnidentifiableError:
        return unchanged_result(robot, meas, plate, opts, "no parameter is informed by these "
                                "data against its prior (their posterior spread is that of "
                                "the prior): touches at more orientations and placements "
                                "are needed")
    return solve(problem)


def without_bad_placements(robot: Robot, meas: Measurements, plate: Plate | None,
                           opts: IdentifyOptions, result: IdentificationResult):
    """(result, data, excluded): the fit again without the placements far worse than the
    others (``optcal.identify.checks.bad_placements``), when enough others remain."""
    bad = bad_placements(result)
    left = len(set(meas.placement.tolist())) - len(bad)
    if not bad or left < MIN_PLACEMENTS_LEFT:
        return result, meas, []
    keep = ~np.isin(meas.placement, [b["placement"] for b in bad])
    meas = meas.subset(np.flatnonzero(keep))
    return fit_informed(robot, meas, plate, opts), meas, bad


def add_validation(result: IdentificationResult, meas: Measurements, plate: Plate | None,
                   leave_one_out: bool = False, progress=None) -> IdentificationResult:
    """The result with its ``validation`` section: hole spacing before/after (with
    ``leave_one_out`` and a plate, also refits without each hole in turn); instrument points
    predicted by fits that did not see them (``optcal.identify.holdout``)."""
    holdout = None if result.fit_state is None else Holdout(*result.fit_state)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidationWarning)
        loo = None
        if leave_one_out and plate is not None and holdout is not None:
            loo = leave_one_hole_out(meas, plate, progress=progress,
                                     points=holdout.points_without_each)
        figures = validate(result.nominal, result.robot, meas, plate, leave_one_out=loo)
    notes = list(dict.fromkeys(str(w.message) for w in caught))
    section = figures.to_dict()
    if holdout is not None:
        section["new_poses"] = new_poses(result, holdout.downdates)
    for key, figure in (("held_out_points", holdout and holdout.points()),
                        ("leave_one_placement_out", holdout and holdout.placements())):
        if figure is not None:
            section[key] = figure
    return result.with_sections(validation=section,
                                warnings=tuple(dict.fromkeys(result.warnings + tuple(notes))))


def add_truth(result: IdentificationResult, truth: Robot, plate: Plate | None,
              seed: int = 0) -> IdentificationResult:
    """The result with its ``truth`` section: errors of the nominal and of the calibrated
    model against ``truth`` after the best rigid alignment (plate region with a plate, the
    workspace otherwise; both regions are given)."""
    evaluation = evaluate_models(result.nominal, truth, result.robot, plate,
                                 rng=np.random.default_rng(seed))
    regions = evaluation.to_dict()
    main = "plate" if plate is not None else "workspace"
    doc = {"file": None, "region": main, "nominal": regions[main]["nominal"],
           "model": regions[main]["model"], "regions": regions}
    return result.with_sections(truth=doc)
