"""Where the robot must be accurate: the region the I criterion averages the error over.

Either a box in the world frame (``X0:X1,Y0:Y1,Z0:Z1``, mm), or the application's own joint
targets (a file of the measurement format: one configuration per row, placement and hole
optional). A box is represented by configurations of the nominal robot reaching points in
it as an application would: sphere centres uniform in the box, the stylus (the tool)
pointing down within ``REGION_TILT_DEG`` of the world's -z axis (uniform on that cap, as
most applications hold a tool: from above, leant), a uniform spin about it, solved on the
nominal within the joint limits from random starts on any arm branch; points no
configuration reaches are left out (the reachable part of the box). A file's targets are
used as they are, and its box is the bounding box of their sphere centres.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optcal.exceptions import DataError, PlanningError
from optcal.files.measurements import load_measurements
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.model.transforms import frame_from_axis
from optcal.simulate import random_configurations
from planning.candidates import solve_poses

REGION_TILT_DEG = 60.0  # the tool's lean from straight down, at most
REGION_SAMPLES = 400  # configurations a box is represented by
REGION_STARTS = 4  # random starts per point
MIN_REACHABLE = 20  # fewer reachable points than this: the box is out of reach
_NUMBER = r"\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*"
_BOX = re.compile(rf"^({_NUMBER}):({_NUMBER}),({_NUMBER}):({_NUMBER}),({_NUMBER}):({_NUMBER})$")


@dataclass(frozen=True)
class Region:
    """The region: ``q`` (S, n) configurations (internal units), their sphere centres
    ``points`` (S, 3) mm, the ``box`` (3, 2) [[x0, x1], [y0, y1], [z0, z1]] mm (world),
    ``source`` ("box" or the targets file) and how many points were tried (``tried``)."""

    q: np.ndarray
    points: np.ndarray
    box: np.ndarray
    source: str
    tried: int

    @property
    def is_box(self) -> bool:
        return self.source == "box"

    def to_dict(self) -> dict:
        """The region for the plan document (box, source, counts; points in the map)."""
        return {"source": self.source, "box": self.box.tolist(),
                "configurations": int(len(self.q)), "tried": int(self.tried),
                "tilt_deg": REGION_TILT_DEG if self.is_box else None}


def parse_box(text: str) -> np.ndarray | None:
    """[[x0, x1], [y0, y1], [z0, z1]] (3, 2) from ``X0:X1,Y0:Y1,Z0:Z1`` (mm); None when the
    text is not of that form; DataError for an empty or non-finite box."""
    match = _BOX.match(text.strip())
    if match is None:
        return None
    box = np.array([float(v) for v in match.groups()]).reshape(3, 2)
    if not np.all(np.isfinite(box)) or np.any(box[:, 1] <= box[:, 0]):
        raise DataError(None, f"--region {text}: each range must go from a lower to a higher "
                        "finite value (X0 < X1, Y0 < Y1, Z0 < Z1, mm)")
    return box


def box_region(robot: Robot, box: np.ndarray, rng: np.random.Generator,
               samples: int = REGION_SAMPLES, rounds: int = 4) -> Region:
    """``samples`` configurations reaching points uniform in the box (the module's rule),
    drawn in up to ``rounds`` rounds; PlanningError when fewer than ``MIN_REACHABLE``."""
    box = np.asarray(box, dtype=float)
    axis = robot.tool_axis_unit()
    found: list[np.ndarray] = []
    tried = 0
    for _ in range(rounds):
        need = samples - sum(len(f) for f in found)
        if need <= 0:
            break
        count = 2 * need
        tried += count
        points = box[:, 0] + rng.random((count, 3)) * (box[:, 1] - box[:, 0])
        cos_t = 1.0 - rng.random(count) * (1.0 - math.cos(math.radians(REGION_TILT_DEG)))
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t ** 2))
        az = rng.random(count) * 2.0 * math.pi
        down = np.stack([sin_t * np.cos(az), sin_t * np.sin(az), -cos_t], axis=1)
        R = frame_from_axis(axis, down, rng.random(count) * 2.0 * math.pi)
        reps = np.tile(np.arange(count), REGION_STARTS)
        q, ok = solve_poses(robot, points[reps], R[reps],
                            random_configurations(robot, len(reps), rng))
        first = np.full(count, -1)
        for k in np.flatnonzero(ok)[::-1]:  # the first start that reached each point
            first[reps[k]] = k
        found.append(q[first[first >= 0]][:need])
    q = np.concatenate(found) if found else np.zeros((0, robot.n_joints))
    if len(q) < MIN_REACHABLE:
        raise PlanningError(None, f"the region {box_text(box)} is out of reach: "
                            f"{len(q)} of {tried} points in it reached with the tool pointing "
                            f"down within {REGION_TILT_DEG:g} deg")
    return Region(q, model_for(robot).position(q, robot.parameters()), box, "box", tried)


def targets_region(robot: Robot, path: str | Path) -> Region:
    """The application's joint targets (a measurement-format file) as the region."""
    meas = load_measurements(path, robot, hole_required=False)
    if len(meas) == 0:
        raise DataError(str(path), "the region's targets file has no rows")
    points = model_for(robot).position(meas.q, robot.parameters())
    box = np.stack([points.min(axis=0), points.max(axis=0)], axis=1)
    return Region(np.asarray(meas.q, dtype=float), points, box, str(path), len(meas))


def region_of(robot: Robot, spec: str, rng: np.random.Generator) -> Region:
    """The region of ``--region``: a box ``X0:X1,Y0:Y1,Z0:Z1`` or a targets file."""
    box = parse_box(spec)
    if box is not None:
        return box_region(robot, box, rng)
    if not Path(spec).exists():
        raise DataError(spec, "--region is neither a box X0:X1,Y0:Y1,Z0:Z1 (mm) nor an "
                        "existing file of joint targets")
    return targets_region(robot, spec)


def box_text(box: np.ndarray) -> str:
    """``X0:X1,Y0:Y1,Z0:Z1`` of a box (3, 2)."""
    return ",".join(f"{lo:g}:{hi:g}" for lo, hi in np.asarray(box))
