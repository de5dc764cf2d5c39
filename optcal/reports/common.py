"""Shared layout of optcal's PDF reports: A4 pages, styles, wrapped tables, figures.

reportlab (platypus) lays out the pages; matplotlib draws the figures with the Agg backend
(imported lazily, through ``Figure`` objects, never the global pyplot state). Tables wrap
their cells and split over pages with the header row repeated, so they never overflow A4.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from optcal import __version__

PAGE_MARGIN_MM = 16.0


def styles():
    """Paragraph styles (title, headings, body, small, cell, cell_bold)."""
    from reportlab.lib import colors
    from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet

    base = getSampleStyleSheet()
    out = {
        "title": ParagraphStyle("title", parent=base["Title"], fontSize=20, leading=24,
                                spaceAfter=6),
        "subtitle": ParagraphStyle("subtitle", parent=base["Normal"], fontSize=11,
                                   leading=14, textColor=colors.HexColor("#444444"),
                                   spaceAfter=10),
        "h1": ParagraphStyle("h1", parent=base["Heading1"], fontSize=15, leading=18,
                             spaceBefore=8, spaceAfter=6),
        "h2": ParagraphStyle("h2", parent=base["Heading2"], fontSize=12, leading=15,
                             spaceBefore=8, spaceAfter=4),
        "body": ParagraphStyle("body", parent=base["BodyText"], fontSize=9.5, leading=12.5,
                               spaceAfter=5),
        "small": ParagraphStyle("small", parent=base["BodyText"], fontSize=8, leading=10,
                                textColor=colors.HexColor("#444444"), spaceAfter=4),
        "cell": ParagraphStyle("cell", parent=base["BodyText"], fontSize=7.5, leading=9,
                               spaceAfter=0, spaceBefore=0),
        "cell_bold": ParagraphStyle("cell_bold", parent=base["BodyText"], fontSize=7.5,
                                    leading=9, fontName="Helvetica-Bold"),
        "headline": ParagraphStyle("headline", parent=base["BodyText"], fontSize=10.5,
                                   leading=14),
    }
    return out


def escape(text: Any) -> str:
    """Text for a reportlab Paragraph (its markup is XML-like)."""
    from xml.sax.saxutils import escape as xml_escape

    return xml_escape(str(text))


def fmt(value: Any, decimals: int = 4, unit: str | None = None) -> str:
    """A number for people: fixed decimals, '-' for None/NaN, with the unit if given."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int,)) and not isinstance(value, bool):
        text = str(value)
    else:
        try:
            x = float(value)
        except (TypeError, ValueError):
            return str(value)
        if math.isnan(x):
            return "-"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        text = f"{x:.{decimals}f}"
        if text.startswith("-") and float(text) == 0.0:
            text = text[1:]
    return f"{text} {unit}" if unit else text


def fmt_sig(value: Any, digits: int = 3, unit: str | None = None) -> str:
    """A number with ``digits`` significant digits (for values spanning decades)."""
    if value is None:
        return "-"
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(x):
        return "-"
    text = f"{x:.{digits}g}"
    return f"{text} {unit}" if unit else text


def table(rows: Sequence[Sequence[Any]], header: Sequence[str], widths_mm: Sequence[float],
          align_right: Sequence[int] = (), zebra: bool = True, highlight: Sequence[int] = ()):
    """A LongTable of Paragraph cells (wrapping) that splits over pages with its header
    repeated. ``widths_mm`` must sum to at most the frame width (A4 minus margins).
    ``highlight`` lists row indices (0-based, data rows) drawn in a warning colour."""
    from reportlab.lib import colors
    from reportlab.lib.enums import TA_RIGHT
    from reportlab.lib.styles import ParagraphStyle
    from reportlab.lib.units import mm
    from reportlab.platypus import LongTable, Paragraph, TableStyle

    st = styles()
    right = ParagraphStyle("cell_right", parent=st["cell"], alignment=TA_RIGHT)
    right_bold = ParagraphStyle("cell_right_bold", parent=st["cell_bold"], alignment=TA_RIGHT)
    data = [[Paragraph(escape(h), right_bold if k in align_right else st["cell_bold"])
             for k, h in enumerate(header)]]
    for row in rows:
        data.append([Paragraph(escape(c), right if k in align_right else st["cell"])
                     for k, c in enumerate(row)])
    t = LongTable(data, colWidths=[w * mm for w in widths_mm], repeatRows=1)
    style = [
        ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#dde4ee")),
        ("LINEBELOW", (0, 0), (-1, 0), 0.8, colors.HexColor("#333333")),
        ("VALIGN", (0, 0), (-1, -1), "TOP"),
        ("TOPPADDING", (0, 0), (-1, -1), 1.5),
        ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
        ("LEFTPADDING", (0, 0), (-1, -1), 3),
        ("RIGHTPADDING", (0, 0), (-1, -1), 3),
        ("LINEBELOW", (0, -1), (-1, -1), 0.5, colors.HexColor("#333333")),
    ]
    if zebra:
        for r in range(2, len(data), 2):
            style.append(("BACKGROUND", (0, r), (-1, r), colors.HexColor("#f4f6f9")))
    for r in highlight:
        style.append(("BACKGROUND", (0, r + 1), (-1, r + 1), colors.HexColor("#fde9d9")))
    t.setStyle(TableStyle(style))
    t.hAlign = "LEFT"
    return t


def key_value_table(pairs: Sequence[tuple[str, str]], widths_mm=(55.0, 123.0)):
    """A two-column table of labels and values (no header)."""
    from reportlab.lib import colors
    from reportlab.lib.units import mm
    from reportlab.platypus import Paragraph, Table, TableStyle

    st = styles()
    data = [[Paragraph(escape(k), st["cell_bold"]), Paragraph(escape(v), st["cell"])]
            for k, v in pairs]
    t = Table(data, colWidths=[w * mm for w in widths_mm])
    t.setStyle(TableStyle([
        ("VALIGN", (0, 0), (-1, -1), "TOP"),
        ("LINEBELOW", (0, 0), (-1, -1), 0.25, colors.HexColor("#cccccc")),
        ("TOPPADDING", (0, 0), (-1, -1), 2),
        ("BOTTOMPADDING", (0, 0), (-1, -1), 2),
    ]))
    t.hAlign = "LEFT"
    return t


def new_figure(width_mm: float = 170.0, height_mm: float = 80.0):
    """A matplotlib Figure on the Agg canvas (no pyplot), sized in mm."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_mm / 25.4, height_mm / 25.4))
    FigureCanvasAgg(fig)
    return fig


def margins_mm(fig, left: float, bottom: float, right: float = 3.0, top: float = 6.0,
               wspace: float | None = None) -> None:
    """Fixed margins around the axes, in mm: the layout ``tight_layout`` would compute, without
    drawing the figure once more to find it (a report's figures have known labels)."""
    w_in, h_in = fig.get_size_inches()
    w, h = w_in * 25.4, h_in * 25.4
    fig.subplots_adjust(left=left / w, bottom=bottom / h, right=1 - right / w, top=1 - top / h,
                        wspace=wspace)


def log_axis(ax, which: str = "y") -> None:
    """A log scale whose tick labels are plain numbers (``0.01``, ``1e-05``): matplotlib's
    default labels are mathtext, whose parser alone costs a report about 0.4 s."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    axis = ax.yaxis if which == "y" else ax.xaxis
    (ax.set_yscale if which == "y" else ax.set_xscale)("log")
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def figure_flowable(fig, width_mm: float = 170.0, dpi: int = 150, tight: bool = True):
    """The figure as a reportlab Image of the given width (PNG at ``dpi``), with a little
    space above, kept on one page. ``tight``: crop to the drawn area (one more drawing of
    the figure; a figure laid out by ``tight_layout`` needs none)."""
    from reportlab.lib.units import mm
    from reportlab.platypus import Image, KeepTogether, Spacer

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight" if tight else None)
    buf.seek(0)
    w_in, h_in = fig.get_size_inches()
    img = Image(buf)
    aspect = img.imageHeight / img.imageWidth if img.imageWidth else h_in / w_in
    img.drawWidth = width_mm * mm
    img.drawHeight = width_mm * mm * aspect
    img.hAlign = "CENTER"
    return KeepTogether([Spacer(1, 3 * mm), img, Spacer(1, 2 * mm)])


def frame_width_mm() -> float:
    return 210.0 - 2 * PAGE_MARGIN_MM


def build_pdf(story: list, path: str | Path, title: str, footer: str) -> None:
    """Lay out ``story`` on A4 pages (footer with ``footer`` and page numbers) and write the
    PDF atomically to ``path``."""
    from optcal.files.io_utils import atomic_write_bytes

    atomic_write_bytes(path, pdf_bytes(story, title, footer))


def pdf_bytes(story: list, title: str, footer: str) -> bytes:
    """The PDF of ``story`` on A4 pages (footer with ``footer`` and page numbers)."""
    from reportlab import rl_config
    from reportlab.lib.pagesizes import A4
    from reportlab.lib.units import mm
    from reportlab.platypus import SimpleDocTemplate

    rl_config.useA85 = 0  # binary image streams: reportlab's ASCII85 is pure Python and slow
    buf = io.BytesIO()

    def on_page(canvas, doc):
        canvas.saveState()
        canvas.setFont("Helvetica", 7.5)
        canvas.setFillGray(0.35)
        canvas.drawString(PAGE_MARGIN_MM * mm, 9 * mm, footer)
        canvas.drawRightString(A4[0] - PAGE_MARGIN_MM * mm, 9 * mm, f"page {doc.page}")
        canvas.restoreState()

    doc = SimpleDocTemplate(buf, pagesize=A4, leftMargin=PAGE_MARGIN_MM * mm,
                            rightMargin=PAGE_MARGIN_MM * mm, topMargin=PAGE_MARGIN_MM * mm,
                            bottomMargin=18 * mm, title=title,
                            author=f"optcal {__version__}", creator=f"optcal {__version__}")
    doc.build(story, onFirstPage=on_page, onLaterPages=on_page)
    return buf.getvalue()


def now_utc() -> str:
    """The current time, ISO 8601 UTC to the second."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def require_keys(doc, keys, file: str | None, what: str, at: str = "") -> None:
    """DataError unless ``doc`` is a mapping with every key of ``keys``; ``what`` names it
    ("an identification result"), ``at`` is its place in the document ("touches[3].")."""
    from optcal.exceptions import DataError

    if not isinstance(doc, dict):
        raise DataError(file, f"{what} must be a JSON object (a mapping)",
                        key=at.rstrip(".") or None)
    for key in keys:
        if key not in doc:
            raise DataError(file, "missing required key", key=f"{at}{key}")


def headline_box(rows: list) -> object:
    """The framed, tinted box of a report's headline lines (``rows``: one flowable each)."""
    from reportlab.lib import colors
    from reportlab.lib.units import mm as MM
    from reportlab.platypus import Table, TableStyle

    box = Table(rows, colWidths=[frame_width_mm() * MM])
    box.setStyle(TableStyle([
        ("BOX", (0, 0), (-1, -1), 0.8, colors.HexColor("#2b6cb0")),
        ("BACKGROUND", (0, 0), (-1, -1), colors.HexColor("#eef4fb")),
        ("TOPPADDING", (0, 0), (-1, -1), 4), ("BOTTOMPADDING", (0, 0), (-1, -1), 4),
        ("LEFTPADDING", (0, 0), (-1, -1), 6), ("RIGHTPADDING", (0, 0), (-1, -1), 6)]))
    return box
