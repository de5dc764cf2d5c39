"""Shared fixtures: the bundled robots and plate, seeded rngs, and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.model.robot import load_robot

REPO = Path(__file__).resolve().parents[1]
DATA = resources.files("optcal") / "data"
ROBOT_NAMES = ("paper-p5r", "ur5", "industrial6r")


def robot_path(name: str) -> Path:
    return Path(str(DATA / "robots" / f"{name}.yaml"))


PLATE_PATH = Path(str(DATA / "plates" / "six_hole.yaml"))
SEED_TABLE = Path(str(DATA / "examples" / "seed_table1.csv"))
TEST_DATA = Path(__file__).resolve().parent / "data"
# Test robots beyond the bundled ones: 7 axes, and a prismatic joint in the middle with
# non-zero betas, a tilted base and an off-axis tool (angles in rad).
TEST_ROBOT_NAMES = ("seven_axis", "mixed_prismatic")
ALL_ROBOT_NAMES = ROBOT_NAMES + TEST_ROBOT_NAMES


def any_robot_path(name: str) -> Path:
    """A bundled robot or a test robot (tests/data) by name."""
    if name in TEST_ROBOT_NAMES:
        return TEST_DATA / f"{name}.yaml"
    return robot_path(name)


@pytest.fixture(params=ROBOT_NAMES)
def robot(request):
    """Each bundled robot in turn."""
    return load_robot(robot_path(request.param))


@pytest.fixture(params=ALL_ROBOT_NAMES)
def any_robot(request):
    """Each bundled robot and each test robot in turn."""
    return load_robot(any_robot_path(request.param))


@pytest.fixture
def industrial():
    return load_robot(robot_path("industrial6r"))


@pytest.fixture
def plate():
    return load_plate(PLATE_PATH)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m optcal ARGS`` as a user would; returns the finished process."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["OPTCAL_NO_PROGRESS"] = "1"
    return subprocess.run([sys.executable, "-m", "optcal", *map(str, args)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=600)


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture(scope="session")
def capture_files(tmp_path_factory):
    """A quick plan and a true robot for the capture tests (tests/capture_tools.py)."""
    from tests.capture_tools import make_capture_files

    return make_capture_files(tmp_path_factory.mktemp("capture"))
