"""Benchmark of ``optcal capture``'s targets, printed with PASS/FAIL (exit 1 on a miss).

Run from the repository root::

    python benchmarks/bench_capture.py            # full run
    python benchmarks/bench_capture.py --quick    # fewer trials, the quick plan

The plan is ``optcal plan optcal/data/robots/industrial6r.yaml optcal/data/plates/
six_hole.yaml`` (2 placements x 6 holes x 5 touches = 60; ``--quick``: ``--candidates 30
--random-plans 1``), made once per run. True robots: the industrial preset, seeded. The
simulator source is ``--source sim:TRUE.yaml`` (seating noise 0.01 mm, joint noise 0.002 deg).

1. speed: the 60 touches recorded through the API of a real server (``python -m optcal
   capture`` in a subprocess, one ``POST /api/touch {}`` after the other), <= 10 s; against the
   baseline ``optcal simulate --plan`` of the same plan (the same readings in one go, no page,
   no checks), timed in the same run;
2. SIGKILL: trials killing the server at a random moment while touches are being posted
   (after a random number of answers, within the next touch's time);
   every touch the API answered must be in DATA.csv with the values it answered, the file
   must read back, and the restarted server must resume at the first touch not recorded;
3. flags: trials with one touch (at a random place of the plan) seated 1 mm off in a random
   direction: flagged by the time the plan is recorded in >= 95 % of the trials, and at most
   1 % of the correct touches flagged; the one-sided 95 % Clopper-Pearson bounds say whether
   enough trials were run to claim it (these trials run the session in this process: the same code
   as the server, without HTTP); how many were flagged the moment they were recorded is
   printed too;
4. accuracy: the captured DATA.csv calibrated at the end of the capture against data of
   ``optcal.simulate.simulate_touches(..., plan=...)`` for the same true robot (independent
   noise), both identified with the plate; RMS error over the plate region after the best
   rigid alignment (``optcal.alignment.evaluate_models``): the median over the seeds of the
   captured data within 20 % of the simulated data's, and the captured errors not
   significantly larger (one-sided Mann-Whitney test, p >= 0.05). One fit's error varies by
   a factor of three from one noise draw to the next (0.007-0.028 mm, with a long tail), so
   the median and a rank test, over 32 seeds.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import argparse
import csv
import http.client
import json
import os
import signal
import subprocess
import tempfile
import threading
import time
import warnings

import numpy as np
from scipy.stats import beta, mannwhitneyu

from benchmarks.harness import PLATE_PATH, Targets, load, robot_path, run_optcal, subprocess_env
from optcal.alignment import evaluate_models
from optcal.capture.plan import load_capture_plan
from optcal.capture.session import CaptureSession, Outputs
from optcal.capture.sources import MisSeat, SimulatedSource
from optcal.files.measurements import load_measurements, measurements_frame, write_table
from optcal.files.plate import load_plate
from optcal.identify import identify
from optcal.model.robot import load_robot, save_robot
from optcal.simulate import perturb_robot, simulate_touches

ROBOT = robot_path("industrial6r")
PLATE = PLATE_PATH
ENV = subprocess_env(PYTHONUNBUFFERED="1")
SPEED_TARGET_S = 10.0
DETECT_TARGET, FALSE_TARGET = 0.95, 0.01
ACCURACY_RATIO = 1.2


class Server:
    """``python -m optcal capture`` with the simulator source, and its API."""

    def __init__(self, plan: Path, truth: Path, out: Path, *extra: str):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "optcal", "capture", str(plan), str(ROBOT), "--plate",
             str(PLATE), "--out", str(out), "--source", f"sim:{truth}", "--port", "0",
             "--timeout", "600", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=ENV)
        line = self.proc.stdout.readline()
        if not line.startswith("open http://"):
            self.proc.kill()
            raise RuntimeError(f"capture did not start: {line!r} {self.proc.stderr.read()}")
        address, self.token = line.split()[1].split("/?token=")
        host, port = address.removeprefix("http://").rsplit(":", 1)
        self.host, self.port = host, int(port)

    def call(self, method: str, path: str, body: dict | None = None) -> tuple[int, dict]:
        connection = http.client.HTTPConnection(self.host, self.port, timeout=120)
        try:
            data = None if body is None else json.dumps(body).encode()
            connection.request(method, path, body=data,
                               headers={"X-Optcal-Token": self.token})
            response = connection.getresponse()
            return response.status, json.loads(response.read())
        finally:
            connection.close()

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.communicate(timeout=60)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.communicate(timeout=60)


def make_plan(folder: Path, quick: bool) -> Path:
    plan = folder / "plan.csv"
    extra = ["--candidates", "30", "--random-plans", "1"] if quick else []
    seconds, done = run_optcal("plan", ROBOT, PLATE, "--out", plan, *extra)
    if done.returncode:
        raise SystemExit(f"optcal plan failed: {done.stderr.strip()}")
    print(f"plan: optcal plan {'(quick) ' if quick else ''}in {seconds:.1f} s")
    return plan


def true_robot(folder: Path, seed: int) -> Path:
    path = folder / f"true_{seed}.yaml"
    save_robot(perturb_robot(load_robot(ROBOT), np.random.default_rng(seed)), path)
    return path


def rows_of(path: Path) -> dict[tuple[str, str, str], list[float]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))[1:]
    return {tuple(r[:3]): [float(v) for v in r[3:]] for r in rows}


# --------------------------------------------------------------------- 1. speed
def bench_speed(plan: Path, folder: Path) -> dict:
    truth = true_robot(folder, 101)
    out = folder / "speed.csv"
    server = Server(plan, truth, out)
    try:
        start = time.perf_counter()
        for k in range(60):
            status, answer = server.call("POST", "/api/touch", {})
            if status != 200 or answer["done"] != k + 1:
                raise RuntimeError(f"touch {k + 1}: {status} {answer}")
        elapsed = time.perf_counter() - start
        flags = len(server.call("GET", "/api/state")[1]["flags"])
        t0 = time.perf_counter()
        while server.call("GET", "/api/state")[1]["calibration"]["status"] == "running":
            time.sleep(0.2)
        calibrate = time.perf_counter() - t0
    finally:
        server.stop()
    baseline, done = run_optcal("simulate", ROBOT, PLATE, "--plan", plan, "--out",
                                folder / "sim.csv", "--truth", folder / "sim_true.yaml")
    if done.returncode:
        raise SystemExit(f"optcal simulate failed: {done.stderr.strip()}")
    ok = elapsed <= SPEED_TARGET_S and flags == 0
    print(f"[{'PASS' if ok else 'FAIL'}] speed: 60 touches through the API in {elapsed:.2f} s "
          f"({1e3 * elapsed / 60:.0f} ms per touch; target <= {SPEED_TARGET_S:g} s), "
          f"{flags} flagged; `optcal simulate --plan` (the same 60 readings in one go, no "
          f"page, no checks) {baseline:.2f} s: capture / baseline = {elapsed / baseline:.2f}; "
          f"the identification at the end took {calibrate:.1f} s more")
    return {"checks": [(f"speed: 60 touches through the API in {elapsed:.2f} s (<= "
                        f"{SPEED_TARGET_S:g} s), {flags} flagged", ok)],
            "text": f"60 touches recorded through the API of a real server with the simulator "
                    f"source in {elapsed:.2f} s ({1e3 * elapsed / 60:.0f} ms per touch, "
                    f"{flags} flagged) against {baseline:.2f} s for `optcal simulate --plan` "
                    f"making the same readings in one go ({elapsed / baseline:.1f}x), the "
                    f"identification at the end {calibrate:.1f} s more."}


# --------------------------------------------------------------------- 2. SIGKILL
def bench_sigkill(plan: Path, folder: Path, trials: int, rng: np.random.Generator) -> dict:
    truth = true_robot(folder, 102)
    lost = failures = 0
    counts = []
    for trial in range(trials):
        out = folder / f"kill_{trial}.csv"
        server = Server(plan, truth, out)
        answered: list[dict] = []

        def post(server=server, answered=answered):
            while True:
                try:
                    status, answer = server.call("POST", "/api/touch", {})
                except (OSError, http.client.HTTPException, json.JSONDecodeError):
                    return
                if status != 200:
                    return
                answered.append(answer)

        worker = threading.Thread(target=post)
        worker.start()
        after = int(rng.integers(1, 60))  # killed after a random number of answers, and
        while len(answered) < after and worker.is_alive():  # then within a touch's time
            time.sleep(0.002)
        time.sleep(float(rng.uniform(0.0, 0.08)))
        server.kill()
        worker.join(60)
        recorded = rows_of(out) if out.exists() else {}
        missing = [a for a in answered
                   if recorded.get((a["touch"]["placement"], a["touch"]["hole"],
                                    str(a["touch"]["touch"]))) != a["joints"]]
        lost += len(missing)
        try:
            n_file = len(load_measurements(out, load_robot(ROBOT), load_plate(PLATE))) \
                if recorded else 0
        except Exception as exc:  # noqa: BLE001 (any failure to read back is a miss)
            print(f"  trial {trial}: DATA.csv does not read back: {exc}")
            failures += 1
            continue
        again = Server(plan, truth, out)
        try:
            state = again.call("GET", "/api/state")[1]
            touches = load_capture_plan(plan, load_robot(ROBOT), load_plate(PLATE)).touches
            expected = touches[n_file] if n_file < len(touches) else None
            resumed = state["done"] == n_file and (
                state["next"] is None if expected is None else
                (state["next"]["placement"], state["next"]["hole"], state["next"]["touch"])
                == expected.key)
        finally:
            again.stop()
        failures += not resumed or n_file < len(answered) or n_file > len(answered) + 1
        counts.append((len(answered), n_file))
    ok = lost == 0 and failures == 0
    shown = ", ".join(f"{a}/{n}" for a, n in counts)
    print(f"[{'PASS' if ok else 'FAIL'}] SIGKILL: {trials} trials killed at random moments "
          f"while posting (answered/in DATA.csv: {shown}); answered touches lost: {lost}; "
          f"trials failing to read back or resume at the first touch not recorded: {failures}")
    return {"checks": [(f"SIGKILL: {trials} trials, answered touches lost {lost}, trials "
                        f"failing to read back or resume {failures}", ok)],
            "text": f"The server SIGKILLed at random moments while touches were posted in "
                    f"{trials} trials: {lost} answered touches lost, {failures} trials whose "
                    f"DATA.csv did not read back or did not resume at the first touch not "
                    f"recorded."}


# --------------------------------------------------------------------- 3. flags
def capture_in_process(robot, plate, plan, truth, out: Path, seed: int,
                       misseats: tuple[MisSeat, ...] = ()):
    """Record the whole plan through a CaptureSession (the server's code, no HTTP); the
    session and the answers."""
    for suffix in ("", "_calibrated.yaml", "_result.json", "_report.pdf"):
        path = Path(str(out.with_suffix("")) + suffix) if suffix else out
        if path.exists():
            path.unlink()
    source = SimulatedSource(truth, robot, plate, seed=seed, misseats=misseats)
    session = CaptureSession(robot, plan, plate, Outputs.beside(out), source)
    return session, [session.record({}) for _ in range(len(plan))]


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """One-sided Clopper-Pearson bounds of a rate from k of n: (lower, upper), each holding
    with probability ``level`` (60 of 60 gives a lower bound of 95.1 %)."""
    a = 1 - level
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def bench_flags(plan_path: Path, folder: Path, trials: int, rng: np.random.Generator) -> dict:
    robot, plate = load_robot(ROBOT), load_plate(PLATE)
    plan = load_capture_plan(plan_path, robot, plate)
    hit = at_once = false_end = false_once = correct = 0
    start = time.perf_counter()
    missed = []
    for trial in range(trials):
        truth = perturb_robot(robot, np.random.default_rng(1000 + trial))
        target = plan.touches[int(rng.integers(len(plan)))]
        session, answers = capture_in_process(
            robot, plate, plan, truth, folder / "flags.csv", seed=trial,
            misseats=(MisSeat(target.key, 1.0),))
        flags = session.state()["flags"]
        flagged = {(f["placement"], f["hole"], f["touch"]) for f in flags}
        hit += target.key in flagged
        if target.key not in flagged:
            missed.append(target.key)
        wrong_once = {tuple(a["touch"].values()) for a in answers if not a["accepted"]}
        at_once += target.key in wrong_once
        false_end += len(flagged - {target.key})
        false_once += len(wrong_once - {target.key})
        correct += len(plan) - 1
        session.wait(300)  # an identification started by a miss: let it end first
        session.close()
    elapsed = time.perf_counter() - start
    lo_hit, _ = clopper_pearson(hit, trials)
    _, hi_false = clopper_pearson(false_end, correct)
    ok_hit = hit / trials >= DETECT_TARGET
    ok_false = false_end / correct <= FALSE_TARGET
    print(f"[{'PASS' if ok_hit else 'FAIL'}] mis-seat 1 mm flagged by the end of the plan: "
          f"{hit} of {trials} trials ({100 * hit / trials:.1f} %, 95 % lower bound "
          f"{100 * lo_hit:.1f} %; target >= {100 * DETECT_TARGET:g} %"
          + ("" if lo_hit >= DETECT_TARGET else "; more trials to claim it at 95 %")
          + f"); flagged the moment it was recorded: {at_once} of {trials}"
          + (f"; missed: {missed}" if missed else ""))
    print(f"[{'PASS' if ok_false else 'FAIL'}] correct touches flagged by the end: "
          f"{false_end} of {correct} ({100 * false_end / correct:.2f} %, 95 % upper bound "
          f"{100 * hi_false:.2f} %; target <= {100 * FALSE_TARGET:g} %"
          + ("" if hi_false <= FALSE_TARGET else "; more trials to claim it at 95 %")
          + f"); flagged for a while and cleared later: {false_once} "
          f"({trials} trials in {elapsed:.0f} s)")
    return {"checks": [(f"mis-seat 1 mm flagged by the end of the plan in {hit} of {trials} "
                        f"trials (>= {100 * DETECT_TARGET:g} %)", ok_hit),
                       (f"correct touches flagged by the end: {false_end} of {correct} (<= "
                        f"{100 * FALSE_TARGET:g} %)", ok_false)],
            "text": f"A touch seated 1 mm off (random place in the plan, random direction) was "
                    f"flagged by the end of the plan in {hit} of {trials} trials (one-sided "
                    f"95 % lower bound {100 * lo_hit:.1f} %), the moment it was recorded in "
                    f"{at_once}; correct touches flagged: {false_end} of {correct} (upper "
                    f"bound {100 * hi_false:.2f} %)."}


# --------------------------------------------------------------------- 4. accuracy
def bench_accuracy(plan_path: Path, folder: Path, seeds: int) -> dict:
    robot, plate = load_robot(ROBOT), load_plate(PLATE)
    plan = load_capture_plan(plan_path, robot, plate)
    planned = {}
    for touch in plan.touches:
        planned.setdefault((touch.placement, touch.hole), []).append(touch.q)
    planned = {k: np.array(v) for k, v in planned.items()}
    captured, simulated = [], []
    for seed in range(seeds):
        truth = perturb_robot(robot, np.random.default_rng(2000 + seed))
        out = folder / f"accuracy_{seed}.csv"
        session, _ = capture_in_process(robot, plate, plan, truth, out, seed=seed)
        if session.state()["calibration"]["status"] == "not_started":  # a flag: finish
            session.finish()
        calibration = session.wait(300)
        if calibration["status"] != "done":
            raise RuntimeError(f"seed {seed}: the identification at the end: {calibration}")
        model = load_robot(out.with_name(out.stem + "_calibrated.yaml"))
        session.close()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exp = simulate_touches(truth, plate, np.random.default_rng(3000 + seed),
                                   plan=planned, nominal=robot)
            frame = measurements_frame(robot, exp.placement, exp.hole, exp.touch,
                                       exp.q_recorded)
            write_table(frame, folder / f"simulated_{seed}.csv")
            meas = load_measurements(folder / f"simulated_{seed}.csv", robot, plate)
            reference = identify(robot, meas, plate).robot
        for model_, sink in ((model, captured), (reference, simulated)):
            figures = evaluate_models(robot, truth, model_, plate,
                                      rng=np.random.default_rng(seed)).to_dict()
            sink.append(figures["plate"]["model"]["rms_mm"])
    captured, simulated = np.array(captured), np.array(simulated)
    ratio = float(np.median(captured) / np.median(simulated))
    # one-sided: is the captured data's error distribution shifted up?
    p_value = float(mannwhitneyu(captured, simulated, alternative="greater").pvalue)
    ok = ratio <= ACCURACY_RATIO and p_value >= 0.05
    print(f"[{'PASS' if ok else 'FAIL'}] accuracy: RMS error over the plate region after "
          f"rigid alignment, {seeds} true robots: captured median {np.median(captured):.4f} mm "
          f"(mean {captured.mean():.4f}, max {captured.max():.4f}), `simulate --plan` data "
          f"median {np.median(simulated):.4f} mm (mean {simulated.mean():.4f}, max "
          f"{simulated.max():.4f}); ratio of the medians {ratio:.2f} (target <= "
          f"{ACCURACY_RATIO:g}), of the means {captured.mean() / simulated.mean():.2f}; "
          f"captured worse than simulated (Mann-Whitney, one-sided): p = {p_value:.2f} "
          "(target >= 0.05)")
    return {"checks": [(f"accuracy: captured / simulated median {ratio:.2f} (<= "
                        f"{ACCURACY_RATIO:g}), one-sided Mann-Whitney p = {p_value:.2f} "
                        f"(>= 0.05)", ok)],
            "text": f"The captured data of {seeds} true robots calibrate to a median "
                    f"{np.median(captured):.4f} mm RMS over the plate region (after rigid "
                    f"alignment) against {np.median(simulated):.4f} mm for `simulate --plan` "
                    f"data of the same robots (ratio {ratio:.2f}; one-sided rank test for a "
                    f"shift up: p = {p_value:.2f})."}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer trials, the quick plan")
    parser.add_argument("--plan", type=Path, help="use this plan instead of making one")
    parser.add_argument("--kill-trials", type=int, default=None)
    parser.add_argument("--flag-trials", type=int, default=None)
    parser.add_argument("--accuracy-seeds", type=int, default=None)
    parser.add_argument("--only", choices=["speed", "sigkill", "flags", "accuracy"],
                        action="append", help="run only these parts (repeatable)")
    args = parser.parse_args(argv)
    kill = args.kill_trials or (3 if args.quick else 8)
    flag = args.flag_trials or (10 if args.quick else 60)
    seeds = args.accuracy_seeds or (3 if args.quick else 32)
    parts = args.only or ["speed", "sigkill", "flags", "accuracy"]
    print(f"at the start: {load()} ({os.cpu_count()} CPUs)")
    rng = np.random.default_rng(11)
    targets, sentences = Targets("bench_capture"), []
    with tempfile.TemporaryDirectory(prefix="bench_capture_") as tmp:
        folder = Path(tmp)
        plan = args.plan or make_plan(folder, args.quick)
        for part in [p for p in ("speed", "sigkill", "flags", "accuracy") if p in parts]:
            match part:
                case "speed":
                    outcome = bench_speed(plan, folder)
                case "sigkill":
                    outcome = bench_sigkill(plan, folder, kill, rng)
                case "flags":
                    outcome = bench_flags(plan, folder, flag, rng)
                case "accuracy":
                    outcome = bench_accuracy(plan, folder, seeds)
                case _:
                    raise AssertionError(part)
            targets.extend(outcome["checks"])
            sentences.append(outcome["text"])
    print(f"at the end: {load()}")
    plan_text = f"the plan {args.plan.name}" if args.plan else (
        f"the {'quick' if args.quick else 'default'} plan of industrial6r (2 placements x 6 "
        "holes x 5 touches)")
    return targets.finish(f"`optcal capture` on {plan_text}, true robots of the industrial "
                          "preset: " + " ".join(sentences))


if __name__ == "__main__":
    sys.exit(main())
