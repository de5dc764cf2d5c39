"""Benchmark results on file, and the README's figures made from them.

A benchmark ends with ``record(name, summary, checks)``: ``benchmarks/results/NAME.json``
gets the command line, the date, the load average, a one-paragraph summary of its figures
(built from the values it measured) and its checks. The README's "Figures" block is
``render()`` of every results file: ``python benchmarks/results.py --write`` puts it between
the markers, and ``tests/test_readme.py`` checks that the README says exactly that.
"""

from __future__ import annotations

import datetime
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
README = ROOT / "README.md"
START, END = "<!-- figures: start (python benchmarks/results.py --write) -->", \
    "<!-- figures: end -->"


def record(name: str, summary: str, checks: list[tuple[str, bool]] | None = None,
           command: str | None = None, table: dict | None = None) -> Path:
    """Write the results file of a benchmark run; returns its path. ``table``: a table the
    README shows under the summary, ``{"columns": [...], "rows": [[...], ...]}`` (text)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    doc = {"command": command or "python " + " ".join(
               [str(Path(sys.argv[0]).resolve().relative_to(ROOT))] + sys.argv[1:]),
           "date": datetime.date.today().isoformat(),
           "load": round(os.getloadavg()[0], 2),
           "summary": " ".join(summary.split()),
           "checks": [{"text": text, "ok": bool(ok)} for text, ok in (checks or [])]}
    if table is not None:
        doc["table"] = {"columns": [str(c) for c in table["columns"]],
                        "rows": [[str(v) for v in row] for row in table["rows"]]}
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def render() -> str:
    """The README's figures: one item per results file, in name order."""
    items = []
    for path in sorted(RESULTS.glob("*.json")):
        doc = json.loads(path.read_text())
        checks = doc.get("checks") or []
        met = sum(c["ok"] for c in checks)
        verdict = f"; {met} of {len(checks)} targets met" if checks else ""
        missed = [c["text"] for c in checks if not c["ok"]]
        tail = f" Missed: {'; '.join(missed)}." if missed else ""
        items.append(f"- `{doc['command']}` ({doc['date']}, load {doc['load']}{verdict}): "
                     f"{doc['summary']}{tail}" + markdown_table(doc.get("table")))
    return "\n".join(items).rstrip("\n")  # a table ends its item with a blank line


def markdown_table(table: dict | None) -> str:
    """A results file's table as Markdown inside its list item (indented, after a blank
    line), or nothing."""
    if not table:
        return ""
    lines = [table["columns"], ["---"] * len(table["columns"]), *table["rows"]]
    return "\n\n" + "\n".join("  | " + " | ".join(row) + " |" for row in lines) + "\n"


def readme_block(text: str) -> str:
    """The figures block of the README text (between the markers)."""
    start, end = text.index(START) + len(START), text.index(END)
    return text[start:end].strip("\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = README.read_text()
    if "--write" in argv:
        start, end = text.index(START) + len(START), text.index(END)
        README.write_text(text[:start] + "\n" + render() + "\n" + text[end:])
        print(f"wrote the figures of {len(list(RESULTS.glob('*.json')))} benchmarks into "
              f"{README.name}")
        return 0
    same = readme_block(text) == render()
    print("the README's figures match the results files" if same else
          "the README's figures differ from the results files: run with --write")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
