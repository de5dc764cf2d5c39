"""Simulated data sets as Measurements (shared by the validation-side tests)."""

from __future__ import annotations

import numpy as np

from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches
from optcal.study.trial import read_back


def as_measurements(nominal: Robot, exp, plate: Plate | None = None) -> Measurements:
    """The experiment's recorded joint values as a measurement table read back."""
    return read_back(nominal, plate, exp)


def simulated(nominal: Robot, plate: Plate, seed: int, preset=ErrorPreset.INDUSTRIAL,
              seat_noise: float = 0.01, joint_noise: float = 0.002, touches: int = 5):
    """(truth, experiment, measurements) for one seed."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, preset)
    exp = simulate_touches(truth, plate, rng, touches=touches, seat_noise=seat_noise,
                           joint_noise=joint_noise)
    return truth, exp, as_measurements(nominal, exp, plate)
