"""The README's delivery block (URDF and MoveIt, the UR calibration file, compensation) runs
as shown, and its files are what the prose says."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pandas as pd

from optcal.compensate import base_frame_parameters
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from tests.conftest import REPO

README = REPO / "README.md"
HEADING = "## Into the robot: URDF and MoveIt, the UR calibration file and ur_robot_driver\n"


def _block() -> str:
    text = README.read_text()
    start = text.index(HEADING)
    end = text.find("\n## ", start + 1)
    return re.findall(r"```\n(.*?)```", text[start:end], re.S)[0]


def test_the_delivery_block_runs_as_shown(tmp_path):
    (tmp_path / "datasets").symlink_to(REPO / "datasets")
    env = dict(os.environ, PYTHONPATH=str(REPO), OPTCAL_NO_PROGRESS="1")
    script = f'optcal() {{ "{sys.executable}" -m optcal "$@"; }}\nset -e\n' + _block()
    done = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    work = tmp_path / "work"
    assert "Successfully Parsed XML" in done.stdout
    for name in ("ur10_cal.urdf", "ur10_calibration.yaml", "ur10_home_commands.csv"):
        assert (work / name).is_file(), name
    # the home pose compensated exactly on the calibration the block made
    cal = load_robot(work / "ur10_cal.yaml")
    nominal = load_robot(REPO / "datasets" / "ipa_ur10" / "ur10.yaml")
    q_cmd = np.radians(pd.read_csv(work / "ur10_home_commands.csv").to_numpy())
    q_home = np.radians([[-180.0, -90.0, 0.0, -90.0, 0.0, 0.0]])
    reached = model_for(cal).position(q_cmd, base_frame_parameters(cal))
    target = model_for(nominal).position(q_home, base_frame_parameters(nominal))
    assert np.linalg.norm(reached - target) < 1e-6
