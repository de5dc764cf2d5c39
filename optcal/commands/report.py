"""``optcal report RESULT.json --out REPORT.pdf``."""

from __future__ import annotations

HELP = "the identification report (PDF) from a saved result (optcal identify --json)"


def add_arguments(parser) -> None:
    parser.add_argument("result", metavar="RESULT.json", help="identification result")
    parser.add_argument("--out", required=True, metavar="REPORT.pdf", help="output PDF")


def run(args) -> int:
    from optcal.reports.identify import load_result, write_identify_report

    result = load_result(args.result)
    write_identify_report(result, args.out)
    print(f"wrote the identification report {args.out}")
    return 0
