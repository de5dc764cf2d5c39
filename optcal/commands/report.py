"""``optcal report RESULT.json --out REPORT.pdf``."""

from __future__ import annotations

HELP = "the identification report (PDF) from a saved result (optcal identify --json)"


def add_arguments(parser) -> None:
    parser.add_argument("result", metavar="RESULT.json", help="identification result")
    parser.add_argument("--out", required=True, metavar="REPORT.pdf", help="output PDF")


def run(args) -> int:
    from optcal.files.io_utils import atomic_write_bytes
    from optcal.progress import Progress
    from optcal.reports.identify import identify_report_bytes, load_result

    result = load_result(args.result)
    with Progress(total=1, desc="report", unit="section") as bar:
        pdf = identify_report_bytes(result, progress=bar)
    atomic_write_bytes(args.out, pdf)
    print(f"wrote the identification report {args.out}")
    return 0
