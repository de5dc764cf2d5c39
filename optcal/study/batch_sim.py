"""Planned touches of a study's trial, simulated all at once.

``optcal.simulate.simulate_touches`` solves each hole's touches on its own; a study touches
the same plan thousands of times, so what depends only on the nominal robot and the plan
(the planned flange orientations, the seated points, the row labels) is computed once per
plan (``PlannedLayout``) and every trial solves all its touches in ONE batched inverse
kinematics call (the chain compiled to C, else the plain-numpy chain: ``ik_model``).
A trial whose true robot cannot reach a planned touch at its planned orientation from the
planned joints falls back to ``simulate_touches`` (random restarts, the nearest orientation),
so what it records is what ``optcal simulate --plan`` would make of it.

The one-branch touches (random stylus orientations on one arm branch per placement) are laid
out the same way (``BranchLayout``: the nominal's reference configuration of each placement
solved once per study) and every trial seats all of them from it in one batched call per
placement (``optcal.simulate.seat_from_reference``); a trial whose true robot cannot seat a
touch that way falls back to ``simulate_touches`` too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optcal.files.plate import Plate
from optcal.model.ik import solve_ik
from optcal.model.kinematics import NumpyKinematics, model_for
from optcal.model.robot import Robot

Plan = dict[tuple[str, str], np.ndarray]
BRANCH_SEED = 2026  # the generator of a study's one-branch reference configurations
BRANCH_ROUNDS = 20  # stylus directions drawn per one-branch touch before falling back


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


def ik_model(robot: Robot):
    """The kinematics a trial's batched inverse kinematics evaluates: the chain compiled to
    C when this process compiles (``optcal.model.compiled``; the study imposes its choice on
    every worker), else the plain-numpy chain (quicker than CasADi's virtual machine)."""
    from optcal.model import compiled

    if compiled.enabled() and compiled.compiler() is not None:
        return model_for(robot)
    return NumpyKinematics(robot)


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
    sol = solve_ik(ik_model(truth), truth.parameters(), target, layout.q_plan, lo, hi,
                   target_rot=layout.R, revolute=truth.revolute_mask, tol_pos=1e-10)
    ok = (sol.position_error < 1e-7) & (sol.orientation_error < 1e-8) & sol.within_limits
    if not ok.all():
        return None
    return recorded_joints(truth, sol.q, joint_noise, rng, joint_decimals)[1]


@dataclass(frozen=True)
class BranchLayout:
    """One-branch touches in the order ``simulate_touches`` makes them (placements as
    given, holes in the plate's order, ``touches`` per hole): labels (N,), the seated points
    (N, 3) world mm and, per placement, the nominal's reference configuration (n,) internal
    units (``optcal.simulate.reference_configuration``, from a generator seeded
    ``BRANCH_SEED``: the same for every study of the robot and plate)."""

    placement: np.ndarray
    hole: np.ndarray
    touch: np.ndarray
    seated: np.ndarray
    references: dict[str, np.ndarray]

    @classmethod
    def of(cls, nominal: Robot, plate: Plate, touches: int, placements) -> BranchLayout:
        from optcal.simulate import reference_configuration

        rng = np.random.default_rng(BRANCH_SEED)
        placement, hole, touch, seated, references = [], [], [], [], {}
        for name in placements:
            references[name] = reference_configuration(nominal, plate, name, rng)
            placement += [name] * (touches * len(plate.hole_ids))
            hole += [h for h in plate.hole_ids for _ in range(touches)]
            touch += list(range(1, touches + 1)) * len(plate.hole_ids)
            seated.append(np.repeat(plate.seated_points_world(name), touches, axis=0))
        return cls(np.array(placement, dtype=object), np.array(hole, dtype=object),
                   np.array(touch), np.concatenate(seated), references)


def branch_readings(truth: Robot, plate: Plate, layout: BranchLayout, seat_noise_mm: float,
                    joint_noise: float, joint_decimals: int | None,
                    rng: np.random.Generator) -> np.ndarray | None:
    """The recorded joint readings (N, n) of ``truth`` touching as ``layout`` says: each
    sphere centre seated at its point plus Gaussian noise (1-sigma ``seat_noise_mm`` per
    axis), the stylus direction uniform in the tilt cone with a random spin, by inverse
    kinematics from the placement's reference configuration (so on its arm branch; a
    direction not reached is drawn again, up to ``BRANCH_ROUNDS`` times); reading noise and
    rounding as ``optcal.simulate.recorded_joints``. None when a touch is not reached."""
    from optcal.simulate import recorded_joints, seat_from_reference

    target = layout.seated + seat_noise_mm * rng.normal(size=layout.seated.shape)
    q = np.empty((len(target), truth.n_joints))
    for name, q_ref in layout.references.items():
        rows = np.flatnonzero(layout.placement == name)
        q[rows] = seat_from_reference(truth, plate, name, target[rows], q_ref, rng,
                                      rounds=BRANCH_ROUNDS)
    if not np.all(np.isfinite(q)):
        return None
    return recorded_joints(truth, q, joint_noise, rng, joint_decimals)[1]
