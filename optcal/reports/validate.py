"""The validation report: an A4 PDF of ``optcal validate``'s figures.

Page one is for handing on: the data, the models, the table of figures per placement with
the models side by side, and the acceptance verdict when a limit was given (the failing
figures marked). Then the detail: per placement of touches, the consistency of every hole as
bars, one per model.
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


def _story(doc: dict) -> list:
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
    return story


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


def validation_pdf(doc: dict) -> bytes:
    """The report's PDF bytes from the validate document (``optcal validate --json``)."""
    return pdf_bytes(_story(doc), "optcal validation", f"optcal validation of {doc['data']}")


def write_validation_report(doc: dict, path) -> None:
    """Write the report of ``doc`` to ``path`` (atomically)."""
    build_pdf(_story(doc), path, "optcal validation", f"optcal validation of {doc['data']}")
