"""The shared IPA UR10 laser-tracker series (``datasets/ipa_ur10``): a model fitted on one
series, scored on the other.

Run from the repository root: ``python benchmarks/ipa_ur10.py [--quick]``.

The data (see its README): a UR10 with a Leica T-Mac on its flange, its position measured by
a laser tracker in the tracker's frame. Series B (1,495 rows, about 750 goal poses each
reached on both elbow branches) and C (2,773 random poses, one elbow branch). Read here by
``read_series``: ``;`` separated, decimal commas, joints in radians, ``measurement_x/y/z``
in mm in the tracker frame; each series is one instrument set-up (its tracker pose an
unknown of the fit); rows that repeat the previous row's measurement while the joints
changed (a stale tracker reading) are left out.

Figure of merit: the RMS distance between the model's tool point and the tracker's point
after the best rigid fit (rotation and translation) of that series' points alone.

Models: the nominal; optcal's geometry-only fit (``terms=()``), the hand-set shrinkage of
the issue (compliance and harmonics with 0.0005 deg/Nm and 0.002 deg priors) and optcal's
default (``identify`` with no options). Targets (default flags): fitted on B, on C <=
0.51 mm; fitted on C, on B <= 0.55 mm; the default never worse than geometry-only on the
other series by more than 2 %; its "predicted on new poses" figure within 20 % of the
error on the other series where that lies inside the data's coverage, flagged as
extrapolation where it does not.

Tuning and judging: the defaults were tuned on series B's own internal folds (and on
MUKCa's panda_3); every cross-series figure here is held out (never looked at to choose a
candidate list, threshold or prior size). Exit 1 when a target is missed.
"""

# ruff: noqa: E402  (imports after putting the repository root on sys.path)
from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import argparse
import math
import os
import pickle
import time
import warnings
from functools import cache

import numpy as np

from optcal.files.measurements import Measurements, make_measurements
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot, load_robot
from optcal.model.transforms import kabsch

IPA = REPO / "datasets" / "ipa_ur10"
SERIES = {"B": IPA / "Series_B" / "measurements_joint_configurations.csv",
          "C": IPA / "Series_C" / "measurements_random_poses.csv"}
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
TARGETS_MM = {"B": 0.51, "C": 0.55}  # fitted on the key, scored on the other series
GEOMETRY_MARGIN = 1.02  # the default never worse than geometry-only by more than this
PREDICTED_WITHIN = 0.20  # predicted-on-new-poses within this of the measured, in coverage
HAND_SET = {"terms": ("compliance", "harmonic")}  # with the hand-set priors below
HAND_PRIOR = {"compliance": math.radians(0.0005), "harmonic": math.radians(0.002)}


def _number(text: str) -> float:
    return float(text.strip().replace(",", "."))


@cache
def read_series(name: str) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(joints (N, 6) rad, tracker points (N, 3) mm, the 1-based data lines left out as
    stale repeats) of one series."""
    lines = SERIES[name].read_text().splitlines()
    header = lines[0].split(";")
    cols = [header.index(j) for j in JOINTS]
    xyz = [header.index(f"measurement_{a}") for a in "xyz"]
    q, p, stale = [], [], []
    for k, line in enumerate(lines[1:], start=2):
        cells = line.split(";")
        if len(cells) < len(header):
            continue
        qk = [_number(cells[c]) for c in cols]
        pk = [_number(cells[c]) for c in xyz]
        if p and pk == p[-1] and qk != q[-1]:
            stale.append(k)
            continue
        q.append(qk)
        p.append(pk)
    return np.array(q), np.array(p), stale


@cache
def nominal() -> Robot:
    return load_robot(IPA / "ur10.yaml")


def measurements(names: tuple[str, ...]) -> Measurements:
    """The series as optcal's instrument-point rows, one set-up per series."""
    robot = nominal()
    qs, ps, placement = [], [], []
    for name in names:
        q, p, _ = read_series(name)
        qs.append(q)
        ps.append(p)
        placement += [name] * len(q)
    q = np.concatenate(qs)
    return make_measurements(q, np.array(placement), np.array([""] * len(q)),
                             point=np.concatenate(ps), file="+".join(names))


def rigid_rms(model: Robot, name: str) -> float:
    """The figure of merit of a model on one series (mm)."""
    q, p, _ = read_series(name)
    pos = sphere_positions(model, q)
    R, t = kabsch(p, pos)
    return float(np.sqrt(np.mean(np.sum((pos - (p @ R.T + t)) ** 2, axis=1))))
