"""Speed of ``optcal validate``: the whole process (start to exit) on 10,000 instrument
points and on 5,000 touches.

Run from the repository root: ``python benchmarks/bench_validate.py``.

Points: 10,000 probe points at random configurations of the bundled industrial6r, as a
perturbed "true" robot (industrial preset) puts them, seen from 4 instrument set-ups
(2,500 each, each in its own frame), scored for the nominal and the truth. Touches: the
shared panda_3 recordings (``datasets/mukca``, ``import-sockets``) repeated to 5,000 rows,
with the plate, for the nominal. Each timing is the best of 3 runs (``python -m optcal
validate ...``, the import of optcal and its packages included). Targets: each under 1 s.
Exit 1 when a target is missed.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np

from benchmarks.harness import Targets, bundled, load, robot_path, run_optcal

POINTS, SETUPS, TOUCHES = 10_000, 4, 5_000
LIMIT_S = 1.0
MUKCA = REPO / "datasets" / "mukca"


def _points_file(folder: Path) -> tuple[Path, Path]:
    """(the points file, the true robot file) for POINTS points over SETUPS set-ups."""
    from optcal.files.measurements import measurements_frame, write_table
    from optcal.files.plate import pose_matrix
    from optcal.model.kinematics import sphere_positions
    from optcal.model.robot import save_robot
    from optcal.simulate import perturb_robot, random_configurations

    rng = np.random.default_rng(0)
    nominal = bundled("industrial6r")
    truth = perturb_robot(nominal, rng)
    q = random_configurations(nominal, POINTS, rng)
    p = sphere_positions(truth, q)
    setup = np.repeat(np.arange(SETUPS), POINTS // SETUPS)
    for k in range(SETUPS):  # each set-up sees the points in its own frame
        T = pose_matrix(rng.uniform(-500, 500, 3), rng.uniform(-np.pi, np.pi, 3))
        rows = setup == k
        p[rows] = (p[rows] - T[:3, 3]) @ T[:3, :3]
    frame = measurements_frame(nominal, [f"T{k + 1}" for k in setup], [""] * POINTS,
                               np.arange(1, POINTS + 1), q,
                               extra={"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]})
    write_table(frame.drop(columns=["hole"]), folder / "points.csv")
    save_robot(truth, folder / "truth.yaml")
    return folder / "points.csv", folder / "truth.yaml"


def _touches_file(folder: Path) -> tuple[Path, Path, Path]:
    """(robot, touches file of TOUCHES rows, plate) from panda_3's recordings."""
    robot, data, plate = folder / "panda.yaml", folder / "p3.csv", folder / "p3plate.yaml"
    for args in (("import-urdf", MUKCA / "urdf" / "panda.urdf", "--base", "panda_link0",
                  "--tip", "ball_link", "--out", robot),
                 ("import-sockets", MUKCA / "data" / "panda_3", "--robot", robot, "--out",
                  data, "--plate-out", plate)):
        _, done = run_optcal(*args)
        if done.returncode != 0:
            raise SystemExit(f"optcal {args[0]} failed: {done.stderr.strip()}")
    with data.open() as f:
        header, *body = list(csv.reader(f))
    big = folder / "touches.csv"
    with big.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        n = 0
        while n < TOUCHES:
            for r in body[:TOUCHES - n]:
                w.writerow([r[0], r[1], str(n + 1), *r[3:]])
                n += 1
    return robot, big, plate


def _best(*args) -> float:
    """Best of 3 whole-process times s (infinite when a run fails)."""
    times = []
    for _ in range(3):
        seconds, done = run_optcal("validate", *args)
        times.append(seconds if done.returncode == 0 else float("inf"))
        if done.returncode != 0:
            print(done.stderr.strip())
    return min(times)


def measure() -> dict[str, float]:
    """{"points_s": ..., "touches_s": ...}: best whole-process times, s."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        points, truth = _points_file(d)
        robot, touches, plate = _touches_file(d)
        figures = {"points_s": _best(robot_path("industrial6r"), truth, points),
                   "touches_s": _best(robot, touches, "--plate", plate)}
    print(f"validate: {POINTS} points {figures['points_s']:.3f} s, {TOUCHES} touches "
          f"{figures['touches_s']:.3f} s (whole process, best of 3; {load()})")
    return figures


def judge(figures: dict[str, float]) -> Targets:
    targets = Targets("bench_validate")
    targets.check(f"validate of {POINTS} points (two models, {SETUPS} set-ups) "
                  f"{figures['points_s']:.3f} s whole process (< {LIMIT_S:g} s)",
                  figures["points_s"] < LIMIT_S)
    targets.check(f"validate of {TOUCHES} touches with the plate {figures['touches_s']:.3f} s "
                  f"whole process (< {LIMIT_S:g} s)", figures["touches_s"] < LIMIT_S)
    return targets


def summary(figures: dict[str, float]) -> str:
    return (f"optcal validate, whole process (start to exit, best of 3): {POINTS} instrument "
            f"points over {SETUPS} set-ups, the nominal and the true industrial6r side by "
            f"side, in {figures['points_s']:.2f} s; {TOUCHES} touches (the shared panda_3 "
            f"recordings repeated) with the plate in {figures['touches_s']:.2f} s.")


def main() -> int:
    figures = measure()
    return judge(figures).finish(summary(figures))


if __name__ == "__main__":
    sys.exit(main())
