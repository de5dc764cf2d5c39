"""Planned touches of a study's trial, simulated all at once.

``optcal.simulate.simulate_touches`` solves each hole's touches on its own; a study touches
the same plan thousands of times, so what depends only on the nominal robot and the plan
(the planned flange orientations, the seated points, the row labels) is computed once per
plan (``PlannedLayout``) and every trial solves all its touches in ONE batched inverse
kinematics call of the plain-numpy chain (``optcal.model.kinematics.NumpyKinematics``).
A trial whose true robot cannot reach a planned touch at its planned orientation from the
planned joints falls back to ``simulate_touches`` (random restarts, the nearest orientation),
so what it records is what ``optcal simulate --plan`` would make of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optcal.files.plate import Plate
from optcal.model.ik import solve_ik
from optcal.model.kinematics import NumpyKinematics
from optcal.model.robot import Robot

Plan = dict[tuple[str, str], np.ndarray]


@dataclass(frozen=True)
class PlannedLayout:
    """One plan's touches in the order ``simulate_touches`` makes them (placements in the
    plate's order, holes in the plate's order, touches as planned): labels (N,), the
    planned joints q (N, n) internal units, the nominal flange orientations R (N, 3, 3) and
    the seated points (N, 3) world mm."""

    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    q_plan: np.ndarray
    R: np.ndarray
    seated: np.ndarray

    @classmethod
    def of(cls, nominal: Robot, plate: Plate, plan: Plan) -> PlannedLayout:
        placement, hole, touch, q, seated = [], [], [], [], []
        for name in plate.placements:
            points = dict(zip(plate.hole_ids, plate.seated_points_world(name), strict=True))
            for h in plate.hole_ids:
                if (name, h) not in plan:
                    continue
                rows = np.atleast_2d(np.asarray(plan[(name, h)], dtype=float))
                placement += [name] * len(rows)
                hole += [h] * len(rows)
                touch += list(range(1, len(rows) + 1))
                q.append(rows)
                seated.append(np.repeat(points[h][None], len(rows), axis=0))
        q_plan = np.concatenate(q)
        R = NumpyKinematics(nominal).evaluate_all(q_plan, nominal.parameters())["rot"]
        return cls(np.array(placement, dtype=object), np.array(hole, dtype=object),
                   np.array(touch), q_plan, R, np.concatenate(seated))


def planned_readings(truth: Robot, layout: PlannedLayout, seat_noise_mm: float,
                     joint_noise: float, joint_decimals: int | None,
                     rng: np.random.Generator) -> np.ndarray | None:
    """The recorded joint readings (N, n) of ``truth`` touching as ``layout`` says: each
    sphere centre seated at its point plus Gaussian noise (1-sigma ``seat_noise_mm`` per
    axis), at the planned flange orientation, by one inverse kinematics from the planned
    joints; reading noise and rounding as ``optcal.simulate.recorded_joints``. None when a
    touch is not reached that way (the caller falls back to ``simulate_touches``)."""
    from optcal.simulate import recorded_joints

    target = layout.seated + seat_noise_mm * rng.normal(size=layout.seated.shape)
    lo, hi = truth.joint_limits()
    sol = solve_ik(NumpyKinematics(truth), truth.parameters(), target, layout.q_plan, lo, hi,
                   target_rot=layout.R, revolute=truth.revolute_mask, tol_pos=1e-10)
    ok = (sol.position_error < 1e-7) & (sol.orientation_error < 1e-8) & sol.within_limits
    if not ok.all():
        return None
    return recorded_joints(truth, sol.q, joint_noise, rng, joint_decimals)[1]
