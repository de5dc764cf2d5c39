"""Cost of a whole ``optcal identify`` over the size of the data: the target (10,000
touches over 1,000 hole placements, process start to exit, <= 2 s), the cost curve over
touches and holes, and the linear-cost parts against the ways they replaced, timed in the same
run. Exit 1 when a target is missed.

Run from the repository root: ``python benchmarks/bench_scale.py [--quick]``.

Data (industrial6r, ``industrial`` errors, seating noise 0.01 mm, joint noise 0.002 deg): a
plate of 10 holes (2 x 5, 40 mm) at up to 100 placements near one another, 10 touches per
hole. The touches of the first placement are simulated at random orientations
(``optcal.simulate.simulate_touches``); every other placement re-seats them, turned with the
plate, by batched inverse kinematics on the true robot from the first placement's joints.
Sizes: the first P placements and the first T touches of each hole.

Timed: ``python -m optcal identify ROBOT DATA.csv --plate PLATE.yaml --out CAL.yaml``
(everything: interpreter start, imports, reading, the fit, leave-one-hole-out and
leave-one-placement-out by linearised downdates, the checks, writing), median of runs.
Baselines in the same run: leave-one-hole-out by one full refit per hole (the way before the
downdates) on 100 holes; the adjacent-pair search by the definition (every pair, every hole
between) against the sorting one on a 200-hole plate.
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
import statistics
import tempfile
import time
import warnings
from dataclasses import replace

import numpy as np

from benchmarks.harness import PLATE_PATH, Targets, load, robot_path, run_optcal
from optcal.files.measurements import measurements_frame, parse_measurements
from optcal.files.plate import Placement, load_plate, save_plate
from optcal.model.ik import solve_ik
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches, tilt_of

ROBOT = robot_path("industrial6r")
TARGET_S = 2.0
LINEARITY = 2.0  # the marginal cost per touch of the upper sizes at most this times the lower


def grid_plate(placements: int, rng: np.random.Generator):
    """The 10-hole plate at ``placements`` placements (P0 the reference one)."""
    base = load_plate(PLATE_PATH)
    holes = {str(k + 1): (40.0 * (k % 5), 40.0 * (k // 5), 0.0) for k in range(10)}
    poses = {"P0": Placement("P0", (300.0, -80.0, 120.0), (0.0, 0.0, math.radians(10.0)))}
    for k in range(1, placements):
        xyz = np.array(poses["P0"].xyz) + rng.uniform(-40.0, 40.0, 3)
        rpy = np.array(poses["P0"].rpy) + np.radians(rng.uniform(-5.0, 5.0, 3))
        poses[f"P{k}"] = Placement(f"P{k}", tuple(xyz), tuple(rpy))
    return replace(base, holes=holes, placements=poses)


def simulate_big(placements: int, touches: int, seed: int = 0):
    """(nominal, plate, experiment arrays) of ``placements`` x 10 holes x ``touches``."""
    nominal = load_robot(ROBOT)
    rng = np.random.default_rng(seed)
    plate = grid_plate(placements, rng)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    first = replace(plate, placements={"P0": plate.placements["P0"]})
    exp = simulate_touches(truth, first, rng, touches=touches, seat_noise=0.01,
                           joint_noise=0.002)
    model, p = model_for(truth), truth.parameters()
    R0 = model.pose(exp.q_true, p)[:, :3, :3]
    T0 = plate.placements["P0"].T_world_plate()
    seated0 = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
    rows = {"placement": [], "hole": [], "touch": [], "q": []}
    lo, hi = truth.joint_limits()
    for name, placement in plate.placements.items():
        T = placement.T_world_plate()
        turn = T[:3, :3] @ T0[:3, :3].T
        local = np.array([seated0[h] for h in exp.hole])
        target = local @ T[:3, :3].T + T[:3, 3] + 0.01 * rng.normal(size=local.shape)
        sol = solve_ik(model, p, target, exp.q_true, lo, hi, target_rot=turn @ R0,
                       revolute=truth.revolute_mask, tol_pos=1e-10)
        ok = sol.converged & sol.within_limits & \
            (tilt_of(plate, name, (turn @ R0) @ truth.tool_axis_unit()) <= plate.max_tilt)
        rows["placement"] += [name] * int(ok.sum())
        rows["hole"] += list(exp.hole[ok])
        rows["touch"] += list(exp.touch[ok])
        rows["q"].append(sol.q[ok])
    q_true = np.concatenate(rows["q"])
    q_rec = q_true + math.radians(0.002) * rng.normal(size=q_true.shape)
    return nominal, plate, rows, q_rec


def subset_files(folder: Path, nominal, plate, rows, q_rec, placements: int, touches: int
                 ) -> tuple[Path, Path, int, int]:
    """Data and plate files of the first ``placements`` and ``touches`` per hole."""
    names = [f"P{k}" for k in range(placements)]
    keep = np.array([pl in names and t <= touches
                     for pl, t in zip(rows["placement"], rows["touch"], strict=True)])
    data = folder / f"data_{placements}_{touches}.csv"
    frame = measurements_frame(nominal, np.array(rows["placement"])[keep],
                               np.array(rows["hole"])[keep], np.array(rows["touch"])[keep],
                               q_rec[keep])
    data.write_text(frame.to_csv(index=False, lineterminator="\n"))
    plate_file = folder / f"plate_{placements}.yaml"
    save_plate(replace(plate, placements={n: plate.placements[n] for n in names}), plate_file)
    holes = len(set(zip(np.array(rows["placement"])[keep], np.array(rows["hole"])[keep],
                        strict=True)))
    return data, plate_file, int(keep.sum()), holes


def cli_seconds(data: Path, plate: Path, out: Path, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        seconds, done = run_optcal("identify", ROBOT, data, "--plate", plate, "--out", out)
        times.append(seconds)
        if done.returncode != 0:
            raise SystemExit(f"optcal identify failed: {done.stderr.strip()}")
    return statistics.median(times)


def loho_baseline(nominal, plate_file: Path, data: Path) -> tuple[float, float, float]:
    """(seconds by full refits, seconds by downdates, largest difference of the figure mm)
    of leave-one-hole-out on one data set."""
    from optcal.files.plate import load_plate as read_plate
    from optcal.hole_spacing import leave_one_hole_out
    from optcal.identify import identify
    from optcal.identify.holdout import Holdout

    plate = read_plate(plate_file)
    meas = parse_measurements(data.read_text(), nominal, str(data), plate)
    result = identify(nominal, meas, plate, validation=False)
    holdout = Holdout(*result.fit_state)

    def refit(held):
        keep = np.setdiff1d(np.arange(len(meas)), held)
        return identify(nominal, meas.subset(keep), plate, validation=False).robot

    start = time.perf_counter()
    slow = leave_one_hole_out(meas, plate, refit)
    t_slow = time.perf_counter() - start
    start = time.perf_counter()
    fast = leave_one_hole_out(meas, plate, points=holdout.points_without_each)
    t_fast = time.perf_counter() - start
    diff = max(abs(a.pair.third_mm - b.pair.third_mm)
               for a, b in zip(fast.entries, slow.entries, strict=True))
    return t_slow, t_fast, diff


def pairs_baseline(holes: int = 200) -> tuple[float, float, bool]:
    """(seconds by the definition, seconds by sorting, same pairs) on a square-ish grid."""
    sys.path.insert(0, str(ROOT))
    from tests.test_plate import _brute_force_pairs

    base = load_plate(PLATE_PATH)
    side = int(math.ceil(math.sqrt(holes)))
    grid = {str(k): (10.0 * (k % side), 10.0 * (k // side), 0.0) for k in range(holes)}
    start = time.perf_counter()
    slow = _brute_force_pairs(replace(base, holes=grid))
    t_slow = time.perf_counter() - start
    start = time.perf_counter()
    fast = replace(base, holes=grid).adjacent_pairs()
    t_fast = time.perf_counter() - start
    return t_slow, t_fast, slow == fast


def cost_curve(curve: list[tuple[int, int, float]]) -> tuple[float, float, float]:
    """(fixed s, marginal s per touch over the lower half of the sizes, over the upper half)
    of (touches, holes, seconds) runs."""
    by_n = sorted(curve)
    mid = by_n[len(by_n) // 2]
    low = (mid[2] - by_n[0][2]) / (mid[0] - by_n[0][0])
    high = (by_n[-1][2] - mid[2]) / (by_n[-1][0] - mid[0])
    return by_n[0][2] - low * by_n[0][0], low, high


def judge(curve: list[tuple[int, int, float]], loho_mm: float, same_pairs: bool) -> Targets:
    """The targets: the largest size's time, the linear cost, the downdated
    leave-one-hole-out's agreement with refits (mm) and the adjacent pairs."""
    targets = Targets("bench_scale")
    n_big, holes_big, t_big = curve[-1]
    targets.check(f"whole optcal identify on {n_big} touches over {holes_big} holes "
                  f"{t_big:.2f} s <= {TARGET_S} s", t_big <= TARGET_S and n_big >= 9500
                  and holes_big >= 1000)
    _, low, high = cost_curve(curve)
    targets.check(f"linear cost: marginal cost per touch, upper / lower sizes "
                  f"{high / low:.2f} <= {LINEARITY}", high / low <= LINEARITY)
    targets.check(f"downdated leave-one-hole-out within 5 um of the refits "
                  f"({1e3 * loho_mm:.2f} um)", loho_mm < 5e-3)
    targets.check("adjacent pairs by sorting equal the definition's", same_pairs)
    return targets


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    print(load())
    start = time.perf_counter()
    nominal, plate, rows, q_rec = simulate_big(100, 10)
    print(f"simulated {len(q_rec)} touches in {time.perf_counter() - start:.1f} s")
    sizes = [(10, 5), (10, 10), (30, 10), (50, 10), (100, 5), (100, 10)]
    if args.quick:
        sizes = [(10, 10), (50, 10), (100, 10)]
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        curve = []
        print(f"{'placements':>10} {'holes':>6} {'touches':>8} {'seconds':>8} "
              f"{'ms/1000 touches':>16}")
        for placements, touches in sizes:
            data, plate_file, n, holes = subset_files(folder, nominal, plate, rows, q_rec,
                                                      placements, touches)
            repeat = 3 if (placements, touches) == sizes[-1] else (1 if args.quick else 2)
            seconds = cli_seconds(data, plate_file, folder / "cal.yaml", repeat)
            curve.append((n, holes, seconds))
            print(f"{placements:>10} {holes:>6} {n:>8} {seconds:>8.3f} "
                  f"{1e3 * seconds / n * 1000:>16.1f}")
        n_big, holes_big, t_big = curve[-1]
        fixed, low, high = cost_curve(curve)
        print(f"cost curve: about {fixed:.2f} s fixed (interpreter, imports, model) + "
              f"{1e3 * low:.3f} ms per touch (lower half), {1e3 * high:.3f} ms per touch "
              f"(upper half): ratio {high / low:.2f}")

        data, plate_file, n, holes = subset_files(folder, nominal, plate, rows, q_rec, 10, 10)
        t_slow, t_fast, diff = loho = loho_baseline(nominal, plate_file, data)
        print(f"leave-one-hole-out on {holes} holes ({n} touches): full refits {t_slow:.2f} s, "
              f"downdates {1e3 * t_fast:.1f} ms: {t_slow / t_fast:.0f}x faster; largest "
              f"difference of a held-out spacing figure {1e3 * diff:.2f} um")
    t_slow, t_fast, same = pairs = pairs_baseline()
    print(f"adjacent pairs of a 200-hole plate: by the definition {t_slow:.2f} s, by sorting "
          f"{1e3 * t_fast:.2f} ms: {t_slow / t_fast:.0f}x faster, same pairs: {same}")
    return judge(curve, diff, same).finish(
        f"Whole `optcal identify` (process start to exit) on {n_big} "
        f"touches over {holes_big} hole placements: {t_big:.2f} s; cost curve "
        + ", ".join(f"{n} touches / {h} holes {t:.2f} s" for n, h, t in curve)
        + f" (about {fixed:.2f} s fixed + {1e3 * low:.3f} ms per touch). "
        f"Leave-one-hole-out by downdates {loho[0] / loho[1]:.0f}x faster than by refits "
        f"({loho[0]:.2f} s against {1e3 * loho[1]:.0f} ms on 100 holes, figures within "
        f"{1e3 * loho[2]:.2f} um); adjacent pairs by sorting {pairs[0] / pairs[1]:.0f}x "
        "faster than by the definition on 200 holes.")


if __name__ == "__main__":
    sys.exit(main())
