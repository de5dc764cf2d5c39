"""Planning a calibration by an external instrument (laser tracker): which configurations
to measure at each set-up.

Each set-up of the instrument is one ``InstrumentPoints`` group (an unknown pose, eliminated
like a plate placement); the candidates are configurations drawn uniformly within the joint
limits (a margin kept) of the nominal robot, the same pool for every set-up; the design is
``planning.design.design`` with the set-ups as the cardinality groups (K configurations per
set-up), for the same criteria as the plate plans (D, A, E, I).

With ``orientation`` (a 6D instrument: a tracker's 6D probe, a camera's marker) each
configuration also measures the target frame's orientation (``InstrumentPoses``: its three
orientation rows, weighted by the ratio of the position and orientation noises, and the
target's unknown rotation relative to the flange shared by the set-ups); the plan then says
what the orientations buy: the plan's predicted error with them and from its positions
alone.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from optcal import __version__
from optcal.defaults import ORIENTATION_NOISE_DEG, POINT_NOISE_MM
from optcal.exceptions import PlanningError
from optcal.files.measurements import write_table
from optcal.identify.crossval import outside
from optcal.identify.identifiability import perturbed_parameters
from optcal.model.kinematics import model_for, row_points
from optcal.model.params import layout_for
from optcal.model.robot import Robot
from optcal.observations import InstrumentPoints, InstrumentPoses
from optcal.reports.plan import INDEX_LABELS
from optcal.simulate import random_configurations
from planning.design import Criterion, DesignResult, design
from planning.information import (
    GroupBlocks,
    Predictor,
    identifiable_set,
    scaled_jacobians,
    summary,
)

LIMIT_MARGIN_DEG = 5.0  # candidates keep this far from every revolute joint limit


@dataclass(frozen=True)
class PointPlan:
    """The chosen configurations: ``q`` (N, n) internal units, ``setup`` (N,) set-up names,
    with the plan's indices and those of random selections from the same pool."""

    robot: Robot
    q: np.ndarray
    setup: np.ndarray
    criterion: Criterion
    poses_per_setup: int
    free_names: tuple[str, ...]
    indices: dict
    random_indices: dict
    design: DesignResult
    noise_mm: float
    candidates: int
    seed: int | None
    timing_s: dict
    robot_file: str | None = None
    cover: dict | None = None
    orientation: dict | None = None
    created: str = field(default_factory=lambda: datetime.now(UTC).strftime(
        "%Y-%m-%dT%H:%M:%SZ"))

    def frame(self) -> pd.DataFrame:
        """The plan table: placement (the set-up), touch (running number), joints."""
        touch = np.zeros(len(self.q), dtype=int)
        for name in dict.fromkeys(self.setup.tolist()):
            rows = self.setup == name
            touch[rows] = np.arange(1, rows.sum() + 1)
        data: dict[str, object] = {"placement": list(self.setup), "touch": touch}
        q_file = self.robot.to_file_units(self.q)
        for j, name in enumerate(self.robot.joint_names):
            data[name] = q_file[:, j]
        return pd.DataFrame(data)

    def csv_text(self) -> str:
        """The plan file's text (exact floats): a measurement-format file with one row per
        configuration to measure, the x, y, z columns left to the instrument."""
        return self.frame().to_csv(index=False, lineterminator="\n")

    def write_csv(self, path: str | Path) -> None:
        """The plan file, written atomically."""
        write_table(self.frame(), path)

    def to_dict(self) -> dict:
        d = self.design
        return {"optcal_version": __version__, "created": self.created,
                "robot": {"name": self.robot.name, "file": self.robot_file},
                "kind": "instrument points", "criterion": self.criterion.value,
                "setups": list(dict.fromkeys(self.setup.tolist())),
                "poses_per_setup": self.poses_per_setup, "candidates": self.candidates,
                "seed": self.seed, "identified_parameters": list(self.free_names),
                "configurations": [{"placement": str(s), "q": [float(v) for v in q]}
                                   for s, q in zip(self.setup,
                                                   self.robot.to_file_units(self.q),
                                                   strict=True)],
                "indices": {"plan": self.indices, "random": self.random_indices},
                "relaxation": d.to_dict(), "noise_mm": self.noise_mm,
                "cover": self.cover, "orientation": self.orientation,
                "timing_s": self.timing_s}

    def table(self) -> str:
        """The plan's predicted errors against random selections."""
        r = self.random_indices
        lines = [f"{'figure':<24}{'plan':>12}{'random median':>15}"]
        for key in ("pred_std_mm", "O1", "log_det"):
            name, _, unit = INDEX_LABELS[key]
            label = f"{name} ({unit})" if unit == "mm" else name
            lines.append(f"{label:<24}{self.indices[key]:>12.5g}{r[key]:>15.5g}")
        o = self.orientation
        if o:
            lines.append(f"with orientations ({o['noise_deg']:g} deg per axis): predicted "
                         f"workspace error {o['pred_std_mm']['with_orientation']:.5g} mm, "
                         f"{o['pred_std_mm']['positions_only']:.5g} mm from the plan's "
                         "positions alone"
                         + (f"; identifiable only with them: {', '.join(o['only_with'])}"
                            if o["only_with"] else ""))
        d = self.design
        lines.append(f"relaxation ({d.criterion.value}): bound over all candidates "
                     f"{d.bound_all:.6g}, plan {d.exchanged:.6g}, gap {d.gap:.4g}"
                     + (" (log det)" if d.criterion is Criterion.D else " (relative)"))
        return "\n".join(lines)


def candidate_pool(robot: Robot, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` configurations (count, n) uniform within the joint limits, a margin kept."""
    lo, hi = robot.joint_limits()
    margin = np.where(robot.revolute_mask, math.radians(LIMIT_MARGIN_DEG), 5.0)
    q = random_configurations(robot, count, rng)
    fin = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > 2 * margin)
    q[:, fin] = np.clip(q[:, fin], (lo + margin)[fin], (hi - margin)[fin])
    return q


def outside_cover(robot: Robot, cover: dict, q: np.ndarray, setup: np.ndarray,
                  poses: int) -> tuple[np.ndarray, dict]:
    """(rows of the candidates q (N, n) to design on, what was done): the candidates beyond
    the coverage ``cover`` (``optcal.identify.crossval.coverage`` of the data's readings);
    every candidate, with a warning, when a set-up has fewer than ``poses`` of them."""
    out, reasons = outside(robot, cover, q)
    per_setup = {str(n): int(out[setup == n].sum()) for n in dict.fromkeys(setup.tolist())}
    enough = min(per_setup.values()) >= poses
    if not enough:
        warnings.warn(f"only {min(per_setup.values())} of the candidates of a set-up lie "
                      f"outside the data's coverage, fewer than the {poses} poses asked: "
                      "planned from every candidate", stacklevel=2)
    note = {"data_rows": cover["rows"], "candidates": int(len(q)),
            "outside": int(out.sum()), "outside_per_setup": per_setup,
            "restricted": bool(enough), "not_reached": reasons}
    return (np.flatnonzero(out) if enough else np.arange(len(q))), note


def information_blocks(robot: Robot, q: np.ndarray, setup: np.ndarray, at: np.ndarray,
                       pick: np.ndarray, orientation: bool, noise_mm: float, noise_rad: float
                       ) -> tuple[np.ndarray, np.ndarray, GroupBlocks]:
    """(free indices, column scales, blocks of every candidate) of the configurations q
    (N, n) at set-ups ``setup`` (N,), the identifiable set judged on the rows ``pick``; a
    candidate's block holds its position row and, with ``orientation``, its three
    orientation rows (each weighted to the position noise ``noise_mm``)."""
    positions = model_for(robot).position(q, at)
    if not orientation:
        obs = InstrumentPoints.of(setup, positions, positions)
        free, scales = identifiable_set(robot, q[pick], obs.subset(pick))
        J = scaled_jacobians(robot, q, free, scales, at=at)
        return free, scales, GroupBlocks.build(J, obs.directions(positions), obs.group)
    flange = model_for(robot).pose(q, at)[:, :3, :3]
    obs = InstrumentPoses.of(setup, positions, flange, positions, flange,
                             noise=(noise_mm, noise_rad))
    rows = np.flatnonzero(np.isin(obs.source, pick))
    free, scales = identifiable_set(robot, q[obs.source[rows]], obs.subset(rows))
    side, Jp = row_points(robot, q[obs.source], at, obs.probe_scale(), obs.flange_offset())
    J = Jp[:, :, free] * scales[free]
    D = obs.directions(side)
    order = np.argsort(obs.source, kind="stable")  # every candidate's 4 rows together
    per = 4
    J = J[order].reshape(len(q), 3 * per, -1)
    D = D[order].reshape(len(q), 3 * per, -1)
    return free, scales, GroupBlocks.build(J, D, np.zeros(len(q), dtype=int))


def plan_points(robot: Robot, setups: int = 2, poses: int = 40,
                criterion: str | Criterion = "D", candidates: int = 400,
                rng: np.random.Generator | None = None, seed: int | None = None,
                noise_mm: float = POINT_NOISE_MM, random_plans: int = 20,
                robot_file: str | None = None, cover: dict | None = None,
                orientation: bool = False,
                orientation_noise_deg: float = ORIENTATION_NOISE_DEG) -> PointPlan:
    """Choose ``poses`` configurations for each of ``setups`` instrument set-ups (named T1,
    T2, ...) from ``candidates`` uniform configurations per set-up, by ``criterion``.

    noise_mm : 1-sigma noise of a measured point per axis, for the predicted accuracy.
    cover : the coverage of data already measured (``optcal.identify.crossval.coverage``):
        the candidates are those beyond it (``outside_cover``).
    orientation : every configuration also measures the target's orientation, 1-sigma
        ``orientation_noise_deg`` per axis (module docstring).
    """
    crit = criterion if isinstance(criterion, Criterion) else Criterion(str(criterion).upper())
    if setups < 1 or poses < 3:
        raise PlanningError(None, "a point plan needs at least 1 set-up and 3 poses per set-up")
    if candidates < poses:
        raise PlanningError(None, f"{candidates} candidates per set-up for {poses} poses")
    rng = np.random.default_rng(seed) if rng is None else rng
    t0 = time.perf_counter()
    names = [f"T{k + 1}" for k in range(setups)]
    q = np.concatenate([candidate_pool(robot, candidates, rng) for _ in names])
    setup = np.repeat(np.array(names, dtype=object), candidates)
    cover_note = None
    if cover is not None:
        rows, cover_note = outside_cover(robot, cover, q, setup, poses)
        q, setup = q[rows], setup[rows]
    at = perturbed_parameters(robot, np.random.default_rng(0))
    setup_index = np.unique(setup, return_inverse=True)[1]
    pick = np.concatenate([np.flatnonzero(setup == n)[:200] for n in names])
    noise_rad = math.radians(orientation_noise_deg)
    free, scales, blocks = information_blocks(robot, q, setup, at, pick, orientation,
                                              noise_mm, noise_rad)
    predictor = Predictor.build(robot, free, scales, q, at=at)
    t1 = time.perf_counter()
    result = design(blocks, setup_index, poses, crit, gram=predictor.gram_workspace)
    t2 = time.perf_counter()
    n_rows = poses * setups

    def indices_of(sel: np.ndarray, of=(blocks, predictor)) -> dict:
        w = np.zeros(len(q))
        w[sel] = 1.0
        return summary(of[0].information(w), n_rows, of[1], noise_mm)

    rand = [indices_of(np.concatenate([rng.choice(np.flatnonzero(setup_index == g), poses,
                                                  replace=False) for g in range(setups)]))
            for _ in range(random_plans)]
    median = {k: float(np.median([r[k] for r in rand])) for k in rand[0]}
    sel = np.sort(result.selection)
    layout = layout_for(robot.n_joints)
    buys = None
    if orientation:  # the same plan's positions alone: their own identifiable set
        free3, scales3, blocks3 = information_blocks(robot, q, setup, at, pick, False,
                                                     noise_mm, noise_rad)
        alone = indices_of(sel, (blocks3, Predictor.build(robot, free3, scales3, q, at=at)))
        buys = {"noise_deg": float(orientation_noise_deg),
                "pred_std_mm": {"with_orientation": indices_of(sel)["pred_std_mm"],
                                "positions_only": alone["pred_std_mm"]},
                "only_with": [layout.names[k] for k in sorted(set(free) - set(free3))],
                "definition": "the plan's predicted 1-sigma workspace position error (mm) "
                              "with its orientations and from its positions alone (each with "
                              "its own identifiable set)"}
    return PointPlan(robot=robot, q=q[sel], setup=setup[sel], criterion=crit,
                     poses_per_setup=poses, free_names=tuple(layout.names[k] for k in free),
                     indices=indices_of(sel), random_indices=median, design=result,
                     noise_mm=noise_mm, candidates=candidates, seed=seed,
                     timing_s={"information": t1 - t0, "design": t2 - t1,
                               "total": time.perf_counter() - t0},
                     robot_file=robot_file, cover=cover_note, orientation=buys)
