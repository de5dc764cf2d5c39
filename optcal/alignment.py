"""Accuracy against a known truth, after the best rigid alignment (simulation studies).

Touching holes tells the robot nothing about where its base is, so a calibrated model is
only determined up to a rigid motion of the world. Its accuracy
against the true robot is therefore judged on the sphere centres of many configurations
after moving the model's points by the best rigid motion onto the truth's (Kabsch/Umeyama
without scale): ``p_truth ~ R_truth_model p_model + t_truth_model``.

Two regions of configurations are used:

- ``workspace``: uniform random joint values within the joint limits;
- ``plate``: configurations in which the TRUE robot seats its probe in every hole of every
  placement of the plate, at random stylus orientations within the plate's tilt cone
  (``optcal.simulate``'s machinery), i.e. where the calibration data were taken.

Each region gets its own best alignment. Positions are in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optcal.exceptions import ModelError, PlanningError
from optcal.files.plate import Plate
from optcal.model.kinematics import sphere_positions
from optcal.model.robot import Robot, check_same_joints
from optcal.model.transforms import kabsch
from optcal.simulate import random_configurations, reference_configuration, seat_from_reference

DEFAULT_COUNT = 300
PLATE_SAMPLE_SEED = 2026  # a study's plate region: the region the planner predicts over


@dataclass(frozen=True)
class RigidTransform:
    """``target = R @ source + t`` (R (3, 3) proper rotation, t (3,) mm)."""

    R: np.ndarray
    t: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Move points (N, 3) mm."""
        return np.asarray(points, dtype=float) @ self.R.T + self.t


def _check_points(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    source = np.asarray(source, dtype=float)
    target = np.asarray(target, dtype=float)
    if source.ndim != 2 or source.shape[1] != 3 or source.shape != target.shape:
        raise ModelError(f"point sets must both be (N, 3); got {source.shape} and "
                         f"{target.shape}")
    if len(source) < 3:
        raise ModelError(f"a rigid alignment needs at least 3 points, got {len(source)}")
    if not (np.all(np.isfinite(source)) and np.all(np.isfinite(target))):
        raise ModelError("point sets must be finite")
    return source, target


def best_rigid_transform(source: np.ndarray, target: np.ndarray) -> RigidTransform:
    """The rotation and translation (no scale) minimising ``sum |R s_i + t - t_i|^2``.

    Kabsch/Umeyama: SVD of the cross-covariance of the centred sets, with the sign fix that
    keeps ``det R = +1``. ``source`` and ``target`` are (N, 3) mm, N >= 3.
    """
    source, target = _check_points(source, target)
    R, t = kabsch(source, target)
    return RigidTransform(R=R, t=t)


def aligned_errors(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Distances (N,) mm between the target points and the best rigidly moved source."""
    transform = best_rigid_transform(source, target)
    return np.linalg.norm(transform.apply(source) - np.asarray(target, dtype=float), axis=1)


# --------------------------------------------------------------------- regions
def workspace_configurations(robot: Robot, count: int, rng: np.random.Generator
                             ) -> np.ndarray:
    """Uniform random joint values (count, n) within the joint limits (internal units)."""
    return random_configurations(robot, count, rng)


def plate_configurations(robot: Robot, plate: Plate, count: int, rng: np.random.Generator,
                         placements: list[str] | None = None, rounds: int = 4) -> np.ndarray:
    """Joint values (<= count, n) that seat ``robot``'s probe in the plate's holes.

    The count is shared evenly over the placements and, within a placement, cycles through
    the holes; every configuration seats the sphere centre exactly at the hole's seated
    point, with a stylus direction drawn uniformly within the tilt cone and a random spin,
    reached by inverse kinematics from the placement's reference configuration (so on its
    arm branch). A direction the robot cannot reach is drawn again, up to ``rounds`` times;
    what is still unreached is left out (so a few fewer rows may come back).
    """
    names = list(plate.placements) if placements is None else list(placements)
    if not names:
        raise ModelError("no placement to build the plate region from")
    if count < len(names):
        raise ModelError(f"count must be at least the number of placements ({len(names)}), "
                         f"got {count}")
    out = []
    for k, name in enumerate(names):
        share = count // len(names) + (1 if k < count % len(names) else 0)
        if share == 0:
            continue
        seated = plate.seated_points_world(name)
        targets = seated[np.arange(share) % len(seated)]
        q_ref = reference_configuration(robot, plate, name, rng)
        q = seat_from_reference(robot, plate, name, targets, q_ref, rng, rounds=rounds)
        out.append(q[np.all(np.isfinite(q), axis=1)])
    q = np.concatenate(out)
    if len(q) < 3:
        raise PlanningError(None, f"the robot '{robot.name}' reaches fewer than 3 seated "
                            "configurations on the plate")
    return q


# --------------------------------------------------------------------- figures
@dataclass(frozen=True)
class RegionErrors:
    """Position errors (mm) of a model and of the nominal against the truth over one region,
    each after its own best rigid alignment onto the truth."""

    region: str  # "workspace" | "plate"
    description: str
    count: int
    model_rms_mm: float
    model_max_mm: float
    nominal_rms_mm: float
    nominal_max_mm: float

    @property
    def improvement(self) -> float:
        """How many times smaller the model's RMS error is than the nominal's."""
        return self.nominal_rms_mm / self.model_rms_mm if self.model_rms_mm > 0 else math.inf

    def to_dict(self) -> dict:
        return {"region": self.region, "description": self.description, "count": self.count,
                "model": {"rms_mm": self.model_rms_mm, "max_mm": self.model_max_mm},
                "nominal": {"rms_mm": self.nominal_rms_mm, "max_mm": self.nominal_max_mm}}


@dataclass(frozen=True)
class ModelEvaluation:
    """The figures of ``evaluate_models``: one RegionErrors per region, workspace first."""

    regions: tuple[RegionErrors, ...]

    def region(self, name: str) -> RegionErrors:
        for r in self.regions:
            if r.region == name:
                return r
        raise KeyError(name)

    def to_dict(self) -> dict:
        return {r.region: r.to_dict() for r in self.regions}

    def table(self) -> str:
        """The figures as a text table."""
        lines = [f"{'region':<10} {'count':>6} {'model rms':>10} {'model max':>10} "
                 f"{'nominal rms':>12} {'nominal max':>12} {'ratio':>7}"]
        for r in self.regions:
            lines.append(f"{r.region:<10} {r.count:>6d} {r.model_rms_mm:>10.5f} "
                         f"{r.model_max_mm:>10.5f} {r.nominal_rms_mm:>12.5f} "
                         f"{r.nominal_max_mm:>12.5f} {r.improvement:>7.3g}")
        lines += [f"  {r.region}: {r.description}" for r in self.regions]
        return "\n".join(lines)


def rms(values: np.ndarray) -> float:
    """Root mean square of distances (N,)."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values ** 2)))


def position_error(truth: Robot, model: Robot, q: np.ndarray) -> float:
    """RMS 3-D position error (mm) of ``model`` against ``truth`` at the configurations q
    (N, n), after the best rigid alignment."""
    return rms(aligned_errors(sphere_positions(model, q), sphere_positions(truth, q)))


def position_errors(truth: Robot, model: Robot, sets: dict[str, np.ndarray]
                    ) -> dict[str, float]:
    """``position_error`` at each configuration set of ``sets`` ({name: (S, n)}), every set
    after its own best rigid alignment, the sphere centres of all sets computed in one
    batched call per robot (what a study scores every trial with)."""
    names = list(sets)
    if not names:
        return {}
    q = np.concatenate([np.atleast_2d(sets[name]) for name in names])
    p_model, p_truth = sphere_positions(model, q), sphere_positions(truth, q)
    edges = np.cumsum([0] + [len(np.atleast_2d(sets[name])) for name in names])
    return {name: rms(aligned_errors(p_model[a:b], p_truth[a:b]))
            for name, a, b in zip(names, edges[:-1], edges[1:], strict=True)}


def scoring_sample(nominal: Robot, plate: Plate, count: int, rng: np.random.Generator
                   ) -> dict[str, np.ndarray]:
    """The configurations a study scores all its trials at, drawn once on the NOMINAL robot:
    ``workspace`` (count uniform within the limits, from ``rng``) and ``plate`` (up to
    count seating the nominal's probe in the plate's holes, ``plate_configurations`` with
    its own generator, seeded ``PLATE_SAMPLE_SEED``: with the default count, the plate
    region the planner predicts over); internal units. A true robot's sphere centres there
    stand within its parameter errors of the holes, where the calibration data were taken."""
    return {"workspace": workspace_configurations(nominal, count, rng),
            "plate": plate_configurations(nominal, plate, count,
                                          np.random.default_rng(PLATE_SAMPLE_SEED))}


def region_errors(region: str, description: str, q: np.ndarray, nominal: Robot,
                  truth: Robot, model: Robot) -> RegionErrors:
    """Errors of ``model`` and ``nominal`` against ``truth`` at configurations q (N, n)."""
    p_truth = sphere_positions(truth, q)
    e_model = aligned_errors(sphere_positions(model, q), p_truth)
    e_nominal = aligned_errors(sphere_positions(nominal, q), p_truth)
    return RegionErrors(region=region, description=description, count=len(q),
                        model_rms_mm=rms(e_model), model_max_mm=float(e_model.max()),
                        nominal_rms_mm=rms(e_nominal), nominal_max_mm=float(e_nominal.max()))


def evaluate_models(nominal: Robot, truth: Robot, model: Robot, plate: Plate | None = None,
                    rng: np.random.Generator | None = None, count: int = DEFAULT_COUNT
                    ) -> ModelEvaluation:
    """RMS and max position error of ``model`` and of ``nominal`` against ``truth``.

    Parameters
    ----------
    nominal, truth, model : robots of the same joint structure.
    plate : when given, the ``plate`` region is added (see ``plate_configurations``).
    rng : seeded generator (default ``numpy.random.default_rng(0)``); same seed, same figures.
    count : configurations per region.

    Returns
    -------
    ModelEvaluation with the ``workspace`` region and, with a plate, the ``plate`` region.
    """
    for robot in (truth, model):
        check_same_joints(robot, nominal, what=f"the nominal robot '{nominal.name}'")
    if count < 3:
        raise ModelError(f"count must be at least 3, got {count}")
    rng = np.random.default_rng(0) if rng is None else rng
    q_ws = workspace_configurations(truth, count, rng)
    regions = [region_errors(
        "workspace", f"{count} uniform random configurations within the joint limits",
        q_ws, nominal, truth, model)]
    if plate is not None:
        q_pl = plate_configurations(truth, plate, count, rng)
        names = ", ".join(plate.placements)
        regions.append(region_errors(
            "plate", f"{len(q_pl)} configurations seating the true robot's probe in the "
            f"{len(plate.holes)} holes of placement(s) {names}, stylus directions uniform "
            f"within the {math.degrees(plate.max_tilt):g} deg tilt cone",
            q_pl, nominal, truth, model))
    return ModelEvaluation(regions=tuple(regions))
