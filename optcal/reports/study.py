"""The study report: an A4 PDF of a Monte Carlo study (``optcal study``'s STUDY.json).

``write_study_report(study, path)`` writes: a cover with the settings and the headline
(confirmed against predicted); the distribution table of every arm (plan, the
alternative with ``--against``, the candidates of ``--compare``); histograms and box plots
of the workspace and plate-region RMS error after alignment and of the hole-spacing figure,
the arms side by side; with several arms the paired differences (the same true robots)
with their 95 % intervals and their distributions; the planner's prediction against the
confirmed figures; and the failed trials, if any.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from optcal import __version__
from optcal.exceptions import DataError
from optcal.reports.common import (
    build_pdf,
    escape,
    figure_flowable,
    fmt,
    fmt_sig,
    frame_width_mm,
    key_value_table,
    new_figure,
    now_utc,
    styles,
    table,
)

FIGURES = (("workspace_rms", "workspace RMS error"),
           ("plate_rms", "plate-region RMS error"),
           ("spacing_mean", "hole-spacing error (3rd touch), mean"))
REGION = ("region_rms", "region RMS error (--region)")
STATS = ("median", "p10", "p90", "mean")
COLOURS = ("#2b6cb0", "#c05621", "#2f855a", "#6b46c1", "#b7791f", "#c53030", "#319795")


def check_study(study) -> None:
    """Raise DataError naming the first missing key of a study dict."""
    if not isinstance(study, dict):
        raise DataError(None, "a study must be a mapping")
    for key in ("trials", "seed", "settings", "plan", "predicted"):
        if key not in study:
            raise DataError(None, "missing required key", key=key)
    for name, block in _arms(study):
        for key in ("label", "values", "failed", *(f for f, _ in FIGURES)):
            if key not in block:
                raise DataError(None, "missing required key", key=f"{name}.{key}")


def _figures(study: dict) -> tuple[tuple[str, str], ...]:
    """(key, label) of the study's figures: FIGURES, and the region's when it has one."""
    return FIGURES + ((REGION,) if REGION[0] in study["plan"] else ())


def _position_figures(study: dict) -> list[tuple[str, str]]:
    """The figures that are position errors (the predicted ones)."""
    return [f for f in _figures(study) if f[0] != "spacing_mean"]


def _arms(study: dict) -> list[tuple[str, dict]]:
    """(name, block) of every arm: the plan, the alternative, the --compare candidates."""
    names = ["plan", "against"] + sorted((k for k in study if k.startswith("compare_")),
                                         key=lambda k: int(k.split("_")[1]))
    return [(k, study[k]) for k in names if isinstance(study.get(k), dict)]


def _colour(k: int) -> str:
    return COLOURS[k % len(COLOURS)]


def _values(block: dict, figure: str) -> np.ndarray:
    return np.array([v for v in block["values"][figure] if v is not None], dtype=float)


def headline_lines(study: dict) -> list[str]:
    """The cover's headline: confirmed medians (10-90 %), predicted, the alternative."""
    plan, pred = study["plan"], study.get("predicted") or {}
    lines = []
    for figure, label in _figures(study):
        d = plan[figure]
        text = (f"{_upper(label)}: median {fmt(d['median'], 4)} mm (10-90 %: "
                f"{fmt(d['p10'], 4)} to {fmt(d['p90'], 4)} mm, mean {fmt(d['mean'], 4)})")
        p = pred.get(figure) if isinstance(pred, dict) else None
        if isinstance(p, dict) and p.get("median"):
            text += (f"; predicted median {fmt(p['median'], 4)} mm, confirmed / predicted "
                     f"{fmt_sig(d['median'] / p['median'], 3)}")
        lines.append(text + ".")
    against = study.get("against")
    if isinstance(against, dict):
        for figure, label in _position_figures(study):
            a, b = plan[figure]["median"], against[figure]["median"]
            if a is not None and b:
                lines.append(f"{_upper(label)}, median: plan / {against['label']} "
                             f"{fmt_sig(a / b, 3)} ({fmt(a, 4)} against {fmt(b, 4)} mm).")
    failed = sum(len(block["failed"]) for _, block in _arms(study))
    if failed:
        lines.append(f"{failed} trial(s) failed and are left out (listed at the end).")
    return lines


def _upper(text: str) -> str:
    return text[:1].upper() + text[1:]


def _histograms(study: dict):
    from matplotlib.ticker import MaxNLocator

    fig = new_figure(170, 58)
    pred = study.get("predicted") or {}
    for col, (figure, label) in enumerate(_figures(study)):
        ax = fig.add_subplot(1, len(_figures(study)), col + 1)
        arms = _arms(study)
        every = np.concatenate([_values(b, figure) for _, b in arms])
        if every.size:
            lo, hi = float(every.min()), float(every.max())
            edges = np.linspace(lo, hi if hi > lo else lo + 1e-6, 21)
            for k, (_, block) in enumerate(arms):
                ax.hist(_values(block, figure), bins=edges, alpha=0.55, color=_colour(k),
                        label=block["label"])
        p = pred.get(figure) if isinstance(pred, dict) else None
        if isinstance(p, dict) and p.get("median") is not None:
            ax.axvline(p["median"], color="#222222", ls="--", lw=0.9,
                       label="predicted median (plan)")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        _style_histogram(ax, label, first=col == 0)
    fig.tight_layout()
    return fig


def _style_histogram(ax, title: str, first: bool) -> None:
    """Title, mm axis, and the trial count and legend on the first panel of a row."""
    ax.set_title(title, fontsize=6.5)
    ax.set_xlabel("mm", fontsize=6)
    ax.set_ylabel("trials" if first else "", fontsize=6)
    ax.tick_params(labelsize=5.5)
    if first:
        ax.legend(fontsize=5, frameon=False)


def _box_plots(study: dict):
    fig = new_figure(170, 58)
    pred = study.get("predicted") or {}
    for col, (figure, label) in enumerate(_figures(study)):
        ax = fig.add_subplot(1, len(_figures(study)), col + 1)
        arms = _arms(study)
        data = [_values(b, figure) for _, b in arms]
        labels = [b["label"] for _, b in arms]
        p = pred.get(figure) if isinstance(pred, dict) else None
        keep = [k for k, d in enumerate(data) if d.size]
        if keep:
            ax.boxplot([data[k] for k in keep], positions=[k + 1 for k in keep],
                       whis=(10, 90), widths=0.5, showmeans=True,
                       meanprops={"marker": "^", "markersize": 3})
        ticks = list(range(1, len(data) + 1))
        if isinstance(p, dict) and p.get("median") is not None:
            x = len(data) + 1
            ax.errorbar([x], [p["median"]], yerr=[[p["median"] - p["p10"]],
                                                  [p["p90"] - p["median"]]],
                        fmt="o", color="#222222", ms=3, capsize=3, lw=0.9)
            ticks.append(x)
            labels.append("predicted (plan)")
        ax.set_xticks(ticks)
        ax.set_xticklabels(labels, fontsize=5, rotation=20, ha="right")
        ax.set_title(label, fontsize=6.5)
        ax.set_ylabel("mm" if col == 0 else "", fontsize=6)
        ax.tick_params(axis="y", labelsize=5.5)
    fig.tight_layout()
    return fig


def _pair_rows(study: dict) -> list[list[str]]:
    """One row per pair and position figure: the mean paired difference b - a and its
    95 % interval, mm."""
    labels = dict(_position_figures(study))
    rows = []
    for p in study.get("pairs") or ():
        for figure, label in labels.items():
            d = p.get(figure) or {}
            low, high = d.get("ci95") or (None, None)
            rows.append([f"{p['b_label']} - {p['a_label']}", label, str(d.get("trials")),
                         fmt(d.get("mean"), 4), fmt(low, 4), fmt(high, 4)])
    return rows


def _pair_histograms(study: dict):
    """Per position figure, the distribution over the trials of each pair's difference."""
    names = dict(_arms(study))
    figures = _position_figures(study)
    fig = new_figure(170, 58)
    for col, (figure, label) in enumerate(figures):
        ax = fig.add_subplot(1, len(figures), col + 1)
        for k, p in enumerate(study.get("pairs") or ()):
            a, b = names[p["a"]]["values"][figure], names[p["b"]]["values"][figure]
            d = np.array([y - x for x, y in zip(a, b, strict=True)
                          if x is not None and y is not None], dtype=float)
            if d.size:
                ax.hist(d, bins=21, alpha=0.55, color=_colour(k),
                        label=f"{p['b_label']} - {p['a_label']}")
        ax.axvline(0.0, color="#222222", lw=0.8)
        _style_histogram(ax, f"difference in {label}", first=col == 0)
    fig.tight_layout()
    return fig


def _settings_pairs(study: dict, engine: str | None) -> list[tuple[str, str]]:
    s = study["settings"]
    plan = study["plan"]
    decimals = s.get("joint_decimals")
    pairs = [
        ("Robot", str(s.get("robot"))),
        ("Plate", str(s.get("plate"))),
        ("Plan", f"{plan.get('file') or plan['label']}: {plan.get('touches')} touches"),
    ]
    against = study.get("against")
    if isinstance(against, dict):
        pairs.append(("Against", f"{against['label']} ({against.get('kind')}): "
                                 f"{against.get('touches')} touches per trial"))
    for name, block in _arms(study):
        if name.startswith("compare_"):
            pairs.append(("Compared", f"{block['label']}: {block.get('touches')} touches "
                                      "per trial"))
    until = study.get("until")
    if isinstance(until, dict):
        pairs.append(("Until", f"every 95 % interval narrower than "
                               f"{fmt_sig(until.get('width_mm'), 4)} mm: "
                               + ("met" if until.get("met") else "not met (trials reached)")))
    pairs += [
        ("Trials", f"{study['trials']} per arm; completed: "
                   + ", ".join(f"{b['label']} {b.get('completed')}" for _, b in _arms(study))),
        ("Seed", f"{study['seed']} (trial k's numbers depend only on the seed and k)"),
        ("True robots", f"preset '{s.get('preset')}' x {fmt_sig(s.get('error_scale'), 4)} "
                        "(nominal + Gaussian parameter errors)"),
        ("Seating noise", f"{fmt_sig(s.get('seat_noise_mm'), 4)} mm, 1 sigma per axis"),
        ("Joint noise", f"{fmt_sig(s.get('joint_noise'), 4)} deg (mm for prismatic joints), "
                        "1 sigma" + ("" if decimals is None else
                                     f"; readings rounded to {decimals} decimals")),
        ("Identification", "optcal identify with the plate pattern (defaults)"),
        ("Score", f"after the best rigid alignment onto the true robot, over "
                  f"{s.get('eval_count')} configurations per region, drawn once for the "
                  "whole study on the nominal robot (workspace: uniform within the joint "
                  "limits; plate region: the nominal seated in the holes); hole spacing "
                  "from each hole's 3rd touch"),
    ]
    region = s.get("region")
    if isinstance(region, dict):
        where = ("box " + ", ".join(f"{a}: {fmt(lo, 0)} to {fmt(hi, 0)}" for a, (lo, hi)
                                    in zip("xyz", region["box"], strict=True)) + " mm"
                 if region.get("source") == "box" else f"the joint targets of "
                 f"{region.get('source')}")
        pairs.append(("Region", f"{where}: {region.get('configurations')} configurations "
                                "of the nominal, each aligned on its own"))
    if engine:
        pairs.append(("Engine", engine))
    pairs += [("Report written", now_utc()), ("optcal version", __version__)]
    return pairs


def _distribution_table(study: dict):
    rows = []
    for _, block in _arms(study):
        for figure, label in _figures(study):
            d = block[figure]
            rows.append([block["label"], label, *(fmt(d[k], 4) for k in STATS)])
    return table(rows, ["arm", "figure (mm)", "median", "p10", "p90", "mean"],
                 [42, 56, 20, 20, 20, 20], align_right=(2, 3, 4, 5))


def _prediction_rows(study: dict) -> list[list[str]]:
    rows = []
    for name, block in _arms(study):
        pred = study.get("predicted") if name == "plan" else block.get("predicted")
        if not isinstance(pred, dict):
            continue
        for figure, label in _position_figures(study):
            p = pred.get(figure) or {}
            x = _values(block, figure)
            confirmed = {**block[figure],
                         "rms": float(np.sqrt(np.mean(x ** 2))) if x.size else None}
            for stat in ("median", "mean", "p10", "p90", "rms"):
                pv, cv = p.get(stat), confirmed.get(stat)
                ratio = fmt_sig(cv / pv, 3) if pv and cv is not None else "-"
                rows.append([block["label"], f"{label}, {stat}", fmt(pv, 4), fmt(cv, 4),
                             ratio])
    return rows


def write_study_report(study: dict, path: str | Path, engine: str | None = None) -> None:
    """Write the report of ``study`` (STUDY.json's layout) to ``path`` as an A4 PDF,
    atomically. ``engine``: where the trials ran, for the cover (not in the JSON)."""
    from reportlab.lib import colors
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import Paragraph, Spacer, Table, TableStyle

    check_study(study)
    st = styles()
    s = study["settings"]
    story = [Paragraph("Monte Carlo study of a calibration plan", st["title"]),
             Paragraph(escape(f"robot {s.get('robot')} on plate {s.get('plate')}: "
                              f"{study['trials']} simulated calibrations of the plan"
                              + (f" and of {study['against']['label']}"
                                 if isinstance(study.get("against"), dict) else "")
                              + "".join(f" and of {b['label']}" for n, b in _arms(study)
                                        if n.startswith("compare_"))),
                       st["subtitle"]),
             key_value_table(_settings_pairs(study, engine)), Spacer(1, 4 * MM),
             Paragraph("Headline", st["h2"])]
    box = Table([[Paragraph(escape(line), st["headline"])] for line in headline_lines(study)],
                colWidths=[frame_width_mm() * MM])
    box.setStyle(TableStyle([
        ("BOX", (0, 0), (-1, -1), 0.8, colors.HexColor("#2b6cb0")),
        ("BACKGROUND", (0, 0), (-1, -1), colors.HexColor("#eef4fb")),
        ("TOPPADDING", (0, 0), (-1, -1), 3), ("BOTTOMPADDING", (0, 0), (-1, -1), 3),
        ("LEFTPADDING", (0, 0), (-1, -1), 6), ("RIGHTPADDING", (0, 0), (-1, -1), 6)]))
    story += [box, Paragraph("Distributions over the trials", st["h1"]),
              Paragraph("Each trial draws a true robot, touches where the arm says (the same "
                        "true robot for every arm of a trial), identifies with the plate "
                        "pattern and scores the calibrated model against the truth. p10 and "
                        "p90: 10th and 90th percentiles. Lengths in mm.", st["body"]),
              _distribution_table(study), figure_flowable(_histograms(study)),
              Paragraph("Box plots: the box spans the quartiles, the whiskers the 10th to "
                        "90th percentiles, the triangle is the mean; the planner's predicted "
                        "distribution (median, 10-90 %) beside them.", st["small"]),
              figure_flowable(_box_plots(study))]
    pair_rows = _pair_rows(study)
    if pair_rows:
        story += [Paragraph("Paired differences", st["h1"]),
                  Paragraph("Trial k of every arm calibrates the same true robot, so the "
                            "arms are compared trial by trial: the mean difference b - a "
                            "over the trials both completed (positive: b is worse) and its "
                            "95 % Student-t confidence interval. Lengths in mm.", st["body"]),
                  table(pair_rows, ["pair (b - a)", "figure (mm)", "pairs", "mean",
                                    "95 % low", "95 % high"], [50, 46, 16, 20, 20, 20],
                        align_right=(2, 3, 4, 5)),
                  figure_flowable(_pair_histograms(study))]
    rows = _prediction_rows(study)
    story += [Paragraph("Predicted against confirmed", st["h1"]),
              Paragraph("The planner's prediction comes from the plan's information (the "
                        "linearised calibration with the plate pattern at the seating and "
                        "joint noise above): the distribution over calibrations of the RMS "
                        "error after alignment. rms: the root mean square over the trials "
                        "(the planner's 1-sigma figure). ratio = confirmed / predicted.",
                        st["body"])]
    if rows:
        story.append(table(rows, ["arm", "figure (mm)", "predicted", "confirmed", "ratio"],
                           [42, 62, 25, 25, 24], align_right=(2, 3, 4)))
    else:
        story.append(Paragraph("No prediction in this study.", st["body"]))
    failed = [[block["label"], str(f["trial"]), str(f["reason"])]
              for _, block in _arms(study) for f in block["failed"]]
    if failed:
        story += [Paragraph("Failed trials", st["h1"]),
                  table(failed, ["arm", "trial", "reason"], [42, 16, 120], align_right=(1,))]
    build_pdf(story, path, title=f"optcal study: {s.get('robot')}",
              footer=f"optcal {__version__} - Monte Carlo study - {s.get('robot')} on "
                     f"{s.get('plate')} - seed {study['seed']}")

