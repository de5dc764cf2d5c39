"""The exported URDF of a calibrated robot as ROS tools read it: urdfdom's check_urdf (the
parser robot_state_publisher and MoveIt use; installed by tests/system-packages.sh) and
Pinocchio."""

from __future__ import annotations

import re
import subprocess
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from optcal.model.kinematics import sphere_positions
from optcal.model.robot import load_robot
from optcal.simulate import random_configurations
from tests.conftest import run_cli
from tests.ipa_tools import calibrate_ur10


def test_calibrated_urdf_passes_check_urdf_and_loads_in_pinocchio(tmp_path):
    cal = calibrate_ur10(tmp_path)
    urdf = tmp_path / "ur10_calibrated.urdf"
    done = run_cli("export-urdf", cal, "--out", urdf)
    assert done.returncode == 0, done.stderr
    check = subprocess.run(["check_urdf", str(urdf)], capture_output=True, text=True,
                           timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr
    assert "Successfully Parsed XML" in check.stdout
    assert "root Link: base_link" in check.stdout
    # one chain, base_link to probe_tip, each link with one child but the last
    tree = re.findall(r"child\(1\):\s+(\S+)", check.stdout)
    links = [link.get("name") for link in ET.parse(urdf).getroot().findall("link")]
    assert ["base_link", *tree] == links and tree[-1] == "probe_tip"
    robot = load_robot(cal)
    model = pin.buildModelFromUrdf(str(urdf))
    assert model.nq == robot.n_joints
    q = random_configurations(robot, 50, np.random.default_rng(4))
    data = model.createData()
    frame = model.getFrameId("probe_tip")
    tips = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        tips.append(data.oMf[frame].translation * 1e3)
    assert np.abs(np.array(tips) - sphere_positions(robot, q)).max() < 1e-9
