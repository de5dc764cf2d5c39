"""Benchmark of the joint terms on simulated robots: what a geometry-only fit misses on a robot
whose joints sag under gravity and have first-harmonic errors, what ``--terms`` recovers, and
that ``--terms auto`` leaves a robot without such errors alone. Exit 1 when a target is missed.

Run from the repository root: ``python benchmarks/bench_terms.py [--seeds N]``.

Set-up, per robot (ur5, industrial6r: the bundled files, link masses included) and seed: a
true robot with the ``industrial`` geometric errors of ``optcal simulate`` and, for the
"terms" robot, joint compliance of 1-sigma ``COMPLIANCE_DEG_PER_KNM`` per kN m of gravity
torque and first-harmonic errors of 1-sigma ``HARMONIC_DEG`` (``optcal simulate --compliance
--harmonic``); the "plain" robot has the same geometry and no terms. Touches: the bundled
six-hole plate at four placements (A, B of the file and two more, C and D), 5 touches per hole
at random orientations, seating noise 0.01 mm, joint noise 0.002 deg. Fits: geometry only;
``terms=(compliance, harmonic)`` (forced); ``--terms auto`` (kept where leave-one-placement-out
shows it pays). Accuracy: RMS sphere-centre error against the true robot after the best rigid
alignment, over the workspace region of ``optcal.alignment`` (random configurations within
the limits: away from the plate).

Targets:
- terms robot: ``--terms auto`` keeps a joint-term family in every seed and its workspace
  error is at most ``RECOVERY`` (0.75) of the geometry-only fit's (RMS over the seeds);
- plain robot: ``--terms auto`` keeps the geometry only in at least 2 of 3 seeds, and its
  error is within ``NO_HARM`` (1.1) of the geometry-only fit's.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import argparse
import math
import os
import time
import warnings
from dataclasses import replace

import numpy as np

from benchmarks.harness import PLATE_PATH, Targets, load, read_back, robot_path
from optcal.files.plate import Placement, load_plate
from optcal.identify import add_truth, identify
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, perturb_terms, simulate_touches

ROBOTS = ("ur5", "industrial6r")
COMPLIANCE_DEG_PER_KNM = 5.0
HARMONIC_DEG = 0.01
RECOVERY = 0.75
NO_HARM = 1.1
EXTRA_PLACEMENTS = {"C": ((250.0, 250.0, 150.0), (0.0, 10.0, -20.0)),
                    "D": ((400.0, -50.0, 250.0), (10.0, 0.0, 60.0))}


def plate_with_four_placements():
    plate = load_plate(PLATE_PATH)
    placements = dict(plate.placements)
    for name, (xyz, rpy) in EXTRA_PLACEMENTS.items():
        placements[name] = Placement(name, xyz, tuple(math.radians(v) for v in rpy))
    return replace(plate, placements=placements)


def measurements(nominal, truth, plate, rng):
    exp = simulate_touches(truth, plate, rng, touches=5, seat_noise=0.01, joint_noise=0.002)
    return read_back(nominal, plate, exp.placement, exp.hole, exp.touch, exp.q_recorded)


def workspace_rms(result) -> float:
    return float(result.truth["regions"]["workspace"]["model"]["rms_mm"])


def _chosen(result) -> list[str]:
    """The term families the choice kept ([] for the geometry only or no choice)."""
    doc = ((result.fit or {}).get("choices") or {}).get("terms") or {}
    chosen = doc.get("chosen", "geometry only")
    return [] if chosen == "geometry only" else chosen.split("+")


def run(robot_name: str, seed: int, plate) -> dict:
    nominal = load_robot(robot_path(robot_name))
    rng = np.random.default_rng(seed)
    plain = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    terms = perturb_terms(plain, rng, math.radians(COMPLIANCE_DEG_PER_KNM) / 1e3,
                          math.radians(HARMONIC_DEG))
    out = {}
    for kind, truth in (("terms", terms), ("plain", plain)):
        meas = measurements(nominal, truth, plate, np.random.default_rng(seed + 1000))
        row = {}
        for label, options in (("geometry", {"terms": ()}),
                               ("forced", {"terms": ("compliance", "harmonic")}),
                               ("auto", {"terms": ("compliance", "harmonic"),
                                         "choose_terms": True})):
            start = time.perf_counter()
            result = identify(nominal, meas, plate, **options)
            seconds = time.perf_counter() - start
            result = add_truth(result, truth, plate, seed=seed)
            row[label] = {"rms": workspace_rms(result), "s": seconds,
                          "chosen": _chosen(result)}
        row["nominal"] = float(result.truth["regions"]["workspace"]["nominal"]["rms_mm"])
        out[kind] = row
    return out


def rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    warnings.simplefilter("ignore")
    print(f"{load()}; seeds {args.seeds}")
    plate = plate_with_four_placements()
    checks, lines = [], []
    print(f"{'robot':13s} {'true robot':10s} {'nominal':>9s} {'geometry':>9s} {'forced':>9s} "
          f"{'auto':>9s}  auto kept (per seed)            [workspace RMS error, mm]")
    for name in ROBOTS:
        runs = [run(name, seed, plate) for seed in range(args.seeds)]
        for kind in ("terms", "plain"):
            figs = {k: rms([r[kind][k]["rms"] for r in runs])
                    for k in ("geometry", "forced", "auto")}
            nominal = rms([r[kind]["nominal"] for r in runs])
            kept = ["+".join(r[kind]["auto"]["chosen"]) or "geometry" for r in runs]
            print(f"{name:13s} {kind:10s} {nominal:9.4f} {figs['geometry']:9.4f} "
                  f"{figs['forced']:9.4f} {figs['auto']:9.4f}  {', '.join(kept)}")
            ratio = figs["auto"] / figs["geometry"]
            lines.append(f"{name} {'with' if kind == 'terms' else 'without'} joint terms: "
                         f"nominal {nominal:.3f}, geometry only {figs['geometry']:.3f}, "
                         f"terms forced {figs['forced']:.3f}, --terms auto {figs['auto']:.3f} "
                         f"mm (kept: {', '.join(kept)})")
            if kind == "terms":
                some = sum(bool(r[kind]["auto"]["chosen"]) for r in runs)
                checks.append((f"{name} terms robot: auto / geometry {ratio:.3f} <= "
                               f"{RECOVERY}", ratio <= RECOVERY))
                checks.append((f"{name} terms robot: auto keeps joint terms in {some} of "
                               f"{len(runs)} seeds (all)", some == len(runs)))
            else:
                alone = sum(not r[kind]["auto"]["chosen"] for r in runs)
                checks.append((f"{name} plain robot: auto keeps the geometry only in {alone} "
                               f"of {len(runs)} seeds (>= 2/3)", alone >= 2 * len(runs) / 3))
                checks.append((f"{name} plain robot: auto / geometry {ratio:.3f} <= "
                               f"{NO_HARM}", ratio <= NO_HARM))
        seconds = np.mean([r["terms"]["auto"]["s"] for r in runs])
        print(f"{name}: identify() with --terms auto {seconds:.2f} s (4 candidate models, "
              f"validation included; {len(runs[0]['terms'])} fits)")
    return Targets("bench_terms").extend(checks).finish(
        f"Simulated robots, {args.seeds} seeds, 4 plate placements, RMS error over the "
        "workspace after rigid alignment (away from the plate): " + "; ".join(lines) + ".")


if __name__ == "__main__":
    sys.exit(main())
