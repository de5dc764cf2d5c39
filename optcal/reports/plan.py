"""The plan report: an A4 PDF of a calibration plan (``planning``'s ``PlanResult.to_dict()``).

``plan_report_pdf(plan, plate)`` makes (``write_plan_report`` writes): a cover with the
robot, the plate, the criterion and the headline (the predicted error against an operator's
hand and random plans, the gap to the bound); where the plates go and the design's error
map (a top and a side view of the region, the chosen placements among the candidate ones,
the error at the region's points); the figures table and bar charts against random plans
and an operator's; the relaxation's bound against the rounded and the exchanged plan; a 3D
picture per placement of the plate, its holes and the planned stylus directions; and, for
each placement and hole, the touches with their joint values (the robot file's units) and
tilts (deg).
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import Any

from optcal import __version__
from optcal.exceptions import DataError
from optcal.reports.common import (
    escape,
    figure_flowable,
    fmt,
    fmt_sig,
    frame_width_mm,
    headline_box,
    key_value_table,
    new_figure,
    now_utc,
    pdf_bytes,
    require_keys,
    styles,
    table,
)

REQUIRED = ("robot", "criterion", "joint_names", "touches", "indices")
TOUCH_KEYS = ("placement", "hole", "q", "tilt_deg")
WEIGHED = "each touch weighed by its covariance"
# key: (name, meaning, unit). "The predicted error" is pred_std_mm, and only it.
INDEX_LABELS = {
    "pred_std_mm": ("predicted error",
                    "1-sigma (RMS) position error over the region (the workspace without one) "
                    "predicted for what optcal identify gives from the plan, the calibration "
                    "it is for, with the shop floor's errors: touches up to the operator's "
                    "orientation error off the plan", "mm"),
    "pred_std_planned_mm": ("predicted error, as planned",
                            "the same with every touch exactly at its planned orientation",
                            "mm"),
    "pred_median_mm": ("predicted error, median",
                       "the median over calibrations of the error as planned (whose RMS is "
                       "the predicted error as planned)", "mm"),
    "pred_std_design_mm": ("design criterion",
                           f"the design's I criterion as an error: the same, {WEIGHED} (the "
                           "relaxation bounds it)", "mm"),
    "O1": ("O1", "geometric mean of the singular values / sqrt(touches), each hole's point "
           "eliminated", "scaled mm"),
    "O2": ("O2", "inverse condition number (smallest / largest)", "-"),
    "O3": ("O3", "smallest singular value", "scaled mm"),
    "O4": ("O4", "noise amplification index (smallest^2 / largest)", "scaled mm"),
    "O5": ("O5", "1 / sum(1 / singular value)", "scaled mm"),
    "log_det": ("log det", "log det of the information, each hole's point eliminated (D "
                "criterion)", "-"),
}
_CALIBRATIONS = {"plate_pattern": ("plate pattern", "with the plate pattern (optcal identify "
                                   "--plate)"),
                 "hole_points": ("hole points", "each hole's point unknown (optcal identify "
                                 "without --plate)")}
_OVER = {"workspace": ("workspace", "over the workspace (random configurations within the "
                       "limits)"),
         "plate": ("at the plates", "at the configurations that seat the probe on the plates"),
         "region": ("region", "over the region")}
INDEX_LABELS.update({
    f"{cal}_{over}_mm": (f"{cal_name}, {over_name}",
                         f"1-sigma position error {over_text}, calibration {cal_text}, "
                         f"{WEIGHED}", "mm")
    for cal, (cal_name, cal_text) in _CALIBRATIONS.items()
    for over, (over_name, over_text) in _OVER.items()})


def predicted_error_sentence(plan: dict) -> str | None:
    """The plan's headline sentence: its predicted error (``pred_std_mm``) against an
    operator's hand and random plans; None when the plan has no such figure. The terminal,
    the demo and the report print this same sentence."""
    p = plan["indices"].get("plan") or {}
    if not _is_number(p.get("pred_std_mm")):
        return None
    rand = plan["indices"].get("random") or {}
    med = rand.get("median") or {}
    omed = (plan["indices"].get("operator") or {}).get("median") or {}
    shop = plan.get("shop_floor") or {}
    over = "the region" if plan.get("region") else "the workspace"
    text = (f"Predicted error over {over}: {fmt_sig(p['pred_std_mm'], 4)} mm (1 sigma, RMS, "
            f"for optcal identify with the {plan.get('design_calibration', 'plate pattern')}; "
            f"seating noise {fmt_sig(plan.get('noise_mm'), 3)} mm, joint noise "
            f"{fmt_sig(shop.get('joint_noise', plan.get('joint_noise_deg')), 3)} deg")
    if shop.get("joint_decimals") is not None:
        text += f", readings to {shop['joint_decimals']} decimals"
    text += f", touches {fmt_sig(shop.get('orientation_error_deg'), 3)} deg off the plan)"
    if _is_number(omed.get("pred_std_mm")):
        text += (f"; an operator's hand (one arm branch per placement) "
                 f"{fmt_sig(omed['pred_std_mm'], 4)} mm (plan / operator "
                 f"{fmt_sig(p['pred_std_mm'] / omed['pred_std_mm'], 3)})")
    if _is_number(med.get("pred_std_mm")):
        text += (f"; median of {rand.get('count', '?')} random plans "
                 f"{fmt_sig(med['pred_std_mm'], 4)} mm")
    return text + "."


DESIGN_FOR = {"hole points": "each hole's point an unknown (optcal identify without --plate)",
              "plate pattern": "the known hole pattern, one unknown pose per placement "
                               "(optcal identify --plate)"}


def lower_is_better(key: str) -> bool:
    """Predicted errors (mm) are better small; the observability indices and log det large."""
    return INDEX_LABELS.get(key, ("", "", ""))[2] == "mm"
STYLUS_DRAW_MM = 40.0


def _is_number(value: Any) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_plan(plan: Any, file: str | None = None) -> None:
    """Raise DataError naming the missing or malformed key of a plan dict."""
    require_keys(plan, REQUIRED, file, "a plan")
    if not isinstance(plan["touches"], list) or not plan["touches"]:
        raise DataError(file, "must be a non-empty list", key="touches")
    n = len(plan["joint_names"])
    for k, t in enumerate(plan["touches"]):
        require_keys(t, TOUCH_KEYS, file, "a touch", at=f"touches[{k}].")
        if len(t["q"]) != n:
            raise DataError(file, f"has {len(t['q'])} joint values, expected {n}",
                            key=f"touches[{k}].q")
    if not isinstance(plan["indices"], dict) or "plan" not in plan["indices"]:
        raise DataError(file, "missing required key", key="indices.plan")


def joint_decimals(unit: str) -> int:
    """Decimals of a joint value in the touch tables (3 for deg and mm, 5 for rad)."""
    return 5 if unit == "rad" else 3


# --------------------------------------------------------------------- figures
def _plate_figure(plan: dict, plate, placements: list[str]):
    import numpy as np

    cols = min(3, len(placements))  # three side by side still fit the cover
    rows = math.ceil(len(placements) / cols)
    fig = new_figure(170, (85 if cols < 3 else 62) * rows)
    cmap = _colours(len(plate.hole_ids))
    for k, name in enumerate(placements):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        points = []
        if name in plate.placements:
            T = plate.placements[name].T_world_plate()
            holes = np.array([plate.holes[h] for h in plate.hole_ids], dtype=float)
            lo, hi = holes.min(0) - 15.0, holes.max(0) + 15.0
            corners = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                                [lo[0], hi[1], 0], [lo[0], lo[1], 0]])
            cw = corners @ T[:3, :3].T + T[:3, 3]
            ax.plot(cw[:, 0], cw[:, 1], cw[:, 2], color="#555555", lw=1.0)
            from mpl_toolkits.mplot3d.art3d import Poly3DCollection

            ax.add_collection3d(Poly3DCollection([cw[:4]], facecolor="#cbd5e0", alpha=0.5,
                                                 edgecolor="none"))
            hw = holes @ T[:3, :3].T + T[:3, 3]
            ax.scatter(hw[:, 0], hw[:, 1], hw[:, 2], color=cmap[:len(hw)], s=14,
                       depthshade=False)
            for hid, p in zip(plate.hole_ids, hw, strict=True):
                ax.text(p[0], p[1], p[2] - 6.0, hid, fontsize=6, color="#222222")
            points += list(cw)
        segments, colours = [], []  # one collection: a line per touch would draw slowly
        for t in plan["touches"]:
            if t["placement"] != name or t.get("sphere") is None or t.get("axis") is None:
                continue
            s = np.asarray(t["sphere"], dtype=float)
            u = np.asarray(t["axis"], dtype=float)
            u = u / max(np.linalg.norm(u), 1e-12)
            tail = s - STYLUS_DRAW_MM * u  # the stylus runs from the flange to the tip
            h = plate.hole_ids.index(str(t["hole"])) if str(t["hole"]) in plate.hole_ids else 0
            segments.append([tail, s])
            colours.append(cmap[h])
            points += [s, tail]
        if segments:
            from mpl_toolkits.mplot3d.art3d import Line3DCollection

            ax.add_collection3d(Line3DCollection(segments, colors=colours, linewidths=0.9))
        if points:
            P = np.asarray(points)
            centre, half = P.mean(0), (P.max(0) - P.min(0)).max() / 2 + 5.0
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_title(f"placement {name}" + (": plate, holes, stylus directions" if cols < 3
                                            else ""), fontsize=8)
        for axis, label in ((ax.xaxis, "x (mm)"), (ax.yaxis, "y (mm)"), (ax.zaxis, "z (mm)")):
            axis.set_label_text(label, fontsize=6)
        ax.tick_params(labelsize=5.5)
        ax.view_init(elev=28, azim=-60)
    fig.tight_layout()
    return fig


def _colours(count: int):
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(k % 10) for k in range(max(count, 1))]


FIGURE_KEYS = ("pred_std_mm", "pred_std_design_mm", "log_det")
FIGURE_DPI = 150  # enough for print at 170 mm; the PDF lays out faster than at 200


def _indices_figure(indices: dict):
    plan = indices.get("plan") or {}
    rand = indices.get("random") or {}
    keys = [k for k in FIGURE_KEYS if _is_number(plan.get(k))]
    cols = 3
    rows = math.ceil(len(keys) / cols)
    fig = new_figure(170, 38 * rows + 6)
    series = [("plan", plan, "#2b6cb0"), ("random best", rand.get("best") or {}, "#68a0cf"),
              ("random median", rand.get("median") or {}, "#a0aec0"),
              ("random worst", rand.get("worst") or {}, "#c05621"),
              ("operator median", (indices.get("operator") or {}).get("median") or {},
               "#805ad5")]
    for k, key in enumerate(keys):
        ax = fig.add_subplot(rows, cols, k + 1)
        labels, values, colours = [], [], []
        for label, src, colour in series:
            if _is_number(src.get(key)):
                labels.append(label.replace("random ", "r. ").replace("operator ", "op. "))
                values.append(float(src[key]))
                colours.append(colour)
        ax.bar(range(len(values)), values, color=colours)
        ax.set_xticks(range(len(values)))
        ax.set_xticklabels(labels, fontsize=5.5, rotation=30, ha="right")
        name, _, unit = INDEX_LABELS.get(key, (key, "", ""))
        better = "lower" if lower_is_better(key) else "higher"
        ax.set_title(f"{name} ({better} is better)", fontsize=6.5)
        if unit == "mm":
            ax.set_ylabel("mm", fontsize=6)
        ax.tick_params(axis="y", labelsize=5.5)
        if values and min(values) > 0 and max(values) / min(values) > 100:
            ax.set_yscale("log")
        else:
            from matplotlib.ticker import FormatStrFormatter

            ax.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
    fig.suptitle(f"The plan against {rand.get('count', '?')} random plans and an operator's "
                 "hand", fontsize=8)
    fig.tight_layout()
    return fig


def _relaxation_figure(relax: dict):
    fig = new_figure(170, 45)
    ax = fig.add_subplot(1, 1, 1)
    items = [(label, relax.get(key)) for key, label in
             (("bound", "relaxation bound"), ("rounded", "rounded"),
              ("exchanged", "after exchange"))]
    items = [(lab, float(v)) for lab, v in items if _is_number(v)]
    ax.barh(range(len(items)), [v for _, v in items],
            color=["#a0aec0", "#c05621", "#2b6cb0"][:len(items)])
    ax.set_yticks(range(len(items)))
    ax.set_yticklabels([lab for lab, _ in items], fontsize=7)
    ax.invert_yaxis()
    values = [v for _, v in items]
    if values:
        span = max(values) - min(values)
        pad = max(span * 0.6, abs(max(values)) * 0.02, 1e-9)
        ax.set_xlim(min(values) - pad, max(values) + pad)
    for y, (_, v) in enumerate(items):
        ax.text(v, y, f" {v:.4g}", va="center", fontsize=6.5)
    ax.set_xlabel(f"criterion {relax.get('criterion', '')} value", fontsize=7)
    ax.tick_params(axis="x", labelsize=6.5)
    ax.set_title("Convex relaxation bound against the rounded and the exchanged plan",
                 fontsize=8)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------- sections
def headline_lines(plan: dict) -> list[str]:
    """The headline sentences: the predicted error against an operator's hand and random
    plans, the indices, the gap to the bound, and where the placements came from."""
    lines = []
    p = plan["indices"].get("plan") or {}
    rand = plan["indices"].get("random") or {}
    med = rand.get("median") or {}
    count = rand.get("count", "?")
    sentence = predicted_error_sentence(plan)
    if sentence:
        lines.append(sentence)
    for key in ("log_det", "O1"):
        if p.get(key) is None:
            continue
        _, meaning, _ = INDEX_LABELS[key]
        text = f"{meaning[0].upper()}{meaning[1:]}: plan {fmt_sig(p[key], 5)}"
        if med.get(key) is not None:
            text += f", median of {count} random plans {fmt_sig(med[key], 5)}"
        lines.append(text + ".")
    relax = plan.get("relaxation")
    if isinstance(relax, dict) and relax.get("bound") is not None:
        text = (f"Relaxation bound {fmt_sig(relax.get('bound'), 6)}, rounded "
                f"{fmt_sig(relax.get('rounded'), 6)}, after exchange "
                f"{fmt_sig(relax.get('exchanged'), 6)} (gap {fmt_sig(relax.get('gap'), 4)}")
        if _is_number(relax.get("error_gap")) and math.isfinite(relax["error_gap"]):
            text += (f": no plan of these candidates has a design criterion "
                     f"more than {fmt(100 * relax['error_gap'], 2)} % smaller")
        lines.append(text + ").")
    faces = faces_sentence(plan)
    if faces:
        lines.append(faces)
    placements = plan.get("placements")
    if isinstance(placements, dict) and placements:
        lines.append(f"Placements chosen by the planner: {placements.get('count')} of "
                     f"{placements.get('candidates')} candidate placements in the region "
                     f"({placements.get('admissible')} admissible); that design is within "
                     f"{fmt(100 * placements.get('error_gap', math.nan), 2)} % of its bound "
                     "over every candidate placement and touch.")
    return lines


def faces_sentence(plan: dict) -> str | None:
    """What the plan's face touches buy (None for a plan without faces)."""
    f = plan.get("faces")
    if not isinstance(f, dict) or not f:
        return None
    where = "; ".join(f"placement {p}: " + ", ".join(f"{n} on {k}" for k, n in v.items())
                      for p, v in (f.get("per_face") or {}).items()) or "none chosen"
    text = (f"Faces {', '.join(str(x) for x in f.get('faces', []))}: "
            f"{f.get('face_touches')} of the {f.get('touches')} touches rest the probe on a "
            f"face ({where})")
    if _is_number(f.get("holes_only_mm")) and _is_number(f.get("with_faces_mm")):
        text += (f"; predicted error {fmt_sig(f['holes_only_mm'], 4)} mm with holes only, "
                 f"{fmt_sig(f['with_faces_mm'], 4)} mm with holes and faces at the same "
                 "number of touches (the other figures: the plan of holes only)")
    return text + "."


def _cover(plan: dict, plate, st: dict) -> list:
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import Paragraph, Spacer

    robot = plan["robot"] if isinstance(plan["robot"], dict) else {"name": str(plan["robot"])}
    pl = plan.get("plate") if isinstance(plan.get("plate"), dict) else {}
    touches = plan["touches"]
    placements = list(dict.fromkeys(str(t["placement"]) for t in touches))
    holes = len({(str(t["placement"]), str(t["hole"])) for t in touches if str(t["hole"])})
    timing = plan.get("timing_s") or {}
    pairs = [
        ("Robot", f"{robot.get('name')} ({robot.get('file', '-')})"),
        ("Plate", f"{pl.get('name', plate.name)} ({pl.get('file', '-')}): "
                  f"{len(plate.hole_ids)} holes, max tilt "
                  f"{fmt(math.degrees(plate.max_tilt), 1)} deg"),
        ("Plan", f"{len(touches)} touches, {holes} holes, placements {', '.join(placements)}; "
                 f"{plan.get('touches_per_hole', '-')} touches per hole chosen from "
                 f"{plan.get('candidates_per_hole', '-')} candidates"),
        ("Criterion", f"{plan.get('criterion')}, designed for the calibration with "
                      f"{DESIGN_FOR.get(plan.get('design_calibration'), 'hole points')}"),
        ("Seed", str(plan.get("seed", "-"))),
        ("Assumed noise", f"{fmt(plan.get('noise_mm'), 4)} mm (1 sigma per axis)"),
        ("Planning time", ", ".join(f"{k.replace('_', ' ')} {fmt(v, 2)} s"
                                    for k, v in timing.items()) or "-"),
        ("Planned", str(plan.get("created", "-"))),
        ("Report written", now_utc()),
        ("optcal version", f"{plan.get('optcal_version', '-')} (plan), {__version__} (report)"),
    ]
    story = [Paragraph("Calibration plan", st["title"]),
             Paragraph(escape(f"robot {robot.get('name')} on plate {plate.name} - where to "
                              "touch each hole, and how"), st["subtitle"]),
             key_value_table(pairs), Spacer(1, 5 * MM), Paragraph("Headline", st["h2"])]
    rows = [[Paragraph(escape(line), st["headline"])] for line in headline_lines(plan)]
    if rows:
        story.append(headline_box(rows))
    story.append(Paragraph(
        "Units: lengths in mm, angles in deg, joint values in the robot file's units. Tilt = "
        "angle between the stylus and the hole's axis (the plate's -z).", st["small"]))
    story.append(figure_flowable(_plate_figure(plan, plate, placements), dpi=FIGURE_DPI))
    return story


def _outline(plate, placement):
    """The plate's outline (5, 3) in the world: its holes' box grown by 15 mm."""
    import numpy as np

    T = placement.T_world_plate()
    holes = np.array([plate.holes[h] for h in plate.hole_ids], dtype=float)
    lo, hi = holes.min(0) - 15.0, holes.max(0) + 15.0
    corners = np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0],
                        [lo[0], hi[1], 0], [lo[0], lo[1], 0]])
    return corners @ T[:3, :3].T + T[:3, 3]


def _region_figure(plan: dict, plate):
    """Top (x-y) and side (x-z) views: the design's error at the region's points, the
    region's box, the candidate placements (grey; dashed: not admissible) and the plates."""
    import numpy as np
    from matplotlib.patches import Rectangle

    from optcal.files.plate import Placement

    emap = plan.get("error_map") or {}
    pts = np.asarray(emap.get("points") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
    err = np.asarray(emap.get("std_mm") or np.zeros(0), dtype=float)
    region = plan.get("region") or {}
    box = np.asarray(region.get("box"), dtype=float) if region.get("box") else None
    cands = (plan.get("placements") or {}).get("candidate_placements") or {}
    fig = new_figure(170, 82)
    scatter = None
    for k, (i, j, label) in enumerate(((0, 1, "top view (x, y)"), (0, 2, "side view (x, z)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        if len(pts):
            order = np.argsort(err)
            scatter = ax.scatter(pts[order, i], pts[order, j], c=err[order], s=5,
                                 cmap="viridis", vmin=0.0, vmax=float(np.percentile(err, 98)))
        if box is not None:
            ax.add_patch(Rectangle((box[i, 0], box[j, 0]), box[i, 1] - box[i, 0],
                                   box[j, 1] - box[j, 0], fill=False, lw=0.8, ls="--",
                                   color="#444444"))
        for name, c in cands.items():
            pl = Placement(name, tuple(c["xyz"]), (0.0, 0.0, math.radians(c["yaw_deg"])))
            o = _outline(plate, pl)
            ax.plot(o[:, i], o[:, j], color="#a0aec0", lw=0.5,
                    ls="-" if c.get("admissible") else ":")
        labels: dict[tuple, list[str]] = {}  # plates that coincide in this view: one label
        for name, pl in plate.placements.items():
            o = _outline(plate, pl)
            ax.plot(o[:, i], o[:, j], color="#c05621", lw=1.4)
            key = (round(o[:4, i].mean()), round(o[:4, j].mean()))
            labels.setdefault(key, []).append(name)
        for (x, y), names in labels.items():
            ax.text(x, y, ", ".join(names), fontsize=7, color="#c05621", ha="center",
                    va="center", fontweight="bold")
        ax.plot([0.0], [0.0], marker="P", color="#222222", ms=6)
        ax.set_xlabel(f"{'xyz'[i]} (mm)", fontsize=7)
        ax.set_ylabel(f"{'xyz'[j]} (mm)", fontsize=7)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
        ax.set_title(label, fontsize=8)
    if scatter is not None:
        bar = fig.colorbar(scatter, ax=fig.axes, shrink=0.8, pad=0.02)
        bar.set_label("design's 1-sigma error (mm)", fontsize=7)
        bar.ax.tick_params(labelsize=6)
    return fig


def _region_section(plan: dict, plate, st: dict) -> list:
    import numpy as np
    from reportlab.platypus import PageBreak, Paragraph

    region = plan.get("region")
    emap = plan.get("error_map") or {}
    err = np.asarray(emap.get("std_mm") or [], dtype=float)
    over = "the region" if region else "the workspace (random configurations within the limits)"
    story = [PageBreak(), Paragraph("Where the plate goes, and where the error is", st["h1"])]
    text = (f"Each dot is a configuration of {over}, coloured by the 1-sigma position error "
            "the design predicts there for the calibrated model (touches as planned, each "
            "weighed by its covariance, rigid motion of the world removed: the RMS over the "
            "dots is the design criterion); the cross is the robot's base origin. The "
            "plates are outlined in orange")
    placements = plan.get("placements")
    if isinstance(placements, dict) and placements:
        text += (f"; the {placements.get('candidates')} candidate placements the planner chose "
                 f"them from in grey (dotted: not every hole reachable with enough orientation "
                 f"spread)")
    story.append(Paragraph(escape(text + "."), st["body"]))
    story.append(figure_flowable(_region_figure(plan, plate), dpi=FIGURE_DPI))
    pairs = []
    if region:
        box = region.get("box") or []
        pairs.append(("Region", f"{region.get('source')}: "
                      + ", ".join(f"{a} {fmt(lo, 1)} to {fmt(hi, 1)} mm"
                                  for a, (lo, hi) in zip("xyz", box, strict=False))
                      + f"; {region.get('configurations')} configurations"
                      + (f" (tool within {fmt(region.get('tilt_deg'), 0)} deg of straight "
                         f"down; {region.get('tried')} points tried)"
                         if region.get("tilt_deg") else "")))
    if err.size:
        pairs.append(("Design's error at the points", f"median {fmt_sig(np.median(err), 4)} "
                      f"mm, 90th percentile {fmt_sig(np.percentile(err, 90), 4)} mm, largest "
                      f"{fmt_sig(err.max(), 4)} mm"))
    for name, pl in plate.placements.items():
        pairs.append((f"Placement {name}", f"xyz [{', '.join(fmt(v, 1) for v in pl.xyz)}] mm, "
                      f"rpy [{', '.join(fmt(math.degrees(v), 1) for v in pl.rpy)}] deg"))
    if isinstance(placements, dict) and placements:
        pairs.append(("Placement design", f"criterion {placements.get('criterion')}: value "
                      f"{fmt_sig(placements.get('value'), 6)}, bound over every candidate "
                      f"placement and touch {fmt_sig(placements.get('bound'), 6)}, gap "
                      f"{fmt(100 * placements.get('error_gap', math.nan), 2)} % of its "
                      f"criterion as an error ({placements.get('coarse_candidates_per_hole')} "
                      f"candidate touches per hole and half as many near the rim at each "
                      f"candidate placement; {placements.get('swaps')} placement swaps)"))
    if pairs:
        story.append(key_value_table(pairs))
    return story


RELAXATION_LABELS = {
    "bound_screened": "Bound over the screened candidates",
    "bound_linear": "Bound before the Frank-Wolfe steps",
    "frank_wolfe_steps": "Frank-Wolfe steps",
    "screened_candidates": "Candidates the relaxation was solved on",
    "error_gap": "Gap, share of the design criterion (I, as an error)",
    "first_exchange": "First plan, after its exchange",
    "status": "Solver",
    "swaps": "Swaps in the exchange",
    "sweeps": "Sweeps of the exchange",
    "candidates": "Candidates",
}


def _relaxation_value(key: str, value) -> str:
    if key == "error_gap":
        return "-" if not _is_number(value) or not math.isfinite(value) \
            else f"{fmt(100 * value, 2)} %"
    return fmt_sig(value, 8) if _is_number(value) and not isinstance(value, int) \
        else str(value)


def _indices_section(plan: dict, st: dict) -> list:
    from reportlab.platypus import KeepTogether, PageBreak, Paragraph

    indices = plan["indices"]
    p = indices.get("plan") or {}
    rand = indices.get("random") or {}
    operator = (indices.get("operator") or {}).get("median") or {}
    story = [PageBreak(), Paragraph("The plan against random plans and an operator's hand",
                                    st["h1"]),
             Paragraph(escape(f"The plan's figures (predicted errors in mm; observability "
                              f"indices of the identification Jacobian, columns scaled per "
                              f"robot) against {rand.get('count', '?')} random plans with the "
                              f"same number of touches (stylus directions uniform in the tilt "
                              f"cone) and an operator's hand."), st["body"])]
    rows = []
    order = [k for k in INDEX_LABELS if k in p] + [k for k in p if k not in INDEX_LABELS]
    for key in order:
        value = p[key]
        if not _is_number(value):
            continue
        name, meaning, unit = INDEX_LABELS.get(key, (key.replace("_", " "), "", "-"))
        med = (rand.get("median") or {}).get(key)
        ratio = "-"
        if _is_number(med) and med != 0 and key != "log_det":
            ratio = fmt_sig(value / med, 3)
        elif _is_number(med) and key == "log_det":
            ratio = f"+{fmt_sig(value - med, 3)}" if value >= med else fmt_sig(value - med, 3)
        row = [name, meaning, unit, fmt_sig(value, 5),
               fmt_sig((rand.get("best") or {}).get(key), 5), fmt_sig(med, 5),
               fmt_sig((rand.get("worst") or {}).get(key), 5)]
        if operator:
            row.append(fmt_sig(operator.get(key), 5))
        rows.append(row + [ratio])
    header = ["figure", "meaning", "unit", "plan", "random best", "random median",
              "random worst"] + (["operator median"] if operator else []) + ["plan / median"]
    widths = [22, 56, 12, 18, 18, 18, 18, 14] if not operator else \
        [22, 48, 10, 16, 16, 16, 16, 16, 14]
    story.append(table(rows, header, widths, align_right=tuple(range(3, len(header)))))
    story.append(Paragraph("plan / median: ratio to the random plans' median for the "
                           "figures, difference for log det. Operator: an operator's hand, "
                           "stylus orientations at random on one arm branch per placement "
                           "(what optcal simulate does without --plan). Random plans' and the "
                           "operator's orientations are random anyway: their predicted error "
                           "is the one at their own orientations.", st["small"]))
    if any(_is_number(p.get(k)) for k in FIGURE_KEYS):
        story.append(figure_flowable(_indices_figure(indices), dpi=FIGURE_DPI))
    relax = plan.get("relaxation")
    if isinstance(relax, dict) and relax:
        part = [Paragraph("Relaxation", st["h1"])]
        part.append(Paragraph(
            "The convex relaxation (continuous weights on the candidates) bounds what any "
            "plan can reach; the rounded plan takes its largest weights, the exchange then "
            "swaps touches while the criterion improves. The gap: how far the final value is "
            "from the bound (relative; for D the difference of log det).", st["body"]))
        part.append(key_value_table([
            ("Criterion", str(relax.get("criterion", plan.get("criterion")))),
            ("Relaxation bound", fmt_sig(relax.get("bound"), 8)),
            ("Rounded", fmt_sig(relax.get("rounded"), 8)),
            ("After exchange", fmt_sig(relax.get("exchanged"), 8)),
            ("Gap", fmt_sig(relax.get("gap"), 6))]
            + [(RELAXATION_LABELS.get(key, key), _relaxation_value(key, value))
               for key, value in relax.items()
               if key not in ("criterion", "bound", "rounded", "exchanged", "gap")
               and not isinstance(value, (list, dict))]))
        part.append(figure_flowable(_relaxation_figure(relax), dpi=FIGURE_DPI))
        story.append(KeepTogether(part))
    return story


def _touch_tables(plan: dict, st: dict) -> list:
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import CondPageBreak, Paragraph

    names = [str(n) for n in plan["joint_names"]]
    units = [str(u) for u in (plan.get("joint_units") or ["-"] * len(names))]
    story = [CondPageBreak(70 * MM), Paragraph("Touches", st["h1"]),
             Paragraph("For each placement and hole, the planned touches: the joint values on "
                       "the nominal robot and the stylus tilt. Record the real joint readings "
                       "into a copy of the plan CSV.", st["body"])]
    fixed = 12 + 12 + 16
    width = (frame_width_mm() - fixed) / max(len(names), 1)
    header = ["hole", "touch"] + [f"{n} ({u})" for n, u in zip(names, units, strict=True)] \
        + ["tilt (deg)"]
    by_placement: dict[str, list[dict]] = {}
    for t in plan["touches"]:
        by_placement.setdefault(str(t["placement"]), []).append(t)
    for placement, touches in by_placement.items():
        story.append(Paragraph(f"Placement {escape(placement)}", st["h2"]))
        rows = []
        for t in touches:
            hole = str(t["hole"]) or f"face {t.get('plane', '')}"
            rows.append([hole, str(t.get("touch", "-"))]
                        + [fmt(v, joint_decimals(u)) for v, u in zip(t["q"], units,
                                                                   strict=True)]
                        + [fmt(t["tilt_deg"], 2)])
        story.append(table(rows, header, [12, 12] + [width] * len(names) + [16],
                           align_right=tuple(range(1, len(names) + 3))))
    return story


# --------------------------------------------------------------------- entry point
def plan_report_pdf(plan: dict, plate, progress=None) -> bytes:
    """The plan report of ``plan`` (schema of ``PlanResult.to_dict()``) for ``plate`` (an
    ``optcal.files.plate.Plate``): an A4 PDF's bytes. ``progress``: optional
    callable(done, total) over its parts. Raises DataError when a required key is missing."""
    check_plan(plan)
    st = styles()
    parts = (lambda: _cover(plan, plate, st), lambda: _region_section(plan, plate, st),
             lambda: _indices_section(plan, st), lambda: _touch_tables(plan, st))
    total = len(parts) + 1
    story: list = []
    for k, part in enumerate(parts):
        story += part()
        if progress is not None:
            progress(k + 1, total)
    robot = plan["robot"].get("name", "robot") if isinstance(plan["robot"], dict) \
        else str(plan["robot"])
    data = pdf_bytes(story, title=f"optcal calibration plan: {robot}",
                     footer=f"optcal {__version__} - calibration plan - {robot} on "
                            f"{plate.name} - {plan.get('created', '')}")
    if progress is not None:
        progress(total, total)
    return data


def write_plan_report(plan: dict, plate, path: str | Path) -> None:
    """Write ``plan_report_pdf(plan, plate)`` to ``path`` atomically."""
    from optcal.files.io_utils import atomic_write_bytes

    atomic_write_bytes(path, plan_report_pdf(plan, plate))
