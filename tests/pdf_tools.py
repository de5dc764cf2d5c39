"""Helpers to read the PDFs the reports write: text per page, PNG rendering, margins."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def page_texts(path: Path) -> list[str]:
    """The text of every page, whitespace collapsed to single spaces."""
    from pypdf import PdfReader

    reader = PdfReader(str(path))
    return [" ".join((page.extract_text() or "").split()) for page in reader.pages]


def render_pages(path: Path, out_dir: Path, dpi: int = 50) -> list[Path]:
    """Render every page to ``out_dir/page-N.png`` at ``dpi`` (pypdfium2, a wheel from PyPI:
    the README's test line installs it); raises if the PDF does not open."""
    import pypdfium2 as pdfium

    out_dir.mkdir(parents=True, exist_ok=True)
    pdf = pdfium.PdfDocument(str(path))
    width = len(str(len(pdf)))
    paths = []
    for i, page in enumerate(pdf, start=1):
        target = out_dir / f"page-{i:0{width}d}.png"
        page.render(scale=dpi / 72.0).to_pil().save(target)
        paths.append(target)
    pdf.close()
    return paths


def ink_in_side_margins(png: Path, margin_mm: float = 12.0) -> bool:
    """True when anything is drawn in the outer ``margin_mm`` of the page's left or right
    side (the layout keeps 16 mm; a table or figure that overflows lands there)."""
    from PIL import Image

    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    width_px = img.shape[1]
    cut = int(round(width_px * margin_mm / 210.0))
    body = img[: int(img.shape[0] * 0.95)]  # the footer line is at the bottom
    return bool((body[:, :cut] < 200).any() or (body[:, width_px - cut:] < 200).any())
