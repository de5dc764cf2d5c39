"""Simulated hole and face touches for the plane-touch tests (small and quick)."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from optcal.files.measurements import read_back_readings
from optcal.files.plate import Face, load_plate
from optcal.model.robot import load_robot
from optcal.simulate import perturb_robot, simulate_face_touches, simulate_touches
from tests.conftest import PLATE_PATH, robot_path


def face_plate():
    """The six-hole plate with its top face declared."""
    return replace(load_plate(PLATE_PATH), faces={"top": Face("top", (0.0, 0.0, 0.0),
                                                              (0.0, 0.0, 1.0))})


@functools.lru_cache(maxsize=8)
def experiment(robot: str = "ur5", seed: int = 0, touches: int = 5, face_touches: int = 12,
               bowl_mm: float = 0.0, seat_noise: float = 0.01):
    """(nominal, plate, truth, hole experiment, face experiment)."""
    nominal = load_robot(robot_path(robot))
    plate = face_plate()
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng)
    holes = simulate_touches(truth, plate, rng, touches=touches, seat_noise=seat_noise)
    faces = simulate_face_touches(truth, plate, rng, touches=face_touches, bowl_mm=bowl_mm,
                                  seat_noise=seat_noise)
    return nominal, plate, truth, holes, faces


def measurements(nominal, holes=None, faces=None, plate=None):
    """The rows of the hole and face experiments (either may be None) read back."""
    pl, h, f, t, q = [], [], [], [], []
    if holes is not None:
        pl += list(holes.placement)
        h += list(holes.hole)
        f += [""] * len(holes.hole)
        t += list(holes.touch)
        q.append(holes.q_recorded)
    if faces is not None:
        pl += list(faces.placement)
        h += [""] * len(faces.plane)
        f += list(faces.plane)
        t += list(faces.touch)
        q.append(faces.q_recorded)
    return read_back_readings(nominal, pl, h, t, np.concatenate(q), plate=plate, plane=f)
