"""Benchmark of ``optcal study``'s engines and their targets, timed against each other in
the same run.

    python benchmarks/bench_study.py [--quick] [--trials 200] [--serial-trials 40]
                                     [--scaling-trials 80] [--max-busy 0.3] [--wait 600]
                                     [--attempts 2]

On a plan of the industrial arm (5 touches per hole, 60 touches): trials per second serially
(in this process, warm), on local processes with 1 worker (``--serial-trials``) and 2
workers (``--scaling-trials``, pool start-up included), and at ``--trials`` on 2 local
processes and on a Dask ``LocalCluster`` with 2 single-threaded worker processes (cluster
already running, as a user's scheduler is; worker warm-up included on both sides). Targets:
2 local processes >= 1.8x the serial rate; the Dask path's per-trial time at most 10 %
above the local processes' at ``--trials``; the same STUDY.json bit for bit from every
engine at the same trial count.

The machine's cores are shared: before every measurement the benchmark waits (up to
``--wait`` s) until processes other than its own keep fewer than ``--max-busy`` cores busy
(/proc/stat minus this process tree's CPU time, over 3 s), measures what they kept busy
DURING the measurement too, and measures again (``--attempts``) when that was more than
``--max-busy``, keeping the least disturbed attempt; both figures and the load average are
printed next to every result.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.harness import PLATE_PATH, Targets, load, robot_path, run_optcal  # noqa: E402

ROBOT = robot_path("industrial6r")
PLATE = PLATE_PATH
SCALING = 1.8  # 2 local processes at least this times the serial rate
DASK_OVERHEAD = 0.10  # the Dask path's per-trial time at most this fraction above theirs


def _proc_stat() -> tuple[float, float]:
    """(total, idle) jiffies of the machine (/proc/stat)."""
    with open("/proc/stat") as fh:
        fields = [float(x) for x in fh.readline().split()[1:]]
    return sum(fields), fields[3] + fields[4]  # idle + iowait


def _tree_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of this process and every descendant, by pid."""
    ticks = os.sysconf("SC_CLK_TCK")
    parent, cpu = {}, {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        pid = int(entry)
        parent[pid] = int(fields[1])
        cpu[pid] = (float(fields[11]) + float(fields[12])) / ticks
    ours = {os.getpid()}
    grew = True
    while grew:
        new = {p for p, pp in parent.items() if pp in ours and p not in ours}
        ours |= new
        grew = bool(new)
    return {p: cpu[p] for p in ours if p in cpu}


class OthersMeter:
    """The cores that processes OTHER than this benchmark's kept busy while it ran: the
    machine's busy time (/proc/stat) minus this process tree's CPU time, sampled every
    0.5 s (a process that lives less than that is missed)."""

    def __enter__(self) -> OthersMeter:
        import threading

        self._seen: dict[int, float] = {}
        self._start = _tree_cpu()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._t0, self._stat0 = time.perf_counter(), _proc_stat()
        self._thread.start()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(0.5):
            self._seen.update(_tree_cpu())

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._seen.update(_tree_cpu())
        wall = time.perf_counter() - self._t0
        total, idle = (a - b for a, b in zip(_proc_stat(), self._stat0, strict=True))
        cores = os.cpu_count() or 1
        busy_s = cores * wall * (1.0 - idle / max(total, 1e-9))
        ours_s = sum(v - self._start.get(p, 0.0) for p, v in self._seen.items())
        self.others = max(busy_s - ours_s, 0.0) / wall


def busy_cores(seconds: float = 3.0) -> float:
    """Cores kept busy by processes other than this benchmark's over ``seconds``."""
    with OthersMeter() as meter:
        time.sleep(seconds)
    return meter.others


def wait_for_quiet(max_busy: float, wait_s: float) -> str:
    """Wait until fewer than ``max_busy`` cores are busy (at most ``wait_s``); returns the
    figure to print."""
    t0 = time.perf_counter()
    busy = busy_cores()
    while busy > max_busy and time.perf_counter() - t0 < wait_s:
        time.sleep(7.0)
        busy = busy_cores()
    waited = time.perf_counter() - t0
    note = "" if busy <= max_busy else f" (still busy after waiting {waited:.0f} s)"
    return f"{busy:.2f} cores busy before{note}"


def timed(label: str, spec, trials: int, engine, predicted, quiet: tuple[float, float],
          attempts: int):
    """(trials/s, wall s, STUDY.json text) of one study, measured again (up to
    ``attempts`` times in all) while other processes kept more than ``max_busy`` cores
    busy during it; the least disturbed attempt counts."""
    from optcal.files.io_utils import to_plain
    from optcal.study import run_study

    best = None
    for _ in range(attempts):
        before = wait_for_quiet(*quiet)
        with OthersMeter() as meter:
            t0 = time.perf_counter()
            result = run_study(spec, trials, engine, predicted=predicted)
            wall = time.perf_counter() - t0
        disturbed = meter.others > quiet[0]
        print(f"  {label:<31}{trials:>4} trials {wall:7.1f} s {trials / wall:6.3f} trials/s  "
              f"[other processes: {before}, {meter.others:.2f} during; {load()} after]"
              + (" (disturbed)" if disturbed else ""), flush=True)
        if best is None or meter.others < best[0]:
            best = (meter.others, wall, json.dumps(to_plain(result.to_dict())))
        if not disturbed:
            break
    others, wall, text = best
    return trials / wall, wall, text, others


def make_study(folder: Path):
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot
    from optcal.study import Arm, PlannedTouches, StudySettings, load_plan, make_spec
    from planning.study import predicted_for

    plan_csv = folder / "plan.csv"
    _, proc = run_optcal("plan", ROBOT, PLATE, "--out", plan_csv, "--touches", "5",
                         "--candidates", "60", "--random-plans", "1")
    if proc.returncode:
        raise SystemExit(proc.stderr)
    robot, plate = load_robot(ROBOT), load_plate(PLATE)
    plan, rows = load_plan(plan_csv, robot, plate)
    settings = StudySettings()
    spec = make_spec(robot, plate, [Arm("plan", "plan.csv", PlannedTouches(plan))], settings)
    return spec, {"plan": predicted_for(robot, plate, rows, settings)}, len(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="8 serial trials, 16 for the scaling, 40 for the Dask comparison")
    parser.add_argument("--trials", type=int, default=None,
                        help="trials of the 2-worker engines (default 200)")
    parser.add_argument("--serial-trials", type=int, default=None,
                        help="trials of the serial and 1-worker runs (default 40)")
    parser.add_argument("--scaling-trials", type=int, default=None,
                        help="trials of the 2-worker run the scaling is judged on "
                        "(default 80)")
    parser.add_argument("--max-busy", type=float, default=0.3,
                        help="wait until fewer cores than this are busy (default 0.3)")
    parser.add_argument("--wait", type=float, default=600.0,
                        help="longest wait for a quiet machine, s (default 600)")
    parser.add_argument("--attempts", type=int, default=2,
                        help="measure a figure again when other processes kept more than "
                        "--max-busy cores busy during it, up to this many times in all "
                        "(default 2)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    n = args.trials or (40 if args.quick else 200)
    s = args.serial_trials or (8 if args.quick else 40)
    m = args.scaling_trials or (16 if args.quick else 80)
    quiet = (args.max_busy, args.wait)
    figures = measure(n, s, m, quiet, args.attempts)
    return judge(figures).finish(summary(figures))


def measure(n: int, s: int, m: int, quiet: tuple[float, float], attempts: int) -> dict:
    """The engines' rates (trials/s), wall times (s), STUDY.json texts and the cores other
    processes kept busy; the Dask figures only when ``distributed`` is installed."""
    import importlib.util

    from optcal.study import Task, run_task
    from optcal.study.engines import DaskCluster, LocalProcesses, Serial

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        spec, predicted, touches = make_study(Path(tmp))
    print(f"== optcal study engines: industrial6r, {touches}-touch plan, {os.cpu_count()} "
          f"cores ({load()})")
    run_task(spec, Task(0, n + 1))  # warm this process (CasADi functions, compile cache)
    how = (predicted, quiet, attempts)
    f = {"n": n, "s": s, "m": m, "touches": touches}
    f["r_serial"], _, f["j_serial"], f["o_serial"] = timed(
        "serial (in this process, warm)", spec, s, Serial(), *how)
    f["r_p1"], _, f["j_p1"], _ = timed("local processes, 1 worker", spec, s,
                                       LocalProcesses(1), *how)
    f["r_scale"], _, _, f["o_scale"] = timed("local processes, 2 workers", spec, m,
                                             LocalProcesses(2), *how)
    f["r_p2"], f["w_p2"], f["j_p2"], f["o_p2"] = timed("local processes, 2 workers", spec, n,
                                                       LocalProcesses(2), *how)
    if importlib.util.find_spec("distributed") is not None:
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            f["r_dask"], f["w_dask"], f["j_dask"], f["o_dask"] = timed(
                "Dask LocalCluster, 2 workers", spec, n,
                DaskCluster(cluster.scheduler_address), *how)
    r = f["r_serial"]
    print("scaling with workers (trials/s over the serial rate): "
          f"1 process {f['r_p1'] / r:.2f}x, 2 processes {f['r_scale'] / r:.2f}x "
          f"({m} trials), {f['r_p2'] / r:.2f}x ({n} trials)"
          + (f"; Dask 2 workers {f['r_dask'] / r:.2f}x ({n} trials)" if "r_dask" in f else ""))
    print(f"({time.perf_counter() - t_start:.0f} s, {load()})")
    return f


def judge(f: dict) -> Targets:
    """The targets of the figures ``measure`` returns (the Dask ones missed without Dask)."""
    targets = Targets("bench_study")
    n, s, m, r_serial = f["n"], f["s"], f["m"], f["r_serial"]
    targets.check(f"2 local processes >= {SCALING}x the serial rate: "
                  f"{f['r_scale'] / r_serial:.2f}x at {m} trials ({f['r_scale']:.3f} against "
                  f"{r_serial:.3f} trials/s; other processes kept {f['o_scale']:.2f} and "
                  f"{f['o_serial']:.2f} cores busy)", f["r_scale"] >= SCALING * r_serial)
    targets.check(f"same STUDY.json serially and on 1 local process: {s} trials, "
                  f"{len(f['j_serial'])} characters", f["j_serial"] == f["j_p1"])
    head = json.loads(f["j_p2"])["plan"]["values"]
    serial = json.loads(f["j_serial"])["plan"]["values"]
    targets.check(f"a trial's numbers do not depend on the trial count or the engine: the "
                  f"first {s} of the {n} trials on 2 processes = the {s} serial ones",
                  all(head[k][:s] == serial[k] for k in head))
    dask = (f"Dask per-trial overhead <= {DASK_OVERHEAD:.0%} against local processes at {n} "
            f"trials", "same STUDY.json on 2 local processes and on Dask")
    if "w_dask" not in f:
        for text in dask:
            targets.unjudged(text, "distributed is not installed: pip install -e "
                             "'.[distributed]'")
        return targets
    overhead = f["w_dask"] / f["w_p2"] - 1.0
    targets.check(f"{dask[0]}: {100 * overhead:+.1f} % ({1000 * f['w_dask'] / n:.0f} against "
                  f"{1000 * f['w_p2'] / n:.0f} ms per trial; other processes kept "
                  f"{f['o_dask']:.2f} and {f['o_p2']:.2f} cores busy)",
                  overhead <= DASK_OVERHEAD)
    targets.check(f"{dask[1]}: {n} trials, {len(f['j_p2'])} characters",
                  f["j_p2"] == f["j_dask"])
    return targets


def summary(f: dict) -> str:
    n, m, r = f["n"], f["m"], f["r_serial"]
    dask = (f"Dask LocalCluster 2 workers {f['r_dask'] / r:.2f}x ({n} trials), "
            f"{1000 * f['w_dask'] / n:.0f} against {1000 * f['w_p2'] / n:.0f} ms per trial on "
            f"local processes ({100 * (f['w_dask'] / f['w_p2'] - 1.0):+.1f} %)"
            if "w_dask" in f else "Dask not installed")
    return (f"`optcal study`'s engines on a {f['touches']}-touch plan of industrial6r: serial "
            f"{r:.3f} trials/s; local processes 1 worker {f['r_p1'] / r:.2f}x the serial rate, "
            f"2 workers {f['r_scale'] / r:.2f}x ({m} trials) and {f['r_p2'] / r:.2f}x ({n} "
            f"trials); {dask}. STUDY.json compared bit for bit across engines.")

if __name__ == "__main__":
    raise SystemExit(main())
