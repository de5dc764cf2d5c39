"""Closing the loop: simulate touches at planned joints, identify, score against the truth.

Used by the tests and the benchmark to confirm predicted accuracies by simulation.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from optcal.alignment import aligned_errors
from optcal.kinematics import sphere_positions
from optcal.measurements import load_measurements, measurements_frame, write_table
from optcal.plate import Plate
from optcal.robot import Robot
from optcal.simulate import random_configurations, simulate_touches


def workspace_error(truth: Robot, model: Robot, samples: int = 400, seed: int = 2026) -> float:
    """RMS 3-D position error (mm) of ``model`` against ``truth`` over random configurations
    within the joint limits, after the best rigid alignment."""
    q = random_configurations(truth, samples, np.random.default_rng(seed))
    err = aligned_errors(sphere_positions(model, q), sphere_positions(truth, q))
    return float(np.sqrt(np.mean(err ** 2)))


def calibrate_plan(nominal: Robot, truth: Robot, plate: Plate,
                   plan: dict[tuple[str, str], np.ndarray], rng: np.random.Generator,
                   seat_noise: float = 0.01, joint_noise: float = 0.002,
                   use_pattern: bool = True) -> float:
    """Simulate the plan's touches on ``truth``, identify from them (``optcal.identify``,
    with the plate pattern by default) and return the workspace error of the result, mm."""
    from optcal.identify import identify

    exp = simulate_touches(truth, plate, rng, plan=plan, nominal=nominal,
                           seat_noise=seat_noise, joint_noise=joint_noise)
    frame = measurements_frame(nominal, exp.placement, exp.hole, exp.touch, exp.q_recorded)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "touches.csv"
        write_table(frame, path)
        meas = load_measurements(path, nominal, plate)
    result = identify(nominal, meas, plate=plate if use_pattern else None, validation=False)
    return workspace_error(truth, result.robot)
