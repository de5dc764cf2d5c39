"""The identification result: a frozen record that checks, prints and serialises itself.

``IdentificationResult.to_dict()`` is the result document written by ``optcal identify
--json`` and read by ``optcal report``: values for people, lengths in mm and angles in deg.
``from_dict`` reads it back. ``optcal.identify.assemble`` builds it from a fitted problem.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from optcal import __version__
from optcal.exceptions import DataError, ModelError
from optcal.files.io_utils import file_sha256, to_plain
from optcal.model.robot import Robot, robot_from_dict, robot_to_dict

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
    prior_std: float | None = None  # the prior's 1-sigma (None: no prior)
    informed: float | None = None  # 1 - posterior / prior variance: what the data add

    def to_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "nominal": self.nominal,
                "correction": self.correction, "calibrated": self.calibrated, "std": self.std,
                "status": self.status, "reason": self.reason, "partner": self.partner,
                "at_bound": self.at_bound,
                "bound": None if self.bound is None else list(self.bound),
                "prior_std": self.prior_std, "informed": self.informed}

    @classmethod
    def from_dict(cls, d: dict) -> ParameterEstimate:
        b = d.get("bound")
        return cls(name=d["name"], unit=d["unit"], nominal=d["nominal"],
                   correction=d["correction"], calibrated=d["calibrated"], std=d.get("std"),
                   status=d["status"], reason=d["reason"], partner=d.get("partner"),
                   at_bound=bool(d.get("at_bound", False)),
                   bound=None if b is None else (float(b[0]), float(b[1])),
                   prior_std=d.get("prior_std"), informed=d.get("informed"))


@dataclass(frozen=True)
class IdentificationResult:
    """Everything an identification found (the result document via ``to_dict``).

    ``robot`` is the calibrated robot, ``nominal`` the model it started from; ``parameters``
    one ``ParameterEstimate`` per parameter of the full vector; ``covariance`` (m, m) of the
    identified corrections in internal units (mm, rad) in the order of ``free_names``.
    The other fields are the plain sections of the result document.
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
    assessment: dict | None = None  # optcal.identify.checks.assess: written or not, why
    poses: tuple[dict, ...] = ()  # the fitted pose of every plate placement / set-up
    created: str = field(default_factory=lambda: _now())
    fit_state: Any = field(default=None, compare=False, repr=False)  # (problem, outcome)

    # ----------------------------------------------------------------- status
    @property
    def writable(self) -> bool:
        """Whether the calibrated model should be written (``assessment``): not when the
        data do not fit the robot file, nor when the model is predicted or shown worse than
        the nominal away from the data."""
        return bool((self.assessment or {}).get("writable", True))

    @property
    def refusal(self) -> str | None:
        """Why the model should not be written (one line), None when it should."""
        reasons = (self.assessment or {}).get("reasons") or []
        return None if self.writable else "; ".join(reasons)

    @property
    def success(self) -> bool:
        """The solver converged (every stage)."""
        return bool(self.solver.get("success"))

    @property
    def converged(self) -> bool:
        """The fit converged: the solver's success (a fit that stopped at its iteration
        limit did not)."""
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
        raise ModelError(f"unknown parameter '{name}' (known: "
                         f"{', '.join(p.name for p in self.parameters)})")

    def with_sections(self, **sections) -> IdentificationResult:
        """A copy with some sections replaced (validation, truth, warnings, ...)."""
        return replace(self, **sections)

    # ----------------------------------------------------------------- serialising
    def to_dict(self) -> dict:
        """The result document (mm, deg), with ``calibrated_robot`` (the robot file's
        mapping)."""
        doc = to_plain({
            "optcal_version": __version__, "created": self.created,
            "robot": self.robot_info, "data": self.data, "method": self.method,
            "plate": self.plate,
            "parameters": [p.to_dict() for p in self.parameters],
            "identifiability": self.identifiability, "fit": self.fit,
            "touches": [], "outliers": list(self.outliers),
            "validation": self.validation, "uncertainty": self.uncertainty,
            "truth": self.truth, "solver": self.solver, "warnings": list(self.warnings),
            "assessment": self.assessment, "converged": self.converged,
            "poses": [dict(p) for p in self.poses],
            "free_parameters": list(self.free_names),
            "covariance": np.asarray(self.covariance).tolist(),
            "calibrated_robot": robot_to_dict(self.robot, calibration={}),
        })
        doc["touches"] = [dict(t) for t in self.touches]  # plain already (many rows)
        return doc

    @classmethod
    def from_dict(cls, d: dict) -> IdentificationResult:
        """Read back ``to_dict()`` output (the calibrated and nominal robots included)."""
        try:
            doc = dict(d["calibrated_robot"])
            doc.pop("calibration", None)
            robot = robot_from_dict(doc, file="<result>")
            params = tuple(ParameterEstimate.from_dict(p) for p in d["parameters"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError("<result>", f"not an identification result ({exc})") from None
        nominal_vec = np.array([math.radians(p.nominal) if p.unit in ("deg", "deg/Nm")
                                else p.nominal for p in params])
        if len(nominal_vec) not in (len(robot.layout()), len(robot.layout(terms=True))):
            raise DataError("<result>", "the result's parameter list does not match its "
                            "robot")
        return cls(robot=robot, nominal=robot.with_parameters(nominal_vec), parameters=params,
                   free_names=tuple(d.get("free_parameters", ())),
                   covariance=np.array(d.get("covariance", []), dtype=float),
                   method=d["method"], robot_info=d["robot"], data=d["data"],
                   plate=d.get("plate"), identifiability=d["identifiability"], fit=d["fit"],
                   touches=tuple(d.get("touches", ())), outliers=tuple(d.get("outliers", ())),
                   validation=d.get("validation"), uncertainty=d.get("uncertainty", {}),
                   truth=d.get("truth"), solver=d["solver"],
                   warnings=tuple(d.get("warnings", ())), created=d.get("created", ""),
                   assessment=d.get("assessment"),
                   poses=tuple(d.get("poses") or ()))

    def calibration_section(self) -> dict:
        """The ``calibration:`` mapping of the calibrated robot file."""
        return {
            "dataset": self.data.get("file"), "dataset_sha256": file_sha256(self.data.get("file")),
            "held_out": list(self.data.get("held_out") or []),
            "date": self.created, "method": self.method,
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
            "converged": self.converged,
            "warnings": list(self.warnings),
        } | ({"unchanged": self.solver["unchanged"]} if self.solver.get("unchanged") else {})

    # ----------------------------------------------------------------- printing
    def table(self) -> str:
        """A readable summary for the terminal."""
        f, s = self.fit, self.solver
        if s.get("unchanged"):
            return "\n".join([f"WARNING: nothing calibrated, the model written is the nominal, "
                              f"unchanged: {s['unchanged']}",
                              f"identification of '{self.robot_info.get('name')}' from "
                              f"{_rows_text(self.data)}"]
                             + [f"warning: {w}" for w in self.warnings[1:]])
        lines = [f"identification of '{self.robot_info.get('name')}' from "
                 f"{_rows_text(self.data)} "
                 f"(method {self.method}, solver {s.get('name')}: {s.get('status')}, "
                 f"{s.get('iterations')} iterations, {1e3 * float(s.get('time_s', 0)):.1f} ms)"]
        note = s.get("status_note") or STATUS_NOTES.get(str(s.get("status")))
        if note:
            lines.append(f"solver status: {note}")
        if f:
            what = f.get("residual") or residual_label(self.data)
            lines.append(f"{what} RMS {_num(f.get('rms_before_mm'))} mm -> "
                         f"{_num(f.get('rms_after_mm'))} mm (max {_num(f.get('max_after_mm'))}),"
                         f" noise {_num(f.get('noise_sigma_mm'))} mm per axis, "
                         f"{used_rows_text(f)}, loss {f.get('loss')}")
        scales = (f or {}).get("prior_scales")
        if scales:
            lines.append("prior 1-sigma estimated from the data (marginal likelihood per group; "
                         "--prior-class CLASS for a fixed class): " + ", ".join(
                             f"{k} {v['sigma']:.3g} {v['unit']}"
                             + (" (not informed: kept at its start)"
                                if v["why"] != "evidence maximum" else "")
                             for k, v in scales.items()))
        terms = (f or {}).get("terms")
        if terms:
            scores = ", ".join(f"{'+'.join(c['terms']) or 'geometry'} "
                               f"{_num(c['held_out_rms_mm'])}" for c in terms["candidates"])
            lines.append(f"joint terms: {terms['reason']}"
                         + (f" (held-out RMS, mm: {scores})" if terms["candidates"] else ""))
        ident = self.identifiability
        lines.append(f"identified {len(self.free_names)} of {ident.get('n_parameters')} "
                     f"parameters (rank {ident.get('rank')}); scale "
                     f"{'observable' if self.scale_observable else 'NOT observable'}")
        lines.append(f"{'parameter':<13}{'unit':<7}{'nominal':>12}{'correction':>13}"
                     f"{'std':>11}{'calibrated':>13}  status")
        for p in self.parameters:
            if p.status == "identified":
                std = "" if p.std is None else f"{p.std:11.5f}"
                flag = " AT BOUND" if p.at_bound else ""
                lines.append(f"{p.name:<13}{p.unit:<7}{p.nominal:12.5f}{p.correction:13.6f}"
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
                         f" mm; {near_data_label(self.data)} mean "
                         f"{u['plate_mm']['mean']:.4f} max {u['plate_mm']['max']:.4f} mm")
            prior = prior_spread_text(u)
            if prior:
                lines.append(f"  for comparison, {prior}")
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
        lopo = (v or {}).get("leave_one_placement_out")
        if lopo:
            per = ", ".join(f"{p['placement']} {p['held_out_rms_mm']:.4f}"
                            for p in lopo["placements"])
            lines.append(f"{holdout_name(self.data)}: RMS {lopo['held_out_rms_mm']:.4f} mm "
                         f"(nominal {lopo['nominal_rms_mm']:.4f} mm; {per})")
        held = (v or {}).get("held_out_points")
        if held:
            lines.append(f"instrument points predicted by fits without them ({held['folds']} "
                         f"folds): RMS {held['rms_mm']:.4f} mm, max {held['max_mm']:.4f} mm "
                         f"(fitted: RMS {held['in_sample_rms_mm']:.4f} mm): "
                         f"{held_out_verdict(held)}")
        from optcal.identify.orientation_text import orientation_lines

        lines += orientation_lines(self.fit)
        for pose in self.poses:
            lines.append(pose_text(pose))
        lines += validation_lines(self.fit, v)
        if self.truth:
            t = self.truth
            lines.append(f"against the truth ({t.get('region')}, after rigid alignment): "
                         f"nominal RMS {t['nominal']['rms_mm']:.4f} mm, model RMS "
                         f"{t['model']['rms_mm']:.6f} mm (max {t['model']['max_mm']:.6f})")
        for o in self.outliers:
            extra = (f", probably recorded under the wrong hole (fits hole "
                     f"{o['better_hole']})" if o.get("better_hole") else "")
            what = f"hole {o['hole']}, touch {o['touch']}" if o.get("hole") else \
                "measured point"
            lines.append(f"outlier: line {o['line']} (placement {o['placement']}, {what}) "
                         f"{o['residual_mm']:.4f} mm off, excluded{extra}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    __str__ = table


# --------------------------------------------------------------------- the data at hand
def data_section(meas, used=None, dropped=()) -> dict:
    """The result's ``data`` section of ``meas``: counts of its rows, touches (rows without a
    measured point) and instrument points; of the rows ``used`` by the fit (indices, default
    all) the holes and the placements by kind (plate placements hold touches, instrument
    set-ups points); ``dropped`` the holes left out and why."""
    used = np.arange(len(meas)) if used is None else np.asarray(used, dtype=int)
    is_point = meas.is_point[used]
    placement = meas.placement[used]
    holes = {(meas.placement[r], meas.hole[r]) for r in used[~is_point] if meas.hole[r] != ""}
    planes = {(meas.placement[r], meas.plane[r]) for r in used[~is_point] if meas.plane[r] != ""}
    return {"file": meas.file, "rows": int(len(meas)),
            "touches": int(len(meas) - meas.is_point.sum()), "holes": len(holes),
            "plane_touches": int(np.sum(meas.is_plane)), "planes": len(planes),
            "points": int(meas.is_point.sum()),
            "placements": list(dict.fromkeys(placement.tolist())),
            "plate_placements": list(dict.fromkeys(placement[~is_point].tolist())),
            "setups": list(dict.fromkeys(placement[is_point].tolist())),
            "dropped_holes": [dict(d) for d in dropped]}


def data_kinds(data: dict) -> tuple[int, int, list[str], list[str]]:
    """(touches, points, plate placements, instrument set-ups) of a ``data`` section (also
    of results written before the section said them apart, when ``touches`` counted every
    row)."""
    points = int(data.get("points") or 0)
    if "rows" in data:
        touches = int(data.get("touches") or 0)
    else:
        touches = int(data.get("touches") or 0) - points
    placements = [str(p) for p in data.get("placements") or []]
    if "setups" in data:
        plates = [str(p) for p in data.get("plate_placements") or []]
        setups = [str(p) for p in data.get("setups") or []]
    elif points and not touches:
        plates, setups = [], placements
    else:  # touches, or both kinds without the split: every placement counted once
        plates, setups = placements, []
    return touches, points, plates, setups


def _count(n: int, one: str, many: str | None = None) -> str:
    return f"{n} {one if n == 1 else (many or one + 's')}"


def describe_data(data: dict) -> str:
    """The data at hand in words: '60 touches of 12 holes at 2 plate placements (A, B)',
    '1495 instrument points of 1 instrument set-up (T1)', or both joined by 'and'."""
    touches, points, plates, setups = data_kinds(data)
    parts = []
    if touches:
        where = f" at {_count(len(plates), 'plate placement')} ({', '.join(plates)})" \
            if plates else ""
        parts.append(f"{_count(touches, 'touch', 'touches')} of "
                     f"{_count(int(data.get('holes') or 0), 'hole')}{where}")
    if points:
        where = f" of {_count(len(setups), 'instrument set-up')} ({', '.join(setups)})" \
            if setups else ""
        parts.append(f"{_count(points, 'instrument point')}{where}")
    return " and ".join(parts) or "no rows"


def more_data_advice(data: dict) -> str:
    """What to measure next for a calibration that holds away from the data."""
    touches, points, _, _ = data_kinds(data)
    advice = []
    if touches or not points:
        advice.append("touch at more plate placements (optcal plan --placements)")
    if points:
        advice.append("measure from more instrument set-ups (optcal plan --points N "
                      "--setups K)")
    return " or ".join(advice)


def holdout_name(data: dict) -> str:
    """'leave one placement out', 'leave one set-up out' or both, for the data at hand."""
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "leave one placement or set-up out"
    return "leave one set-up out" if points else "leave one placement out"


def holdout_note(data: dict, method: str, new_poses: bool = False) -> str:
    """Why there is no leave-one-placement-out figure, and what to do about it; with
    ``new_poses`` the figure held out by regions within the one placement or set-up exists."""
    touches, points, plates, setups = data_kinds(data)
    if len(plates) + len(setups) >= 2:
        return (f"no leave-one-placement-out figure (method {method} has no fit to hold a "
                "placement out of): how the calibration does away from the data is not shown")
    within = ("held out by regions of the joint space within it (predicted on new poses), "
              if new_poses else "")
    if points and not touches:
        return ("calibrated from one instrument set-up only: " + within + "its held-out "
                "points share that set-up's pose and session, so how the calibration does on "
                f"other set-ups is predicted, not shown; {more_data_advice(data)}")
    return ("calibrated from one plate placement only: " + within + "how it does away from "
            "the plate is predicted, not shown (no placement to hold out); "
            + more_data_advice(data))


def near_data_label(data: dict) -> str:
    """The name of the region of the used rows' configurations (``uncertainty.plate_mm``)."""
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "at the touched and measured configurations"
    if points:
        return "at the measured poses"
    return "around the plate (the touched configurations)"


def non_convergence_message(solver: dict) -> str | None:
    """One line saying that the fit did not converge and what to change; None when it
    did."""
    if solver.get("success", True):
        return None
    status = str(solver.get("status"))
    limit = "stopped at its iteration limit" if "iter" in status.lower() else \
        f"stopped without converging ({status})"
    return (f"the fit did not converge: {solver.get('name')} {limit} after "
            f"{solver.get('iterations')} iterations, so the calibration is its last iterate, "
            "not an optimum: raise --max-iter, try --method nlp, or check that the data fit "
            "the robot file (a flat objective along parameters the data barely inform: fix "
            "them, --fix, or tighten the prior, --prior-class industrial)")


def held_out_verdict(held: dict) -> str:
    """Whether held-out instrument points are predicted as well as the fitted ones: their
    RMS against the fitted RMS, judged by the spread of the folds' RMS (2 standard errors of
    their mean)."""
    held_rms, fitted = float(held["rms_mm"]), float(held["in_sample_rms_mm"])
    folds = [float(v) for v in held.get("fold_rms_mm") or []]
    ratio = held_rms / fitted if fitted > 0 else math.inf
    if len(folds) < 2:
        return f"{ratio:.3f} times the fitted figure (no per-fold figures to judge it by)"
    spread = float(np.std(folds, ddof=1) / math.sqrt(len(folds)))
    if held_rms - fitted > 2.0 * spread:
        return (f"{ratio:.3f} times the fitted figure, beyond 2 standard errors of the folds' "
                f"RMS ({2 * spread:.4f} mm): too few points for the parameters, or errors "
                "the model does not describe")
    return (f"in line with the fitted figure (ratio {ratio:.3f}; the difference is within 2 "
            f"standard errors of the folds' RMS, {2 * spread:.4f} mm): on these poses the fit "
            "predicts points it did not see as well as those it saw")


def residual_label(data: dict) -> str:
    """What the fit's residuals are, for the rows at hand."""
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "residuals (touches about their hole's point, points about the measured ones)"
    if points:
        return "point residuals (model against measured point, set-up pose fitted)"
    return "touch residuals (about each hole's point)"


def prior_spread_text(uncertainty: dict) -> str | None:
    """What ``uncertainty.prior_workspace_mm`` is, in words (None without a prior)."""
    prior = uncertainty.get("prior_workspace_mm")
    if not prior or prior.get("mean") is None:
        return None
    cls = uncertainty.get("prior_class")
    if cls == "evidence":
        return (f"the prior, its scales estimated from these data, expects a robot to be "
                f"{prior['mean']:.4f} mm (1 sigma, workspace mean) from its nominal: the "
                "spread the prior assumes before the fit, not this robot's measured error")
    cls = f" ('{cls}')" if cls else ""
    return (f"the prior{cls} expects a robot of its tolerance class to be "
            f"{prior['mean']:.4f} mm (1 sigma, workspace mean) from its nominal: the spread "
            "the prior assumes before any data, not this robot's measured error")


def pose_text(pose: dict) -> str:
    """One line of a fitted placement or set-up pose."""
    xyz = ", ".join(f"{v:.3f}" for v in pose["xyz_mm"])
    rpy = ", ".join(f"{v:.4f}" for v in pose["rpy_deg"])
    return (f"fitted pose of {pose['kind']} {pose['placement']} ({pose['rows']} rows): xyz "
            f"[{xyz}] mm, rpy [{rpy}] deg")


def _rows_text(data: dict) -> str:
    return describe_data(data)


def _num(value, digits: int = 4) -> str:
    """A number for the table, or '-' when there is none."""
    if value is None or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}"


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def payload_line(doc: dict | None) -> str | None:
    """"payload mass identified: x kg +- s" of the tool-mass choice
    (``optcal.identify.payload``), None when the mass was not identified."""
    if not doc or doc.get("payload_mass_kg") is None:
        return None
    return (f"payload mass identified: {doc['payload_mass_kg']:.3g} kg "
            f"\u00b1 {doc['payload_sd_kg']:.2g}")


def used_rows_text(fit: dict) -> str:
    """'N rows used', or with 6D rows the data rows and the orientation rows apart."""
    ori = int(fit.get("n_used_orientation_rows") or 0)
    if not ori:
        return f"{fit.get('n_used')} rows used"
    return (f"{int(fit.get('n_used') or 0) - ori} data rows and {ori} orientation rows "
            f"({ori // 3} orientations, 3 rows each) used")


def validation_lines(fit: dict | None, validation: dict | None) -> list[str]:
    """The block of the held-out validation and the choices it made, for the terminal."""
    new = (validation or {}).get("new_poses") or {}
    choices = (fit or {}).get("choices") or {}
    if not new and not choices:
        return []
    out = ["-- validation on poses the fit did not see --"]
    if new.get("predicted_rms_mm") is not None:
        out.append(f"predicted on new poses: RMS {new['predicted_rms_mm']:.4f} mm, spread "
                   f"{new['spread_mm']:.4f} mm over {len(new['folds'])} folds "
                   f"({new['fold_kind']})")
    cover = new.get("coverage") or {}
    for reason in cover.get("not_reached") or []:
        out.append(f"the data do not reach: {reason}")
    unc = cover.get("uncertainty") or {}
    if (unc.get("outside") or {}).get("mean_mm") is not None:
        out.append(f"extrapolation: {100 * cover['outside_share']:.0f} % of random poses "
                   f"within the limits lie outside the data; predicted 1-sigma there mean "
                   f"{unc['outside']['mean_mm']:.4f} mm (at the data's poses "
                   f"{_num((unc.get('inside') or {}).get('mean_mm'))} mm)")
    for key, doc in choices.items():
        cands = ", ".join(f"{c['label']} {_num(c['predicted_rms_mm'])}"
                          for c in doc.get("candidates", []))
        out.append(f"choice of {key}: {doc['chosen']} ({doc['reason']})"
                   + (f"; candidates, predicted RMS mm: {cands}" if cands else ""))
        if payload_line(doc):
            out.append(f"  {payload_line(doc)}")
        if doc.get("excluded_touches"):
            out.append(f"  rows excluded as outliers: {', '.join(doc['excluded_touches'])}")
        if doc.get("kept_touches"):
            out.append(f"  rows beyond the outlier threshold kept (excluding them does not "
                       f"pay on held-out poses): {', '.join(doc['kept_touches'])}")
    return out
