"""The identification report: an A4 PDF from an identification result (RESULT.json).

``identify_report_bytes(result)`` takes the result dict (``IdentificationResult.to_dict()``,
the schema of ``optcal identify --json``; lengths in mm, angles in deg) and lays out, in words
that follow the data at hand (hole touches, instrument points, or both):

1. a cover with the robot, the data set, the dates, the versions and the headline: first
   what needs attention (a fit that did not converge, nothing calibrated, the verdict and its
   notes), then the figures the data allow: leave-one-placement-out, held-out instrument
   points, the hole-distance error as the seed paper states it, the residuals, and, for
   simulations (``truth``), the error against the true robot after the best rigid alignment;
2. the parameter table (nominal, correction, calibrated, 1 sigma, at a bound, fixed and why);
3. the fitted pose of every plate placement and instrument set-up;
4. identifiability (rank, singular values figure) and the observability indices;
5. the per-row residuals before and after (figure; the table lists every row of a small data
   set, the largest residuals of a large one);
6. the figures on data the fit did not see (``HELD_OUT_BLOCKS``) and, with touches, the
   hole-distance errors per pair of adjacent holes (the seed paper's Fig. 6);
7. outliers, predicted uncertainty (against the prior's spread), solver figures, warnings.

``write_identify_report(result, path)`` writes it atomically.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from optcal import __version__
from optcal.exceptions import DataError
from optcal.identify.result import (
    data_kinds,
    describe_data,
    held_out_verdict,
    holdout_name,
    near_data_label,
    non_convergence_message,
    payload_line,
    prior_spread_text,
    residual_label,
    used_rows_text,
)
from optcal.reports.common import (
    escape,
    figure_flowable,
    fmt,
    fmt_sig,
    headline_box,
    key_value_table,
    log_axis,
    margins_mm,
    new_figure,
    now_utc,
    pdf_bytes,
    require_keys,
    styles,
    table,
)

REQUIRED = ("robot", "data", "parameters", "identifiability", "fit", "touches", "validation",
            "solver")
PARAMETER_KEYS = ("name", "unit", "nominal", "correction", "calibrated", "std", "status")
TOUCH_KEYS = ("placement", "hole", "residual_before_mm", "residual_after_mm")
PAIR_KEYS = ("placement", "hole_a", "hole_b", "before_third_mm", "after_third_mm")


# --------------------------------------------------------------------- reading, checking
def load_result(path: str | Path) -> dict:
    """Read and check a RESULT.json. Raises DataError (file, line, key) on bad input."""
    path = Path(path)
    if not path.is_file():
        raise DataError(str(path), "result file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(str(path), f"cannot read the result file ({exc})") from None
    if not text.strip():
        raise DataError(str(path), "the result file is empty")
    try:
        result = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataError(str(path), f"not valid JSON ({exc.msg})", line=exc.lineno) from None
    check_result(result, str(path))
    return result


def check_result(result: Any, file: str | None = None) -> None:
    """Raise DataError naming the missing or malformed key of an identification result."""
    require_keys(result, REQUIRED, file, "an identification result")
    for key in ("robot", "data", "identifiability", "fit", "validation", "solver"):
        if not isinstance(result[key], dict):
            raise DataError(file, "must be an object", key=key)
    for key, items, needed in (("parameters", result["parameters"], PARAMETER_KEYS),
                               ("touches", result["touches"], TOUCH_KEYS),
                               ("validation.pairs", result["validation"].get("pairs", []),
                                PAIR_KEYS)):
        if not isinstance(items, list):
            raise DataError(file, "must be a list", key=key)
        for k, item in enumerate(items):
            require_keys(item, needed, file, "an entry", at=f"{key}[{k}].")
    if not result["parameters"]:
        raise DataError(file, "no parameters", key="parameters")
    if "name" not in result["robot"]:
        raise DataError(file, "missing required key", key="robot.name")


# --------------------------------------------------------------------- formatting
def param_decimals(unit: str) -> int:
    """Decimals of a parameter value in the table: 4 for mm (0.1 um), 5 for deg."""
    return 5 if unit in ("deg", "rad") else 4


def format_param(value: Any, unit: str) -> str:
    """A parameter value (nominal, correction, calibrated, sigma) as printed in the table."""
    if value is None:
        return "-"
    x = float(value)
    if math.isnan(x):
        return "-"
    dec = param_decimals(unit)
    if x != 0.0 and abs(x) < 0.5 * 10.0 ** (-dec):
        return f"{x:.2e}"
    return fmt(x, dec)


def mm(value: Any) -> str:
    """A length in mm with 4 decimals, as the report prints figures."""
    return fmt(value, 4)


def _summary(result: dict, key: str) -> dict | None:
    summary = (result.get("validation") or {}).get("summary") or {}
    value = summary.get(key)
    return value if isinstance(value, dict) else None


def _has(summary: dict | None, *keys: str) -> bool:
    return bool(summary) and all(summary.get(k) is not None for k in keys)


def headline_lines(result: dict) -> list[str]:
    """The headline sentences of the cover (plain text, numbers in mm): first what needs
    attention (a fit that did not converge, nothing calibrated, the verdict), then the
    figures the data at hand allow."""
    lines = []
    data = result.get("data") or {}
    solver = result.get("solver") or {}
    unconverged = non_convergence_message(solver)
    if unconverged:
        lines.append(f"NOT CONVERGED: {unconverged}.")
    verdict = result.get("assessment") or {}
    unchanged = solver.get("unchanged")
    if unchanged:
        lines.append(f"Nothing calibrated, the model is unchanged: {unchanged}.")
    for reason in verdict.get("reasons") or []:
        lines.append(f"NOT BETTER: {reason}.")
    for note in verdict.get("notes") or []:
        lines.append(f"Note: {note}.")
    validation = result.get("validation") or {}
    new = validation.get("new_poses") or {}
    if new.get("predicted_rms_mm") is not None:
        share = (new.get("coverage") or {}).get("outside_share")
        lines.append(f"Predicted on new poses ({new['fold_kind']} held out): RMS "
                     f"{mm(new['predicted_rms_mm'])} mm, spread {mm(new['spread_mm'])} mm"
                     + (f"; {100 * share:.0f} % of random poses within the limits lie "
                        "outside the data (extrapolation there)" if share else "") + ".")
    lopo = validation.get("leave_one_placement_out")
    if lopo:
        lines.append(f"{holdout_name(data).capitalize()} (each {_place_word(data)} predicted "
                     "by the fit "
                     f"without it, its pose fitted): RMS {mm(lopo['held_out_rms_mm'])} mm, "
                     f"the nominal's {mm(lopo['nominal_rms_mm'])} mm.")
    held = validation.get("held_out_points")
    if held:
        lines.append(f"Instrument points predicted by fits that did not see them "
                     f"({held['folds']} folds): RMS {mm(held['rms_mm'])} mm against "
                     f"{mm(held['in_sample_rms_mm'])} mm fitted, {held_out_verdict(held)}.")
    before, after = _summary(result, "before_third"), _summary(result, "after_third")
    if _has(before, "mean", "max") and _has(after, "mean", "max"):
        lines.append(
            "Hole-distance error as the seed paper states it (adjacent holes' sphere centres "
            f"from each hole's 3rd touch vs the known spacing): before mean {mm(before['mean'])}"
            f" mm, max {mm(before['max'])} mm; after mean {mm(after['mean'])} mm, max "
            f"{mm(after['max'])} mm.")
    before, after = _summary(result, "before_mean"), _summary(result, "after_mean")
    if _has(before, "mean", "max") and _has(after, "mean", "max"):
        lines.append(
            f"Hole-distance error from all touches averaged: before mean {mm(before['mean'])} "
            f"mm, max {mm(before['max'])} mm; after mean {mm(after['mean'])} mm, max "
            f"{mm(after['max'])} mm.")
    loo = _summary(result, "leave_one_out_after")
    if _has(loo, "mean", "max"):
        lines.append(f"Leave-one-hole-out hole-distance error after calibration: mean "
                     f"{mm(loo['mean'])} mm, max {mm(loo['max'])} mm.")
    fit = result.get("fit") or {}
    if fit.get("rms_before_mm") is not None and fit.get("rms_after_mm") is not None:
        what = fit.get("residual") or residual_label(data)
        lines.append(f"{what[0].upper()}{what[1:]}, RMS: before "
                     f"{mm(fit['rms_before_mm'])} mm, after {mm(fit['rms_after_mm'])} mm"
                     + (f" (max {mm(fit['max_after_mm'])} mm)"
                        if fit.get("max_after_mm") is not None else "") + ".")
    truth = result.get("truth")
    if isinstance(truth, dict) and isinstance(truth.get("model"), dict):
        region = truth.get("region", "workspace")
        nom = truth.get("nominal") or {}
        lines.append(
            f"Error against the true robot after the best rigid alignment ({region}): nominal "
            f"RMS {mm(nom.get('rms_mm'))} mm, max {mm(nom.get('max_mm'))} mm; calibrated RMS "
            f"{mm(truth['model'].get('rms_mm'))} mm, max {mm(truth['model'].get('max_mm'))} mm.")
    return lines


def _place_word(data: dict) -> str:
    """'plate placement', 'instrument set-up' or both, for the data at hand."""
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "plate placement or instrument set-up"
    return "instrument set-up" if points else "plate placement"


def _base_unseen(data: dict) -> str:
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "neither the touches nor the instrument points say where the base is"
    if points:
        return "the instrument's set-up poses are unknowns: its points do not say where " \
            "the base is"
    return "touching holes says nothing about where the base is"


def _rows_word(data: dict) -> str:
    """'touches', 'points' or 'rows' (both), for the data at hand."""
    touches, points, _, _ = data_kinds(data)
    return "rows" if touches and points else ("points" if points else "touches")


def _subtitle(data: dict) -> str:
    touches, points, _, _ = data_kinds(data)
    if touches and points:
        return "identification from hole touches and instrument points (hybrid)"
    if points:
        return "identification from instrument points (laser tracker or camera)"
    return "multi-hole (point-constraint) identification"


# --------------------------------------------------------------------- figures
def _singular_values_figure(ident: dict):
    import numpy as np

    sv = np.asarray([float(v) for v in ident.get("singular_values") or []], dtype=float)
    fig = new_figure(170, 62)
    ax = fig.add_subplot(1, 1, 1)
    if sv.size:
        rank = ident.get("rank")
        k = np.arange(1, sv.size + 1)
        floor = max(sv.max() * 1e-16, 1e-300)
        colours = ["#2b6cb0" if (rank is None or i < rank) else "#c05621" for i in range(sv.size)]
        ax.bar(k, np.maximum(sv, floor), color=colours)
        log_axis(ax)
        if rank is not None and 0 < rank < sv.size:
            ax.axvline(rank + 0.5, color="#555555", ls="--", lw=0.8)
            ax.text(rank + 0.7, sv.max(), f"rank {rank}", va="top", fontsize=7)
    ax.set_xlabel("singular value index")
    ax.set_ylabel("singular value (scaled, mm)")
    ax.set_title("Identification Jacobian: singular values (blue identified, orange not)",
                 fontsize=8)
    ax.tick_params(labelsize=7)
    ax.xaxis.label.set_size(8)
    ax.yaxis.label.set_size(8)
    margins_mm(fig, left=17, bottom=11)
    return fig


def _residuals_figure(touches: list[dict], data: dict):
    import numpy as np

    before = np.array([float(t["residual_before_mm"]) for t in touches])
    after = np.array([float(t["residual_after_mm"]) for t in touches])
    outlier = np.array([bool(t.get("outlier", False)) for t in touches])
    fig = new_figure(170, 70)
    ax = fig.add_subplot(1, 1, 1)
    k = np.arange(1, len(touches) + 1)
    floor = 1e-6
    ax.plot(k, np.maximum(before, floor), "o", ms=3, color="#c05621", label="before (nominal)")
    ax.plot(k, np.maximum(after, floor), "o", ms=3, color="#2b6cb0", label="after (calibrated)")
    if outlier.any():
        ax.plot(k[outlier], np.maximum(after[outlier], floor), "x", ms=7, color="#9b2c2c",
                label="outlier (excluded)")
    log_axis(ax)
    ax.set_xlabel("row (file order)")
    ax.set_ylabel("residual (mm)")
    ax.set_title(f"Per-row residuals before and after calibration ({_rows_word(data)})",
                 fontsize=8)
    # separators between holes
    keys = [(t["placement"], t["hole"]) for t in touches]
    for i in range(1, len(keys)):
        if keys[i] != keys[i - 1]:
            ax.axvline(i + 0.5, color="#dddddd", lw=0.6, zorder=0)
    ax.legend(fontsize=7, loc="best")
    ax.tick_params(labelsize=7)
    ax.xaxis.label.set_size(8)
    ax.yaxis.label.set_size(8)
    margins_mm(fig, left=17, bottom=11)
    return fig


def _pairs_figure(pairs: list[dict]):
    import numpy as np

    labels = [f"{p['placement']}: {p['hole_a']}-{p['hole_b']}" for p in pairs]
    before = np.array([float(p["before_third_mm"]) for p in pairs])
    after = np.array([float(p["after_third_mm"]) for p in pairs])
    fig = new_figure(170, 78)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(pairs))
    w = 0.4
    ax.bar(x - w / 2, before, w, color="#c05621", label="before (nominal)")
    ax.bar(x + w / 2, after, w, color="#2b6cb0", label="after (calibrated)")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=60 if len(pairs) > 8 else 0, ha="right"
                       if len(pairs) > 8 else "center", fontsize=6.5)
    ax.set_ylabel("|distance - spacing| (mm)")
    ax.set_title("Hole-distance error per pair of adjacent holes (3rd touch of each hole, "
                 "as in the seed paper's Fig. 6)", fontsize=8, pad=16)
    if before.size and before.max() > 0 and after.size and after.max() > 0 \
            and before.max() / max(after.max(), 1e-12) > 30:
        log_axis(ax)
    ax.legend(fontsize=7, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False,
              borderaxespad=0.1)
    ax.tick_params(axis="y", labelsize=7)
    ax.yaxis.label.set_size(8)
    longest = max((len(label) for label in labels), default=0)  # ~1.1 mm per rotated char
    margins_mm(fig, left=17, bottom=6 + 1.1 * longest if len(pairs) > 8 else 9, top=13)
    return fig


def _parameter_corrections_figure(params: list[dict]):
    import numpy as np

    ident = [p for p in params if p.get("status") == "identified" and p.get("correction")
             is not None]
    fig = new_figure(170, 70)
    if not ident:
        return None
    for col, unit in enumerate(("mm", "deg")):
        items = [p for p in ident if p.get("unit") == unit]
        ax = fig.add_subplot(1, 2, col + 1)
        if not items:
            ax.set_axis_off()
            continue
        y = np.arange(len(items))
        corr = np.array([float(p["correction"]) for p in items])
        std = np.array([float(p["std"]) if p.get("std") is not None else 0.0 for p in items])
        ax.barh(y, corr, xerr=std, color="#2b6cb0", ecolor="#333333", capsize=1.5, height=0.6)
        ax.set_yticks(y)
        ax.set_yticklabels([p["name"] for p in items], fontsize=6)
        ax.invert_yaxis()
        ax.axvline(0, color="#555555", lw=0.6)
        ax.set_xlabel(f"correction ({unit}), bars: 1 sigma", fontsize=7)
        ax.tick_params(axis="x", labelsize=6.5)
        ax.set_title(f"identified {'lengths' if unit == 'mm' else 'angles'}", fontsize=8)
    margins_mm(fig, left=16, bottom=10, wspace=0.35)
    return fig


# --------------------------------------------------------------------- sections
def _cover(result: dict, st: dict) -> list:
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import Paragraph, Spacer

    robot = result["robot"]
    data = result["data"]
    plate = result.get("plate")
    story = [Paragraph("Kinematic calibration report", st["title"]),
             Paragraph(escape(f"robot {robot.get('name')} - {_subtitle(data)}"),
                       st["subtitle"])]
    dropped = data.get("dropped_holes") or []
    touches, _, _, _ = data_kinds(data)
    plate_text = "not used (holes as unknown points only)" if touches else \
        "none (instrument points only)"
    if isinstance(plate, dict):
        plate_text = f"{plate.get('file', '-')}; known hole pattern " + \
            ("used in the fit" if plate.get("used_pattern") else "not used in the fit")
    pairs = [
        ("Robot", f"{robot.get('name')} ({robot.get('file', '-')})"),
        ("Data set", f"{data.get('file', '-')}: {describe_data(data)}"
                     + (f"; {len(dropped)} holes dropped" if dropped else "")),
    ] + ([("Plate", plate_text)] if touches or isinstance(plate, dict) else []) + [
        ("Method", str(result.get("method", "-"))),
        ("Identified on", str(result.get("created", "-"))),
        ("Report written", now_utc()),
        ("optcal version", f"{result.get('optcal_version', '-')} (identification), "
                           f"{__version__} (report)"),
    ]
    story += [key_value_table(pairs), Spacer(1, 5 * MM),
              Paragraph("Headline", st["h2"])]
    rows = [[Paragraph(escape(line), st["headline"])] for line in headline_lines(result)]
    if not rows:
        rows = [[Paragraph("No validation figures in this result.", st["headline"])]]
    story.append(headline_box(rows))
    story.append(Spacer(1, 3 * MM))
    scale = (result.get("identifiability") or {}).get("scale_observable")
    if scale is False and result.get("method") == "paper":
        story.append(Paragraph(
            "<b>No length reference:</b> the seed paper's equations (differences of "
            "consecutive touches) cannot tell the robot's overall scale, and their "
            "minimum-norm step may shrink the robot: compare the hole-distance error before "
            "and after.", st["body"]))
    elif scale is False:
        story.append(Paragraph(
            "<b>No length reference:</b> this data set cannot tell the robot's overall scale "
            "(no prismatic joint and no plate pattern); the calibrated lengths keep the "
            "nominal's scale.", st["body"]))
    story.append(Paragraph(
        "Units: lengths in mm, angles in deg, throughout. A calibrated model is determined "
        f"only up to a rigid motion of the world ({_base_unseen(data)}), so accuracy is "
        "stated by distances between points and after the best rigid alignment.",
        st["small"]))
    if pairs and result.get("validation", {}).get("pairs"):
        story.append(figure_flowable(_pairs_figure(result["validation"]["pairs"]), tight=False))
    return story


def _parameters_section(result: dict, st: dict) -> list:
    from reportlab.platypus import PageBreak, Paragraph

    params = result["parameters"]
    story = [PageBreak(), Paragraph("Parameters", st["h1"]),
             Paragraph("Modified Denavit-Hartenberg (Craig) rows with Hayati's beta, tool "
                       "offset and base pose. Correction = calibrated - nominal. 1 sigma from "
                       "the covariance of the fit (maximum a posteriori: the data and the "
                       "prior), 'data' the share of the prior's variance the data removed. "
                       "Fixed parameters keep their nominal value; the last column says why.",
                       st["body"])]
    rows, highlight = [], []
    for k, p in enumerate(params):
        unit = str(p.get("unit", ""))
        identified = p.get("status") == "identified"
        if identified:
            status = "identified"
        else:
            status = f"fixed: {p.get('reason') or p.get('status')}"
            if p.get("partner"):
                status += f" (with {p['partner']})"
        bound = p.get("bound")
        if not identified:
            at_bound = "-"
        elif p.get("at_bound"):
            at_bound = "YES" + (f" [{fmt(bound[0], 3)}, {fmt(bound[1], 3)}]"
                                if isinstance(bound, list) and len(bound) == 2 else "")
            highlight.append(k)
        else:
            at_bound = "no"
        informed = p.get("informed")
        rows.append([p["name"], unit, format_param(p.get("nominal"), unit),
                     format_param(p.get("correction"), unit) if identified else "-",
                     format_param(p.get("calibrated"), unit),
                     format_param(p.get("std"), unit) if identified else "-",
                     "-" if informed is None else f"{100 * informed:.0f}%",
                     at_bound, status])
    header = ["parameter", "unit", "nominal", "correction", "calibrated", "1 sigma", "data",
              "at bound", "status / why fixed"]
    story.append(table(rows, header, [17, 8, 20, 19, 21, 16, 10, 20, 47],
                       align_right=(2, 3, 4, 5, 6), highlight=highlight))
    n_ident = sum(1 for p in params if p.get("status") == "identified")
    story.append(Paragraph(f"{n_ident} of {len(params)} parameters identified.", st["small"]))
    fig = _parameter_corrections_figure(params)
    if fig is not None:
        story.append(figure_flowable(fig, tight=False))
    return story


def _identifiability_section(result: dict, st: dict) -> list:
    from reportlab.platypus import Paragraph

    ident = result["identifiability"]
    story = [Paragraph("Identifiability and observability", st["h1"])]
    story.append(key_value_table([
        ("Rank", f"{ident.get('rank', '-')} of {ident.get('n_parameters', '-')} parameters"),
        ("Relative tolerance", fmt_sig(ident.get("tolerance"), 3)),
        ("Overall scale observable", fmt(ident.get("scale_observable"))),
    ] + ([("Rank at the solution", str(ident["rank_at_solution"]))]
         if ident.get("rank_at_solution") is not None else [])
      + ([("Column scale of angles", f"{fmt(ident['column_length_mm'], 1)} mm per rad")]
         if ident.get("column_length_mm") is not None else [])))
    obs = ident.get("observability") or {}
    if obs:
        meaning = {"O1": "geometric mean of the singular values / sqrt(rows) (mm)",
                   "O2": "smallest / largest singular value (inverse condition number)",
                   "O3": "smallest singular value (mm)",
                   "O4": "noise amplification: smallest^2 / largest (mm)",
                   "O5": "1 / sum(1 / singular value) (mm)"}
        rows = [[k, fmt_sig(v, 4), meaning.get(k, "")] for k, v in obs.items()]
        story.append(Paragraph("Observability indices (larger is better)", st["h2"]))
        story.append(table(rows, ["index", "value", "meaning"], [18, 30, 130],
                           align_right=(1,)))
    if ident.get("singular_values"):
        story.append(figure_flowable(_singular_values_figure(ident), tight=False))
    return story


ROW_TABLE_MAX = 100  # residual tables list every row up to this many, else the largest
ROW_TABLE_LARGEST = 25


def _row_kind(t: dict) -> str:
    """A residual row's hole id, or 'point' for an instrument point."""
    return str(t["hole"]) if t.get("hole") not in (None, "") else "point"


def _listed_rows(touches: list[dict]) -> tuple[list[int], str | None]:
    """(indices of the rows the table lists, a sentence saying which when not all)."""
    if len(touches) <= ROW_TABLE_MAX:
        return list(range(len(touches))), None
    after = [float(t["residual_after_mm"]) if t.get("residual_after_mm") is not None
             else -1.0 for t in touches]
    largest = sorted(range(len(touches)), key=lambda k: -after[k])[:ROW_TABLE_LARGEST]
    keep = sorted(set(largest) | {k for k, t in enumerate(touches) if t.get("outlier")})
    return keep, (f"The {len(keep)} rows with the largest residuals after calibration (and "
                  f"every outlier) of {len(touches)}; the result file holds every row.")


def _poses_section(result: dict, st: dict) -> list:
    from reportlab.platypus import Paragraph

    poses = result.get("poses") or []
    if not poses:
        return []
    rows = [[str(p["placement"]), str(p["kind"]), str(p.get("rows", "-"))]
            + [fmt(v, 3) for v in p["xyz_mm"]] + [fmt(v, 4) for v in p["rpy_deg"]]
            for p in poses]
    what = _place_word(result.get("data") or {})
    return [Paragraph(f"Fitted {what} poses", st["h1"]),
            Paragraph(f"The pose in the world (the calibrated robot's base frame) of each "
                      f"{what}, fitted with the parameters: position mm, rotation "
                      "R = Rz(yaw) Ry(pitch) Rx(roll) deg.", st["body"]),
            table(rows, ["name", "kind", "rows", "x (mm)", "y (mm)", "z (mm)", "roll (deg)",
                         "pitch (deg)", "yaw (deg)"], [16, 28, 12, 21, 21, 21, 20, 20, 19],
                  align_right=tuple(range(2, 9)))]


def _fit_section(result: dict, st: dict) -> list:
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import CondPageBreak, Paragraph

    fit = result["fit"]
    touches = result["touches"]
    data = result.get("data") or {}
    story = [CondPageBreak(90 * MM), Paragraph("Fit and per-row residuals", st["h1"]),
             key_value_table([
                 ("Loss", str(fit.get("loss", "-"))),
                 ("Noise sigma (from the residuals)", f"{mm(fit.get('noise_sigma_mm'))} mm"),
                 ("RMS residual before / after", f"{mm(fit.get('rms_before_mm'))} mm / "
                                                 f"{mm(fit.get('rms_after_mm'))} mm"),
                 ("Max residual after", f"{mm(fit.get('max_after_mm'))} mm"),
                 ("Rows used", used_rows_text(fit).removesuffix(" used")
                  if fit.get("n_used") is not None else "-"),
             ] + [(label, text) for key, label, text in (
                 ("robust_sigma_mm", "Robust noise sigma",
                  f"{mm(fit.get('robust_sigma_mm'))} mm"),
                 ("loss_scale_mm", "Loss scale", f"{mm(fit.get('loss_scale_mm'))} mm"),
                 ("dof", "Degrees of freedom", str(fit.get("dof"))),
                 ("n_outliers", "Outliers excluded", str(fit.get("n_outliers"))))
                 if fit.get(key) is not None])]
    from optcal.identify.orientation_text import orientation_lines

    story += [Paragraph(escape(line), st["body"]) for line in orientation_lines(fit)]
    touches = [t for t in touches if t.get("residual_before_mm") is not None
               and t.get("residual_after_mm") is not None]
    if touches:
        story.append(figure_flowable(_residuals_figure(touches, data), tight=False))
        listed, which = _listed_rows(touches)
        rows, highlight = [], []
        for k in listed:
            t = touches[k]
            flag = "outlier" if t.get("outlier") else ""
            if t.get("better_hole") not in (None, ""):
                flag += f" (fits hole {t['better_hole']})"
            if t.get("outlier"):
                highlight.append(len(rows))
            touch = t.get("touch")
            rows.append([str(t.get("line", "-")), str(t["placement"]), _row_kind(t),
                         "-" if touch is None else str(touch), mm(t["residual_before_mm"]),
                         mm(t["residual_after_mm"]), flag])
        story.append(Paragraph(escape(f"Residual: {residual_label(data)}, mm. "
                                      + (which or "")), st["small"]))
        has_touches, _, _, _ = data_kinds(data)
        if has_touches:
            story.append(table(rows, ["line", "placement", "hole / point", "touch",
                                      "before (mm)", "after (mm)", "note"],
                               [14, 20, 16, 14, 28, 28, 58], align_right=(0, 3, 4, 5),
                               highlight=highlight))
        else:  # instrument points: no hole, no touch number
            story.append(table([r[:2] + r[4:] for r in rows],
                               ["line", "set-up", "before (mm)", "after (mm)", "note"],
                               [16, 24, 30, 30, 78], align_right=(0, 2, 3),
                               highlight=highlight))
    return story


def _new_poses_section(result: dict, st: dict) -> list:
    """The held-out validation on new poses and the choices it made (one block)."""
    from reportlab.platypus import Paragraph

    new = (result.get("validation") or {}).get("new_poses") or {}
    choices = (result.get("fit") or {}).get("choices") or {}
    if not new and not choices:
        return []
    story = [Paragraph("Predicted on new poses", st["h1"])]
    if new.get("predicted_rms_mm") is not None:
        story += [Paragraph(escape(
            f"Each fold ({new['fold_kind']}: blocks of neighbouring poses, never random rows) "
            f"predicted by the fit that did not see it, its group's pose or point fitted to "
            f"the group's other rows: RMS {mm(new['predicted_rms_mm'])} mm, spread "
            f"{mm(new['spread_mm'])} mm over {len(new['folds'])} folds."), st["body"]),
                  table([[f["fold"], str(f["rows"]), mm(f["rms_mm"])] for f in new["folds"]],
                        ["fold", "rows", "held out (mm)"], [50, 24, 40],
                        align_right=(1, 2))]
    cover = new.get("coverage") or {}
    reached = [f"{r['joint']} {r['min']:.0f} to {r['max']:.0f} {r['unit']}"
               for r in cover.get("joint_ranges") or []]
    if reached:
        text = "The data reach " + "; ".join(reached) + "."
        unc = cover.get("uncertainty") or {}
        if cover.get("not_reached"):
            text += " They do not reach: " + "; ".join(cover["not_reached"]) + "."
        if (unc.get("outside") or {}).get("mean_mm") is not None:
            text += (f" Extrapolation: {100 * cover['outside_share']:.0f} % of random poses "
                     f"within the limits lie outside the data, where the predicted 1-sigma "
                     f"position uncertainty is {mm(unc['outside']['mean_mm'])} mm on "
                     f"average (at the data's poses "
                     f"{mm((unc.get('inside') or {}).get('mean_mm'))} mm).")
        story.append(Paragraph(escape(text), st["body"]))
    for key, doc in choices.items():
        rows = [[c["label"], mm(c["predicted_rms_mm"]), mm(c["spread_mm"]),
                 "chosen" if c["label"] == doc["chosen"] else ""]
                for c in doc.get("candidates", [])]
        story.append(Paragraph(escape(f"Choice of {key}: {doc['chosen']} ({doc['reason']})."
                                      + (f" Rows excluded as outliers: "
                                         f"{', '.join(doc['excluded_touches'])}."
                                         if doc.get("excluded_touches") else "")
                                      + (" Rows beyond the outlier threshold kept (excluding "
                                         f"them does not pay): "
                                         f"{', '.join(doc['kept_touches'])}."
                                         if doc.get("kept_touches") else "")
                                      + (f" {payload_line(doc).capitalize()} kg."
                                         if payload_line(doc) else "")),
                               st["body"]))
        if rows:
            story.append(table(rows, ["candidate", "predicted (mm)", "spread (mm)", ""],
                               [80, 32, 28, 20], align_right=(1, 2)))
    return story


def _held_out_points_block(result: dict, st: dict) -> list:
    """Instrument points predicted by fits that did not see them (random folds)."""
    from reportlab.platypus import Paragraph

    held = result["validation"].get("held_out_points")
    if not held:
        return []
    return [Paragraph("Held-out instrument points", st["h1"]),
            Paragraph(escape(
                f"The {held['points']} instrument points, dealt into {held['folds']} folds, "
                f"each predicted by a fit (model and set-up poses) that did not see its fold: "
                f"RMS {mm(held['rms_mm'])} mm, max {mm(held['max_mm'])} mm, against "
                f"{mm(held['in_sample_rms_mm'])} mm for the fitted points: "
                f"{held_out_verdict(held)}. The folds share the set-ups and the session of the "
                "fit: this does not show how the model does on other poses."), st["body"])]


def _placements_block(result: dict, st: dict) -> list:
    """Leave one placement (or set-up) out."""
    from reportlab.platypus import Paragraph

    lopo = result["validation"].get("leave_one_placement_out")
    if not lopo:
        return []
    return [Paragraph(holdout_name(result.get("data") or {}).capitalize(), st["h1"]),
            Paragraph(f"Each {_place_word(result.get('data') or {})} predicted by the fit "
                      "that did not see it (one linearised step from the full fit, its pose "
                      "fitted to the predicted points), by the nominal the same way, and by "
                      "the full fit: RMS distance of its rows from their predicted targets. "
                      "The honest figure of how the calibration holds away from the data.",
                      st["body"]),
            table([[p["placement"], str(p["rows"]), mm(p["held_out_rms_mm"]),
                    mm(p["nominal_rms_mm"]), mm(p["fitted_rms_mm"])]
                   for p in lopo["placements"]],
                  ["placement / set-up", "rows", "held out (mm)", "nominal (mm)",
                   "fitted (mm)"], [34, 20, 38, 38, 38], align_right=(1, 2, 3, 4))]


# the figures on data the fit did not see, in the order the report shows them (a new figure
# of the result's ``validation`` section is one more block here)
HELD_OUT_BLOCKS = (_new_poses_section, _held_out_points_block, _placements_block)


def _validation_section(result: dict, st: dict) -> list:
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import CondPageBreak, Paragraph

    val = result["validation"]
    pairs = val.get("pairs") or []
    story = [CondPageBreak(80 * MM)]
    held_out = [f for block in HELD_OUT_BLOCKS for f in block(result, st)]
    story += held_out
    touches, _, _, _ = data_kinds(result.get("data") or {})
    if not pairs and (held_out or not touches):
        return story
    story += [Paragraph("Hole-distance validation", st["h1"]),
             Paragraph("For each pair of adjacent holes (neighbours along a plate axis with no "
                       "hole between), the absolute difference between the distance of their "
                       "sphere centres and the known spacing: centres from each hole's 3rd "
                       "touch (the seed paper's figure) and from all touches averaged.",
                       st["body"])]
    if not pairs:
        story.append(Paragraph("No hole pairs with a known spacing in this result (no plate "
                               "file).", st["body"]))
        return story
    loo = any(p.get("leave_one_out_third_mm") is not None for p in pairs)
    rows = []
    for p in pairs:
        row = [str(p["placement"]), f"{p['hole_a']}-{p['hole_b']}",
               mm(p.get("spacing_mm")), mm(p["before_third_mm"]),
               mm(p["after_third_mm"]), mm(p.get("before_mean_mm")),
               mm(p.get("after_mean_mm"))]
        rows.append(row + ([mm(p.get("leave_one_out_third_mm"))] if loo else []))
    header = ["placement", "holes", "spacing (mm)", "3rd touch before (mm)",
              "3rd touch after (mm)", "averaged before (mm)", "averaged after (mm)"]
    widths = [20, 16, 24, 30, 30, 29, 29]
    if loo:
        header, widths = header + ["3rd touch, hole left out (mm)"], \
            [18, 14, 20, 22, 22, 22, 22, 26]
    story.append(table(rows, header, widths, align_right=tuple(range(2, len(header)))))
    summary = val.get("summary") or {}
    labels = {"before_third": "3rd touch, before", "after_third": "3rd touch, after",
              "before_mean": "averaged, before", "after_mean": "averaged, after",
              "leave_one_out_after": "leave one hole out, 3rd touch, after",
              "leave_one_out_after_mean": "leave one hole out, averaged, after"}
    srows = [[labels.get(k, k), mm(v.get("mean")), mm(v.get("max"))]
             for k, v in summary.items() if isinstance(v, dict)]
    if srows:
        story.append(Paragraph("Summary", st["h2"]))
        story.append(table(srows, ["figure", "mean (mm)", "max (mm)"], [70, 40, 40],
                           align_right=(1, 2)))
    return story


def _other_sections(result: dict, st: dict) -> list:
    from reportlab.platypus import Paragraph

    story = [Paragraph("Outliers", st["h1"])]
    outliers = result.get("outliers") or []
    if outliers:
        rows = [[str(o.get("line", "-")), str(o.get("placement", "-")), _row_kind(o),
                 "-" if o.get("touch") is None else str(o["touch"]), mm(o.get("residual_mm")),
                 "-" if o.get("better_hole") in (None, "") else str(o["better_hole"])]
                for o in outliers]
        count = f"{len(outliers)} row{'s' if len(outliers) > 1 else ''}"
        story.append(Paragraph(f"{count} flagged and excluded from the final fit (robust fit, "
                               "then refit without them).", st["body"]))
        story.append(table(rows, ["line", "placement", "hole", "touch", "residual (mm)",
                                  "fits hole better"], [16, 24, 18, 16, 34, 40],
                           align_right=(0, 3, 4)))
    else:
        story.append(Paragraph(f"No outlying {_rows_word(result.get('data') or {})}.",
                               st["body"]))

    unc = result.get("uncertainty")
    if isinstance(unc, dict) and unc:
        story.append(Paragraph("Predicted uncertainty of the calibrated model", st["h1"]))
        rows = []
        near = near_data_label(result.get("data") or {})
        cls = f" ('{unc['prior_class']}')" if unc.get("prior_class") else ""
        names = {"workspace_mm": "calibrated model, over the workspace (random configurations "
                                 "within the limits), after rigid alignment",
                 "plate_mm": f"calibrated model, {near}",
                 "workspace_base_frame_mm": "calibrated model, over the workspace, in the "
                                            "base frame (no alignment)",
                 "prior_workspace_mm": f"the prior's spread{cls}, over the workspace: a robot "
                                       "of its tolerance class before any data",
                 "prior_plate_mm": f"the prior's spread{cls}, {near}"}
        for key, value in unc.items():
            if isinstance(value, dict):
                label = names.get(key) or key.removesuffix("_mm").replace("_", " ")
                rows.append([label, mm(value.get("mean")), mm(value.get("max"))])
        story.append(table(rows, ["position, 1 sigma", "mean (mm)", "max (mm)"],
                           [110, 34, 34], align_right=(1, 2)))
        prior = prior_spread_text(unc)
        if prior:
            story.append(Paragraph(escape(f"For comparison, {prior} (on these data the "
                                          f"nominal's residual RMS was "
                                          f"{mm((result.get('fit') or {}).get('rms_before_mm'))}"
                                          " mm)."), st["small"]))
        if unc.get("definition"):
            story.append(Paragraph(escape(str(unc["definition"])), st["small"]))

    truth = result.get("truth")
    if isinstance(truth, dict):
        story.append(Paragraph("Against the true robot (simulation)", st["h1"]))
        story.append(Paragraph(escape(f"Truth: {truth.get('file', '-')}; position errors after "
                                      "the best rigid alignment of each model onto the truth; "
                                      f"headline region: {truth.get('region', '-')}."),
                               st["body"]))
        regions = truth.get("regions")
        if not isinstance(regions, dict) or not regions:
            regions = {str(truth.get("region", "-")): truth}
        rows = []
        for name, reg in regions.items():
            if not isinstance(reg, dict):
                continue
            nom, mod = reg.get("nominal") or {}, reg.get("model") or {}
            rows.append([name, mm(nom.get("rms_mm")), mm(nom.get("max_mm")),
                         mm(mod.get("rms_mm")), mm(mod.get("max_mm")),
                         str(reg.get("description", ""))])
        story.append(table(rows, ["region", "nominal RMS (mm)", "nominal max (mm)",
                                  "calibrated RMS (mm)", "calibrated max (mm)", "sample"],
                           [18, 22, 22, 24, 24, 68], align_right=(1, 2, 3, 4)))

    solver = result["solver"]
    story.append(Paragraph("Solver", st["h1"]))
    pairs = [("Solver", str(solver.get("name", "-"))),
             ("Status", str(solver.get("status", "-"))),
             ("Converged", "yes" if solver.get("success") else
              "NO: " + (non_convergence_message(solver) or "")),
             ("Iterations", str(solver.get("iterations", "-"))),
             ("Solver time", f"{fmt(solver.get('time_s'), 3)} s"),
             ("Refits (outlier rounds)", str(solver.get("refits", "-")))]
    if solver.get("total_time_s") is not None:
        pairs.append(("Total time", f"{fmt(solver.get('total_time_s'), 3)} s"))
    known = {"name", "status", "success", "iterations", "time_s", "refits", "total_time_s",
             "stages"}
    names = {"choice": "Why this solver", "status_note": "What the status means",
             "unchanged": "Nothing calibrated, because"}
    for key, value in solver.items():
        if key not in known and not isinstance(value, (list, dict)):
            pairs.append((names.get(key, key.replace("_", " ")), str(value)))
    story.append(key_value_table(pairs))
    stages = solver.get("stages")
    if isinstance(stages, list) and stages and all(isinstance(s, dict) for s in stages):
        rows = [[str(k + 1), str(s.get("status", "-")), str(s.get("iterations", "-")),
                 fmt(s.get("time_s"), 3), fmt_sig(s.get("objective"), 6)]
                for k, s in enumerate(stages)]
        story.append(Paragraph("Stages (robust fit, then refits)", st["h2"]))
        story.append(table(rows, ["stage", "status", "iterations", "time (s)", "objective"],
                           [16, 60, 24, 24, 40], align_right=(0, 2, 3, 4)))

    story.append(Paragraph("Warnings", st["h1"]))
    warnings_ = list(result.get("warnings") or [])
    for d in (result.get("data") or {}).get("dropped_holes") or []:
        warnings_.append(f"placement {d.get('placement')}, hole {d.get('hole')} dropped: "
                         f"{d.get('reason')}")
    if warnings_:
        for w in warnings_:
            story.append(Paragraph("&bull; " + escape(w), st["body"]))
    else:
        story.append(Paragraph("None.", st["body"]))
    return story


# --------------------------------------------------------------------- entry point
def identify_report_bytes(result: dict, progress=None) -> bytes:
    """The identification report of ``result`` (schema of ``optcal identify --json``) as an
    A4 PDF; ``progress(done, total)`` is told of each section. Raises DataError when a
    required key is missing."""
    check_result(result)
    st = styles()
    sections = (_cover, _parameters_section, _poses_section, _identifiability_section,
                _fit_section, _validation_section, _other_sections)
    total = len(sections) + 1
    story = []
    for k, section in enumerate(sections):
        story += section(result, st)
        if progress is not None:
            progress(k + 1, total)
    name = result["robot"].get("name", "robot")
    pdf = pdf_bytes(story, title=f"optcal calibration report: {name}",
                    footer=f"optcal {__version__} - calibration report - {name} - "
                           f"{result.get('created', '')}")
    if progress is not None:
        progress(total, total)
    return pdf


def write_identify_report(result: dict, path: str | Path, progress=None) -> None:
    """Write the identification report of ``result`` to ``path`` as an A4 PDF, atomically
    (``identify_report_bytes``)."""
    from optcal.files.io_utils import atomic_write_bytes

    atomic_write_bytes(path, identify_report_bytes(result, progress))
