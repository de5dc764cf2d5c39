"""The identification result of a fitted problem: parameters with standard deviations,
residuals before and after, outliers, identifiability at the solution, uncertainty."""

from __future__ import annotations

import math
import warnings

import numpy as np

from optcal.identify.identifiability import ABSOLUTE_FLOOR, DEFAULT_TOLERANCE, observability_indices
from optcal.identify.outcome import FitOutcome
from optcal.identify.problem import IdentificationProblem
from optcal.identify.result import (
    STATUS_NOTES,
    IdentificationResult,
    ParameterEstimate,
    data_section,
    non_convergence_message,
)
from optcal.model.params import layout_for
from optcal.model.priors import PriorSpec, tolerance_class
from optcal.model.transforms import rigid_motion_basis, rotation_to_rpy
from optcal.simulate import random_configurations

WORKSPACE_SAMPLES = 200
NOT_INFORMED = 0.9  # posterior variance above this fraction of the prior's: not informed
WEAK = 0.5  # above this fraction: weakly informed (said in the table)


def _stat(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"mean": None, "max": None}
    return {"mean": float(values.mean()), "max": float(values.max())}


def _rms(values: np.ndarray) -> float | None:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values ** 2))) if values.size else None


def _touch_number(value) -> int | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return int(v) if math.isfinite(v) else None


def position_std(J: np.ndarray, cov: np.ndarray, pos: np.ndarray | None = None
                 ) -> np.ndarray:
    """1-sigma position uncertainty (M,) mm, sqrt(trace(J C J^T)), for position Jacobians J
    (M, 3, m) w.r.t. corrections of covariance C.

    With ``pos`` (M, 3), of the positions after the best rigid alignment of the whole set
    (the rigid motion the data cannot see is projected out of J), as model errors are judged.
    """
    if len(J) == 0 or cov.size == 0:
        return np.zeros(len(J))
    if pos is not None and len(J) >= 3:
        G = rigid_motion_basis(pos).reshape(-1, 6)
        U, s, _ = np.linalg.svd(G, full_matrices=False)
        U = U[:, s > 1e-10 * max(s[0], 1.0)]
        Jf = J.reshape(-1, J.shape[-1])
        J = (Jf - U @ (U.T @ Jf)).reshape(J.shape)
    JC = np.einsum("nij,jk->nik", J, cov)
    return np.sqrt(np.maximum(np.einsum("nik,nik->n", JC, J), 0.0))


def covariance(problem: IdentificationProblem, outcome: FitOutcome, sigma: float
               ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(covariance (m, m) of the internal corrections, the eliminated information Jacobian of
    the used rows (3N', m), notes): Gauss-Newton, with the prior's precision."""
    used = outcome.weights > 0
    A = problem.information_jacobian(outcome.x, used)
    m = problem.n_free
    prior = problem.prior_precision / problem.scales ** 2
    info = A.T @ A + sigma ** 2 * np.diag(prior) if A.size else np.zeros((m, m))
    try:
        return sigma ** 2 * np.linalg.inv(info), A, []
    except np.linalg.LinAlgError:
        return sigma ** 2 * np.linalg.pinv(info), A, [
            "the information matrix is singular at the solution; the standard deviations use "
            "its pseudo-inverse"]


def _estimates(problem: IdentificationProblem, p_hat: np.ndarray, cov: np.ndarray
               ) -> tuple[list[ParameterEstimate], list[str]]:
    """One ParameterEstimate per parameter (display units), with what the data add to its
    prior, and a note for corrections at their bound."""
    layout = problem.layout
    ident = problem.identifiability
    delta = np.zeros(len(layout))
    delta[problem.free] = p_hat[problem.free] - problem.p0[problem.free]
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    std_full = np.full(len(layout), np.nan)
    std_full[problem.free] = std
    with np.errstate(divide="ignore"):  # prior precision 0: no prior
        prior_std = np.where(problem.prior_precision > 0, problem.scales
                             / np.sqrt(problem.prior_precision), np.inf)
    prior_full = np.full(len(layout), np.nan)
    prior_full[problem.free] = prior_std
    prior_d = layout.to_display(prior_full)
    bound_full = np.full(len(layout), np.nan)
    bound_full[problem.free] = problem.bound_internal
    nominal_d, delta_d, cal_d = (layout.to_display(v) for v in (problem.p0, delta, p_hat))
    std_d, bound_d = layout.to_display(std_full), layout.to_display(bound_full)
    units = layout.display_units()
    free_set = set(problem.free.tolist())
    out = []
    for k, name in enumerate(layout.names):
        identified = k in free_set
        out.append(ParameterEstimate(
            name=name, unit=units[k], nominal=float(nominal_d[k]),
            correction=float(delta_d[k]), calibrated=float(cal_d[k]),
            std=float(std_d[k]) if identified else None,
            status="identified" if identified else "fixed",
            reason=ident.reasons[k].value, partner=ident.partners[k],
            at_bound=bool(identified and abs(delta[k]) >= bound_full[k] * (1 - 1e-6)),
            bound=(float(-bound_d[k]), float(bound_d[k])) if identified else None,
            prior_std=float(prior_d[k]) if identified and np.isfinite(prior_d[k]) else None,
            informed=float(1.0 - (std_full[k] / prior_full[k]) ** 2)
            if identified and np.isfinite(prior_full[k]) else None))
    hit = [e.name for e in out if e.at_bound]
    notes = [f"correction(s) at their bound: {', '.join(hit)} (widen with --bound "
             "NAME=VALUE if the robot really is that far from its nominal)"] if hit else []
    return out, notes


def _better_target(problem: IdentificationProblem, x: np.ndarray, k: int, pos: np.ndarray,
                   own: float, limit: float) -> str | None:
    """The other hole of the same placement whose target row k fits much better."""
    nuisance = problem.observations.parts(problem.nuisance_of(x))
    for o, s, v in zip(problem.observations, problem.observations.spans, nuisance,
                       strict=True):
        if s.start <= k < s.stop:
            own_hole = problem.meas.hole[problem.rows[k]]
            best, best_d = None, math.inf
            for hid, c in o.alternatives(v, k - s.start).items():
                d = float(np.linalg.norm(pos - c))
                if hid != own_hole and d < best_d:
                    best, best_d = hid, d
            if best is not None and best_d < max(limit, 0.0) and best_d < 0.2 * own:
                return best
    return None


def _rows(problem: IdentificationProblem, outcome: FitOutcome, res_before, res_after
          ) -> tuple[list[dict], list[dict], list[str]]:
    """Per data row: residuals before and after, outlier flag (and a likely other hole);
    the outliers; their notes."""
    meas, x = problem.meas, outcome.x
    used = outcome.weights > 0
    n_after = np.linalg.norm(res_after, axis=1)
    n_before = np.linalg.norm(res_before, axis=1)
    limit = max(problem.options.outlier_sigma * outcome.sigma * math.sqrt(3.0), 1e-3)
    pos_after = problem.probe_points(problem.parameters_of(x))
    row_of = {int(r): k for k, r in enumerate(problem.rows)}
    rows, outliers, notes = [], [], []
    for r in range(len(meas)):
        k = row_of.get(r)
        entry = {"line": int(meas.lines[r]), "placement": str(meas.placement[r]),
                 "hole": str(meas.hole[r]), "touch": _touch_number(meas.touch[r]),
                 "residual_before_mm": None if k is None else float(n_before[k]),
                 "residual_after_mm": None if k is None else float(n_after[k]),
                 "outlier": bool(k is not None and not used[k]), "better_hole": None}
        if meas.plane[r] != "":
            entry["plane"] = str(meas.plane[r])
        if k is not None and not used[k]:
            better = _better_target(problem, x, k, pos_after[k], float(n_after[k]), limit)
            entry["better_hole"] = better
            outliers.append({"line": entry["line"], "placement": entry["placement"],
                             "hole": entry["hole"], "touch": entry["touch"],
                             "residual_mm": float(n_after[k]), "better_hole": better})
            what = (f"hole {entry['hole']}" if entry["hole"] else
                    f"plane {entry['plane']}" if entry.get("plane") else "measured point")
            msg = (f"line {entry['line']} (placement {entry['placement']}, {what}) is "
                   f"{n_after[k]:.3f} mm off its target: flagged as an outlier and excluded")
            if better:
                msg += f"; it fits hole {better}: probably recorded under the wrong hole"
            notes.append(msg)
        rows.append(entry)
    return rows, outliers, notes


def _uncertainty(problem: IdentificationProblem, x: np.ndarray, cov: np.ndarray,
                 used: np.ndarray, calibrated) -> dict:
    rng = np.random.default_rng(problem.options.seed)
    q_ws = random_configurations(calibrated, WORKSPACE_SAMPLES, rng)
    pos_ws, J_ws = problem.position_jacobian(x, q_ws)
    pos_pl, J_pl = problem.position_jacobian(x, problem.q[used])
    out = {"workspace_mm": _stat(position_std(J_ws, cov, pos_ws)),
           "plate_mm": _stat(position_std(J_pl, cov, pos_pl)),
           "workspace_base_frame_mm": _stat(position_std(J_ws, cov)),
           "workspace_samples": WORKSPACE_SAMPLES,
           "definition": "1 sigma of the sphere centre, sqrt(trace(J C J^T)), C the "
                         "Gauss-Newton covariance of the corrections, J with the rigid "
                         "motion of the region projected out (positions after the best "
                         "rigid alignment, as errors are judged); workspace: random "
                         "configurations within the limits; near the data: the used rows' "
                         "configurations; the prior's spread: C the prior's covariance of the "
                         "same parameters, the spread it assumes for a robot of its "
                         "tolerance class before any data"}
    prior = problem.prior_precision
    opts = problem.options
    cls = tolerance_class(opts.prior_class) if opts.prior_class is not None else \
        (problem.robot.prior or PriorSpec()).tolerance
    out["prior_class"] = cls.value
    if np.all(prior > 0):  # the nominal's expected error, by the prior
        C0 = np.diag((problem.scales ** 2) / prior)
        out["prior_workspace_mm"] = _stat(position_std(J_ws, C0, pos_ws))
        out["prior_plate_mm"] = _stat(position_std(J_pl, C0, pos_pl))
    return out


def fitted_poses(problem: IdentificationProblem, x: np.ndarray) -> tuple[dict, ...]:
    """The fitted pose in the world of every plate placement and instrument set-up (the
    frame's position, mm, and rpy, deg: R = Rz(y) Ry(p) Rx(r))."""
    out = []
    nouns = {"set-up": "instrument set-up", "placement": "plate placement"}
    for o, v in zip(problem.observations, problem.observations.parts(problem.nuisance_of(x)),
                    strict=True):
        for name, R, t in o.frame_poses(v):
            out.append({"placement": name, "kind": nouns.get(o.holdout_unit, o.holdout_unit),
                        "rows": int(np.sum(o.placement == name)), "xyz_mm": [float(c) for c in t],
                        "rpy_deg": [math.degrees(a) for a in rotation_to_rpy(R)]})
    return tuple(out)


def _solver_section(outcome: FitOutcome, total_time_s: float) -> dict:
    stages = outcome.stages
    solver = {"name": outcome.solver_name, "status": stages[-1].status,
              "success": all(s.success for s in stages),
              "iterations": int(sum(s.iterations for s in stages)),
              "time_s": float(sum(s.time_s for s in stages)),
              "total_time_s": float(total_time_s), "refits": int(outcome.refits),
              "stages": [{"status": s.status, "iterations": s.iterations, "time_s": s.time_s,
                          "objective": s.objective} for s in stages]}
    if outcome.choice:
        solver["choice"] = outcome.choice
    if solver["status"] in STATUS_NOTES:
        solver["status_note"] = STATUS_NOTES[solver["status"]]
    return solver


def _identifiability_section(problem: IdentificationProblem, A: np.ndarray, n_used: int
                             ) -> tuple[dict, list[str]]:
    """The identifiability figures, its rank checked again at the solution (the numerical
    rank of the free, nuisance-eliminated, column-scaled Jacobian of the covariance; the
    same tolerances as ``optcal.identify.identifiability``)."""
    ident, layout = problem.identifiability, problem.layout
    sv_free = np.linalg.svd(A * ident.scales[problem.free], compute_uv=False) \
        if A.size else np.zeros(0)
    opts = problem.options
    tol = DEFAULT_TOLERANCE if opts.rank_tolerance is None else float(opts.rank_tolerance)
    rank = int(np.sum(sv_free > max(tol * sv_free[0], ABSOLUTE_FLOOR))) if sv_free.size else 0
    notes = [] if rank == ident.rank else [
        f"the rank at the solution ({rank}) differs from the rank at the perturbed nominal "
        f"({ident.rank})"]
    section = {"rank": int(ident.rank), "n_parameters": len(layout),
               "tolerance": float(ident.tolerance),
               "singular_values": [float(v) for v in ident.singular_values],
               "scale_observable": bool(ident.scale_observable),
               "observability": observability_indices(sv_free, n_used),
               "rank_at_solution": rank,
               "column_length_mm": float(1.0 / ident.scales[0])
               if layout.is_angle()[0] else None,
               "observations": [{"kind": o.kind, "groups": o.n_groups, "rows": len(o)}
                                for o in problem.observations]}
    return section, notes


def assemble_result(problem: IdentificationProblem, outcome: FitOutcome,
                    total_time_s: float = 0.0) -> IdentificationResult:
    """The IdentificationResult of a fitted problem."""
    robot, meas, opts = problem.robot, problem.meas, problem.options
    layout = problem.layout
    notes = list(problem.warnings)
    x = outcome.x
    p_hat = problem.parameters_of(x)
    calibrated = robot.with_parameters(p_hat)
    used = outcome.weights > 0
    res_after, res_before = problem.residuals(x), problem.residuals(problem.x0)
    n_after, n_before = (np.linalg.norm(r, axis=1) for r in (res_after, res_before))
    dof = problem.noise_dof(int(used.sum()), used)
    sigma = math.sqrt(float(np.sum(res_after[used] ** 2)) / dof)
    cov, A, cov_notes = covariance(problem, outcome, sigma)
    estimates, bound_notes = _estimates(problem, p_hat, cov)
    touch_rows, outliers, outlier_notes = _rows(problem, outcome, res_before, res_after)
    ident, ident_notes = _identifiability_section(problem, A, int(used.sum()))
    solver = _solver_section(outcome, total_time_s)
    notes += cov_notes + ident_notes + bound_notes + outlier_notes
    unconverged = non_convergence_message(solver)
    if unconverged:
        notes.insert(0, unconverged)
    for w in notes:
        warnings.warn(w, stacklevel=3)
    fit = {"loss": opts.loss.value, "noise_sigma_mm": sigma,
           "robust_sigma_mm": float(outcome.sigma), "loss_scale_mm": float(outcome.loss_scale),
           "dof": int(dof), "rms_before_mm": _rms(n_before[used]),
           "rms_after_mm": _rms(n_after[used]),
           "max_after_mm": float(n_after[used].max()) if used.any() else None,
           "n_used": int(used.sum()), "n_outliers": len(outliers),
           "n_used_orientation_rows": int(np.sum(used & ~problem.observations.position_rows())),
           "prior_scales": outcome.prior_scales}
    data = data_section(meas, problem.rows, problem.dropped_holes)
    plate = None if problem.plate is None else {
        "file": getattr(problem.plate, "file", None) or problem.plate.name,
        "used_pattern": any(o.uses_hole_pattern for o in problem.observations)}
    return IdentificationResult(
        robot=calibrated, nominal=robot, parameters=tuple(estimates),
        free_names=tuple(layout.names[k] for k in problem.free), covariance=cov,
        method=opts.method.value, robot_info={"name": robot.name, "file": None},
        data=data, plate=plate, identifiability=ident, fit=fit, touches=tuple(touch_rows),
        outliers=tuple(outliers), validation=None,
        uncertainty=_uncertainty(problem, x, cov, used, calibrated), truth=None,
        solver=solver, warnings=tuple(dict.fromkeys(notes)), poses=fitted_poses(problem, x),
        fit_state=(problem, outcome))


def unchanged_result(robot, meas, plate, opts, reason: str) -> IdentificationResult:
    """The result of data that can calibrate nothing: the nominal model unchanged, every
    parameter fixed with ``reason``, which the warnings and the table say."""
    layout = layout_for(robot.n_joints)
    nominal_d = layout.to_display(robot.parameters())
    units = layout.display_units()
    estimates = tuple(ParameterEstimate(
        name=n, unit=units[k], nominal=float(nominal_d[k]), correction=0.0,
        calibrated=float(nominal_d[k]), std=None, status="fixed",
        reason="not informed by these data (stays at its prior)", partner=None,
        at_bound=False, bound=None) for k, n in enumerate(layout.names))
    note = f"nothing calibrated, the model is unchanged: {reason}"
    warnings.warn(note, stacklevel=3)
    return IdentificationResult(
        robot=robot, nominal=robot, parameters=estimates, free_names=(),
        covariance=np.zeros((0, 0)), method=opts.method.value,
        robot_info={"name": robot.name, "file": None},
        data=data_section(meas),
        plate=None if plate is None else {"file": getattr(plate, "file", None) or plate.name,
                                          "used_pattern": False},
        identifiability={"rank": 0, "n_parameters": len(layout), "tolerance": 0.0,
                         "singular_values": [], "scale_observable": False,
                         "observability": observability_indices(np.zeros(0), len(meas))},
        fit={"loss": opts.loss.value, "noise_sigma_mm": None, "rms_before_mm": None,
             "rms_after_mm": None, "max_after_mm": None, "n_used": 0, "n_outliers": 0},
        touches=(), outliers=(), validation=None, uncertainty={}, truth=None,
        solver={"name": "none", "status": "nothing to identify", "success": True,
                "iterations": 0, "time_s": 0.0, "refits": 0, "unchanged": reason},
        warnings=(note,))
