"""``optcal validate`` on the shared Pandas: the nominal, optcal's calibration and the
authors' calibrated URDF side by side, per placement, on placements the fits did not see.

Run from the repository root: ``python benchmarks/validate_mukca.py``.

What a user runs (each a ``python -m optcal`` process, into a temporary directory):
``import-urdf`` of MUKCa's nominal Panda URDF (``panda_link0`` to ``ball_link``),
``import-sockets`` of each robot's recordings (two sockets 50 mm apart), ``identify`` with
the plate and the default flags on the authors' training placement only (panda_6: ``front``,
their config.yaml; panda_3: not recorded, ``frontcenter`` presumed, where their URDF scores
best), every other placement ``--hold-out``, and ``validate`` of the nominal, that
calibration and the authors' calibrated URDF (read directly) with the plate. Figures per
placement: the consistency (mean distance of a touch's sphere centre to its socket's mean,
the MUKCa figure) and the spacing error (| |m_0 - m_1| - 50 mm |), mm.

Targets: every model scored on every placement; on the held-out placements both
calibrations at least 10 times as consistent as the nominal, and optcal's mean consistency
over them within 1.05 times the authors'. Exit 1 when a target is missed.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.harness import Targets, run_optcal

MUKCA = REPO / "datasets" / "mukca"
TRAINING = {"panda_3": "frontcenter", "panda_6": "front"}
MODELS = ("nominal", "optcal", "authors")
NOMINAL_RATIO = 10.0  # calibrations at least this much more consistent than the nominal
AUTHORS_RATIO = 1.05  # optcal's held-out mean consistency within this of the authors'


def _run(*args) -> None:
    seconds, done = run_optcal(*args)
    if done.returncode != 0:
        raise SystemExit(f"optcal {args[0]} failed: {done.stderr.strip()}")


def measure(robots=tuple(TRAINING)) -> dict:
    """{robot: {"training": NAME, "placements": {NAME: {model: (consistency mm, spacing
    error mm)}}}} with the models of ``MODELS``."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        _run("import-urdf", MUKCA / "urdf" / "panda.urdf", "--base", "panda_link0", "--tip",
             "ball_link", "--out", d / "panda.yaml")
        for robot in robots:
            data, plate, cal = d / f"{robot}.csv", d / f"{robot}_plate.yaml", \
                d / f"{robot}_cal.yaml"
            _run("import-sockets", MUKCA / "data" / robot, "--robot", d / "panda.yaml",
                 "--out", data, "--plate-out", plate)
            placements = sorted(p.name for p in (MUKCA / "data" / robot).iterdir()
                                if p.is_dir())
            held = [p for p in placements if p != TRAINING[robot]]
            _run("identify", d / "panda.yaml", data, "--plate", plate, "--hold-out",
                 ",".join(held), "--out", cal)
            report = d / f"{robot}_validate.json"
            _run("validate", d / "panda.yaml", cal,
                 MUKCA / "calibrated_urdf" / robot / "panda_calibrated.urdf", data, "--plate",
                 plate, "--base", "panda_link0", "--tip", "ball_link", "--json", report)
            doc = json.loads(report.read_text())
            table = {}
            for name in [*doc["models"][0]["placements"], "overall"]:
                table[name] = {}
                for model, scored in zip(MODELS, doc["models"], strict=True):
                    fig = scored["overall"] if name == "overall" else \
                        scored["placements"][name]
                    table[name][model] = (fig["consistency_mm"], fig["spacing_error_mm"])
            out[robot] = {"training": TRAINING[robot], "placements": table}
            print(f"{robot} (optcal fitted on {TRAINING[robot]}):")
            for name, row in table.items():
                print(f"  {name:12s} " + "  ".join(f"{m} {c:.4f} / {s:.4f}"
                                                    for m, (c, s) in row.items()))
    return out


def _held_out(robot: dict) -> list[str]:
    return [p for p in robot["placements"] if p not in (robot["training"], "overall")]


def judge(figures: dict) -> Targets:
    targets = Targets("validate_mukca")
    for name, robot in figures.items():
        rows = robot["placements"]
        complete = all(set(row) == set(MODELS) for row in rows.values()) and len(rows) > 2
        targets.check(f"{name}: the three models scored on each of {len(rows) - 1} "
                      f"placements", complete)
        held = _held_out(robot)
        worst = max(rows[p][m][0] / rows[p]["nominal"][0] for p in held
                    for m in ("optcal", "authors"))
        targets.check(f"{name}: on the {len(held)} held-out placements both calibrations at "
                      f"least {NOMINAL_RATIO:g}x as consistent as the nominal (worst ratio "
                      f"{worst:.3f})", worst <= 1.0 / NOMINAL_RATIO)
        ours, theirs = (sum(rows[p][m][0] for p in held) / len(held)
                        for m in ("optcal", "authors"))
        targets.check(f"{name}: optcal's mean held-out consistency {ours:.4f} mm, the "
                      f"authors' {theirs:.4f} mm (<= {AUTHORS_RATIO:g}x)",
                      ours <= AUTHORS_RATIO * theirs)
    return targets


def table(figures: dict) -> dict:
    """The README table: a row per robot and placement, consistency / spacing error mm."""
    rows = []
    for name, robot in figures.items():
        for placement, row in robot["placements"].items():
            label = placement + (" (optcal's fit)" if placement == robot["training"] else "")
            rows.append([name, label, *(f"{c:.3f} / {s:.3f}" for c, s in row.values())])
    return {"columns": ["robot", "placement", "nominal", "optcal", "authors' URDF"],
            "rows": rows}


def summary(figures: dict) -> str:
    parts = []
    for name, robot in figures.items():
        held = _held_out(robot)
        ours, theirs, nominal = (sum(robot["placements"][p][m][0] for p in held) / len(held)
                                 for m in ("optcal", "authors", "nominal"))
        parts.append(f"{name} (optcal fitted on {robot['training']}, {len(held)} placements "
                     f"held out): nominal {nominal:.3f}, optcal {ours:.3f}, the authors' "
                     f"{theirs:.3f} mm")
    return ("optcal validate on the shared Pandas (datasets/mukca), per placement the "
            "consistency / spacing error (mm) of the nominal, optcal's calibration (default "
            "flags, fitted on one placement, the others held out) and the authors' calibrated "
            "URDF read directly (panda_3's authors' training placement is not recorded, so "
            "their figures there may include it); mean held-out consistency: "
            + "; ".join(parts) + ".")


def main() -> int:
    figures = measure()
    return judge(figures).finish(summary(figures), table=table(figures))


if __name__ == "__main__":
    sys.exit(main())
