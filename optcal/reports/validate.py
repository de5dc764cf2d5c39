"""The validation report: an A4 PDF of ``optcal validate``'s figures.

Page one is for handing on: the data, the models, the table of figures per placement with
the models side by side, and the acceptance verdict when a limit was given (the failing
figures marked). Then the detail: per placement of touches, the consistency of every hole as
bars, one per model; then the residual maps in 3D, one panel per model: each touch's sphere
centre coloured by its distance to its hole's mean (the holes' means marked, the residuals
magnified to be seen at the plate's scale), plane touches by their distance to the best
plane, and an instrument's points over the workspace by their residual after the set-up's
best rigid fit.
"""

from __future__ import annotations

import numpy as np

from optcal import __version__
from optcal.reports.common import (
    build_pdf,
    escape,
    figure_flowable,
    frame_width_mm,
    headline_box,
    key_value_table,
    margins_mm,
    new_figure,
    now_utc,
    pdf_bytes,
    styles,
    table,
)
from optcal.validate import table_rows

COLOURS = ("#2b6cb0", "#c05621", "#2f855a", "#6b46c1", "#b7791f", "#4a5568")


def _cell(value) -> str:
    if value is None:
        return "-"
    return str(value) if isinstance(value, int) else f"{value:.4f}"


def _verdict(doc: dict) -> str | None:
    if doc.get("max_error_mm") is None:
        return None
    first = doc["models"][0]["model"]
    if doc.get("accepted"):
        return (f"ACCEPTED: {first} is within {doc['max_error_mm']:g} mm (consistency or RMS) "
                "on every placement")
    return (f"REJECTED: {first} exceeds {doc['max_error_mm']:g} mm on "
            f"{', '.join(doc.get('failing_placements', []))}")


MAX_MAP_MODELS = 3  # panels side by side on a map's row
MAX_MAP_PANELS = 12  # 3D panels in all (about 0.05 s each); placements beyond are named
MAX_MAP_POINTS = 2000  # points drawn in one panel (every k-th beyond it)


def _story(doc: dict, maps: list[dict] | None = None) -> list:
    from reportlab.platypus import PageBreak, Paragraph

    st = styles()
    models = [m["model"] for m in doc["models"]]
    story = [Paragraph("Validation on measurements", st["title"]),
             Paragraph(escape(f"optcal {__version__}, {now_utc()}"), st["subtitle"]),
             key_value_table([("data", str(doc["data"])),
                              ("plate", str(doc.get("plate") or "-"))]
                             + [(f"model {k + 1}", m) for k, m in enumerate(models)])]
    verdict = _verdict(doc)
    if verdict:
        story.append(headline_box([[Paragraph(escape(verdict), st["headline"])]]))
    figures = table_rows(doc)
    rows = [[p, label] + [_cell(v) for v in values] for p, label, values in figures]
    failing = set(doc.get("failing_placements", []))
    marked = [k for k, (p, label, _) in enumerate(figures)
              if p in failing and label in ("consistency mm", "RMS mm")]
    width = frame_width_mm()
    first = (34.0, 34.0)
    rest = (width - sum(first)) / len(models)
    story += [Paragraph("Figures per placement (mm)", st["h2"]),
              table(rows, ["placement", "figure"] + [f"model {k + 1}" for k in
                                                      range(len(models))],
                    [*first] + [rest] * len(models),
                    align_right=range(2, 2 + len(models)), highlight=marked),
              Paragraph("consistency: mean distance of a touch's sphere centre to the mean of "
                        "its hole's touches; spacing error: mean over hole pairs of the "
                        "difference between the holes' measured and the plate's distance; "
                        "RMS and max: after the best rigid fit of each set-up; AP and RP: "
                        "ISO 9283 pose accuracy and repeatability, largest over the repeated "
                        "poses.", st["small"])]
    bars = _hole_bars(doc)
    if bars:
        story += [PageBreak(), Paragraph("Consistency per hole", st["h1"]), *bars]
    if maps:
        story += [PageBreak(), Paragraph("Residual maps", st["h1"]), *_residual_maps(doc, maps)]
    return story


def _residual_maps(doc: dict, maps: list[dict]) -> list:
    """The 3D maps section: a note of what is shown and left out, then one figure per
    placement with one panel per model (at most ``MAX_MAP_MODELS`` models and
    ``MAX_MAP_PANELS`` panels)."""
    from reportlab.platypus import Paragraph

    st = styles()
    names = list(maps[0])
    models = maps[:MAX_MAP_MODELS]
    count = max(1, MAX_MAP_PANELS // len(models))
    shown, left = names[:count], names[count:]
    note = ("One panel per model, on one colour scale per placement (mm, in the robot's base "
            "frame). Touches: each touch's sphere centre, coloured by its distance to its "
            "hole's mean (+), drawn at the mean plus the residual magnified as the title "
            "says; plane touches (triangles): at their place, coloured by their distance to "
            "the best plane of their face. Points: the model's points over the workspace, "
            "coloured by their residual after the set-up's best rigid fit.")
    if left:
        note += (f" Not shown (at most {MAX_MAP_PANELS} panels): placements "
                 f"{', '.join(left)}.")
    if len(maps) > MAX_MAP_MODELS:
        note += (f" Models {MAX_MAP_MODELS + 1} to {len(maps)} are not mapped (at most "
                 f"{MAX_MAP_MODELS} side by side).")
    out = [Paragraph(escape(note), st["small"])]
    for name in shown:
        out.append(figure_flowable(_map_figure(name, [m[name] for m in models]), tight=False,
                                   dpi=110))
    return out


def _magnification(entry: dict) -> float:
    """A round factor (1, 2 or 5 times a power of ten, at least 1) that draws a panel's
    98th-percentile touch residual at a fifth of the smallest distance between its holes'
    means."""
    largest = float(np.percentile(entry["residual"], 98)) if entry["residual"].size else 0.0
    centres = list(entry["means"].values())
    gaps = [float(np.linalg.norm(np.subtract(a, b)))
            for i, a in enumerate(centres) for b in centres[i + 1:]]
    if largest <= 0.0 or not gaps or min(gaps) <= 0.0:
        return 1.0
    raw = 0.2 * min(gaps) / largest
    if raw <= 1.0:
        return 1.0
    power = 10.0 ** np.floor(np.log10(raw))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= raw) * power)


def _map_figure(name: str, entries: list[dict]):
    """One placement's row of 3D panels, one per model, with one colour bar."""
    n = len(entries)
    fig = new_figure(170.0, 64.0 if n > 1 else 82.0)
    fig.subplots_adjust(left=0.0, right=0.9, bottom=0.05, top=0.9, wspace=0.0)
    values = np.concatenate([np.concatenate([e["residual"], e.get("plane_residual",
                                                                  np.zeros(0))])
                             for e in entries])
    vmax = float(np.percentile(values, 98)) if values.size else 1.0
    vmax = vmax if vmax > 0 else 1.0
    touches = entries[0]["kind"] == "touches"
    scatter = None
    for i, e in enumerate(entries):
        ax = fig.add_subplot(1, n, i + 1, projection="3d")
        drawn = []
        if touches:
            k = _magnification(e)
            means = np.array([e["means"][h] for h in e["hole"]]).reshape(-1, 3)
            xyz = means + k * (e["xyz"] - means)
            scatter = _scatter(ax, xyz, e["residual"], vmax, "o")
            centres = np.array(list(e["means"].values())).reshape(-1, 3)
            ax.scatter(centres[:, 0], centres[:, 1], centres[:, 2], marker="+", s=40,
                       color="black", depthshade=False)
            if e["plane_xyz"].size:
                scatter = _scatter(ax, e["plane_xyz"], e["plane_residual"], vmax, "^", 12)
            drawn += [xyz, centres, e["plane_xyz"]]
            figure = (f"mean {e['residual'].mean():.3f} mm" if e["residual"].size else
                      f"plane RMS {np.sqrt(np.mean(e['plane_residual'] ** 2)):.3f} mm")
            if k > 1:
                figure += f", residuals x{k:g}"
            if e["plane_xyz"].size and e["residual"].size:
                figure += f"; plane RMS {np.sqrt(np.mean(e['plane_residual'] ** 2)):.3f} mm"
        else:
            step = max(1, int(np.ceil(len(e["xyz"]) / MAX_MAP_POINTS)))
            scatter = _scatter(ax, e["xyz"][::step], e["residual"][::step], vmax, "o")
            drawn.append(e["xyz"])
            figure = f"RMS {np.sqrt(np.mean(e['residual'] ** 2)):.3f} mm"
            if step > 1:
                figure += f", every {step}th point"
        _equal_box(ax, np.concatenate([d.reshape(-1, 3) for d in drawn]))
        ax.set_title(f"{name}, model {i + 1}: {figure}", fontsize=7)
    if scatter is not None:
        bar = fig.colorbar(scatter, cax=fig.add_axes((0.92, 0.12, 0.015, 0.68)))
        bar.set_label("residual, mm", fontsize=7)
        bar.ax.tick_params(labelsize=6)
    return fig


def _scatter(ax, xyz: np.ndarray, residual: np.ndarray, vmax: float, marker: str,
             size: float = 6.0):
    """Points coloured by residual (0 to ``vmax`` mm), the largest drawn last (on top)."""
    order = np.argsort(residual)
    return ax.scatter(xyz[order, 0], xyz[order, 1], xyz[order, 2], c=residual[order],
                      cmap="viridis", vmin=0.0, vmax=vmax, s=size, marker=marker,
                      depthshade=False, linewidths=0)


def _equal_box(ax, points: np.ndarray) -> None:
    """Equal axis scales around ``points``, small tick labels."""
    if len(points):
        centre = (points.max(0) + points.min(0)) / 2
        half = float((points.max(0) - points.min(0)).max()) / 2 + 2.0
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.tick_params(labelsize=5, pad=0)
    from matplotlib.ticker import MaxNLocator

    for axis, label in ((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z")):
        axis.set_major_locator(MaxNLocator(3))  # ticks are most of a 3D panel's drawing
        axis.set_label_text(label, fontsize=6)
        axis.labelpad = -6
    ax.view_init(elev=28, azim=-60)


def _hole_bars(doc: dict) -> list:
    """One bar chart per placement of touches: every hole's consistency, one bar a model."""
    out = []
    first = doc["models"][0]["placements"]
    for name, figs in first.items():
        if "holes" not in figs:
            continue
        holes = list(figs["holes"])
        fig = new_figure(170.0, 55.0)
        margins_mm(fig, left=16.0, bottom=12.0, top=7.0)
        ax = fig.add_subplot(1, 1, 1)
        n = len(doc["models"])
        x = np.arange(len(holes))
        w = 0.8 / n
        for k, m in enumerate(doc["models"]):
            values = [m["placements"][name]["holes"].get(h, np.nan) for h in holes]
            ax.bar(x + (k - (n - 1) / 2) * w, values, w, color=COLOURS[k % len(COLOURS)],
                   label=f"model {k + 1}")
        ax.set_xticks(x, [f"hole {h}" for h in holes])
        ax.set_ylabel("consistency, mm")
        ax.set_title(f"placement {name}", fontsize=9)
        ax.legend(fontsize=7)
        out.append(figure_flowable(fig, tight=False))
    return out


def validation_pdf(doc: dict, maps: list[dict] | None = None) -> bytes:
    """The report's PDF bytes from the validate document (``optcal validate --json``) and,
    for the 3D maps, each model's ``optcal.validate.residual_maps`` (same order)."""
    return pdf_bytes(_story(doc, maps), "optcal validation",
                     f"optcal validation of {doc['data']}")


def write_validation_report(doc: dict, path, maps: list[dict] | None = None) -> None:
    """Write the report of ``doc`` (and ``maps``) to ``path`` (atomically)."""
    build_pdf(_story(doc, maps), path, "optcal validation",
              f"optcal validation of {doc['data']}")
