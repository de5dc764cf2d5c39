"""Compensation benchmark: exactness, orientation kept, and speed of the batched SQP.

Run from the repository root: ``python benchmarks/compensate.py``. For each bundled robot,
1000 random joint targets (within 80 % of the limits) are compensated for a perturbed
("calibrated") robot of the industrial preset, in one batched call; the baseline is the same
function called row by row on the first 100 targets, timed in the same run.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from benchmarks.harness import Targets, bundled  # noqa: E402
from optcal.compensate import base_frame_parameters, compensate  # noqa: E402
from optcal.model.kinematics import model_for  # noqa: E402
from optcal.simulate import perturb_robot, random_configurations  # noqa: E402

ROBOTS = ("industrial6r", "ur5", "paper-p5r")
COUNT, LOOP_COUNT = 1000, 100
EXACT_MM = 1e-6  # a compensated target's position against the nominal's at the target
SPEEDUP = 5.0  # the batched call at least this much faster per target than row by row
STYLUS_DEG = 0.1  # 95th percentile of the stylus direction change
FLANGE_DEG = 0.2  # 95th percentile of the flange orientation change


def measure(count: int = COUNT, loop_count: int = LOOP_COUNT) -> list[tuple]:
    """Per robot: (name, targets compensated, largest position error mm, uncompensated mean
    error mm, batched ms per target, speed-up over row by row, every target within the
    limits, 95th percentiles of the stylus and flange orientation changes deg)."""
    print(f"compensation of {count} targets per robot (industrial preset errors)")
    figures = []
    for name in ROBOTS:
        nominal = bundled(name)
        rng = np.random.default_rng(0)
        calibrated = perturb_robot(nominal, rng)
        lo, hi = nominal.joint_limits()
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
        q = mid + 0.8 * (random_configurations(nominal, count, rng) - mid)
        compensate(calibrated, nominal, q[:2])  # build the model's functions first
        t0 = time.perf_counter()
        result = compensate(calibrated, nominal, q)
        batched = time.perf_counter() - t0
        t0 = time.perf_counter()
        for k in range(loop_count):
            compensate(calibrated, nominal, q[k:k + 1])
        looped = time.perf_counter() - t0
        # independent check of the position in the base frames
        p_cal = model_for(calibrated).position(result.q, base_frame_parameters(calibrated))
        p_nom = model_for(nominal).position(q, base_frame_parameters(nominal))
        gap = np.linalg.norm(p_cal - p_nom, axis=1)
        miss = np.linalg.norm(model_for(calibrated).position(q, base_frame_parameters(
            calibrated)) - p_nom, axis=1)
        within = np.all((result.q >= lo) & (result.q <= hi))
        print(f"{name:13s} ok {int(result.ok.sum())}/{count}  max position error "
              f"{gap.max():.2e} mm (uncompensated mean {miss.mean():.3f} mm)  "
              f"within limits {within}")
        print(f"{'':13s} stylus direction change median {np.median(result.stylus_error_deg):.2e}"
              f" deg, 95th pct {np.percentile(result.stylus_error_deg, 95):.3f} deg; flange "
              f"orientation median {np.median(result.orientation_error_deg):.2e} deg, 95th pct "
              f"{np.percentile(result.orientation_error_deg, 95):.3f} deg")
        per_batched = batched / count * 1e3
        per_looped = looped / loop_count * 1e3
        print(f"{'':13s} batched {batched:.2f} s ({per_batched:.2f} ms/target, "
              f"{result.iterations} SQP iterations); row by row {per_looped:.2f} ms/target "
              f"over {loop_count}; speed-up {per_looped / per_batched:.1f}x")
        figures.append((name, int(result.ok.sum()), float(gap.max()), float(miss.mean()),
                        per_batched, per_looped / per_batched, bool(within),
                        float(np.percentile(result.stylus_error_deg, 95)),
                        float(np.percentile(result.orientation_error_deg, 95))))
    return figures


def judge(figures: list[tuple], count: int = COUNT) -> Targets:
    """The targets of the figures ``measure`` returns."""
    targets = Targets("compensate")
    for name, ok, gap, _, _, speedup, within, stylus, flange in figures:
        targets.check(f"{name}: {ok} of {count} targets compensated, largest position error "
                      f"{gap:.1e} mm (<= {EXACT_MM:g}), within the limits {within}",
                      ok == count and gap <= EXACT_MM and within)
        targets.check(f"{name}: batched {speedup:.1f}x faster than row by row "
                      f"(>= {SPEEDUP:g}x)", speedup >= SPEEDUP)
        targets.check(f"{name}: 95th percentile of the stylus direction change {stylus:.3f} "
                      f"deg (<= {STYLUS_DEG:g}), of the flange orientation {flange:.3f} deg "
                      f"(<= {FLANGE_DEG:g})", stylus <= STYLUS_DEG and flange <= FLANGE_DEG)
    return targets


def summary(figures: list[tuple], count: int = COUNT, loop_count: int = LOOP_COUNT) -> str:
    robots = "; ".join(f"{name} {ok} of {count}, {gap:.1e} mm ({miss:.3f} mm), {ms:.2f} ms, "
                       f"{speedup:.1f}x" for name, ok, gap, miss, ms, speedup, *_ in figures)
    return (f"Compensation of {count} random joint targets (within 80 % of the "
            f"limits) per bundled robot for a perturbed robot of the industrial preset, in one "
            f"batched call, against the same function row by row on {loop_count} of them; per "
            f"robot the targets compensated, the largest position error after compensation "
            f"(uncompensated: the mean error), the batched time per target and the speed-up "
            f"over row by row: {robots}. Every compensated target within the joint limits: "
            f"{all(f[6] for f in figures)}; the 95th percentile of the stylus direction change "
            f"is at most {max(f[7] for f in figures):.3f} deg, of the flange orientation change "
            f"{max(f[8] for f in figures):.3f} deg.")


def main() -> int:
    figures = measure()
    return judge(figures).finish(summary(figures))


if __name__ == "__main__":
    sys.exit(main())
