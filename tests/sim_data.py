"""Simulated data sets as Measurements (shared by the validation-side tests)."""

from __future__ import annotations

import numpy as np

from optcal.files.measurements import Measurements, measurements_frame, parse_measurements
from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches


def as_measurements(nominal: Robot, exp, plate: Plate | None = None) -> Measurements:
    """The experiment's recorded joint values as a measurement table read back."""
    frame = measurements_frame(nominal, exp.placement, exp.hole, exp.touch, exp.q_recorded)
    return parse_measurements(frame.to_csv(index=False), nominal, "<sim>", plate)


def simulated(nominal: Robot, plate: Plate, seed: int, preset=ErrorPreset.INDUSTRIAL,
              seat_noise: float = 0.01, joint_noise: float = 0.002, touches: int = 5):
    """(truth, experiment, measurements) for one seed."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, preset)
    exp = simulate_touches(truth, plate, rng, touches=touches, seat_noise=seat_noise,
                           joint_noise=joint_noise)
    return truth, exp, as_measurements(nominal, exp, plate)
