"""Benchmark of a mixed file: touches of holes, touches of the plate's declared face and 6D
tracker rows, identified together.

Run from the repository root::

    python benchmarks/bench_mixed.py             # best of 3 runs
    python benchmarks/bench_mixed.py --quick     # one run
    python benchmarks/bench_mixed.py --profile   # also where the time goes (cProfile, in
                                                 # process, the top functions)

The file (ur5, simulated: a true robot of the industrial preset): 2,000 touches of the
six-hole plate's holes at its two placements, 500 touches of its declared top face (250 per
placement), 1,000 6D rows (position and orientation of the target frame) from two tracker
set-ups (500 each), seat noise 0.01 mm, point noise 0.01 mm, orientation noise 0.005 deg.

Targets (exit 1 on a miss): ``optcal identify ROBOT DATA --plate PLATE`` identifies it in
under 2 s, whole process (best of 3 runs), and fits the data it was drawn from: at most
1 % of the rows flagged as outliers (a fast fit that discards the data would not count).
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
import tempfile
import time
import warnings
from dataclasses import replace

import numpy as np

from benchmarks.harness import Targets, load, robot_path, run_optcal, six_hole_plate
from optcal.files.plate import Face, plate_to_yaml
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.model.transforms import euler_xyz_matrix, rotation_to_euler_xyz
from optcal.simulate import (
    perturb_robot,
    random_configurations,
    simulate_face_touches,
    simulate_touches,
)

ROBOT = "ur5"
HOLE_TOUCHES, FACE_TOUCHES, POINTS = 2000, 500, 1000
SETUPS = 2
SPEED_S = 2.0
FLAGGED_SHARE = 0.01  # rows flagged as outliers, at most this share of the file
POINT_NOISE_MM, ROTATION_NOISE_DEG = 0.01, 0.005
TOP = Face("top", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
# the tracker set-ups: T_world_instrument (xyz mm, Euler xyz deg) and the target frame's
# rotation relative to the flange (Euler xyz deg)
SETUP_POSES = (((2500.0, -800.0, 300.0), (2.0, -3.0, 160.0)),
               ((-1800.0, 2200.0, 600.0), (-1.0, 2.0, -70.0)))
TARGET_RPY_DEG = (20.0, -70.0, 150.0)


def six_d_rows(truth, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """``POINTS`` 6D rows of ``truth`` over ``SETUPS`` set-ups: per row the set-up, the
    joints (internal units), the measured point (mm) and orientation (Euler xyz deg) in the
    set-up's frame."""
    per = POINTS // SETUPS
    model, p = model_for(truth), truth.parameters()
    W = euler_xyz_matrix(np.radians(TARGET_RPY_DEG))
    out = {"placement": [], "q": [], "xyz": [], "rxyz": []}
    for k, (xyz, rpy) in enumerate(SETUP_POSES[:SETUPS]):
        q = random_configurations(truth, per, rng)
        T = model.pose(q, p)
        pos = model.position(q, p)
        R_i, t_i = euler_xyz_matrix(np.radians(rpy)), np.asarray(xyz)
        out["xyz"].append((pos - t_i) @ R_i + POINT_NOISE_MM * rng.normal(size=pos.shape))
        Rm = np.einsum("ji,njk,kl->nil", R_i, T[:, :3, :3], W)
        Rm = Rm @ euler_xyz_matrix(np.radians(ROTATION_NOISE_DEG) * rng.normal(size=(per, 3)))
        out["rxyz"].append(np.degrees(rotation_to_euler_xyz(Rm)))
        out["q"].append(q)
        out["placement"] += [f"T{k + 1}"] * per
    return {"placement": np.array(out["placement"], dtype=object),
            **{key: np.concatenate(out[key]) for key in ("q", "xyz", "rxyz")}}


def mixed_frame(seed: int = 4, sigmas: bool = False, orientations: bool = True):
    """(the measurement table, the plate) of the mixed file; ``sigmas``: the 6D rows carry
    the tracker's 1-sigma columns ``sx, sy, sz, srx, sry, srz``; ``orientations`` False:
    the tracker rows carry their positions only (what the rest of the file costs)."""
    import pandas as pd

    from optcal.files.measurements import measurements_frame

    nominal = load_robot(robot_path(ROBOT))
    plate = replace(six_hole_plate(), faces={"top": TOP})
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng)
    per_hole = -(-HOLE_TOUCHES // (len(plate.holes) * len(plate.placements)))
    holes = simulate_touches(truth, plate, rng, touches=per_hole)
    keep = np.arange(HOLE_TOUCHES)
    faces = simulate_face_touches(truth, plate, rng,
                                  touches=FACE_TOUCHES // len(plate.placements))
    six = six_d_rows(truth, rng)
    n6 = len(six["q"])
    points = {axis: six["xyz"][:, k] for k, axis in enumerate("xyz")}
    if orientations:
        points.update({f"r{axis}": six["rxyz"][:, k] for k, axis in enumerate("xyz")})
    if sigmas:
        points.update({f"s{axis}": np.full(n6, POINT_NOISE_MM) for axis in "xyz"})
    if sigmas and orientations:
        points.update({f"sr{axis}": np.full(n6, ROTATION_NOISE_DEG) for axis in "xyz"})
    frame = pd.concat([
        measurements_frame(nominal, holes.placement[keep], holes.hole[keep],
                           holes.touch[keep], holes.q_recorded[keep]),
        measurements_frame(nominal, faces.placement, [""] * len(faces.plane), faces.touch,
                           faces.q_recorded, plane=faces.plane),
        measurements_frame(nominal, six["placement"], [""] * n6, np.arange(1, n6 + 1),
                           six["q"], extra=points)], ignore_index=True)
    frame["plane"] = frame["plane"].fillna("")
    return frame, plate


def write_files(tmp: Path, sigmas: bool = False, orientations: bool = True
                ) -> tuple[Path, Path, int]:
    """(data file, plate file, rows) of the mixed file written in ``tmp``."""
    frame, plate = mixed_frame(sigmas=sigmas, orientations=orientations)
    data, plate_file = tmp / "mixed.csv", tmp / "plate.yaml"
    frame.to_csv(data, index=False, lineterminator="\n")
    plate_file.write_text(plate_to_yaml(plate))
    return data, plate_file, len(frame)


def child_cpu() -> float:
    """CPU time s (user + system) of the finished child processes so far."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed_runs(data: Path, plate_file: Path, out: Path, runs: int
               ) -> tuple[float, float, str]:
    """(best wall time s of ``runs`` whole-process identifications, the best CPU time s,
    the last one's output); a failed run counts as infinitely slow."""
    times, cpu, text = [], [], ""
    for _ in range(runs):
        c0 = child_cpu()
        seconds, done = run_optcal("identify", robot_path(ROBOT), data, "--plate", plate_file,
                                   "--out", out)
        cpu.append(child_cpu() - c0)
        times.append(seconds if done.returncode == 0 else math.inf)
        text = done.stdout + done.stderr
    return min(times), min(cpu), text


def profile(data: Path, plate_file: Path, out: Path, top: int = 25) -> None:
    """The identification in this process under cProfile: the ``top`` functions by
    cumulative time."""
    import cProfile
    import pstats

    from optcal.cli import main as cli

    args = ["identify", str(robot_path(ROBOT)), str(data), "--plate", str(plate_file),
            "--out", str(out)]
    cli(args)  # warm: imports and compiled functions, as a fresh process loads them
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    cli(args)
    profiler.disable()
    print(f"\n== Profile (in process, warm: {time.perf_counter() - t0:.2f} s) ==")
    pstats.Stats(profiler).sort_stats("cumulative").print_stats(top)


def judge(seconds: float, rows: int, flagged: int) -> list[tuple[str, bool]]:
    return [(f"a mixed file of {HOLE_TOUCHES:,} hole touches, {FACE_TOUCHES} face touches and "
             f"{POINTS:,} 6D points ({rows:,} rows) identifies in {seconds:.2f} s "
             f"(< {SPEED_S:g} s, whole process, best of runs)", seconds < SPEED_S),
            (f"the mixed file fitted: {flagged} of {rows:,} rows flagged as outliers (at most "
             f"{100 * FLAGGED_SHARE:g} %)", flagged <= FLAGGED_SHARE * rows)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one timed run")
    parser.add_argument("--profile", action="store_true",
                        help="also profile one identification in process")
    parser.add_argument("--sigmas", action="store_true",
                        help="the 6D rows carry the tracker's 1-sigma columns")
    parser.add_argument("--positions-only", action="store_true",
                        help="the tracker rows without their orientations (not judged: what "
                        "the rest of the file costs)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    os.environ.setdefault("OPTCAL_NO_PROGRESS", "1")
    targets = Targets("bench_mixed")
    with tempfile.TemporaryDirectory() as tmp:
        data, plate_file, rows = write_files(Path(tmp), args.sigmas, not args.positions_only)
        out = Path(tmp) / "cal.yaml"
        seconds, cpu, text = timed_runs(data, plate_file, out, 1 if args.quick else 3)
        kind = "tracker points without orientation" if args.positions_only else "6D"
        print(f"== {rows:,} rows ({HOLE_TOUCHES:,} hole, {FACE_TOUCHES} face, {POINTS:,} {kind}), "
              f"optcal identify --plate, whole process: {seconds:.2f} s wall, {cpu:.2f} s "
              f"CPU ({load()}) ==")
        lines = text.strip().splitlines()
        flagged = [line for line in lines if "flagged as an outlier" in line]
        print("\n".join(line for line in lines if line not in flagged))
        print(f"({len(flagged)} rows flagged as outliers)")
        if args.profile:
            profile(data, plate_file, out)
    if args.positions_only:
        targets.unjudged("the mixed file's speed", "--positions-only: the tracker rows carry "
                         "no orientation")
        return targets.finish(None)
    targets.extend(judge(seconds, rows, len(flagged)))
    summary = (f"Mixed file ({HOLE_TOUCHES:,} hole + {FACE_TOUCHES} face touches + {POINTS:,}"
               f" 6D points, ur5): {seconds:.2f} s whole process (best of runs), "
               f"{len(flagged)} of {rows:,} rows flagged as outliers.")
    return targets.finish(None if args.quick else summary)


if __name__ == "__main__":
    sys.exit(main())
