"""Benchmark of the default prior (class ``evidence``: the prior's scales estimated from the
data) against the best prior in hindsight, on simulated robots of four kinds.

Run from the repository root::

    python benchmarks/bench_defaults.py                # 3 seeds, every bundled robot
    python benchmarks/bench_defaults.py --seeds 1 --robots ur5 --no-panda
    python benchmarks/bench_defaults.py --real         # also the shared real data

Cases: the bundled robots (``optcal/data/robots``) touching the six-hole plate (5 touches
per hole, both placements, stylus directions at random in the tilt cone; seating noise
0.01 mm, joint noise 0.002 deg), with the true robot of the ``industrial`` preset, the
``paper`` preset (3 mm, 1.5 deg), twice the paper preset, and the ``real`` preset
(``optcal.simulate.REAL``: compliance, harmonics, Student-t seating errors with a tilt
bias). Each data set is fitted with default flags, with no prior (exact rank, maximum
likelihood), and with a grid of fixed priors (``GRID`` times the ``standard`` class's sizes:
2 mm, 1 deg, tool 10 mm); each fit is scored against the truth (RMS position error over the
plate region after the best rigid alignment), the mean over the seeds per robot and preset.

Targets (exit 1 on a miss), per robot and preset (``industrial``, ``paper``, ``2x paper``; the
``real`` preset's figures are printed for information: its true robot has errors a geometric
model cannot represent, and the best prior in hindsight there is the one that lets the
geometry absorb the least of them): default flags within 1.05x of the best
prior of the grid in hindsight (the grid includes no prior), and within 1.05x of the
unregularised fit where that is well posed (it converged on every seed). Also: a 7-axis arm
(the Panda of ``datasets/mukca/urdf`` through ``optcal import-urdf``, tracker points: 2
set-ups x 60 poses, 0.02 mm) converges with the default prior on every seed.

``--real`` adds, for information, the figures on the shared real data of the default, of the
former default (``standard``), and of the fixed priors of the grid a tuning would choose on
the simulations with and without the ``real`` preset (the least geometric mean of error over
best, over the cases of the judged presets, or of the real preset): MUKCa (each placement
fitted alone, scored on the others; ratio to the authors' URDF) and IPA's UR10 (fitted on one
series, scored on the other, geometry only). The real preset's sizes were measured on panda_3
and series B only; panda_6 and series C are held out (marked so).
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import argparse
import math
import os
import time
import warnings

import numpy as np

from benchmarks.results import record
from optcal.files.measurements import measurements_frame, parse_measurements
from optcal.files.plate import load_plate
from optcal.identify import identify
from optcal.model.params import layout_for
from optcal.model.robot import Robot, load_robot
from optcal.simulate import REAL, ErrorPreset, perturb_robot, simulate_points, simulate_touches

ROBOTS = ("ur5", "industrial6r", "paper-p5r")
PRESETS = {"industrial": (ErrorPreset.INDUSTRIAL, 1.0), "paper": (ErrorPreset.PAPER, 1.0),
           "2x paper": (ErrorPreset.PAPER, 2.0), "real": (REAL, 1.0)}
GRID = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)  # times the standard class's sizes
STANDARD = (2.0, math.radians(1.0), 10.0)  # mm, rad, mm
TARGET = 1.05
JUDGED = ("industrial", "paper", "2x paper")  # the real preset's figures are for information
PLATE = ROOT / "optcal" / "data" / "plates" / "six_hole.yaml"


def grid_prior(robot: Robot, factor: float) -> dict[str, float]:
    """Per-parameter 1-sigma (internal units) of ``factor`` times the standard sizes."""
    layout = layout_for(robot.n_joints)
    length, angle, tool = (factor * s for s in STANDARD)
    out = {}
    for k in range(layout.rows.start, layout.rows.stop):
        out[layout.names[k]] = angle if layout.is_angle()[k] else length
    for k in range(layout.tool.start, layout.tool.stop):
        out[layout.names[k]] = tool
    return out


def simulate(robot: Robot, plate, preset: str, seed: int, attempts: int = 5):
    """(truth, measurements) of one case; a true robot that cannot reach a placement (large
    errors on a small robot) is drawn again."""
    from optcal.exceptions import PlanningError

    kind, scale = PRESETS[preset]
    for attempt in range(attempts):
        rng = np.random.default_rng(1000 * seed + list(PRESETS).index(preset)
                                    + 100_000 * attempt)
        if kind is REAL:
            truth = REAL.true_robot(robot, rng, scale)
            seating = REAL.seating(rng)
        else:
            truth, seating = perturb_robot(robot, rng, kind, scale), 0.01
        try:
            exp = simulate_touches(truth, plate, rng, touches=5, seat_noise=seating)
            break
        except PlanningError:
            if attempt == attempts - 1:
                raise
    frame = measurements_frame(robot, exp.placement, exp.hole, exp.touch, exp.q_recorded)
    return truth, parse_measurements(frame.to_csv(index=False), robot, "<sim>", plate)


def score(robot, meas, plate, truth, **options) -> tuple[float, bool, dict | None]:
    """(plate-region RMS error against the truth mm, converged, estimated prior scales)."""
    r = identify(robot, meas, plate, truth=truth, validation=False, **options)
    return float(r.truth["model"]["rms_mm"]), bool(r.solver.get("success", True)), \
        r.fit.get("prior_scales")


def run_case(name: str, preset: str, seeds: int, plate) -> dict:
    robot = load_robot(ROOT / "optcal" / "data" / "robots" / f"{name}.yaml")
    default, none, converged, grid = [], [], True, {f: [] for f in GRID}
    scales = []
    for seed in range(seeds):
        truth, meas = simulate(robot, plate, preset, seed)
        e, _, s = score(robot, meas, plate, truth)
        default.append(e)
        scales.append(s)
        e, ok, _ = score(robot, meas, plate, truth, prior_class="none")
        none.append(e)
        converged &= ok
        for f in GRID:
            grid[f].append(score(robot, meas, plate, truth, prior_class="standard",
                                 prior=grid_prior(robot, f))[0])
    means = {f: float(np.mean(v)) for f, v in grid.items()}
    best_f = min(means, key=means.get)
    best = min(means[best_f], float(np.mean(none)))
    return {"robot": name, "preset": preset, "default": float(np.mean(default)),
            "none": float(np.mean(none)), "well_posed": converged, "best": best,
            "best_prior": "none" if best < means[best_f] else f"{best_f:g}x standard",
            "grid": means, "scales": scales[0]}


def tuned_factor(cases: list[dict]) -> float:
    """The grid's fixed prior a tuning on ``cases`` would choose: the least geometric mean,
    over the cases, of its error over the case's best."""
    return min(GRID, key=lambda f: float(np.mean([math.log(c["grid"][f] / c["best"])
                                                  for c in cases])))


def panda_case(seeds: int) -> list[tuple]:
    """Per seed: (seed, then converged and plate-free error (workspace, mm) of the default,
    of no prior and of the former default ``standard``)."""
    from optcal.files.urdf import load_urdf_chain, robot_from_chain

    chain = load_urdf_chain(ROOT / "datasets" / "mukca" / "urdf" / "panda.urdf",
                            "panda_link0", "ball_link")
    robot = robot_from_chain(chain)
    out = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        truth = perturb_robot(robot, rng, ErrorPreset.INDUSTRIAL)
        pts = simulate_points(truth, rng, poses=60, instruments=2, noise_mm=0.02)
        xyz = {a: pts.point_measured[:, k] for k, a in enumerate("xyz")}
        frame = measurements_frame(robot, pts.placement, [""] * len(pts.touch), pts.touch,
                                   pts.q_recorded, extra=xyz).drop(columns=["hole"])
        meas = parse_measurements(frame.to_csv(index=False), robot, "<panda>",
                                  hole_required=False)
        row = [seed]
        for options in ({}, {"prior_class": "none"}, {"prior_class": "standard"}):
            r = identify(robot, meas, None, truth=truth, validation=False, **options)
            row += [bool(r.solver.get("success")), float(r.truth["model"]["rms_mm"])]
        out.append(tuple(row))
    return out


def real_section(candidates: dict[str, float | None]) -> None:
    """Priors on the shared real data: the default, the former default (``standard``) and
    the fixed priors ``candidates`` (label: factor of the standard sizes) tuned in the
    simulations."""
    import mukca
    from research.real_sizes import ipa_series

    from optcal.alignment import aligned_errors, rms
    from optcal.model.kinematics import sphere_positions

    print("\n== Shared real data (for information; the real preset's sizes were measured on "
          "panda_3 and series B only) ==")

    def options_of(robot) -> list[tuple[str, dict]]:
        out = [("default", {}), ("standard", {"prior_class": "standard"})]
        out += [(f"{label} ({f:g}x standard)", {"prior_class": "standard",
                                               "prior": grid_prior(robot, f)})
                for label, f in candidates.items()]
        return out

    for name in mukca.ROBOTS:
        data = mukca.load_robot_data(name)
        authors = mukca.mean_figures([mukca.score(mukca.robot_positions(data.authors), data, p)
                                      for p in data.placements]).consistency
        for label, options in options_of(data.nominal):
            res = mukca.run_protocols(data, mukca.optcal_fit(data, **options), "c")
            held = " (held out)" if name == "panda_6" else ""
            print(f"MUKCa {name}{held}, each placement alone, {label}: "
                  f"{res.c_mean().consistency:.4f} mm = "
                  f"{res.c_mean().consistency / authors:.3f}x the authors' URDF")
    series = {s: ipa_series(s) for s in ("B", "C")}
    for fit_on, other in (("B", "C"), ("C", "B")):
        robot, meas = series[fit_on]
        _, test = series[other]
        for label, options in options_of(robot):
            r = identify(robot, meas, None, validation=False, terms=(), **options)
            pred = sphere_positions(r.robot, test.q)
            err = rms(aligned_errors(pred, test.point))
            print(f"IPA UR10 fitted on {fit_on}, scored on {other}"
                  f"{' (held out)' if 'C' in (fit_on, other) else ''}, {label}: {err:.3f} mm")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--robots", default=",".join(ROBOTS))
    parser.add_argument("--presets", default=",".join(PRESETS))
    parser.add_argument("--no-panda", action="store_true", help="skip the 7-axis check")
    parser.add_argument("--real", action="store_true", help="also the shared real data")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    plate = load_plate(PLATE)
    checks = []
    t0 = time.perf_counter()
    print(f"{'robot':<14}{'preset':<12}{'default':>9}{'no prior':>10}{'best':>9}"
          f"{'best prior':>16}{'/best':>7}{'/none':>7}  default's scales")
    cases = []
    for name in args.robots.split(","):
        for preset in args.presets.split(","):
            c = run_case(name, preset, args.seeds, plate)
            cases.append(c)
            ratio, vs_none = c["default"] / c["best"], c["default"] / c["none"]
            scales = ", ".join(f"{k} {v['sigma']:.3g} {v['unit']}"
                               for k, v in (c["scales"] or {}).items())
            print(f"{name:<14}{preset:<12}{c['default']:>9.4f}{c['none']:>10.4f}"
                  f"{c['best']:>9.4f}{c['best_prior']:>16}{ratio:>7.3f}"
                  f"{vs_none if c['well_posed'] else math.nan:>7.3f}  {scales}")
            if preset not in JUDGED:
                continue
            checks.append((f"{name}/{preset}: default <= {TARGET}x the best prior in "
                           f"hindsight ({ratio:.3f}x)", ratio <= TARGET))
            if c["well_posed"]:
                checks.append((f"{name}/{preset}: default <= {TARGET}x the unregularised fit "
                               f"({vs_none:.3f}x)", vs_none <= TARGET))
    if not args.no_panda:
        print("\n7-axis Panda (MUKCa URDF), tracker points, 2 set-ups x 60 poses:")
        for seed, ok, err, ok_none, err_none, ok_std, err_std in panda_case(args.seeds):
            print(f"  seed {seed}: default {'converged' if ok else 'NOT converged'} "
                  f"{err:.4f} mm; no prior {'converged' if ok_none else 'NOT converged'} "
                  f"{err_none:.4f} mm; standard {'converged' if ok_std else 'NOT converged'} "
                  f"{err_std:.4f} mm")
            checks.append((f"panda seed {seed}: the default converges", ok))
    tuned = {}
    for label, chosen in (("tuned without the real preset",
                           [c for c in cases if c["preset"] in JUDGED]),
                          ("tuned on the real preset", [c for c in cases
                                                        if c["preset"] == "real"])):
        if chosen:
            tuned[label] = tuned_factor(chosen)
            print(f"fixed prior {label}: {tuned[label]:g}x standard")
    if args.real:
        real_section(tuned)
    judged = [c for c in cases if c["preset"] in JUDGED]
    if judged:
        worst = max(judged, key=lambda c: c["default"] / c["best"])
        record("bench_defaults", f"default prior (scales estimated from the data) over "
               f"{len(judged)} robot/preset cases x {args.seeds} seeds: at most "
               f"{worst['default'] / worst['best']:.3f}x the best fixed prior in hindsight "
               f"({worst['robot']}/{worst['preset']}), at most "
               f"{max(c['default'] / c['none'] for c in judged if c['well_posed']):.3f}x "
               "the unregularised fit.", checks)
    print(f"\n== Targets ({time.perf_counter() - t0:.0f} s) ==")
    for text, ok in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {text}")
    print(f"{sum(ok for _, ok in checks)} of {len(checks)} targets met")
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
