"""What the benchmarks share: the bundled robots and plate, simulated touches read as a user's
file, timings taken in the same run, and the targets with the exit status.

A benchmark collects its targets in a ``Targets`` (each a line of text and whether it was
met; a target that cannot be judged on this machine, a package or tool missing, is a miss)
and ends with ``return targets.finish(summary)``: the results file
(``benchmarks/results.py``), the PASS/FAIL lines, and exit status 0 only when every target
was judged and met (a run that judged nothing exits 1 too).
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

DATA = ROOT / "optcal" / "data"
PLATE_PATH = DATA / "plates" / "six_hole.yaml"
BUNDLED_ROBOTS = ("paper-p5r", "ur5", "industrial6r")


def robot_path(name: str) -> Path:
    """The bundled robot file ``name`` (``optcal/data/robots/NAME.yaml``)."""
    return DATA / "robots" / f"{name}.yaml"


def bundled(name: str):
    """The bundled robot ``name``, loaded."""
    from optcal.model.robot import load_robot

    return load_robot(robot_path(name))


def six_hole_plate():
    """The bundled six-hole plate, loaded."""
    from optcal.files.plate import load_plate

    return load_plate(PLATE_PATH)


def read_back(nominal, plate, placement, hole, touch, q_recorded):
    """Simulated touches (arrays, internal units) as ``optcal identify`` reads them from a
    file (``optcal.files.measurements.read_back_readings``)."""
    from optcal.files.measurements import read_back_readings

    return read_back_readings(nominal, placement, hole, touch, q_recorded, plate,
                              file="<simulated touches>")


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment of a timed ``python -m optcal`` run: this checkout on the path, no
    progress bars."""
    return dict(os.environ, PYTHONPATH=str(ROOT), OPTCAL_NO_PROGRESS="1", **extra)


def load() -> str:
    """The machine's 1-minute load average, as printed next to a timing."""
    return f"load {os.getloadavg()[0]:.2f}"


# --------------------------------------------------------------------- timings
def run_optcal(*args: str | Path) -> tuple[float, subprocess.CompletedProcess]:
    """``python -m optcal ARGS`` in a subprocess of this checkout (no progress bars): its
    wall time s (process start to exit) and the finished process (text output)."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "optcal", *map(str, args)], cwd=ROOT,
                          env=subprocess_env(), capture_output=True, text=True)
    return time.perf_counter() - t0, done


def median_time(fun: Callable[[], object], repeat: int) -> tuple[float, object]:
    """(median wall time s over ``repeat`` calls, the last call's result)."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fun()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def best_time(fun: Callable[[], object], repeat: int = 3) -> float:
    """Shortest wall time s over ``repeat`` calls."""
    return min(median_time(fun, 1)[0] for _ in range(repeat))


def interleaved(commands: Sequence[Sequence[str | Path]], runs: int, env=None) -> list[float]:
    """Median wall time s of each command over ``runs`` rounds, the commands taking turns in
    each round so that a change of the machine's load hits them alike. A command that exits
    non-zero counts as infinitely slow."""
    env = subprocess_env() if env is None else env
    times: list[list[float]] = [[] for _ in commands]
    for _ in range(runs):
        for k, cmd in enumerate(commands):
            t0 = time.perf_counter()
            done = subprocess.run([str(c) for c in cmd], cwd=ROOT, env=env,
                                  capture_output=True)
            times[k].append(time.perf_counter() - t0 if done.returncode == 0 else float("inf"))
    return [statistics.median(t) for t in times]


# --------------------------------------------------------------------- targets
def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


class Targets:
    """The targets of one benchmark run, in the order they were judged."""

    def __init__(self, name: str):
        self.name = name
        self.checks: list[tuple[str, bool]] = []

    def check(self, text: str, ok: bool, echo: bool = False) -> bool:
        """Record a target; ``echo`` prints its line now. Returns whether it was met."""
        self.checks.append((text, bool(ok)))
        if echo:
            print(f"  [{verdict(ok)}] {text}", flush=True)
        return bool(ok)

    def extend(self, checks: Iterable[tuple[str, bool]]) -> Targets:
        for text, ok in checks:
            self.check(text, ok)
        return self

    def unjudged(self, text: str, why: str) -> bool:
        """A target this machine cannot judge (a missing package or tool): a miss."""
        return self.check(f"{text}: not judged ({why})", False, echo=True)

    def needs(self, module: str, text: str, install: str) -> bool:
        """Whether ``module`` imports; if not, ``text`` is an unjudged (missed) target."""
        if importlib.util.find_spec(module) is not None:
            return True
        self.unjudged(text, f"{module} is not installed: {install}")
        return False

    @property
    def met(self) -> bool:
        return bool(self.checks) and all(ok for _, ok in self.checks)

    @property
    def exit_code(self) -> int:
        return 0 if self.met else 1

    def report(self) -> None:
        print("\n== Targets ==")
        for text, ok in self.checks:
            print(f"{verdict(ok)}  {text}")
        if not self.checks:
            print("FAIL  no target was judged")
        print(f"{sum(ok for _, ok in self.checks)} of {len(self.checks)} targets met")

    def finish(self, summary: str | None, command: str | None = None,
               table: dict | None = None) -> int:
        """Write the results file (``summary`` None: none; ``table`` a table for the README,
        ``{"columns": [...], "rows": [[...], ...]}``), print the targets, and return the
        exit status."""
        if summary is not None:
            from benchmarks.results import record

            extra = {"table": table} if table is not None else {}
            record(self.name, summary, self.checks, command=command, **extra)
        self.report()
        return self.exit_code
