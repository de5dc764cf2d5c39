"""The shared UR10 calibrated from its laser-tracker data, as a user would (for tests)."""

from __future__ import annotations

import pandas as pd

from tests.conftest import REPO, run_cli

IPA = REPO / "datasets" / "ipa_ur10"
NOMINAL = IPA / "ur10.yaml"
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")


def calibrate_ur10(folder, rows: int = 300):
    """The robot file of the UR10 calibrated (geometry only) from the first ``rows`` rows of
    IPA's series B, written into ``folder``."""
    raw = pd.read_csv(IPA / "Series_B" / "measurements_joint_configurations.csv", sep=";",
                      decimal=",").iloc[:rows]
    frame = pd.DataFrame({"placement": "T1", "x": raw["measurement_x"],
                          "y": raw["measurement_y"], "z": raw["measurement_z"]})
    for joint in JOINTS:
        frame[joint] = raw[joint]
    frame.to_csv(folder / "b.csv", index=False)
    cal = folder / "cal.yaml"
    done = run_cli("identify", NOMINAL, folder / "b.csv", "--out", cal, "--angle-unit", "rad",
                   "--terms", "none")
    assert done.returncode == 0, done.stderr
    return cal
