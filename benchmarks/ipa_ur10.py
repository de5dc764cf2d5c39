"""The shared IPA UR10 laser-tracker series (``datasets/ipa_ur10``): a model fitted on one
series, scored on the other.

Run from the repository root: ``python benchmarks/ipa_ur10.py [--quick]``.

The data (see its README): a UR10 with a Leica T-Mac on its flange, its position measured by
a laser tracker in the tracker's frame. Series B (1,495 rows, about 750 goal poses each
reached on both elbow branches) and C (2,773 random poses, one elbow branch). Read here by
``read_series``: ``;`` separated, decimal commas, joints in radians, ``measurement_x/y/z``
in mm in the tracker frame; each series is one instrument set-up (its tracker pose an
unknown of the fit); rows that repeat the previous row's measurement while the joints
changed (a stale tracker reading) are left out.

Figure of merit: the RMS distance between the model's tool point and the tracker's point
after the best rigid fit (rotation and translation) of that series' points alone.

Models: the nominal; optcal's geometry-only fit (``terms=()``), the hand-set shrinkage of
the issue (compliance and harmonics with 0.0005 deg/Nm and 0.002 deg priors), the same
terms with the prior class's wide term priors, the default's choice with the second
harmonic among the families, and optcal's default (``identify`` with no options).
Targets (default flags): fitted on B, on C <= 0.51 mm; fitted on C, on B <= 0.55 mm; the
default never worse than geometry-only on the other series by more than 2 %; its
"predicted on new poses" figure within 20 % of the error on the other series where that
lies inside the data's coverage, flagged as extrapolation where it does not.

Tuning and judging: the defaults were tuned on series B's own internal folds (and on
MUKCa's panda_3); every cross-series figure here is held out, with two exceptions said in
docs/validation.md (the compliance prior's scaling and the second harmonic's place in the
default were decided after seeing a cross-series figure). Exit 1 when a target is missed.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import argparse
import math
import os
import time
import warnings
from functools import cache

import numpy as np

from optcal.files.measurements import Measurements, make_measurements
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot, load_robot
from optcal.model.transforms import kabsch

IPA = REPO / "datasets" / "ipa_ur10"
SERIES = {"B": IPA / "Series_B" / "measurements_joint_configurations.csv",
          "C": IPA / "Series_C" / "measurements_random_poses.csv"}
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
TARGETS_MM = {"B": 0.51, "C": 0.55}  # fitted on the key, scored on the other series
GEOMETRY_MARGIN = 1.02  # the default never worse than geometry-only by more than this
PREDICTED_WITHIN = 0.20  # predicted-on-new-poses within this of the measured, in coverage
HAND_PRIOR = {"compliance": math.radians(0.0005), "harmonic": math.radians(0.002)}
WIDE_PRIOR = {"compliance": math.radians(0.006), "harmonic": math.radians(0.01)}  # the
# prior class's (standard) term sigmas: the terms as good as unregularised


def _number(text: str) -> float:
    return float(text.strip().replace(",", "."))


@cache
def read_series(name: str) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(joints (N, 6) rad, tracker points (N, 3) mm, the 1-based data lines left out as
    stale repeats) of one series."""
    lines = SERIES[name].read_text().splitlines()
    header = lines[0].split(";")
    cols = [header.index(j) for j in JOINTS]
    xyz = [header.index(f"measurement_{a}") for a in "xyz"]
    q, p, stale = [], [], []
    for k, line in enumerate(lines[1:], start=2):
        cells = line.split(";")
        if len(cells) < len(header):
            continue
        qk = [_number(cells[c]) for c in cols]
        pk = [_number(cells[c]) for c in xyz]
        if p and pk == p[-1] and qk != q[-1]:
            stale.append(k)
            continue
        q.append(qk)
        p.append(pk)
    return np.array(q), np.array(p), stale


@cache
def nominal() -> Robot:
    return load_robot(IPA / "ur10.yaml")


def measurements(names: tuple[str, ...]) -> Measurements:
    """The series as optcal's instrument-point rows, one set-up per series."""
    qs, ps, placement = [], [], []
    for name in names:
        q, p, _ = read_series(name)
        qs.append(q)
        ps.append(p)
        placement += [name] * len(q)
    q = np.concatenate(qs)
    return make_measurements(q, np.array(placement), np.array([""] * len(q)),
                             point=np.concatenate(ps), file="+".join(names))


def rigid_rms(model: Robot, name: str) -> float:
    """The figure of merit of a model on one series (mm)."""
    q, p, _ = read_series(name)
    pos = sphere_positions(model, q)
    R, t = kabsch(p, pos)
    return float(np.sqrt(np.mean(np.sum((pos - (p @ R.T + t)) ** 2, axis=1))))


def term_prior(sizes: dict[str, float]) -> dict[str, float]:
    """A prior on every joint term of the UR10 (rad, rad/Nm) from one size per family."""
    names = [n for n in nominal().layout(terms=True).names
             if n.startswith(("compliance", "hsin", "hcos"))]
    return {n: sizes["compliance" if n.startswith("compliance") else "harmonic"]
            for n in names}


def models(quick: bool) -> dict[str, dict]:
    """The identify() options of each model compared (the default: none)."""
    out = {"geometry only": {"terms": ()}, "default": {}}
    if not quick:
        out["hand-set shrinkage"] = {"terms": ("compliance", "harmonic"),
                                     "prior": term_prior(HAND_PRIOR)}
        out["wide priors"] = {"terms": ("compliance", "harmonic"),
                              "prior": term_prior(WIDE_PRIOR)}
        out["auto + harmonic2"] = {"terms": ("harmonic", "harmonic2", "compliance"),
                                   "choose_terms": True}
    return out


def inside_rms(model: Robot, fitted: tuple[str, ...], name: str) -> tuple[float, float,
                                                                          list[str]]:
    """(RMS mm over the poses of series ``name`` inside the coverage of the series
    ``fitted``, the share of its poses inside, the reasons the others lie outside): the
    rigid fit over all of the series' points."""
    from optcal.identify.crossval import coverage, outside

    q_fit = np.concatenate([read_series(n)[0] for n in fitted])
    cover = coverage(model, q_fit)
    q, p, _ = read_series(name)
    beyond, reasons = outside(model, cover, q)
    pos = sphere_positions(model, q)
    R, t = kabsch(p, pos)
    err = np.linalg.norm(pos - (p @ R.T + t), axis=1)
    inside = ~beyond
    rms = float(np.sqrt(np.mean(err[inside] ** 2))) if inside.any() else math.nan
    return rms, float(inside.mean()), reasons


def run(quick: bool) -> tuple[dict, list[str]]:
    """Every model fitted on B, on C and on both; the figures and the missed targets."""
    from optcal.identify import identify

    robot = nominal()
    figures: dict = {}
    for name in SERIES:
        print(f"series {name}: {len(read_series(name)[0])} rows read, stale repeats left "
              f"out at lines {read_series(name)[2] or 'none'}")
    print(f"nominal: B {rigid_rms(robot, 'B'):.3f} mm, C {rigid_rms(robot, 'C'):.3f} mm")
    print(f"{'fitted on':9s} {'model':20s} {'other':>6s} {'on other':>9s} {'inside':>8s} "
          f"{'share in':>8s} {'predicted':>10s} {'spread':>7s} {'own RMS':>8s} "
          f"{'s':>5s}  solver; terms chosen")
    for fitted in (("B",), ("C",), ("B", "C")):
        meas = measurements(fitted)
        others = [n for n in SERIES if n not in fitted]
        for label, options in models(quick).items():
            start = time.perf_counter()
            result = identify(robot, meas, **options)
            seconds = time.perf_counter() - start
            new = (result.validation or {}).get("new_poses") or {}
            choice = ((result.fit or {}).get("choices") or {}).get("terms") or {}
            solver = result.solver
            entry = {"predicted": new.get("predicted_rms_mm"), "spread": new.get("spread_mm"),
                     "own": float(result.fit.get("rms_after_mm") or math.nan),
                     "converged": bool(solver.get("success")), "status": solver.get("status"),
                     "chosen": choice.get("chosen", "-"), "seconds": seconds}
            other = others[0] if others else None
            if other:
                inside, share, reasons = inside_rms(result.robot, fitted, other)
                entry.update(other=other, on_other=rigid_rms(result.robot, other),
                             inside=inside, share=share, reasons=reasons)
            figures[("+".join(fitted), label)] = entry
            print(f"{'+'.join(fitted):9s} {label:20s} {other or '-':>6s} "
                  f"{entry.get('on_other', math.nan):9.4f} {entry.get('inside', math.nan):8.4f} "
                  f"{entry.get('share', math.nan):8.2f} {_f(entry['predicted']):>10s} "
                  f"{_f(entry['spread']):>7s} {entry['own']:8.4f} {seconds:5.1f}  "
                  f"{entry['status']}; {entry['chosen']}")
    return figures, check(figures)


def _f(value) -> str:
    return "-" if value is None else f"{value:.4f}"


def check(figures: dict) -> list[tuple[str, bool]]:
    """The targets, (text with the figures, met)."""
    out = []
    for fitted, limit in TARGETS_MM.items():
        d, g = figures[(fitted, "default")], figures[(fitted, "geometry only")]
        out.append((f"fitted on {fitted}: {d['on_other']:.4f} mm on {d['other']} <= {limit} mm",
                    d["on_other"] <= limit))
        out.append((f"fitted on {fitted}: the default {d['on_other']:.4f} mm within 2 % of "
                    f"geometry-only {g['on_other']:.4f} mm or better",
                    d["on_other"] <= GEOMETRY_MARGIN * g["on_other"]))
        if d["share"] < 0.9:  # mostly outside the fitted data's coverage: must be flagged
            out.append((f"fitted on {fitted}: extrapolation flagged ({100 * d['share']:.0f} % "
                        "of the other series inside the coverage)", bool(d["reasons"])))
        pred, meas = d["predicted"], d["inside"]
        if pred is not None and math.isfinite(meas) and d["share"] >= 0.1:
            out.append((f"fitted on {fitted}: predicted on new poses {pred:.4f} mm within "
                        f"{100 * PREDICTED_WITHIN:.0f} % of {meas:.4f} mm measured on "
                        f"{d['other']} inside the coverage ({100 * (pred / meas - 1):+.0f} %)",
                        abs(pred / meas - 1.0) <= PREDICTED_WITHIN))
    for (fitted, label), e in figures.items():
        out.append((f"fitted on {fitted}, {label}: converged ({e['status']})",
                    bool(e["converged"])))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="the default and geometry-only models only")
    args = parser.parse_args(argv)
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    warnings.simplefilter("ignore")
    print(f"load average {os.getloadavg()[0]:.2f}")
    figures, checks = run(args.quick)
    for fitted in ("B", "C"):
        d = figures[(fitted, "default")]
        print(f"fitted on {fitted}, scored on {d['other']} (held out): predicted on new poses "
              f"{_f(d['predicted'])} mm, measured {d['on_other']:.4f} mm "
              f"({100 * (d['predicted'] / d['on_other'] - 1):+.0f} %); {100 * d['share']:.0f} % "
              f"of its poses inside the coverage of {fitted}"
              + (f" (extrapolation, flagged: {'; '.join(d['reasons'][:3])})" if d["reasons"]
                 else ""))
    print("tuning: candidate lists, thresholds and prior sizes were set looking at MUKCa "
          "panda_3 and series B's internal folds only; every cross-series figure above is "
          "held out, except that two decisions were made after seeing one (the compliance "
          "prior's arm-wide scaling, the second harmonic left out of the default: "
          "docs/validation.md)")
    from benchmarks.harness import Targets

    return Targets("ipa_ur10").extend(checks).finish(
        "Real laser-tracker data (the shared IPA UR10), optcal with default flags fitted on "
        "one series and scored on the other (RMS after the best rigid fit of that series "
        "alone): " + "; ".join(
            f"fitted on {f}: {figures[(f, 'default')]['on_other']:.3f} mm on "
            f"{figures[(f, 'default')]['other']} (geometry only "
            f"{figures[(f, 'geometry only')]['on_other']:.3f}), predicted on new poses "
            f"{_f(figures[(f, 'default')]['predicted'])} mm" for f in ("B", "C")) + ".")


if __name__ == "__main__":
    sys.exit(main())
