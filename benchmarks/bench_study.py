"""Benchmark of ``optcal study``: a trial at the speed of its fit, the engines, the paired
comparison and the resumption, ratios timed against each other in the same run.

    python benchmarks/bench_study.py [--quick] [--trials 100] [--dask-trials 400]
                                     [--compare-trials 2000] [--attempts 2]

On a plan of the industrial arm with 5 touches per hole on the six-hole plate's two
placements (60 touches). Targets:

- one core: the whole ``optcal study --trials 100 --workers 1`` process (start-up included:
  imports, the scoring configurations, the prediction) in at most 5x the wall time of one
  ``optcal identify --plate`` process on 60 such touches; the 100 trials after start-up
  (``run_study`` on the serial engine, warm) in at most 5x too, and at least 20 trials/s;
- two local processes (started ahead, as the command starts them while it prepares the
  study): at most 0.6x the serial wall for the same trials, the same STUDY.json;
- Dask (a ``LocalCluster`` with two single-threaded worker processes started here): the
  per-trial time at most 10 % above two local processes' at ``--dask-trials``, the same
  STUDY.json;
- a paired comparison of two plans (5 and 3 touches per hole), ``--compare-trials`` each,
  on two local processes within 5 minutes (``--quick``: the same rate, scaled), its 95 %
  intervals within 10 % of their width of a percentile bootstrap of the trials;
- a study killed (SIGKILL) at half way and started again on its checkpoint writes the
  identical STUDY.json.

The machine's cores may be shared: next to every timing the cores that OTHER processes
kept busy during it are printed (/proc/stat minus this process tree's CPU time); each
timing is the best of ``--attempts``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.harness import (  # noqa: E402
    PLATE_PATH,
    ROOT,
    Targets,
    load,
    robot_path,
    run_optcal,
    subprocess_env,
)

ROBOT = robot_path("industrial6r")
PLATE = PLATE_PATH
IDENTIFY_FACTOR = 5.0  # the study of 100 trials at most this many identify processes
SERIAL_RATE = 20.0  # trials/s after start-up, one core
TWO_WORKERS = 0.6  # two local processes' wall at most this fraction of the serial wall
DASK_OVERHEAD = 0.10  # the Dask path's per-trial time at most this fraction above theirs
COMPARE_S = 300.0  # a paired comparison of 2,000 trials per plan within this, two cores
COMPARE_FULL = 2000
BOOTSTRAP_TOLERANCE = 0.10  # interval ends within this fraction of its width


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


def _ended_children_cpu() -> float:
    """CPU s of this process's children that ended and were waited for (and of theirs)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


class OthersMeter:
    """The cores that processes OTHER than this benchmark's kept busy while it ran: the
    machine's busy time (/proc/stat) minus this process tree's CPU time (the processes
    living at the end from /proc, the children that ended, however short, from
    ``getrusage``)."""

    def __enter__(self) -> OthersMeter:
        self._start = _tree_cpu()
        self._ended0 = _ended_children_cpu()
        self._t0, self._stat0 = time.perf_counter(), _proc_stat()
        return self

    def __exit__(self, *exc) -> None:
        living = _tree_cpu()
        wall = time.perf_counter() - self._t0
        total, idle = (a - b for a, b in zip(_proc_stat(), self._stat0, strict=True))
        cores = os.cpu_count() or 1
        busy_s = cores * wall * (1.0 - idle / max(total, 1e-9))
        ours_s = sum(v - self._start.get(p, 0.0) for p, v in living.items()) \
            + _ended_children_cpu() - self._ended0
        self.others = max(busy_s - ours_s, 0.0) / wall


def busy_cores(seconds: float = 3.0) -> float:
    """Cores kept busy by processes other than this benchmark's over ``seconds``."""
    with OthersMeter() as meter:
        time.sleep(seconds)
    return meter.others


def timed(label: str, fun):
    """(wall s, result, cores other processes kept busy) of ``fun()``, printed."""
    with OthersMeter() as meter:
        t0 = time.perf_counter()
        out = fun()
        wall = time.perf_counter() - t0
    print(f"  {label:<58}{wall:8.2f} s  [other processes kept {meter.others:.2f} cores "
          f"busy; {load()}]", flush=True)
    return wall, out, meter.others


def best(label: str, fun, attempts: int):
    """The quickest of ``attempts`` runs of ``fun()`` (``timed``)."""
    return min((timed(label, fun) for _ in range(attempts)), key=lambda r: r[0])


@contextlib.contextmanager
def dask_engine():
    """A ``DaskCluster`` engine on a ``LocalCluster`` of two single-threaded worker
    processes started here, or None without ``distributed``."""
    import importlib.util

    from optcal.study.engines import DaskCluster

    if importlib.util.find_spec("distributed") is None:
        yield None
        return
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        engine = DaskCluster(cluster.scheduler_address).start()
        try:
            yield engine
        finally:
            engine.close()


def make_plans(folder: Path) -> tuple[Path, Path, Path]:
    """The 60-touch plan (5 per hole), a 36-touch one (3 per hole) and 60 simulated
    touches of the first (the ``optcal identify --plate`` input)."""
    plans = []
    for touches in (5, 3):
        path = folder / f"plan{touches}.csv"
        _, proc = run_optcal("plan", ROBOT, PLATE, "--out", path, "--touches", str(touches),
                             "--candidates", "60", "--random-plans", "1")
        if proc.returncode:
            raise SystemExit(proc.stderr)
        plans.append(path)
    data = folder / "touches.csv"
    _, proc = run_optcal("simulate", ROBOT, PLATE, "--plan", plans[0], "--out", data,
                         "--truth", folder / "truth.yaml")
    if proc.returncode:
        raise SystemExit(proc.stderr)
    return plans[0], plans[1], data


def make_study(*plans: Path):
    from optcal.files.plate import load_plate
    from optcal.model.robot import load_robot
    from optcal.study import Arm, PlannedTouches, StudySettings, load_plan, make_spec

    robot, plate = load_robot(ROBOT), load_plate(PLATE)
    arms = [Arm("plan" if k == 0 else f"compare_{k}", p.name,
                PlannedTouches(load_plan(p, robot, plate)[0]), str(p))
            for k, p in enumerate(plans)]
    return make_spec(robot, plate, arms, StudySettings())


def as_json(result) -> str:
    from optcal.files.io_utils import to_plain

    return json.dumps(to_plain(result.to_dict()), indent=2) + "\n"


def killed_and_resumed(plan: Path, trials: int, folder: Path) -> tuple[bool, int, str]:
    """(same JSON, trials recorded when killed, note): ``optcal study --checkpoint`` on
    one process killed with SIGKILL once half its trials are in the checkpoint, then run
    again on it, against the same study run without a stop."""
    base = ["study", ROBOT, PLATE, plan, "--trials", str(trials), "--workers", "1"]
    whole, resumed, ck = folder / "whole.json", folder / "resumed.json", folder / "ck.jsonl"
    _, proc = run_optcal(*base, "--json", whole)
    if proc.returncode:
        return False, 0, proc.stderr.strip()
    child = subprocess.Popen([sys.executable, "-m", "optcal", *map(str, base), "--json",
                              str(resumed), "--checkpoint", str(ck)], cwd=ROOT,
                             env=subprocess_env(), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while child.poll() is None and time.monotonic() < deadline:
        if ck.exists() and ck.read_bytes().count(b"\n") > 1 + trials // 2:
            break
        time.sleep(0.002)
    child.send_signal(signal.SIGKILL)
    child.wait()
    recorded = ck.read_bytes().count(b"\n") - 1 if ck.exists() else 0
    if child.returncode != -signal.SIGKILL or resumed.exists():
        return False, recorded, "the study ended before it was killed"
    _, proc = run_optcal(*base, "--json", resumed, "--checkpoint", ck)
    same = proc.returncode == 0 and resumed.read_text() == whole.read_text()
    return same, recorded, proc.stderr.strip()


def bootstrap_gap(result, rng_seed: int = 5, resamples: int = 4000) -> float:
    """The largest gap between a pair's 95 % interval end and the percentile bootstrap's
    (resampling the paired trials), as a fraction of the interval's width."""
    import numpy as np

    pair = result.pairs()[0]
    rng = np.random.default_rng(rng_seed)
    worst = 0.0
    for figure in result.paired_figures:
        a, b = (np.array([v for v in result.values(k, figure)], dtype=float) for k in (0, 1))
        d = b - a
        d = d[np.isfinite(d)]
        means = d[rng.integers(0, d.size, size=(resamples, d.size))].mean(axis=1)
        low, high = np.percentile(means, [2.5, 97.5])
        got = pair[figure]
        worst = max(worst, abs(got["ci95"][0] - low) / got["width"],
                    abs(got["ci95"][1] - high) / got["width"])
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="20 trials, 40 on Dask, 100 per plan compared, 40 killed")
    parser.add_argument("--trials", type=int, default=None,
                        help="trials of the one-core and two-worker figures (default 100)")
    parser.add_argument("--dask-trials", type=int, default=None,
                        help="trials of the Dask comparison (default 400)")
    parser.add_argument("--compare-trials", type=int, default=None,
                        help="trials per plan of the paired comparison (default 2000)")
    parser.add_argument("--attempts", type=int, default=None,
                        help="each timing is the best of this many runs (default 2; "
                        "--quick 1)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")
    q = args.quick
    sizes = {"n": args.trials or (20 if q else 100),
             "dask": args.dask_trials or (40 if q else 400),
             "compare": args.compare_trials or (100 if q else COMPARE_FULL),
             "attempts": args.attempts or (1 if q else 2)}
    figures = measure(sizes)
    return judge(figures).finish(summary(figures))


def measure(z: dict) -> dict:
    """The figures the targets judge (walls in s, STUDY.json texts, cores others kept
    busy); the Dask ones only when ``distributed`` is installed."""
    from optcal.study import run_study
    from optcal.study.engines import LocalProcesses, Serial

    t_start = time.perf_counter()
    n, attempts = z["n"], z["attempts"]
    f = dict(z)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plan5, plan3, data = make_plans(folder)
        print(f"== optcal study: industrial6r, 60-touch two-placement plan, "
              f"{os.cpu_count()} cores ({load()})")
        f["w_identify"], _, f["o_identify"] = best(
            "one `optcal identify --plate` process (60 touches)",
            lambda: run_optcal("identify", ROBOT, data, "--plate", PLATE, "--out",
                               folder / "cal.yaml")[1].check_returncode(), attempts)
        f["w_study"], _, f["o_study"] = best(
            f"`optcal study --trials {n} --workers 1` process",
            lambda: run_optcal("study", ROBOT, PLATE, plan5, "--trials", str(n), "--workers",
                               "1")[1].check_returncode(), attempts)
        spec = make_study(plan5)
        run_study(spec, 2, Serial())  # warm this process
        m, c = z["dask"], z["compare"]
        with LocalProcesses(2) as local, dask_engine() as dask:
            run_study(spec, 4, local)  # the workers warm, as after the command's start-up
            if dask is not None:
                run_study(spec, 4, dask)  # the same for Dask's
            # interleaved, each figure the best of its attempts: a load that comes and goes
            # weighs on both sides of a ratio alike
            serial, two, local_m, dask_m = [], [], [], []
            for _ in range(attempts):
                serial.append(timed(f"{n} trials serially (in this process, warm)",
                                    lambda: run_study(spec, n, Serial())))
                two.append(timed(f"{n} trials on 2 local processes",
                                 lambda: run_study(spec, n, local)))
                local_m.append(timed(f"{m} trials on 2 local processes",
                                     lambda: run_study(spec, m, local)))
                if dask is not None:
                    dask_m.append(timed(f"{m} trials on Dask LocalCluster, 2 workers",
                                        lambda: run_study(spec, m, dask)))
            for key, runs in (("serial", serial), ("two", two), ("local_m", local_m),
                              ("dask", dask_m)):
                if runs:
                    wall, result, others = min(runs, key=lambda r: r[0])
                    f[f"w_{key}"], f[f"j_{key}"], f[f"o_{key}"] = wall, as_json(result), others
            pair_spec = make_study(plan5, plan3)
            f["w_compare"], compared, f["o_compare"] = timed(
                f"paired comparison, 2 plans x {c} trials, 2 local processes",
                lambda: run_study(pair_spec, c, local))
            f["bootstrap_gap"] = bootstrap_gap(compared)
        k = 40 if z["n"] < 100 else 100
        f["killed_same"], f["killed_at"], f["killed_note"] = killed_and_resumed(plan5, k,
                                                                                folder)
        f["killed_trials"] = k
    print(f"({time.perf_counter() - t_start:.0f} s, {load()})")
    return f


def judge(f: dict) -> Targets:
    """The targets of the figures ``measure`` returns (the Dask ones missed without Dask)."""
    t = Targets("bench_study")
    n = f["n"]
    t.check(f"one core: the whole `optcal study --trials {n} --workers 1` process, start-up "
            f"included, <= {IDENTIFY_FACTOR:g}x one `optcal identify --plate` process: "
            f"{f['w_study'] / f['w_identify']:.2f}x ({f['w_study']:.2f} against "
            f"{f['w_identify']:.2f} s; other processes kept {f['o_study']:.2f} and "
            f"{f['o_identify']:.2f} cores busy)",
            f["w_study"] <= IDENTIFY_FACTOR * f["w_identify"])
    t.check(f"one core: {n} trials after start-up <= {IDENTIFY_FACTOR:g}x one `optcal "
            f"identify --plate` process: {f['w_serial'] / f['w_identify']:.2f}x "
            f"({f['w_serial']:.2f} against {f['w_identify']:.2f} s; other processes kept "
            f"{f['o_serial']:.2f} and {f['o_identify']:.2f} cores busy)",
            f["w_serial"] <= IDENTIFY_FACTOR * f["w_identify"])
    rate = n / f["w_serial"]
    t.check(f"one core after start-up >= {SERIAL_RATE:g} trials/s: {rate:.1f} trials/s "
            f"({n} trials in {f['w_serial']:.2f} s; others kept {f['o_serial']:.2f} cores "
            "busy)", rate >= SERIAL_RATE)
    ratio = f["w_two"] / f["w_serial"]
    t.check(f"two local processes <= {TWO_WORKERS:g}x the serial wall: {ratio:.2f}x "
            f"({f['w_two']:.2f} against {f['w_serial']:.2f} s; others kept "
            f"{f['o_two']:.2f} cores busy)", ratio <= TWO_WORKERS)
    t.check(f"same STUDY.json serially and on two local processes: {n} trials",
            f["j_serial"] == f["j_two"])
    c = f["compare"]
    limit = COMPARE_S * c / COMPARE_FULL
    t.check(f"paired comparison of two plans x {c} trials on two local processes within "
            f"{limit:.0f} s ({COMPARE_S:.0f} s at {COMPARE_FULL}): {f['w_compare']:.1f} s "
            f"(others kept {f['o_compare']:.2f} cores busy)", f["w_compare"] <= limit)
    t.check(f"its 95 % intervals match a percentile bootstrap of the trials within "
            f"{BOOTSTRAP_TOLERANCE:.0%} of their width: {f['bootstrap_gap']:.1%}",
            f["bootstrap_gap"] <= BOOTSTRAP_TOLERANCE)
    t.check(f"killed (SIGKILL) at {f['killed_at']} of {f['killed_trials']} trials and "
            f"restarted on its checkpoint: identical STUDY.json"
            + ("" if f["killed_same"] else f" -- NOT ({f['killed_note'][-200:]})"),
            bool(f["killed_same"]))
    m = f["dask"]
    dask = (f"Dask per-trial overhead <= {DASK_OVERHEAD:.0%} against two local processes at "
            f"{m} trials", f"same STUDY.json on two local processes and on Dask: {m} trials")
    if "w_dask" not in f:
        for text in dask:
            t.unjudged(text, "distributed is not installed: pip install -e '.[distributed]'")
        return t
    overhead = f["w_dask"] / f["w_local_m"] - 1.0
    t.check(f"{dask[0]}: {100 * overhead:+.1f} % ({1000 * f['w_dask'] / m:.1f} against "
            f"{1000 * f['w_local_m'] / m:.1f} ms per trial; others kept {f['o_dask']:.2f} "
            f"and {f['o_local_m']:.2f} cores busy)", overhead <= DASK_OVERHEAD)
    t.check(dask[1], f["j_local_m"] == f["j_dask"])
    return t


def summary(f: dict) -> str:
    n, m, c = f["n"], f["dask"], f["compare"]
    dask = (f"Dask 2 workers {1000 * f['w_dask'] / m:.1f} against {1000 * f['w_local_m'] / m:.1f}"
            f" ms per trial on local processes ({100 * (f['w_dask'] / f['w_local_m'] - 1):+.1f}"
            f" %, {m} trials)" if "w_dask" in f else "Dask not installed")
    return (f"`optcal study` on a 60-touch two-placement plan of industrial6r: the whole "
            f"process of {n} trials in {f['w_study'] / f['w_identify']:.2f}x one `optcal "
            f"identify --plate` process ({f['w_study']:.2f} against {f['w_identify']:.2f} s), "
            f"{n} trials after start-up in {f['w_serial'] / f['w_identify']:.2f}x "
            f"({n / f['w_serial']:.1f} trials/s on one core), two local "
            f"processes {f['w_two'] / f['w_serial']:.2f}x the serial wall; "
            f"{dask}; paired comparison of two plans x {c} trials in {f['w_compare']:.1f} s; "
            f"killed at half and resumed: {'identical' if f['killed_same'] else 'DIFFERENT'} "
            "STUDY.json.")


if __name__ == "__main__":
    raise SystemExit(main())
