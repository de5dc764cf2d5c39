"""Observations: what a row of data measures and which nuisance unknowns it brings.

Every row i of a calibration says that the probe point of the robot, ``p(q_i, theta)``, is at
a target ``c_i`` that depends on a few unknowns of its group (the nuisance); its residual is
``r_i = p(q_i, theta) - c_i(nu_g)`` (mm). Three kinds:

- ``HolePoints``: all touches of a hole are at one unknown point, ``c_i = nu_g`` (3 unknowns
  per hole);
- ``PlatePattern``: the known hole pattern, one unknown pose per placement,
  ``c_i = R(v_g) R0_g a_i + t_g`` with ``a_i`` the seated sphere centre of the touch's hole in
  the plate frame (6 unknowns per placement: the Cayley vector ``v`` about the initial
  rotation ``R0`` and the translation ``t``);
- ``InstrumentPoints``: points measured by an external instrument (laser tracker) in its own
  frame, one unknown instrument pose per set-up, the same form with ``a_i`` the measured point.

Identification, the identifiability analysis, the uncertainty and planning's information all
go through this interface (``targets``, ``target_jacobian``, ``target_ca``, ``directions``,
``eliminate``) and never ask which kind they hold. Each observation holds its own rows
(``group`` sorted), its start values (``nuisance0``, from the nominal model's positions) and
the per-row known points.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, fields, replace
from typing import ClassVar

import casadi as ca
import numpy as np

from optcal.model.transforms import cayley, cayley_apply, cayley_ca, kabsch, rigid_motion_basis

PRISMATIC_REFERENCE_MM = 1.0  # a prismatic joint moving this much within a hole: a length ref


def _indices_of(values: np.ndarray, names: list) -> np.ndarray:
    """The index in ``names`` of each value (N,), by one dictionary."""
    at = {name: k for k, name in enumerate(names)}
    return np.fromiter((at[v] for v in values.tolist()), dtype=int, count=len(values))


def group_rows(group: np.ndarray) -> list[np.ndarray]:
    """The row indices of each group present in ``group`` (N,), in increasing group order:
    one sort, whatever the number of groups."""
    group = np.asarray(group)
    if group.size == 0:
        return []
    order = np.argsort(group, kind="stable")
    cuts = np.flatnonzero(np.diff(group[order])) + 1
    return np.split(order, cuts)


def group_means(values: np.ndarray, group: np.ndarray, count: int) -> np.ndarray:
    """Mean (count, ...) of ``values`` (N, ...) over each group label 0..count-1."""
    sums = np.zeros((count,) + values.shape[1:])
    np.add.at(sums, group, values)
    n = np.bincount(group, minlength=count).astype(float)
    return sums / np.maximum(n, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))


@dataclass(frozen=True)
class Observation(ABC):
    """Rows sharing one kind of nuisance unknowns.

    ``group`` (N,) the group (0..G-1) of each row; ``labels`` (G,) the groups' names for
    people; ``placement`` (N,) the placement of each row; ``nuisance0`` (G, n_local) the start
    values; ``local`` (N, 3) the per-row known points in the group's (rotated) frame, or an
    empty (N, 0) array.
    """

    kind: ClassVar[str]
    n_local: ClassVar[int]  # nuisance unknowns per group
    identity_nuisance: ClassVar[bool]  # the target is the group's own nuisance (Jacobian I)
    length_reference: ClassVar[bool]  # it fixes the overall scale of the robot
    min_rows: ClassVar[int]  # rows a group keeps when outliers are excluded

    group: np.ndarray
    labels: tuple[str, ...]
    placement: np.ndarray
    nuisance0: np.ndarray
    local: np.ndarray

    def __len__(self) -> int:
        return len(self.group)

    @property
    def n_groups(self) -> int:
        return len(self.labels)

    @property
    def n_nuisance(self) -> int:
        return self.n_groups * self.n_local

    @abstractmethod
    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        """Where each row's probe point should be (N, 3) mm, for nuisance (G, n_local)."""

    @abstractmethod
    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        """d target_i / d nuisance of its group, (N, 3, n_local)."""

    @abstractmethod
    def target_ca(self, nu, a):
        """The target of one row as a CasADi expression of its group's nuisance ``nu``
        (n_local) and its known point ``a`` (3, or 0 entries)."""

    @abstractmethod
    def directions(self, targets: np.ndarray) -> np.ndarray:
        """The directions (N, 3, k) in which the group's nuisance moves the targets (N, 3),
        well scaled (for elimination and for planning's information)."""

    def eliminate(self, J: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The Jacobian (N, 3, P) with the nuisance projected out of each group."""
        J = np.asarray(J, dtype=float)
        D = self.directions(targets)
        out = np.empty_like(J)
        for rows in group_rows(self.group):
            G = D[rows].reshape(-1, D.shape[-1])
            U, s, _ = np.linalg.svd(G, full_matrices=False)
            U = U[:, s > 1e-10 * max(s[0], 1.0)]
            Jr = J[rows].reshape(-1, J.shape[-1])
            out[rows] = (Jr - U @ (U.T @ Jr)).reshape(len(rows), 3, -1)
        return out

    def protect(self, excluded: np.ndarray, norms: np.ndarray) -> np.ndarray:
        """``excluded`` (N,) with rows put back so that every group keeps ``min_rows`` rows
        (its best fitting ones, by residual norm)."""
        excluded = np.array(excluded, dtype=bool)
        for g in np.unique(self.group[excluded]):
            rows = np.flatnonzero(self.group == g)
            if np.sum(~excluded[rows]) < self.min_rows:
                excluded[rows[np.argsort(norms[rows])[:self.min_rows]]] = False
        return excluded

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        """Other targets row k might belong to ({hole id: point}), for telling a touch
        recorded under the wrong hole; none by default."""
        return {}

    @abstractmethod
    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        """The targets (N, 3) of the nuisance fitted, group by group, to the probe points
        ``positions`` (N, 3) of a model (least squares, the model fixed): what a model
        predicts for data it did not see. ``fit_rows`` (N,) bool: fit to those rows only
        (default all) and predict every row (NaN where a group has too few of them)."""

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """Whether these rows (joint values q (N, n)) fix the robot's overall scale."""
        return self.length_reference

    def subset(self, rows: np.ndarray) -> Observation:
        """The same observation (same groups, nuisance layout and start) on some rows."""
        rows = np.asarray(rows, dtype=int)
        per_row = {f.name: getattr(self, f.name)[rows] for f in fields(self)
                   if f.name in self._per_row}
        return replace(self, **per_row)

    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local")


# --------------------------------------------------------------------- hole points
@dataclass(frozen=True)
class HolePoints(Observation):
    """Touches of holes, each hole's point unknown (``hole`` (N,) the hole ids)."""

    kind: ClassVar[str] = "hole points"
    n_local: ClassVar[int] = 3
    identity_nuisance: ClassVar[bool] = True
    length_reference: ClassVar[bool] = False
    min_rows: ClassVar[int] = 2

    hole: np.ndarray = None  # type: ignore[assignment]
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "hole")

    @classmethod
    def of(cls, placement, hole, positions: np.ndarray) -> HolePoints:
        """The observation of touches with their placement and hole ids (N,), start points
        the mean of each hole's nominal positions (N, 3)."""
        placement = np.asarray(placement, dtype=object)
        hole = np.asarray(hole, dtype=object)
        keys = list(dict.fromkeys(zip(placement.tolist(), hole.tolist(), strict=True)))
        index = {k: g for g, k in enumerate(keys)}
        group = np.array([index[k] for k in zip(placement.tolist(), hole.tolist(),
                                                strict=True)], dtype=int)
        start = group_means(np.asarray(positions, dtype=float), group, len(keys))
        return cls(group=group, labels=tuple(f"{p}/{h}" for p, h in keys),
                   placement=placement, nuisance0=start, local=np.zeros((len(group), 0)),
                   hole=hole)

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        return np.asarray(nuisance, dtype=float).reshape(-1, 3)[self.group]

    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.eye(3), (len(self), 3, 3))

    def target_ca(self, nu, a):
        return nu

    def directions(self, targets: np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.eye(3), (len(self), 3, 3))

    def eliminate(self, J: np.ndarray, targets: np.ndarray) -> np.ndarray:
        J = np.asarray(J, dtype=float)
        return J - group_means(J, self.group, self.n_groups)[self.group]

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """A prismatic joint moving by more than PRISMATIC_REFERENCE_MM within the touches
        of one hole is a length reference."""
        prismatic = np.flatnonzero(~robot.revolute_mask)
        if prismatic.size == 0 or len(q) == 0:
            return False
        for g in np.unique(self.group):
            rows = self.group == g
            if rows.sum() > 1 and np.any(np.ptp(q[rows][:, prismatic], axis=0)
                                         > PRISMATIC_REFERENCE_MM):
                return True
        return False

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        positions = np.asarray(positions, dtype=float)
        if fit_rows is None:
            return group_means(positions, self.group, self.n_groups)[self.group]
        fit_rows = np.asarray(fit_rows, dtype=bool)
        count = np.bincount(self.group[fit_rows], minlength=self.n_groups)
        sums = np.zeros((self.n_groups, 3))
        np.add.at(sums, self.group[fit_rows], positions[fit_rows])
        with np.errstate(invalid="ignore", divide="ignore"):
            return (sums / count[:, None])[self.group]

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        points = np.asarray(nuisance, dtype=float).reshape(-1, 3)
        out = {}
        for g in np.unique(self.group[self.placement == self.placement[k]]):
            rows = np.flatnonzero(self.group == g)
            out[str(self.hole[rows[0]])] = points[g]
        return out


# --------------------------------------------------------------------- rigid poses
@dataclass(frozen=True)
class RigidPoses(Observation):
    """Rows whose targets are known points ``a_i`` of a rigid frame with an unknown pose per
    group: ``c_i = R(v_g) R0_g a_i + t_g``. ``local`` holds ``R0_g a_i`` (N, 3)."""

    n_local: ClassVar[int] = 6  # v (Cayley, about R0), t (mm)
    identity_nuisance: ClassVar[bool] = False
    length_reference: ClassVar[bool] = True
    min_rows: ClassVar[int] = 3

    R0: np.ndarray = None  # type: ignore[assignment]  # (G, 3, 3)

    @classmethod
    def _fitted(cls, group: np.ndarray, labels, placement, frame_points: np.ndarray,
                world_points: np.ndarray, fallback_R=None, **extra):
        """Start poses: Kabsch of each group's frame points onto the nominal world points
        (or, with fewer than 3 distinct points, ``fallback_R(g)`` and the centroids)."""
        G = len(labels)
        R0 = np.zeros((G, 3, 3))
        start = np.zeros((G, 6))
        local = np.empty_like(frame_points)
        for g, rows in zip(np.unique(group), group_rows(group), strict=True):
            src, dst = frame_points[rows], world_points[rows]
            if len(np.unique(src.round(9), axis=0)) >= 3:
                R, t = kabsch(src, dst)
            else:
                R = np.eye(3) if fallback_R is None else fallback_R(g)
                t = dst.mean(axis=0) - R @ src.mean(axis=0)
            R0[g] = R
            start[g, 3:] = t
            local[rows] = src @ R.T
        return cls(group=group, labels=tuple(labels), placement=np.asarray(placement,
                                                                           dtype=object),
                   nuisance0=start, local=local, R0=R0, **extra)

    def _split(self, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        poses = np.asarray(nuisance, dtype=float).reshape(-1, 6)[self.group]
        return poses[:, :3], poses[:, 3:]

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        poses = np.asarray(nuisance, dtype=float).reshape(-1, 6)
        R = cayley(poses[:, :3])[self.group]  # (N, 3, 3): one rotation per group
        return np.einsum("nij,nj->ni", R, self.local) + poses[self.group, 3:]

    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        v, _ = self._split(nuisance)
        Jv = cayley_apply(v, self.local)[1]
        return np.concatenate([Jv, np.broadcast_to(np.eye(3), Jv.shape)], axis=2)

    def target_ca(self, nu, a):
        return cayley_ca(nu[0:3]) @ a + nu[3:6]

    def directions(self, targets: np.ndarray) -> np.ndarray:
        out = np.empty((len(self), 3, 6))
        for rows in group_rows(self.group):
            out[rows] = rigid_motion_basis(targets[rows])
        return out

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        out = np.full((len(self), 3), np.nan)
        for rows in group_rows(self.group):
            fit = rows if fit_rows is None else rows[np.asarray(fit_rows)[rows]]
            if len(fit) == 0 or (fit_rows is not None and len(fit) < self.min_rows):
                continue
            R, t = kabsch(self.local[fit], positions[fit])
            out[rows] = self.local[rows] @ R.T + t
        return out

    def pose(self, nuisance: np.ndarray, g: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of group g: ``T_world_frame`` for nuisance (G, 6)."""
        poses = np.asarray(nuisance, dtype=float).reshape(-1, 6)
        return cayley(poses[g, :3]) @ self.R0[g], poses[g, 3:].copy()


@dataclass(frozen=True)
class PlatePattern(RigidPoses):
    """Touches of the plate's holes with the known pattern, one unknown plate pose per
    placement. ``hole`` (N,) the hole ids, ``seated`` {hole id: seated centre, plate frame}."""

    kind: ClassVar[str] = "plate pattern"

    hole: np.ndarray = None  # type: ignore[assignment]
    seated: dict = None  # type: ignore[assignment]
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "hole")

    @classmethod
    def of(cls, placement, hole, plate, positions: np.ndarray) -> PlatePattern:
        """From the touches' placement and hole ids (N,), the ``optcal.files.plate.Plate`` and the
        nominal positions (N, 3): start poses by Kabsch of the seated pattern onto each hole's
        mean nominal position (the plate file's rotation for fewer than 3 holes)."""
        placement = np.asarray(placement, dtype=object)
        hole = np.asarray(hole, dtype=object)
        names = list(dict.fromkeys(placement.tolist()))
        group = _indices_of(placement, names)
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        a = np.array([seated[h] for h in hole.tolist()], dtype=float).reshape(-1, 3)
        # one world point per hole: the mean of its touches' nominal positions
        keys = list(zip(placement.tolist(), hole.tolist(), strict=True))
        hole_index = {k: j for j, k in enumerate(dict.fromkeys(keys))}
        hid = np.array([hole_index[k] for k in keys], dtype=int)
        means = group_means(np.asarray(positions, dtype=float), hid, len(hole_index))[hid]

        def plate_rotation(g: int) -> np.ndarray:
            name = names[g]
            if name in plate.placements:
                return plate.placements[name].T_world_plate()[:3, :3]
            return np.eye(3)

        return cls._fitted(group, names, placement, a, means, fallback_R=plate_rotation,
                           hole=hole, seated=seated)

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        R, t = self.pose(nuisance, int(self.group[k]))
        return {h: R @ c + t for h, c in self.seated.items()}


@dataclass(frozen=True)
class InstrumentPoints(RigidPoses):
    """Probe points measured by an external instrument in its own frame (``measured`` (N, 3)
    mm), one unknown instrument pose per set-up (placement)."""

    kind: ClassVar[str] = "instrument points"

    @classmethod
    def of(cls, placement, measured: np.ndarray, positions: np.ndarray) -> InstrumentPoints:
        """From the rows' set-up names (N,), measured points (N, 3) and nominal positions
        (N, 3): start poses by Kabsch of the measured onto the nominal points."""
        placement = np.asarray(placement, dtype=object)
        names = list(dict.fromkeys(placement.tolist()))
        group = _indices_of(placement, names)
        return cls._fitted(group, names, placement, np.asarray(measured, dtype=float),
                           np.asarray(positions, dtype=float))


def stack_targets(observations, nuisance_parts) -> np.ndarray:
    """The targets (N, 3) of several observations, rows in order, for their nuisance
    vectors (one per observation)."""
    return np.concatenate([o.targets(v) for o, v in zip(observations, nuisance_parts,
                                                         strict=True)]) \
        if observations else np.zeros((0, 3))


def target_function(observation: Observation) -> ca.Function:
    """``target(nu, a) -> c`` of one row of ``observation`` as a CasADi Function (SX)."""
    nu = ca.SX.sym("nu", observation.n_local)
    a = ca.SX.sym("a", observation.local.shape[1])
    return ca.Function("target", [nu, a], [observation.target_ca(nu, a)], ["nu", "a"], ["c"])


# --------------------------------------------------------------------- several kinds
@dataclass(frozen=True)
class ObservationSet:
    """Observations over consecutive rows (the first ``len(observations[0])`` rows are the
    first observation's, and so on), and their nuisance unknowns stacked in the same order:
    the bookkeeping every user of several observations shares."""

    observations: tuple[Observation, ...]

    def __iter__(self):
        return iter(self.observations)

    def __len__(self) -> int:
        return len(self.observations)

    @property
    def n_rows(self) -> int:
        return sum(len(o) for o in self.observations)

    @property
    def n_nuisance(self) -> int:
        return sum(o.n_nuisance for o in self.observations)

    @property
    def spans(self) -> tuple[slice, ...]:
        """The rows of each observation."""
        out, start = [], 0
        for o in self.observations:
            out.append(slice(start, start + len(o)))
            start += len(o)
        return tuple(out)

    @property
    def nuisance_spans(self) -> tuple[slice, ...]:
        """Each observation's entries in the stacked nuisance vector."""
        out, start = [], 0
        for o in self.observations:
            out.append(slice(start, start + o.n_nuisance))
            start += o.n_nuisance
        return tuple(out)

    def nuisance0(self) -> np.ndarray:
        """The stacked start values (flat)."""
        return np.concatenate([o.nuisance0.ravel() for o in self.observations]) \
            if self.observations else np.zeros(0)

    def parts(self, nuisance: np.ndarray) -> list[np.ndarray]:
        """The stacked nuisance vector split per observation, each (G, n_local)."""
        nuisance = np.asarray(nuisance, dtype=float)
        return [nuisance[s].reshape(-1, o.n_local)
                for o, s in zip(self.observations, self.nuisance_spans, strict=True)]

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        """Targets (N, 3) of every row for the stacked nuisance vector."""
        parts = self.parts(nuisance)
        if not parts:
            return np.zeros((0, 3))
        return np.concatenate([o.targets(v) for o, v in zip(self.observations, parts,
                                                             strict=True)])

    def eliminate(self, J: np.ndarray, targets: np.ndarray,
                  used: np.ndarray | None = None) -> np.ndarray:
        """The Jacobian (N', 3, P) of the used rows (default all) with every observation's
        nuisance projected out of its groups."""
        out = []
        for o, s in zip(self.observations, self.spans, strict=True):
            keep = np.ones(len(o), dtype=bool) if used is None else np.asarray(used)[s]
            if not keep.any():
                continue
            sub = o.subset(np.flatnonzero(keep))
            out.append(sub.eliminate(J[s][keep], targets[s][keep]))
        if not out:
            return np.zeros((0,) + np.shape(J)[1:])
        return np.concatenate(out)

    def subset(self, rows: np.ndarray) -> ObservationSet:
        """The same observations (same groups and nuisance layout) on a subset of the rows
        (indices in the set's row order, increasing)."""
        rows = np.asarray(rows, dtype=int)
        parts = []
        for o, s in zip(self.observations, self.spans, strict=True):
            mine = rows[(rows >= s.start) & (rows < s.stop)] - s.start
            parts.append(o.subset(mine))
        return ObservationSet(tuple(parts))

    def row_groups(self) -> np.ndarray:
        """A group label (N,) per row, unique across the observations."""
        out, offset = [], 0
        for o in self.observations:
            out.append(o.group + offset)
            offset += o.n_groups
        return np.concatenate(out) if out else np.zeros(0, dtype=int)

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """Whether the rows give a length reference (see ``Observation.fixes_scale``)."""
        return any(o.fixes_scale(robot, q[s])
                   for o, s in zip(self.observations, self.spans, strict=True))
