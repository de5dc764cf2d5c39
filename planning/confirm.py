"""Confirming a plan's predicted accuracy by simulated calibrations.

One trial (``plan_trial``, ``operator_trial``): draw a true robot (``optcal.simulate``'s
industrial errors, seeded), then the one simulated trial of ``optcal.study.trial``
(``simulated_trial``): make its touches as on the shop floor, read them back as a
measurement file, identify with the plate pattern (``optcal identify --plate``) and score
the calibrated model against the truth: the RMS 3-D position error over a set of
configurations (the region's, or random ones within the joint limits: the predicted
figure's), after the best rigid alignment.

- ``plan_trial``: the plan's touches, each made the operator's orientation error off the
  planned flange orientation (about a random axis, re-solved on the nominal from the
  planned joints), read with joint noise and rounded to the pendant's decimals.
- ``operator_trial``: what an operator does by hand and ``optcal simulate`` without
  ``--plan`` simulates: random stylus orientations within the tilt cone on one arm branch
  per placement, the same counts, noise and rounding.

A trial is a function of its seed alone, so ``run_trials`` runs them on any engine of
``optcal.study`` (serial, local processes, a Dask cluster) with the same numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from optcal.defaults import WORKSPACE_SAMPLES, WORKSPACE_SEED
from optcal.files.plate import Plate
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.simulate import perturb_robot, random_configurations
from optcal.study.trial import OneBranch, PlannedTouches, StudySettings, simulated_trial
from planning.candidates import solve_poses
from planning.shopfloor import ShopFloor


def workspace_configurations(robot: Robot) -> np.ndarray:
    """The configurations the predicted workspace error is over (the predictor's)."""
    return random_configurations(robot, WORKSPACE_SAMPLES,
                                 np.random.default_rng(WORKSPACE_SEED))


def off_orientation(robot: Robot, plan: dict[tuple[str, str], np.ndarray], degrees: float,
                    rng: np.random.Generator) -> dict[tuple[str, str], np.ndarray]:
    """The plan's joints (nominal) with each touch's flange turned by ``degrees`` about a
    random axis through the sphere centre, re-solved on the nominal from the planned
    joints (a touch the solve cannot turn keeps its planned joints)."""
    if degrees <= 0.0:
        return plan
    keys = list(plan)
    q = np.concatenate([np.atleast_2d(plan[k]) for k in keys])
    model, p = model_for(robot), robot.parameters()
    T = model.pose(q, p)
    axis = rng.standard_normal((len(q), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = math.radians(degrees)
    K = np.zeros((len(q), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    K -= K.transpose(0, 2, 1)
    turn = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K  # Rodrigues
    q_off, ok = solve_poses(robot, model.position(q, p), turn @ T[:, :3, :3], q)
    q_off[~ok] = q[~ok]
    out, start = {}, 0
    for k in keys:
        n = len(np.atleast_2d(plan[k]))
        out[k] = q_off[start:start + n]
        start += n
    return out


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent generators for the true robot and the touches of trial ``seed``."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


def _settings(shop: ShopFloor) -> StudySettings:
    """What the simulated readings carry of the shop floor's errors."""
    return StudySettings(seat_noise_mm=shop.seat_noise_mm, joint_noise=shop.joint_noise,
                         joint_decimals=shop.joint_decimals)


def plan_trial(seed: int, nominal: Robot, plate: Plate,
               plan: dict[tuple[str, str], np.ndarray], shop: ShopFloor,
               q_score: np.ndarray, use_pattern: bool = True) -> float:
    """One simulated calibration of a plan (the module's docstring): its error, mm."""
    truth_rng, rng = _streams(seed)
    truth = perturb_robot(nominal, truth_rng)
    touched = off_orientation(nominal, plan, shop.orientation_error_deg, rng)
    return simulated_trial(nominal, truth, plate, PlannedTouches(touched), _settings(shop),
                           rng, {"score": q_score}, use_pattern=use_pattern).errors["score"]


def operator_trial(seed: int, nominal: Robot, plate: Plate, touches: int, shop: ShopFloor,
                   q_score: np.ndarray, use_pattern: bool = True) -> float:
    """One simulated calibration by an operator's hand (the module's docstring), mm."""
    truth_rng, rng = _streams(seed)
    truth = perturb_robot(nominal, truth_rng)
    touching = OneBranch(touches, tuple(plate.placements))
    return simulated_trial(nominal, truth, plate, touching, _settings(shop), rng,
                           {"score": q_score}, use_pattern=use_pattern).errors["score"]


@dataclass(frozen=True)
class Trials:
    """``trial(seed, **arguments)`` as an engine's spec (``optcal.study.engines``): the
    trial a module-level function, the arguments picklable."""

    trial: Callable[..., float]
    arguments: dict = field(default_factory=dict)

    def run(self, seed: int) -> float:
        return self.trial(int(seed), **self.arguments)


def run_trials(trial: Callable[..., float], seeds, progress=None, engine=None,
               **arguments) -> np.ndarray:
    """``trial(seed, **arguments)`` for every seed, in the order of ``seeds``, on
    ``engine`` (``optcal.study.make_engine(workers, scheduler)``; default: serial, in this
    process). progress : optional callable(done, total)."""
    from optcal.study.engines import Serial

    engine = Serial() if engine is None else engine
    seeds = [int(s) for s in seeds]
    return np.array(engine.run(Trials(trial, arguments), seeds, progress), dtype=float)
