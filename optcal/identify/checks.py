"""Checks of a fit before anyone trusts it: data grossly inconsistent with the robot file,
placements far worse than the others, and whether the calibration holds away from where it
was fitted.

- ``diagnose_mismatch``: residuals far above any seating noise after the fit (robust noise
  above ``MISMATCH_MM`` per axis) mean the data do not belong to this robot file as read;
  the likely cause is named by refitting the data read differently (joint values in radians
  where the file says degrees and the converse, two joint columns swapped, the joint order
  reversed) and keeping the reading that explains them;
- ``bad_placements``: a placement whose residual RMS is ``BAD_PLACEMENT_RATIO`` times the
  median of the others' (a loose probe, a plate that moved);
- ``assess``: the verdict written into the result: whether the model is predicted better
  than the nominal away from the data (the covariance against the prior's), shown so on
  held-out placements (leave-one-placement-out), and so whether it is written.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np

from optcal.exceptions import OptcalError
from optcal.files.measurements import Measurements, joints_in_other_unit
from optcal.files.plate import Plate
from optcal.identify.options import IdentifyOptions, Method
from optcal.identify.problem import build_problem
from optcal.identify.result import IdentificationResult, holdout_note, more_data_advice
from optcal.identify.solvers.gauss_newton import GaussNewtonSolver
from optcal.model.robot import Robot

MISMATCH_MM = 1.0  # robust noise per axis after the fit above which the data do not fit
BAD_PLACEMENT_RATIO = 3.0  # a placement's residual RMS above this times the others' median
MIN_PLACEMENTS_LEFT = 2  # a bad placement is left out only when this many others remain
DIAGNOSIS_ROWS = 400  # the alternative readings are fitted on at most this many rows


def fit_noise(result: IdentificationResult) -> float | None:
    """The robust per-axis noise (mm) of a fit's residuals, None without a fit."""
    value = result.fit.get("robust_sigma_mm")
    return None if value is None else float(value)


def _refit_noise(robot: Robot, meas: Measurements, plate: Plate | None,
                 opts: IdentifyOptions) -> float:
    """The robust noise (mm) of a quick Gauss-Newton fit of the data (inf when it fails)."""
    rows = np.linspace(0, len(meas) - 1, min(len(meas), DIAGNOSIS_ROWS)).round().astype(int)
    sub = meas.subset(np.unique(rows))
    quick = replace(opts, method=Method.LM, keep_outliers=True)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            outcome = GaussNewtonSolver().fit(build_problem(robot, sub, plate, quick))
    except (OptcalError, np.linalg.LinAlgError):
        return math.inf
    return float(outcome.sigma)


def _readings(robot: Robot, meas: Measurements):
    """(description, data read that way) of the likely mistakes in a robot file or data."""
    n = robot.n_joints
    rev = robot.revolute_mask
    unit = meas.angle_unit or robot.angle_unit
    other = "rad" if unit == "deg" else "deg"
    words = {"deg": "degrees", "rad": "radians"}
    to_other = math.pi / 180.0 if unit == "rad" else 180.0 / math.pi  # internal, reread
    where = ("the robot file says" if meas.angle_unit is None
             else "they were read as (--angle-unit)")
    yield (f"the joint values look like {words[other]} while {where} {words[unit]} (give the "
           f"data's unit with --angle-unit {other}, or convert the data)",
           np.where(rev, meas.q * to_other, meas.q))
    names = robot.joint_names
    alone = joints_in_other_unit(meas, robot)
    if len(alone) == 1:
        j = alone[0]
        yield (f"the values of joint {names[j]} look like {words[other]}, the other joints' "
               f"like {words[unit]} (convert that column to {words[unit]})",
               np.where(np.arange(n) == j, meas.q * to_other, meas.q))
    for i in range(n - 1):
        if robot.joints[i].type is robot.joints[i + 1].type:
            order = list(range(n))
            order[i], order[i + 1] = i + 1, i
            yield (f"the joint columns {names[i]} and {names[i + 1]} look swapped (the data's "
                   "joint order differs from the robot file's)", meas.q[:, order])
    if all(j.type is robot.joints[0].type for j in robot.joints):
        yield ("the joint columns look reversed (last joint first)", meas.q[:, ::-1])


def diagnose_mismatch(robot: Robot, meas: Measurements, plate: Plate | None,
                      opts: IdentifyOptions, result: IdentificationResult,
                      limit_mm: float = MISMATCH_MM) -> str | None:
    """One line naming why the data do not fit the robot file, None when they do."""
    noise = fit_noise(result)
    if noise is None or noise <= limit_mm:
        return None
    head = (f"the data do not fit the robot file: after the calibration the touches are "
            f"still {noise:.3g} mm apart per axis (robust RMS), far above any seating noise")
    for text, q in _readings(robot, meas):
        other = replace(meas, q=q)
        if _refit_noise(robot, other, plate, opts) < min(0.1 * noise, limit_mm):
            return f"{head}: {text}"
    share = len(result.outliers) / max(int(result.fit.get("n_used") or 1), 1)
    better = sum(1 for o in result.outliers if o.get("better_hole"))
    if better >= 3 and better >= 0.5 * len(result.outliers):
        return (f"{head}: {better} touches fit another hole much better: the hole ids look "
                "wrong (recorded under the wrong hole, or the plate file's numbering differs)")
    if share > 0.3:
        return f"{head}: {len(result.outliers)} touches are outliers: check the hole ids"
    return (f"{head}: the robot file does not describe this robot (its geometry, the tool "
            "point, the joint order or units), or the data come from another robot")


def placement_residuals(result: IdentificationResult) -> dict[str, float]:
    """The RMS residual (mm) of each placement's used rows after the fit."""
    sums: dict[str, list[float]] = {}
    for t in result.touches:
        if t.get("residual_after_mm") is not None and not t.get("outlier"):
            sums.setdefault(str(t["placement"]), []).append(float(t["residual_after_mm"]))
    return {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in sums.items()}


def bad_placements(result: IdentificationResult) -> list[dict]:
    """Placements whose residual RMS is ``BAD_PLACEMENT_RATIO`` times the median of the
    others' (and above three times the fit's noise): {placement, rms_mm, others_mm}."""
    rms = placement_residuals(result)
    noise = fit_noise(result) or 0.0
    out = []
    for name, value in rms.items():
        others = [v for k, v in rms.items() if k != name]
        if not others:
            continue
        median = float(np.median(others))
        if value > BAD_PLACEMENT_RATIO * median and value > 3.0 * math.sqrt(3.0) * noise:
            out.append({"placement": name, "rms_mm": value, "others_mm": median})
    return out


def assess(result: IdentificationResult) -> dict:
    """Whether the calibration is predicted and shown better than the nominal away from
    the data, and so whether it is written; the reasons, for the result and the report."""
    unc = result.uncertainty or {}
    post = (unc.get("workspace_mm") or {}).get("mean")
    prior = (unc.get("prior_workspace_mm") or {}).get("mean")
    predicted_better = None if post is None or prior is None else bool(post < prior)
    lopo = (result.validation or {}).get("leave_one_placement_out")
    shown_better = None if not lopo else bool(lopo["held_out_rms_mm"]
                                              < lopo["nominal_rms_mm"])
    reasons = []
    planes = (result.fit.get("choices") or {}).get("planes") or {}
    if planes.get("refused"):
        reasons.append(planes["why"])
    if predicted_better is False:
        reasons.append(f"the calibrated model is predicted worse than the nominal over the "
                       f"workspace ({post:.3g} mm against the prior's {prior:.3g} mm)")
    if shown_better is False:
        reasons.append(f"on placements left out of the fit it is worse than the nominal "
                       f"({lopo['held_out_rms_mm']:.3g} mm against {lopo['nominal_rms_mm']:.3g}"
                       " mm)")
    notes = [planes["why"]] if planes.get("dropped_rows") else []
    if lopo and lopo["worse_than_nominal"] and shown_better:
        notes.append(f"placement(s) {', '.join(lopo['worse_than_nominal'])}: predicted worse "
                     "by the fit without them than by the nominal: "
                     + more_data_advice(result.data))
    new = (result.validation or {}).get("new_poses") or {}
    if not lopo and result.free_names and result.validation is not None:
        notes.append(holdout_note(result.data, result.method,
                                  new.get("predicted_rms_mm") is not None))
    return {"predicted_better": predicted_better, "shown_better": shown_better,
            "writable": not reasons, "reasons": reasons, "notes": notes}
