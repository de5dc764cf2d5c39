"""Rows whose targets are known points of a rigid frame with an unknown pose per group, the
form the plate pattern and instrument points share: ``c_i = R(v_g) R0_g a_i + t_g`` (6
unknowns per group: the Cayley vector ``v`` about the start rotation ``R0`` and the
translation ``t``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.model.transforms import cayley, cayley_apply, cayley_ca, kabsch, rigid_motion_basis
from optcal.observations.base import Observation, group_rows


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
