"""What every kind of observation is: rows whose probe points should be at targets that depend
on a few unknowns of their group (the nuisance).

Every row i of a calibration says that the probe point of the robot, ``p(q_i, theta)``, is at
a target ``c_i`` that depends on the nuisance ``nu_g`` of its group; its residual is
``r_i = p(q_i, theta) - c_i(nu_g)`` (mm). An ``Observation`` knows, for its kind:

- its residual: ``targets``, ``target_jacobian``, ``target_ca`` (the CasADi form);
- its information: ``directions`` (how the nuisance moves the targets) and ``eliminate``;
- its hold-out grouping: ``holdout_groups`` (the rows held out together, a group named
  ``holdout_unit`` for people) and ``folds_within_groups`` (whether single rows of a group
  are dealt into folds, the group's nuisance fitted to the rest), with ``fitted_targets``
  predicting held-out rows;
- its live check (what capture uses to flag a touch): ``live_coarse``, ``live_fit_rows``,
  ``live_points``, ``live_judged_alone``;
- which data rows it claims (``claims``) and how it is built from them
  (``from_measurements``, ``of_rows``).

Rows may measure along one direction only (a probe resting on a flat face: the sphere centre
is known to lie on a plane): for those ``normals`` gives the unit normal ``n_i`` and the
residual is the part of ``p - c_i`` along it, ``r_i = n_i n_i^T (p - c_i)`` (its norm the
signed distance to the plane through ``c_i``), one degree of freedom instead of three
(``residual_dims``). ``residuals`` and ``linearise`` hold the one formula for both.

Each observation holds its own rows (``group`` sorted), its start values (``nuisance0``, from
the nominal model's positions) and the per-row known points.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import ClassVar

import numpy as np


def indices_of(values: np.ndarray, names: list) -> np.ndarray:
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
    holdout_unit: ClassVar[str]  # what one group is, for people: "hole", "placement", ...
    folds_within_groups: ClassVar[bool] = False  # single rows held out, the group kept
    n_local: ClassVar[int]  # nuisance unknowns per group
    identity_nuisance: ClassVar[bool]  # the target is the group's own nuisance (Jacobian I)
    length_reference: ClassVar[bool]  # it fixes the overall scale of the robot
    min_rows: ClassVar[int]  # rows a group keeps when outliers are excluded
    uses_hole_pattern: ClassVar[bool] = False  # the plate's known hole pattern is fitted
    scale_note: ClassVar[str] = ""  # why these rows fix no length, for the scale's note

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

    # ----------------------------------------------------------------- rows along a normal
    def normals(self, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The unit normal (N, 3) of each row measured along one direction only (zero on
        rows measured in full) and its derivative w.r.t. the group's nuisance (N, 3,
        n_local); None when every row is measured in full."""
        return None

    def normals_at(self, targets: np.ndarray) -> np.ndarray | None:
        """``normals`` (N, 3) at the nuisance whose targets are ``targets`` (N, 3)."""
        return None

    def residual_dims(self) -> np.ndarray:
        """Degrees of freedom (N,) of each row's residual: 3, or 1 along a normal (or an
        orientation's row)."""
        return np.full(len(self), 3)

    def residuals(self, nuisance: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Row residuals (N, 3) mm of the probe points (N, 3): ``p - c``, or its part along
        the row's normal."""
        e = np.asarray(points, dtype=float) - self.targets(nuisance)
        nd = self.normals(nuisance)
        if nd is None:
            return e
        n = nd[0]
        along = np.einsum("ni,ni->n", n, e)[:, None] * n
        return np.where(np.any(n != 0.0, axis=1)[:, None], along, e)

    def linearise(self, nuisance: np.ndarray, points: np.ndarray, Jp: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals (N, 3), their Jacobian w.r.t. whatever moves the probe points given
        theirs ``Jp`` (N, 3, m), and w.r.t. the group's nuisance (N, 3, n_local)."""
        e = np.asarray(points, dtype=float) - self.targets(nuisance)
        Jc = self.target_jacobian(nuisance)
        nd = self.normals(nuisance)
        if nd is None:
            return e, Jp, -Jc
        n, dn = nd
        face = np.any(n != 0.0, axis=1)
        s = np.einsum("ni,ni->n", n, e)
        r = np.where(face[:, None], s[:, None] * n, e)
        Jx = np.where(face[:, None, None],
                      n[:, :, None] * np.einsum("ni,nim->nm", n, Jp)[:, None, :], Jp)
        ds = np.einsum("ni,nik->nk", e, dn) - np.einsum("ni,nik->nk", n, Jc)
        Jn = np.where(face[:, None, None], dn * s[:, None, None]
                      + n[:, :, None] * ds[:, None, :], -Jc)
        return r, Jx, Jn

    def row_data(self) -> np.ndarray:
        """The per-row known values (N, k) the CasADi residual reads (default ``local``)."""
        return self.local

    flange_rows: ClassVar[bool] = False  # some rows' robot side holds a flange vector

    def robot_side_ca(self, p, R_flange, a):
        """The robot side of one row as a CasADi expression (``probe_scale`` times the probe
        point ``p`` (3) plus ``R_flange`` (3 x 3) times its ``flange_offset``, read from its
        ``row_data`` ``a``); the probe point itself by default."""
        return p

    def residual_ca(self, p, nu, a):
        """The residual of one row as a CasADi expression of its probe point ``p`` (3), its
        group's nuisance ``nu`` and its ``row_data`` ``a``."""
        return p - self.target_ca(nu, a)

    def eliminate(self, J: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The Jacobian (N, 3, P) with the nuisance projected out of each group (rows along
        a normal: their parts along it)."""
        J = np.asarray(J, dtype=float)
        D = self.directions(targets)
        n = self.normals_at(targets)
        if n is not None:
            face = np.any(n != 0.0, axis=1)[:, None, None]
            J = np.where(face, n[:, :, None] * np.einsum("ni,nim->nm", n, J)[:, None], J)
            D = np.where(face, n[:, :, None] * np.einsum("ni,nik->nk", n, D)[:, None], D)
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

    def frame_poses(self, nuisance: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(group label, R, t) of every frame the nuisance places in the world (a plate
        placement, an instrument set-up); none for kinds without frames."""
        return []

    @abstractmethod
    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        """The targets (N, 3) of the nuisance fitted, group by group, to the probe points
        ``positions`` (N, 3) of a model (least squares, the model fixed): what a model
        predicts for data it did not see. ``fit_rows`` (N,) bool: fit to those rows only
        (default all) and predict every row (NaN where a group has too few of them)."""

    def probe_scale(self) -> np.ndarray:
        """(N,) how much of the probe point each row's robot side holds (1; a weighted row
        its weight, a direction row 0): the robot side is ``probe_scale_i p(q_i) +
        R_world_flange(q_i) flange_offset_i`` (``optcal.model.kinematics.row_points``)."""
        return np.ones(len(self))

    def flange_offset(self) -> np.ndarray:
        """(N, 3) mm, flange frame: the flange vector each row's robot side adds (0)."""
        return np.zeros((len(self), 3))

    def position_rows(self) -> np.ndarray:
        """(N,) bool: the rows that are probe positions (all; not an orientation's rows)."""
        return np.ones(len(self), dtype=bool)

    def weighted(self, noise_mm: float, noise_rad: float) -> Observation:
        """The observation with its rows weighted for a per-axis position noise (mm) and
        orientation noise (rad) beyond the rows' own sigmas; itself for kinds that weigh
        every row alike."""
        return self

    def instrument_sigmas(self) -> tuple[np.ndarray, np.ndarray]:
        """(position sigma (N,) mm, orientation sigma (N,) rad) of the rows' own sigma
        columns, 0 where none."""
        return np.zeros(len(self)), np.zeros(len(self))

    def rotation_errors_deg(self, positions: np.ndarray, nuisance: np.ndarray,
                            used: np.ndarray | None = None) -> np.ndarray:
        """The orientation error (deg) of each measured orientation, from the rows' robot
        side ``positions`` (N, 3) and the nuisance; none for kinds without."""
        return np.zeros(0)

    def rotation_sigmas(self, used: np.ndarray | None = None) -> np.ndarray:
        """The rows' own orientation sigma (rad) of each ``rotation_errors_deg``; none."""
        return np.zeros(0)

    def target_rotation(self, nuisance: np.ndarray, g: int) -> np.ndarray:
        """The target frame's rotation relative to the flange fitted with group g (kinds
        that measure orientation)."""
        raise NotImplementedError(f"{self.kind} measures no orientation")

    def fixes_scale(self, robot, q: np.ndarray) -> bool:
        """Whether these rows (joint values q (N, n)) fix the robot's overall scale."""
        return self.length_reference

    def subset(self, rows: np.ndarray) -> Observation:
        """The same observation (same groups, nuisance layout and start) on some rows."""
        rows = np.asarray(rows, dtype=int)
        per_row = {f.name: getattr(self, f.name)[rows] for f in fields(self)
                   if f.name in self._per_row}
        return replace(self, **per_row)

    # ----------------------------------------------------------------- which rows, built how
    @classmethod
    @abstractmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """Which rows (bool (N,)) of ``meas`` (an ``optcal.files.measurements.Measurements``)
        are of this kind, with ``plate`` (an ``optcal.files.plate.Plate``) or without (None);
        the kinds claim disjoint rows."""

    @classmethod
    @abstractmethod
    def from_measurements(cls, robot, meas, rows: np.ndarray, plate, positions: np.ndarray
                          ) -> tuple[np.ndarray, Observation | None, list[dict]]:
        """(rows kept, the observation of them or None, the groups dropped with their
        reason) from the claimed ``rows`` of ``meas`` (an
        ``optcal.files.measurements.Measurements``), ``positions`` (N, 3) the nominal probe
        points of every data row. DataError for rows the kind cannot use."""

    @classmethod
    @abstractmethod
    def of_rows(cls, *, placement, positions: np.ndarray, hole=None, point=None, plate=None
                ) -> Observation:
        """The observation of rows (placement (N,), nominal positions (N, 3) as the start,
        and what the kind reads of hole (N,), measured point (N, 3), plate)."""

    # ----------------------------------------------------------------- hold-out
    def holdout_groups(self) -> np.ndarray:
        """The label (N,) of the rows held out together (one ``holdout_unit`` each): a
        group, whose nuisance a fit without it cannot know, predicted by the nuisance fitted
        to a model's points (``fitted_targets``)."""
        return self.group

    # ----------------------------------------------------------------- live check
    @classmethod
    def live_coarse(cls, plate, placement: str, holes: list[str], centres: np.ndarray
                    ) -> tuple[np.ndarray, list[list[int]], Callable[[np.ndarray], dict]]:
        """The coarse check of one placement's touches (holes (N,), sphere centres (N, 3)
        on a model a few mm off): per-touch offsets (N, 3) that agree among the touches of
        each comparison group (lists of indices), and the points of every hole given a
        touch's reference offset (for telling the wrong hole)."""
        raise NotImplementedError(f"capture does not record {cls.kind}")

    @classmethod
    def live_fit_rows(cls, plate, holes: list[str], min_touches: int) -> list[int]:
        """The touches (indices into ``holes``, one placement's) a quick fit takes: none
        until the placement has ``min_touches`` touches or every hole touched twice."""
        raise NotImplementedError(f"capture does not record {cls.kind}")

    @classmethod
    def live_points(cls, plate, holes: list[str], centres: np.ndarray, keep: np.ndarray
                    ) -> dict[str, np.ndarray]:
        """Each hole's point {hole id: (3,)} mm fitted to one placement's sphere centres
        (N, 3) on a calibrated model, from the touches ``keep`` (bool (N,))."""
        raise NotImplementedError(f"capture does not record {cls.kind}")

    @classmethod
    def live_judged_alone(cls, touches_of_hole: int, first: bool) -> bool:
        """Whether a touch off its hole's point can be told from the hole's other touches
        (``touches_of_hole`` of them at its placement, itself included; ``first``: it is
        the earliest)."""
        return True

    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local")


