"""Helpers for the capture tests: a plan and a true robot made once per test session, and a
real ``optcal capture`` server in a subprocess (loopback, a free port, a timeout)."""

from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optcal.model.robot import load_robot, save_robot
from optcal.simulate import perturb_robot
from tests.conftest import PLATE_PATH, REPO, robot_path

ROBOT_PATH = robot_path("industrial6r")
SERVER_TIMEOUT_S = 240  # every server of the tests stops by itself after this


@dataclass(frozen=True)
class CaptureFiles:
    plan: Path  # 2 placements x 6 holes x 5 touches (optcal plan, quick settings)
    truth: Path  # a true robot (industrial preset, seed 3)
    robot: Path = ROBOT_PATH
    plate: Path = PLATE_PATH


def make_capture_files(folder: Path) -> CaptureFiles:
    """``optcal plan`` with the quick settings (about 5 s) and a true robot, in ``folder``
    (the session fixture ``capture_files`` of conftest.py)."""
    plan = folder / "plan.csv"
    subprocess.run([sys.executable, "-m", "optcal", "plan", str(ROBOT_PATH), str(PLATE_PATH),
                    "--out", str(plan), "--candidates", "30", "--random-plans", "1"],
                   check=True, capture_output=True, cwd=REPO, env=quiet_env())
    truth = folder / "true.yaml"
    save_robot(perturb_robot(load_robot(ROBOT_PATH), np.random.default_rng(3)), truth)
    return CaptureFiles(plan=plan, truth=truth)


def quiet_env() -> dict[str, str]:
    return dict(os.environ, OPTCAL_NO_PROGRESS="1", PYTHONUNBUFFERED="1")


class CaptureServer:
    """``python -m optcal capture ...`` in a subprocess, and requests to it."""

    def __init__(self, files: CaptureFiles, out: Path, *extra: str, source: str | None = None,
                 plate: bool = True):
        source = f"sim:{files.truth}" if source is None else source
        self.args = [sys.executable, "-m", "optcal", "capture", str(files.plan),
                     str(files.robot), "--out", str(out), "--source", source, "--port", "0",
                     "--timeout", str(SERVER_TIMEOUT_S), *extra]
        if plate:
            self.args += ["--plate", str(files.plate)]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, cwd=REPO, env=quiet_env())
        self.first_line = self.proc.stdout.readline().rstrip("\n")
        if not self.first_line.startswith("open http://"):
            self.proc.kill()
            raise RuntimeError(f"capture did not start: {self.first_line!r} "
                               f"{self.proc.stderr.read()!r}")
        self.url = self.first_line.split(" ", 1)[1]
        address, self.token = self.url.split("/?token=")
        host_port = address.removeprefix("http://")
        self.host, port = host_port.rsplit(":", 1)
        self.port = int(port)

    # ----------------------------------------------------------------- requests
    def request(self, method: str, path: str, body: bytes | None = None,
                token: str | None = "header", headers: dict | None = None
                ) -> tuple[int, dict | bytes]:
        """(status, JSON document or raw bytes). ``token``: "header", "query" or None (no
        token) or any other text (sent in the header as a wrong token)."""
        sent = dict(headers or {})
        if token == "header":
            sent["X-Optcal-Token"] = self.token
        elif token == "query":
            path += ("&" if "?" in path else "?") + f"token={self.token}"
        elif token is not None:
            sent["X-Optcal-Token"] = token
        connection = http.client.HTTPConnection(self.host, self.port, timeout=60)
        try:
            connection.request(method, path, body=body, headers=sent)
            response = connection.getresponse()
            data = response.read()
            kind = response.getheader("Content-Type", "")
        finally:
            connection.close()
        return response.status, json.loads(data) if kind.startswith("application/json") \
            else data

    def state(self) -> dict:
        status, doc = self.request("GET", "/api/state")
        assert status == 200, doc
        return doc

    def touch(self, body: dict | None = None) -> tuple[int, dict]:
        return self.request("POST", "/api/touch", json.dumps(body or {}).encode())

    def wait_calibration(self, timeout: float = 120.0) -> dict:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            calibration = self.state()["calibration"]
            if calibration["status"] in ("done", "failed"):
                return calibration
            time.sleep(0.3)
        raise TimeoutError("the identification did not finish")

    # ----------------------------------------------------------------- stopping
    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(30)

    def stop(self) -> tuple[int, str, str]:
        """SIGTERM; (exit code, rest of stdout, stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        out, err = self.proc.communicate(timeout=60)
        return self.proc.returncode, out, err

    def __enter__(self) -> CaptureServer:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate(timeout=30)


def run_capture(files: CaptureFiles, out: Path, *extra: str) -> subprocess.CompletedProcess:
    """``optcal capture`` expected to refuse its input: the finished process."""
    return subprocess.run([sys.executable, "-m", "optcal", "capture", str(files.plan),
                           str(files.robot), "--out", str(out), "--port", "0", "--timeout",
                           "20", *extra], capture_output=True, text=True, cwd=REPO,
                          env=quiet_env(), timeout=120)


def read_rows(path: Path) -> list[list[str]]:
    """The data rows of a CSV (header dropped)."""
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))[1:]
