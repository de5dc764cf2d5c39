"""What the orientation of 6D rows does in a fit: the position/orientation weighting (the
rows' sigma columns, or variance components estimated from the residuals, iterated), the
orientation residuals, and what the orientations add (the parameters only they make
identifiable, the position uncertainty with and without them)."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np

from optcal.exceptions import UnidentifiableError
from optcal.files.measurements import Measurements
from optcal.identify.options import IdentifyOptions

WEIGHTING_ROUNDS = 3  # variance-component rounds (lambda moves by < 1 % after two)
POSITION_FLOOR_MM = 1e-3  # residual sigmas below these floors weigh as the floors: data
ORIENTATION_FLOOR_DEG = 1e-4  # fitted to numerical noise keep a sane ratio (573 mm per rad)


def has_orientations(meas: Measurements) -> bool:
    return bool(np.any(meas.has_orientation))


def without_orientations(meas: Measurements) -> Measurements:
    """The same rows with their orientations (and orientation sigmas) left out."""
    sigma = meas.sigma.copy()
    sigma[:, 3:] = np.nan
    return replace(meas, rotation=np.full_like(meas.rotation, np.nan), sigma=sigma)


def _quick(opts: IdentifyOptions, lam: float | None) -> IdentifyOptions:
    return replace(opts, terms=(), choose_terms=False, choose_loss=False,
                   orientation_lever=lam)


def residual_sigmas(problem, x: np.ndarray, used: np.ndarray | None = None
                    ) -> tuple[float, float]:
    """(position sigma per axis, mm; orientation sigma per axis, rad) of a fit's used rows:
    the RMS position residual and the RMS orientation error over sqrt(3), each row's weight
    taken out."""
    pos = problem.probe_points(problem.parameters_of(x))
    used = np.ones(problem.n_touches, dtype=bool) if used is None else np.asarray(used)
    pos_sq, rot_sq = [], []
    for o, v, s in zip(problem.observations, problem.observations.parts(problem.nuisance_of(x)),
                       problem.observations.spans, strict=True):
        rows = o.position_rows() & used[s]
        scale = np.where(o.probe_scale() > 0, o.probe_scale(), 1.0)
        r = (pos[s] - o.targets(v)) / scale[:, None]
        pos_sq.append(np.sum(r[rows] ** 2, axis=1))
        angles = np.radians(o.rotation_errors_deg(pos[s], v, used[s]))
        rot_sq.append(angles ** 2)
    p = np.concatenate(pos_sq)
    a = np.concatenate(rot_sq)
    sigma_p = math.sqrt(float(np.mean(p)) / 3.0) if p.size else math.nan
    sigma_r = math.sqrt(float(np.mean(a)) / 3.0) if a.size else math.nan
    return sigma_p, sigma_r


def weighting(robot, meas: Measurements, plate, opts: IdentifyOptions
              ) -> tuple[IdentifyOptions, dict | None]:
    """(options with ``orientation_lever`` set, the weighting section) for data with 6D
    rows: the rows' sigma columns where every 6D row gives them; else ``lambda`` (mm per
    rad, the ratio of the position and orientation sigmas) from quick geometry fits, each
    round's residuals giving the next round's ratio."""
    from optcal.identify import build_problem, solve

    if not has_orientations(meas):
        return opts, None
    rows = meas.is_point & np.isin(meas.placement, meas.placement[meas.has_orientation])
    if np.all(np.isfinite(meas.sigma[rows & meas.has_orientation])) and \
            np.all(np.isfinite(meas.sigma[rows, :3])):
        return opts, {"source": "sigmas", "definition": "every 6D row weighted by its own "
                      "1-sigma columns (sx..srz)"}
    if opts.orientation_lever is not None:
        return opts, {"source": "given", "lambda_mm_per_rad": float(opts.orientation_lever)}
    lam, history = None, []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(WEIGHTING_ROUNDS):
            try:
                problem = build_problem(robot, meas, plate, _quick(opts, lam))
            except UnidentifiableError:
                return opts, None
            result = solve(problem)
            _, outcome = result.fit_state
            sp, sr = residual_sigmas(problem, outcome.x, outcome.weights > 0)
            if not (math.isfinite(sp) and math.isfinite(sr)):
                break
            lam = max(sp, POSITION_FLOOR_MM) / max(sr, math.radians(ORIENTATION_FLOOR_DEG))
            history.append({"position_sigma_mm": sp, "orientation_sigma_deg": math.degrees(sr),
                            "lambda_mm_per_rad": lam})
    if lam is None:
        return opts, None
    return replace(opts, orientation_lever=lam), {
        "source": "estimated", "lambda_mm_per_rad": lam,
        "position_sigma_mm": history[-1]["position_sigma_mm"],
        "orientation_sigma_deg": history[-1]["orientation_sigma_deg"], "rounds": history,
        "definition": "variance components: a geometry fit weighted by lambda = position "
                      "sigma / orientation sigma (mm per rad), lambda from its residuals, "
                      "iterated"}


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
            if label == "after":
                setups += [{"placement": str(name), "target_rotation_rxyz_deg": [
                    math.degrees(c) for c in rotation_to_euler_xyz(o.target_rotation(v, g))]}
                    for g, name in enumerate(o.labels) if a.size]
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
        both = solve(build_problem(robot, meas, plate, _quick(opts, opts.orientation_lever)))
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


def orientation_lines(fit: dict) -> list[str]:
    """The orientation figures of a result's ``fit`` section as lines for people (none
    without 6D rows)."""
    o = (fit or {}).get("orientation")
    if not o:
        return []
    w = o.get("weighting") or {}
    if w.get("source") == "sigmas":
        how = "weighted by the rows' 1-sigma columns"
    elif w.get("source") == "given":
        how = f"weighted {w['lambda_mm_per_rad']:.4g} mm per rad (given)"
    else:
        how = (f"weighting estimated from the residuals: {w.get('position_sigma_mm', 0):.4g} "
               f"mm against {w.get('orientation_sigma_deg', 0):.4g} deg per axis "
               f"(lambda {w.get('lambda_mm_per_rad', 0):.4g} mm per rad)")

    def deg(v):
        return "-" if v is None else f"{v:.4f}"

    lines = [f"orientation of {o.get('rows')} 6D rows: RMS "
             f"{deg(o.get('orientation_rms_before_deg'))} deg -> "
             f"{deg(o.get('orientation_rms_after_deg'))} deg (max "
             f"{deg(o.get('orientation_max_after_deg'))}); {how}"]
    for t in o.get("target_rotation") or []:
        lines.append(f"  target frame relative to the flange ({t['placement']}): rx, ry, rz "
                     + ", ".join(f"{a:.4f}" for a in t["target_rotation_rxyz_deg"]) + " deg")
    adds = o.get("adds")
    if adds:
        only = adds.get("identifiable_only_with_orientation") or []
        u = adds.get("uncertainty") or {}
        alone, both = u.get("positions_only"), u.get("with_orientation")
        spread = ""
        if alone and both:
            spread = (f"; predicted position 1-sigma (workspace mean) "
                      f"{alone['workspace_mean_mm']:.4f} mm from the positions alone, "
                      f"{both['workspace_mean_mm']:.4f} mm with the orientations")
        lines.append("what the orientations add: "
                     + (f"{', '.join(only)} identifiable only with them" if only
                        else "no parameter identifiable only with them")
                     + spread)
    return lines
