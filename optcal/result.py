"""The identification result: a frozen record that checks, prints and serialises itself.

``IdentificationResult.to_dict()`` is schema B of the engineers' interfaces (written by
``optcal identify --json``, read by ``optcal report``): values for people, lengths in mm and
angles in deg. ``from_dict`` reads it back. ``assemble_result`` builds it from a fitted
``optcal.identify.IdentificationProblem``.
"""

from __future__ import annotations

import datetime as _dt
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from optcal import __version__
from optcal.identifiability import (
    ABSOLUTE_FLOOR,
    DEFAULT_TOLERANCE,
    Reason,
    column_scales,
    eliminate_poses,
    observability_indices,
)
from optcal.params import layout_for
from optcal.robot import Robot, robot_from_dict, robot_to_dict
from optcal.simulate import random_configurations

WORKSPACE_SAMPLES = 200


# What an IPOPT status that is not plain success means for a calibration.
STATUS_NOTES = {
    "Solved_To_Acceptable_Level": "converged: for 2 iterations IPOPT's optimality error "
    "stayed below 1e-6 and the objective changed by less than 1e-14 (relative), before its "
    "strict tolerance (default 1e-10) was met; typical when the Gauss-Newton stages had "
    "already reached the optimum",
}


@dataclass(frozen=True)
class ParameterEstimate:
    """One parameter in display units (mm, deg)."""

    name: str
    unit: str
    nominal: float
    correction: float
    calibrated: float
    std: float | None
    status: str  # "identified" | "fixed"
    reason: str
    partner: str | None
    at_bound: bool
    bound: tuple[float, float] | None

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "nominal": self.nominal,
                "correction": self.correction, "calibrated": self.calibrated, "std": self.std,
                "status": self.status, "reason": self.reason, "partner": self.partner,
                "at_bound": self.at_bound,
                "bound": None if self.bound is None else list(self.bound)}

    @classmethod
    def from_dict(cls, d: dict) -> ParameterEstimate:
        b = d.get("bound")
        return cls(name=d["name"], unit=d["unit"], nominal=d["nominal"],
                   correction=d["correction"], calibrated=d["calibrated"], std=d.get("std"),
                   status=d["status"], reason=d["reason"], partner=d.get("partner"),
                   at_bound=bool(d.get("at_bound", False)),
                   bound=None if b is None else (float(b[0]), float(b[1])))


@dataclass(frozen=True)
class IdentificationResult:
    """Everything an identification found (schema B via ``to_dict``).

    ``robot`` is the calibrated robot, ``nominal`` the model it started from; ``parameters``
    one ``ParameterEstimate`` per parameter of the full vector; ``covariance`` (m, m) of the
    identified corrections in internal units (mm, rad) in the order of ``free_names``.
    The other fields are the plain sections of schema B.
    """

    robot: Robot
    nominal: Robot
    parameters: tuple[ParameterEstimate, ...]
    free_names: tuple[str, ...]
    covariance: np.ndarray
    method: str
    robot_info: dict
    data: dict
    plate: dict | None
    identifiability: dict
    fit: dict
    touches: tuple[dict, ...]
    outliers: tuple[dict, ...]
    validation: dict | None
    uncertainty: dict
    truth: dict | None
    solver: dict
    warnings: tuple[str, ...]
    created: str = field(default_factory=lambda: _now())
    fit_state: Any = field(default=None, compare=False, repr=False)  # (problem, outcome)

    # ----------------------------------------------------------------- status
    @property
    def success(self) -> bool:
        return bool(self.solver.get("success"))

    def is_success(self) -> bool:
        """The solver converged (every stage)."""
        return self.success

    @property
    def status(self) -> str:
        return str(self.solver.get("status"))

    @property
    def scale_observable(self) -> bool:
        return bool(self.identifiability.get("scale_observable"))

    def at_bound(self) -> tuple[str, ...]:
        """Names of corrections that ended at their bound."""
        return tuple(p.name for p in self.parameters if p.at_bound)

    def parameter(self, name: str) -> ParameterEstimate:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def with_sections(self, **sections) -> IdentificationResult:
        """A copy with some sections replaced (validation, truth, warnings, ...)."""
        from dataclasses import replace

        return replace(self, **sections)

    # ----------------------------------------------------------------- serialising
    def to_dict(self) -> dict:
        """Schema B (mm, deg), plus ``calibrated_robot`` (the robot file's mapping)."""
        from optcal.io_utils import to_plain

        return to_plain({
            "optcal_version": __version__, "created": self.created,
            "robot": self.robot_info, "data": self.data, "method": self.method,
            "plate": self.plate,
            "parameters": [p.to_dict() for p in self.parameters],
            "identifiability": self.identifiability, "fit": self.fit,
            "touches": list(self.touches), "outliers": list(self.outliers),
            "validation": self.validation, "uncertainty": self.uncertainty,
            "truth": self.truth, "solver": self.solver, "warnings": list(self.warnings),
            "free_parameters": list(self.free_names),
            "covariance": np.asarray(self.covariance).tolist(),
            "calibrated_robot": robot_to_dict(self.robot, calibration={}),
        })

    @classmethod
    def from_dict(cls, d: dict) -> IdentificationResult:
        """Read back ``to_dict()`` output (the calibrated and nominal robots included)."""
        doc = dict(d["calibrated_robot"])
        doc.pop("calibration", None)
        robot = robot_from_dict(doc, file="<result>")
        params = tuple(ParameterEstimate.from_dict(p) for p in d["parameters"])
        layout = layout_for(robot.n_joints)
        nominal_vec = np.array([math.radians(p.nominal) if p.unit == "deg" else p.nominal
                                for p in params])
        if len(nominal_vec) != len(layout):
            raise ValueError("the result's parameter list does not match its robot")
        return cls(robot=robot, nominal=robot.with_parameters(nominal_vec), parameters=params,
                   free_names=tuple(d.get("free_parameters", ())),
                   covariance=np.array(d.get("covariance", []), dtype=float),
                   method=d["method"], robot_info=d["robot"], data=d["data"],
                   plate=d.get("plate"), identifiability=d["identifiability"], fit=d["fit"],
                   touches=tuple(d.get("touches", ())), outliers=tuple(d.get("outliers", ())),
                   validation=d.get("validation"), uncertainty=d.get("uncertainty", {}),
                   truth=d.get("truth"), solver=d["solver"],
                   warnings=tuple(d.get("warnings", ())), created=d.get("created", ""))

    def calibration_section(self) -> dict:
        """The ``calibration:`` mapping of the calibrated robot file."""
        return {
            "dataset": self.data.get("file"), "date": self.created, "method": self.method,
            "optcal_version": __version__,
            "plate": None if self.plate is None else self.plate.get("file"),
            "fit": {k: self.fit.get(k) for k in ("loss", "noise_sigma_mm", "rms_before_mm",
                                                  "rms_after_mm", "max_after_mm", "n_used")},
            "scale_observable": self.scale_observable,
            "solver": {k: self.solver.get(k) for k in ("name", "status", "success",
                                                       "iterations")},
            "parameters": {p.name: {"correction": p.correction, "std": p.std,
                                    "unit": p.unit} for p in self.parameters
                           if p.status == "identified"},
            "fixed": {p.name: p.reason + (f" ({p.partner})" if p.partner else "")
                      for p in self.parameters if p.status != "identified"},
            "outliers": [{"line": o["line"], "hole": o["hole"]} for o in self.outliers],
            "warnings": list(self.warnings),
        }

    # ----------------------------------------------------------------- printing
    def table(self) -> str:
        """A readable summary for the terminal."""
        f, s = self.fit, self.solver
        lines = [f"identification of '{self.robot_info.get('name')}' from "
                 f"{self.data.get('touches')} touches of {self.data.get('holes')} holes "
                 f"(method {self.method}, solver {s.get('name')}: {s.get('status')}, "
                 f"{s.get('iterations')} iterations, {1e3 * float(s.get('time_s', 0)):.1f} ms)"]
        note = s.get("status_note") or STATUS_NOTES.get(str(s.get("status")))
        if note:
            lines.append(f"solver status: {note}")
        if f:
            what = f.get("residual", "touch residuals")
            lines.append(f"{what} RMS {_num(f.get('rms_before_mm'))} mm -> "
                         f"{_num(f.get('rms_after_mm'))} mm (max {_num(f.get('max_after_mm'))}),"
                         f" noise {_num(f.get('noise_sigma_mm'))} mm per axis, "
                         f"{f.get('n_used')} touches used, loss {f.get('loss')}")
        ident = self.identifiability
        lines.append(f"identified {len(self.free_names)} of {ident.get('n_parameters')} "
                     f"parameters (rank {ident.get('rank')}); scale "
                     f"{'observable' if self.scale_observable else 'NOT observable'}")
        lines.append(f"{'parameter':<11}{'unit':<5}{'nominal':>12}{'correction':>13}"
                     f"{'std':>11}{'calibrated':>13}  status")
        for p in self.parameters:
            if p.status == "identified":
                std = "" if p.std is None else f"{p.std:11.5f}"
                flag = " AT BOUND" if p.at_bound else ""
                lines.append(f"{p.name:<11}{p.unit:<5}{p.nominal:12.5f}{p.correction:13.6f}"
                             f"{std:>11}{p.calibrated:13.5f}  identified{flag}")
        fixed = [p for p in self.parameters if p.status != "identified"]
        by_reason: dict[str, list[str]] = {}
        for p in fixed:
            by_reason.setdefault(p.reason, []).append(
                p.name + (f"({p.partner})" if p.partner else ""))
        for reason, names in by_reason.items():
            lines.append(f"fixed, {reason}: {', '.join(names)}")
        u = self.uncertainty or {}
        if u.get("workspace_mm"):
            lines.append(f"predicted 1-sigma position uncertainty: workspace mean "
                         f"{u['workspace_mm']['mean']:.4f} max {u['workspace_mm']['max']:.4f}"
                         f" mm; plate region mean {u['plate_mm']['mean']:.4f} max "
                         f"{u['plate_mm']['max']:.4f} mm")
        v = self.validation
        if v and v.get("pairs") and v.get("summary"):
            sm = v["summary"]
            lines.append(f"hole spacing error (3rd touch): before mean "
                         f"{sm['before_third']['mean']:.4f} max {sm['before_third']['max']:.4f}"
                         f" mm, after mean {sm['after_third']['mean']:.4f} max "
                         f"{sm['after_third']['max']:.4f} mm")
            if sm.get("leave_one_out_after") and sm["leave_one_out_after"].get("mean") \
                    is not None:
                lo = sm["leave_one_out_after"]
                lines.append(f"  leave one hole out: mean {lo['mean']:.4f} max "
                             f"{lo['max']:.4f} mm")
        if self.truth:
            t = self.truth
            lines.append(f"against the truth ({t.get('region')}, after rigid alignment): "
                         f"nominal RMS {t['nominal']['rms_mm']:.4f} mm, model RMS "
                         f"{t['model']['rms_mm']:.6f} mm (max {t['model']['max_mm']:.6f})")
        for o in self.outliers:
            extra = (f", probably recorded under the wrong hole (fits hole "
                     f"{o['better_hole']})" if o.get("better_hole") else "")
            lines.append(f"outlier: line {o['line']} (placement {o['placement']}, hole "
                         f"{o['hole']}, touch {o['touch']}) {o['residual_mm']:.4f} mm off, "
                         f"excluded{extra}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    __str__ = table


def _num(value, digits: int = 4) -> str:
    """A number for the table, or '-' when there is none."""
    if value is None or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _display(layout, values: np.ndarray) -> np.ndarray:
    return layout.to_display(np.asarray(values, dtype=float))


def _stat(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return {"mean": None, "max": None}
    return {"mean": float(values.mean()), "max": float(values.max())}


def position_jacobian(problem, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sphere positions (M, 3) and their Jacobian (M, 3, m) w.r.t. the internal corrections of
    the free parameters, at NLP variables x and configurations q (one mapped call)."""
    from optcal.buffered import buffered
    from optcal.identify import touch_functions_for

    m = len(problem.free)
    fun = touch_functions_for(problem)["res_jac_t"]
    pos, JT = buffered(fun, len(q))(q, np.asarray(x)[:m], np.zeros((len(q), 3)))
    return pos, JT.reshape(len(q), 3, m) / problem.scales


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
        J = eliminate_poses(J, np.zeros(len(J), dtype=int), pos)
    JC = np.einsum("nij,jk->nik", J, cov)
    return np.sqrt(np.maximum(np.einsum("nik,nik->n", JC, J), 0.0))


def _better_hole(problem, x, k: int, pos: np.ndarray, own: float, limit: float
                 ) -> str | None:
    """The hole of the same placement whose point the touch k fits much better."""
    placement = problem.meas.placement[problem.rows[k]]
    own_hole = problem.meas.hole[problem.rows[k]]
    candidates: dict[str, np.ndarray] = {}
    if problem.uses_plate:
        kk = problem.placements.index(placement)
        R, t = problem.placement_pose(x, kk)
        for hid, c in zip(problem.plate.hole_ids, problem.plate.seated_points_plate(),
                          strict=True):
            candidates[hid] = R @ c + t
    else:
        points = np.asarray(x[len(problem.free):]).reshape(-1, 3)
        for g, (pl, hid) in enumerate(problem.hole_keys):
            if pl == placement:
                candidates[hid] = points[g]
    best, best_d = None, math.inf
    for hid, c in candidates.items():
        if hid == own_hole:
            continue
        d = float(np.linalg.norm(pos - c))
        if d < best_d:
            best, best_d = hid, d
    if best is not None and best_d < max(limit, 0.0) and best_d < 0.2 * own:
        return best
    return None


def assemble_result(problem, outcome, total_time_s: float = 0.0) -> IdentificationResult:
    """Build the IdentificationResult of a fitted problem (``optcal.identify``)."""
    from optcal.identify import information_jacobian, noise_dof

    robot, meas, opts = problem.robot, problem.meas, problem.options
    layout = layout_for(robot.n_joints)
    notes = list(problem.warnings)
    x = outcome.x
    p_hat = problem.parameters_of(x)
    calibrated = robot.with_parameters(p_hat)
    ident = problem.identifiability
    m = len(problem.free)
    used = outcome.weights > 0
    # residuals
    res_after = problem.residuals(x)
    res_before = problem.residuals(problem.x0)
    n_after = np.linalg.norm(res_after, axis=1)
    n_before = np.linalg.norm(res_before, axis=1)
    dof = noise_dof(problem, int(used.sum()))
    sigma = math.sqrt(float(np.sum(res_after[used] ** 2)) / dof)
    # covariance of the corrections (Gauss-Newton, internal units)
    A = information_jacobian(problem, x, np.flatnonzero(used))
    scales = problem.scales
    prior_int = problem.prior_precision / scales ** 2
    info = A.T @ A + (sigma ** 2) * np.diag(prior_int) if A.size else np.zeros((m, m))
    try:
        cov = sigma ** 2 * np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = sigma ** 2 * np.linalg.pinv(info)
        notes.append("the information matrix is singular at the solution; the standard "
                     "deviations use its pseudo-inverse")
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    # identifiability checked again at the solution: the numerical rank of the free,
    # nuisance-eliminated, column-scaled Jacobian of the covariance above (the same
    # tolerances as optcal.identifiability; no second full analysis)
    sv_free = np.linalg.svd(A * column_scales(robot)[problem.free], compute_uv=False) \
        if A.size else np.zeros(0)
    tol = DEFAULT_TOLERANCE if opts.rank_tolerance is None else float(opts.rank_tolerance)
    rank_at_solution = int(np.sum(sv_free > max(tol * sv_free[0], ABSOLUTE_FLOOR))) \
        if sv_free.size else 0
    if rank_at_solution != ident.rank:
        notes.append(f"the rank at the solution ({rank_at_solution}) differs from the rank "
                     f"at the perturbed nominal ({ident.rank})")
    # parameters
    delta = np.zeros(len(layout))
    delta[problem.free] = p_hat[problem.free] - problem.p0[problem.free]
    nominal_d, delta_d = _display(layout, problem.p0), _display(layout, delta)
    cal_d = _display(layout, p_hat)
    std_full = np.full(len(layout), np.nan)
    std_full[problem.free] = std
    std_d = _display(layout, std_full)
    bound_full = np.full(len(layout), np.nan)
    bound_full[problem.free] = problem.bound_internal
    bound_d = _display(layout, bound_full)
    units = layout.display_units()
    free_set = set(problem.free.tolist())
    estimates = []
    for k, name in enumerate(layout.names):
        identified = k in free_set
        at_b = bool(identified and abs(delta[k]) >= bound_full[k] * (1 - 1e-6))
        estimates.append(ParameterEstimate(
            name=name, unit=units[k], nominal=float(nominal_d[k]),
            correction=float(delta_d[k]), calibrated=float(cal_d[k]),
            std=float(std_d[k]) if identified else None,
            status="identified" if identified else "fixed",
            reason=ident.reasons[k].value if not identified or
            ident.reasons[k] is Reason.IDENTIFIED else ident.reasons[k].value,
            partner=ident.partners[k], at_bound=at_b,
            bound=(float(-bound_d[k]), float(bound_d[k])) if identified else None))
    hit = [e.name for e in estimates if e.at_bound]
    if hit:
        notes.append(f"correction(s) at their bound: {', '.join(hit)} (widen with --bound "
                     "NAME=VALUE if the robot really is that far from its nominal)")
    # touches and outliers
    limit = max(opts.outlier_sigma * outcome.sigma * math.sqrt(3.0), 1e-3)
    pos_after = res_after + problem.points_of(x)
    touch_rows = []
    outliers = []
    row_of = {int(r): k for k, r in enumerate(problem.rows)}
    for r in range(len(meas)):
        k = row_of.get(r)
        entry = {"line": int(meas.lines[r]), "placement": str(meas.placement[r]),
                 "hole": str(meas.hole[r]), "touch": _touch_number(meas.touch[r]),
                 "residual_before_mm": None if k is None else float(n_before[k]),
                 "residual_after_mm": None if k is None else float(n_after[k]),
                 "outlier": bool(k is not None and not used[k]), "better_hole": None}
        if k is not None and not used[k]:
            better = _better_hole(problem, x, k, pos_after[k], float(n_after[k]), limit)
            entry["better_hole"] = better
            outliers.append({"line": entry["line"], "placement": entry["placement"],
                             "hole": entry["hole"], "touch": entry["touch"],
                             "residual_mm": float(n_after[k]), "better_hole": better})
        touch_rows.append(entry)
    for o in outliers:
        msg = (f"line {o['line']} (placement {o['placement']}, hole {o['hole']}) is "
               f"{o['residual_mm']:.3f} mm off its hole: flagged as an outlier and excluded")
        if o["better_hole"]:
            msg += f"; it fits hole {o['better_hole']}: probably recorded under the wrong hole"
        notes.append(msg)
    # uncertainty
    rng = np.random.default_rng(opts.seed)
    q_ws = random_configurations(calibrated, WORKSPACE_SAMPLES, rng)
    pos_ws, J_ws = position_jacobian(problem, x, q_ws)
    pos_pl, J_pl = position_jacobian(problem, x, problem.q[used])
    u_ws = position_std(J_ws, cov, pos_ws)
    u_pl = position_std(J_pl, cov, pos_pl)
    u_ws_base = position_std(J_ws, cov)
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
    if not solver["success"]:
        notes.append(f"the solver did not converge ({solver['status']})")
    for w in notes:
        warnings.warn(w, stacklevel=3)
    ident_dict = {"rank": int(ident.rank), "n_parameters": len(layout),
                  "tolerance": float(ident.tolerance),
                  "singular_values": [float(v) for v in ident.singular_values],
                  "scale_observable": bool(ident.scale_observable),
                  "observability": observability_indices(sv_free, int(used.sum())),
                  "rank_at_solution": rank_at_solution,
                  "column_length_mm": float(1.0 / column_scales(robot)[0])
                  if layout.is_angle()[0] else None}
    fit = {"loss": opts.loss.value, "noise_sigma_mm": sigma,
           "robust_sigma_mm": float(outcome.sigma), "loss_scale_mm": float(outcome.loss_scale),
           "dof": int(dof),
           "rms_before_mm": _rms(n_before[used]), "rms_after_mm": _rms(n_after[used]),
           "max_after_mm": float(n_after[used].max()) if used.any() else None,
           "n_used": int(used.sum()), "n_outliers": len(outliers)}
    holes = len(problem.hole_keys)
    data = {"file": meas.file, "touches": int(len(meas)), "holes": holes,
            "placements": list(problem.placements),
            "dropped_holes": [dict(d) for d in problem.dropped_holes]}
    plate = None if problem.plate is None else {"file": getattr(problem.plate, "file", None)
                                                or problem.plate.name, "used_pattern": True}
    return IdentificationResult(
        robot=calibrated, nominal=robot, parameters=tuple(estimates),
        free_names=tuple(layout.names[k] for k in problem.free), covariance=cov,
        method=opts.method.value, robot_info={"name": robot.name, "file": None},
        data=data, plate=plate, identifiability=ident_dict, fit=fit,
        touches=tuple(touch_rows), outliers=tuple(outliers), validation=None,
        uncertainty={"workspace_mm": _stat(u_ws), "plate_mm": _stat(u_pl),
                     "workspace_base_frame_mm": _stat(u_ws_base),
                     "workspace_samples": WORKSPACE_SAMPLES,
                     "definition": "1 sigma of the sphere centre, sqrt(trace(J C J^T)), C the "
                                   "Gauss-Newton covariance of the corrections, J with the "
                                   "rigid motion of the region projected out (positions "
                                   "after the best rigid alignment, as errors are judged); "
                                   "workspace: random configurations within the limits; "
                                   "plate: the used touches' configurations"},
        truth=None, solver=solver, warnings=tuple(dict.fromkeys(notes)),
        fit_state=(problem, outcome))


def _rms(values: np.ndarray) -> float | None:
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values ** 2))) if values.size else None


def _touch_number(value) -> int | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return int(v) if math.isfinite(v) else None


def paper_result(robot: Robot, meas, plate, options) -> IdentificationResult:
    """The seed paper's one-step method as an IdentificationResult (``--method paper``)."""
    import time

    from optcal.paper_method import identify_paper

    t0 = time.perf_counter()
    paper = identify_paper(robot, meas)
    elapsed = time.perf_counter() - t0
    layout = layout_for(robot.n_joints)
    p0, p1 = robot.parameters(), paper.robot.parameters()
    units = layout.display_units()
    solved = set(paper.names)
    nominal_d, cal_d = _display(layout, p0), _display(layout, p1)
    estimates = tuple(ParameterEstimate(
        name=n, unit=units[k], nominal=float(nominal_d[k]),
        correction=float(cal_d[k] - nominal_d[k]), calibrated=float(cal_d[k]), std=None,
        status="identified" if n in solved else "fixed",
        reason="identified" if n in solved else "not in the paper's parameter set",
        partner=None, at_bound=False, bound=None) for k, n in enumerate(layout.names))
    notes = [f"the paper's method: one linear least-squares step on consecutive-touch "
             f"differences (rank {paper.rank} of {paper.n_parameters}); no bounds, no "
             "outlier handling, no uncertainty"]
    if plate is not None:
        notes.append("the paper's method does not use the plate pattern (only the "
                     "consecutive-touch differences)")
    if not robot.has_prismatic:
        notes.append("without a length reference the overall scale is not observable by the "
                     "paper's equations: its minimum-norm step may shrink the robot")
    return IdentificationResult(
        robot=paper.robot, nominal=robot, parameters=estimates, free_names=tuple(paper.names),
        covariance=np.zeros((0, 0)), method="paper",
        robot_info={"name": robot.name, "file": None},
        data={"file": meas.file, "touches": int(len(meas)),
              "holes": len(meas.groups()), "placements": meas.placements(),
              "dropped_holes": [{"placement": a, "hole": b, "reason": "touched once"}
                                for a, b in paper.dropped_holes]},
        plate=None, identifiability={"rank": int(paper.rank),
                                     "n_parameters": len(layout), "tolerance": paper.rcond,
                                     "singular_values": [float(s) for s in
                                                         paper.singular_values],
                                     "scale_observable": bool(robot.has_prismatic),
                                     "observability": observability_indices(
                                         paper.singular_values, len(meas))},
        fit={"loss": "squared", "noise_sigma_mm": None,
             "rms_before_mm": paper.rms_before_mm, "rms_after_mm": paper.rms_after_mm,
             "max_after_mm": None, "n_used": int(len(meas)),
             "residual": "consecutive-touch differences"},
        touches=(), outliers=(), validation=None, uncertainty={}, truth=None,
        solver={"name": "paper (numpy lstsq)", "status": "one step", "success": True,
                "iterations": 1, "time_s": elapsed, "refits": 0},
        warnings=tuple(notes))


def result_to_json(result: IdentificationResult) -> str:
    import json

    return json.dumps(result.to_dict(), indent=1, allow_nan=True) + "\n"
