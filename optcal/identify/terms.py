"""Which joint terms a calibration keeps: those that leave-one-placement-out shows pay.

The geometric fit comes first. With at least ``MIN_PLACEMENTS`` placements (fewer are too
few to choose by: on real data the choice from two was noise), each non-empty subset of the
asked-for families (``optcal.model.joint_terms.TermFamily``; compliance only for a robot with link
masses) is fitted too, and scored by its mean leave-one-placement-out RMS
(``Holdout.placements``: each placement predicted by the fit without it). A model with
terms is kept when it predicts the held-out placements at least ``MIN_GAIN`` better than
the geometric fit and than every smaller model it contains; otherwise the simpler model
stays. The choice and every candidate's score go into ``result.fit["terms"]``.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import replace

from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.identify.holdout import Holdout
from optcal.identify.options import IdentifyOptions
from optcal.identify.result import IdentificationResult
from optcal.model.joint_terms import TermFamily
from optcal.model.robot import Robot

MIN_GAIN = 0.10  # relative drop of the held-out RMS a model with more terms must bring
MIN_PLACEMENTS = 3  # fewer: held-out placements too few to choose by (the geometry stays)


def held_out_rms(result: IdentificationResult) -> float | None:
    """The mean leave-one-placement-out RMS (mm) of a fit, None without two placements."""
    if result.fit_state is None:
        return None
    lopo = Holdout(*result.fit_state).placements()
    return None if lopo is None else float(lopo["held_out_rms_mm"])


def _label(families) -> str:
    return "+".join(f.value for f in families) or "geometry only"


def choose_terms(robot: Robot, meas: Measurements, plate: Plate | None,
                 opts: IdentifyOptions, geometric: IdentificationResult,
                 fit: Callable[..., IdentificationResult]) -> IdentificationResult:
    """The chosen model among the geometric fit ``geometric`` and the fits (``fit(robot,
    meas, plate, options)``) with each subset of ``opts.terms``, with the choice recorded."""
    families = [TermFamily(f) for f in opts.terms]
    skipped = []
    if TermFamily.COMPLIANCE in families and not robot.has_inertials:
        families.remove(TermFamily.COMPLIANCE)
        skipped.append("compliance: the robot file has no link masses")
    placements = len(geometric.data.get("placements") or ())
    base = held_out_rms(geometric) if placements >= MIN_PLACEMENTS else None
    doc: dict = {"asked": [f.value for f in opts.terms], "skipped": skipped,
                 "min_gain": MIN_GAIN, "candidates": [], "chosen": []}
    if base is None or not families:
        doc["reason"] = (f"geometry only: {placements} placement(s), joint terms are chosen "
                         f"by leave-one-placement-out over at least {MIN_PLACEMENTS} (touch "
                         "at more placements; optcal plan --placements)"
                         if base is None else "no joint-term family applies to this robot")
        return _with_choice(geometric, doc)
    scores = {(): base}
    results = {(): geometric}
    doc["candidates"].append({"terms": [], "held_out_rms_mm": base})
    for size in range(1, len(families) + 1):
        for subset in itertools.combinations(families, size):
            result = fit(robot, meas, plate, replace(opts, terms=subset, choose_terms=False))
            score = held_out_rms(result)
            doc["candidates"].append({"terms": [f.value for f in subset],
                                      "held_out_rms_mm": score})
            if score is not None:
                scores[subset], results[subset] = score, result
    chosen = ()
    for subset, score in scores.items():
        smaller = [scores[s] for s in scores if set(s) < set(subset)]
        if smaller and score <= (1.0 - MIN_GAIN) * min(smaller) and score < scores[chosen]:
            chosen = subset
    doc["chosen"] = [f.value for f in chosen]
    doc["reason"] = (f"{_label(chosen)}: held-out placements {scores[chosen]:.3g} mm RMS "
                     f"against {base:.3g} mm for the geometry only" if chosen else
                     f"no joint term predicts the held-out placements {MIN_GAIN:.0%} better "
                     f"than the geometry only ({base:.3g} mm RMS)")
    return _with_choice(results[chosen], doc)


def _with_choice(result: IdentificationResult, doc: dict) -> IdentificationResult:
    return result.with_sections(fit={**result.fit, "terms": doc})
