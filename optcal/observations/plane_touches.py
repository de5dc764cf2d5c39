"""Touches of a flat face whose plane is unknown: the probe's sphere rests on a table, a
wall, a fixture's side, and every touch of one plane id at one placement puts the sphere
centre on one plane (3 unknowns per plane: two tilts of the normal and the offset).

The plane of group g is ``n . (c - o_g) = delta`` with ``n = R_g [a, b, 1] / |[a, b, 1]|``
(``R_g`` the start frame, its third column the start normal, ``o_g`` the start centroid) and
nuisance ``(a, b, delta)`` (rad-like, rad-like, mm). Each row is measured along the normal
only: its residual is ``n n^T (p - c_i)`` (``optcal.observations.base``), with the target
``c_i`` the foot on the plane of the row's start point.

A plane touched at several configurations does not fix a length scale: scaling the robot
about its base maps planes onto planes (``length_reference`` False).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.observations.base import Observation, group_rows

MIN_PLANE_TOUCHES = 4  # three touches only define the plane: a fourth carries information


def best_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid (3,), frame (3, 3) with columns two in-plane directions and the unit
    normal, det +1, singular values (3,)) of the least-squares plane of points (k, 3)."""
    points = np.asarray(points, dtype=float)
    o = points.mean(axis=0)
    _, s, Vt = np.linalg.svd(points - o, full_matrices=True)
    R = Vt.T.copy()
    if np.linalg.det(R) < 0:
        R[:, 1] *= -1.0
    return o, R, np.pad(s, (0, 3 - len(s)))


def flatness(points: np.ndarray) -> float:
    """RMS distance (mm) of points (k, 3) to their best plane (0 for fewer than 4)."""
    points = np.asarray(points, dtype=float)
    if len(points) < 4:
        return 0.0
    o, R, _ = best_plane(points)
    return float(np.sqrt(np.mean(((points - o) @ R[:, 2]) ** 2)))


@dataclass(frozen=True)
class PlaneTouches(Observation):
    """Touches of unknown planes (``plane`` (N,) the ids); ``local`` (N, 3) holds each
    row's start point (its nominal probe point), ``frame`` (G, 3, 3) and ``origin`` (G, 3)
    each plane's start frame and centroid."""

    kind: ClassVar[str] = "plane touches"
    holdout_unit: ClassVar[str] = "surface"
    n_local: ClassVar[int] = 3  # a, b (normal tilts), delta (mm)
    identity_nuisance: ClassVar[bool] = False
    length_reference: ClassVar[bool] = False
    min_rows: ClassVar[int] = MIN_PLANE_TOUCHES
    scale_note: ClassVar[str] = " (touches of unknown planes fix no length)"

    plane: np.ndarray = None  # type: ignore[assignment]
    frame: np.ndarray = None  # type: ignore[assignment]
    origin: np.ndarray = None  # type: ignore[assignment]
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "plane")

    # ----------------------------------------------------------------- building
    @classmethod
    def of(cls, placement, plane, positions: np.ndarray) -> PlaneTouches:
        """From the touches' placement and plane ids (N,) and their nominal probe points
        (N, 3): each plane starts as the best plane of its touches' nominal points."""
        placement = np.asarray(placement, dtype=object)
        plane = np.asarray(plane, dtype=object)
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        keys = list(dict.fromkeys(zip(placement.tolist(), plane.tolist(), strict=True)))
        index = {k: g for g, k in enumerate(keys)}
        group = np.array([index[k] for k in zip(placement.tolist(), plane.tolist(),
                                                strict=True)], dtype=int)
        frame, origin = np.zeros((len(keys), 3, 3)), np.zeros((len(keys), 3))
        for g, rows in zip(range(len(keys)), group_rows(group), strict=False):
            origin[g], frame[g], _ = best_plane(positions[rows])
        return cls(group=group, labels=tuple(f"{p}/{f}" for p, f in keys),
                   placement=placement, nuisance0=np.zeros((len(keys), 3)),
                   local=positions.copy(), plane=plane, frame=frame, origin=origin)

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None, plane=None
                ) -> PlaneTouches:
        return cls.of(placement, hole if plane is None else plane, positions)

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The plane touches (those of a declared face the plate pattern takes first)."""
        return np.asarray(meas.is_plane, dtype=bool).copy()

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        """The touches of planes touched at least ``MIN_PLANE_TOUCHES`` times at a
        placement: three only define the plane."""
        claimed = np.zeros(len(meas), dtype=bool)
        claimed[rows] = True
        keep, dropped = [], []
        for placement, plane, idx in meas.plane_groups():
            idx = idx[claimed[idx]]
            if 0 < len(idx) < MIN_PLANE_TOUCHES:
                dropped.append({"placement": placement, "hole": plane, "what": f"plane {plane}",
                                "reason": f"touched {len(idx)} times (a plane needs "
                                          f"{MIN_PLANE_TOUCHES} to tell anything)"})
                continue
            keep.append(idx)
        if not keep:
            return np.zeros(0, dtype=int), None, dropped
        kept = np.sort(np.concatenate(keep))
        return kept, cls.of(meas.placement[kept], meas.plane[kept], positions[kept]), dropped

    # ----------------------------------------------------------------- the planes
    def _normal(self, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit normals (G, 3) and their derivatives (G, 3, 3) w.r.t. (a, b, delta)."""
        nu = np.asarray(nuisance, dtype=float).reshape(-1, 3)
        w = np.stack([nu[:, 0], nu[:, 1], np.ones(len(nu))], axis=1)
        norm = np.linalg.norm(w, axis=1)
        u = w / norm[:, None]
        # d u / d (a, b): (I - u u^T) e_k / |w|
        du = (np.eye(3)[None, :, :2] - u[:, :, None] * u[:, None, :2]) / norm[:, None, None]
        n = np.einsum("gij,gj->gi", self.frame, u)
        dn = np.zeros((len(nu), 3, 3))
        dn[:, :, :2] = np.einsum("gij,gjk->gik", self.frame, du)
        return n, dn

    def normals(self, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n, dn = self._normal(nuisance)
        return n[self.group], dn[self.group]

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        n, _ = self._normal(nuisance)
        delta = np.asarray(nuisance, dtype=float).reshape(-1, 3)[self.group, 2]
        ng = n[self.group]
        u = np.einsum("ni,ni->n", ng, self.local - self.origin[self.group]) - delta
        return self.local - u[:, None] * ng

    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        n, dn = self.normals(nuisance)
        delta = np.asarray(nuisance, dtype=float).reshape(-1, 3)[self.group, 2]
        lever = self.local - self.origin[self.group]
        u = np.einsum("ni,ni->n", n, lever) - delta
        du = np.einsum("ni,nik->nk", lever, dn)
        du[:, 2] = -1.0
        return -dn * u[:, None, None] - n[:, :, None] * du[:, None, :]

    def target_ca(self, nu, a):
        raise NotImplementedError("plane touches have a residual, not a target (residual_ca)")

    def row_data(self) -> np.ndarray:
        """Per row: the start frame's columns (9) and centroid (3) of its plane."""
        F = self.frame.transpose(0, 2, 1).reshape(-1, 9)[self.group]
        return np.concatenate([F, self.origin[self.group]], axis=1)

    def residual_ca(self, p, nu, a):
        import casadi as ca

        w = ca.vertcat(nu[0], nu[1], 1)
        n = (a[0:3] * w[0] + a[3:6] * w[1] + a[6:9] * w[2]) / ca.norm_2(w)
        return (ca.dot(n, p - a[9:12]) - nu[2]) * n

    def residual_dims(self) -> np.ndarray:
        return np.ones(len(self), dtype=int)

    # ----------------------------------------------------------------- information
    def normals_at(self, targets: np.ndarray) -> np.ndarray:
        out = np.zeros((len(self), 3))
        for rows in group_rows(self.group):
            _, R, _ = best_plane(targets[rows])
            n = R[:, 2]
            out[rows] = n if n @ self.frame[self.group[rows[0]], :, 2] >= 0 else -n
        return out

    def directions(self, targets: np.ndarray) -> np.ndarray:
        """Along each row's normal: the plane's two tilts about its touches' centroid (mm
        per rad at the lever) and its offset."""
        out = np.zeros((len(self), 3, 3))
        for rows in group_rows(self.group):
            o, R, _ = best_plane(targets[rows])
            lever = targets[rows] - o
            scalar = np.stack([lever @ R[:, 0], lever @ R[:, 1], np.ones(len(rows))], axis=1)
            out[rows] = R[:, 2][None, :, None] * scalar[:, None, :]
        return out

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        """Each row's foot on the best plane of its group's probe points ``positions`` (of
        the ``fit_rows`` among them)."""
        positions = np.asarray(positions, dtype=float)
        out = np.full((len(self), 3), np.nan)
        for rows in group_rows(self.group):
            fit = rows if fit_rows is None else rows[np.asarray(fit_rows)[rows]]
            if len(fit) < 3:
                continue
            o, R, _ = best_plane(positions[fit])
            n = R[:, 2]
            out[rows] = positions[rows] - ((positions[rows] - o) @ n)[:, None] * n
        return out
