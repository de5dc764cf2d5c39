"""Touches of the plate's holes with the known hole pattern, one unknown plate pose per
placement: ``c_i = R(v_g) R0_g a_i + t_g`` with ``a_i`` the seated sphere centre of the touch's
hole in the plate frame.

Touches of a face the plate file declares, at a placement whose holes are touched too, move
with the same pose: the sphere centre lies on the face's plane moved out by the sphere's
radius, ``n_i . (p - c_i) = 0`` with ``n_i = R(v_g) R0_g m`` (m the face's normal, plate
frame) and ``a_i`` the foot on that plane of the touch's start point; such a row is measured
along ``n_i`` only (``optcal.observations.base``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from optcal.exceptions import DataError
from optcal.model.transforms import cayley_apply, cayley_ca, kabsch
from optcal.observations.base import group_means, group_rows, indices_of
from optcal.observations.rigid import RigidPoses


def check_plate(meas, rows: np.ndarray, plate) -> None:
    """DataError for a placement or hole of the rows ``rows`` of ``meas`` not in ``plate``."""
    for name in sorted(set(meas.placement[rows].tolist())):
        if name not in plate.placements and meas.has_placement:
            raise DataError(meas.file, f"placement '{name}' is not in the plate file (known: "
                            f"{', '.join(plate.placements)})", column="placement")
    for h in sorted(set(meas.hole[rows].tolist())):
        if h not in plate.holes:
            raise DataError(meas.file, f"hole '{h}' is not in the plate file",
                            column="hole")


@dataclass(frozen=True)
class PlatePattern(RigidPoses):
    """Touches of the plate's holes with the known pattern, one unknown plate pose per
    placement. ``hole`` (N,) the hole ids, ``seated`` {hole id: seated centre, plate frame}."""

    kind: ClassVar[str] = "plate pattern"
    holdout_unit: ClassVar[str] = "placement"
    uses_hole_pattern: ClassVar[bool] = True

    hole: np.ndarray = None  # type: ignore[assignment]
    seated: dict = None  # type: ignore[assignment]
    plane: np.ndarray = None  # type: ignore[assignment]  # face id per row, "" on holes
    face_normal: np.ndarray = None  # type: ignore[assignment]  # R0 m (N, 3), 0 on holes
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "hole", "plane",
                                           "face_normal")

    @classmethod
    def of(cls, placement, hole, plate, positions: np.ndarray, plane=None) -> PlatePattern:
        """From the touches' placement and hole ids (N,), the ``optcal.files.plate.Plate`` and
        the nominal positions (N, 3): start poses by Kabsch of the seated pattern onto each
        hole's mean nominal position (the plate file's rotation for fewer than 3 holes).
        ``plane`` (N,): the declared face of each face touch ("" on touches of holes)."""
        placement = np.asarray(placement, dtype=object)
        hole = np.asarray(hole, dtype=object)
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        plane = (np.array([""] * len(hole), dtype=object) if plane is None
                 else np.asarray(plane, dtype=object))
        face = plane != ""
        names = list(dict.fromkeys(placement.tolist()))
        group = indices_of(placement, names)
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        hr = np.flatnonzero(~face)
        a = np.array([seated[h] for h in hole[hr].tolist()], dtype=float).reshape(-1, 3)
        # one world point per hole: the mean of its touches' nominal positions
        keys = list(zip(placement[hr].tolist(), hole[hr].tolist(), strict=True))
        hole_index = {k: j for j, k in enumerate(dict.fromkeys(keys))}
        hid = np.array([hole_index[k] for k in keys], dtype=int)
        means = group_means(positions[hr], hid, len(hole_index))[hid]

        def plate_rotation(g: int) -> np.ndarray:
            name = names[g]
            if name in plate.placements:
                return plate.placements[name].T_world_plate()[:3, :3]
            return np.eye(3)

        holes = cls._fitted(group[hr], names, placement[hr], a, means,
                            fallback_R=plate_rotation, hole=hole[hr], seated=seated)
        local = np.zeros((len(hole), 3))
        local[hr] = holes.local
        normal = np.zeros((len(hole), 3))
        for k in np.flatnonzero(face):  # the foot of the start point on the face's plane
            g = group[k]
            R0, t0 = holes.R0[g], holes.nuisance0[g, 3:]
            m, d = plate.faces[plane[k]].sphere_plane_plate(plate.sphere_radius)
            x = R0.T @ (positions[k] - t0)
            local[k] = R0 @ (x - (m @ x - d) * m)
            normal[k] = R0 @ m
        return cls(group=group, labels=tuple(names), placement=placement,
                   nuisance0=holes.nuisance0, local=local, R0=holes.R0, hole=hole,
                   seated=seated, plane=plane, face_normal=normal)

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None, plane=None
                ) -> PlatePattern:
        return cls.of(placement, hole, plate, positions, plane)

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The touches of holes, when there is a plate pattern, and the touches of the
        faces it declares at placements whose holes are touched."""
        hole = np.asarray(meas.is_hole, dtype=bool)
        if plate is None:
            return np.zeros_like(hole)
        with_holes = set(meas.placement[hole].tolist())
        face = np.array([bool(f) and f in plate.faces and pl in with_holes
                         for f, pl in zip(meas.plane.tolist(), meas.placement.tolist(),
                                          strict=True)], dtype=bool)
        return hole | face

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        """Every claimed touch (DataError for a placement or hole not in the plate)."""
        check_plate(meas, rows[meas.plane[rows] == ""], plate)
        return rows, cls.of(meas.placement[rows], meas.hole[rows], plate, positions[rows],
                            meas.plane[rows]), []

    # ----------------------------------------------------------------- face touches
    @property
    def is_face(self) -> np.ndarray:
        return np.asarray(self.plane, dtype=object) != ""

    def normals(self, nuisance: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.is_face.any():
            return None
        v, _ = self._split(nuisance)
        n, dn = cayley_apply(v, self.face_normal)
        return n, np.concatenate([dn, np.zeros_like(dn)], axis=2)  # t moves no normal

    def normals_at(self, targets: np.ndarray) -> np.ndarray | None:
        face = self.is_face
        if not face.any():
            return None
        out = np.zeros((len(self), 3))
        for rows in group_rows(self.group):
            if face[rows].any():
                R, _ = kabsch(self.local[rows], targets[rows])
                out[rows] = self.face_normal[rows] @ R.T
        return out

    def residual_dims(self) -> np.ndarray:
        return np.where(self.is_face, 1, 3)

    def row_data(self) -> np.ndarray:
        """Per row: the start point (3), the face normal (3, zero on holes) and 1 on face
        touches (1)."""
        return np.concatenate([self.local, self.face_normal,
                               self.is_face[:, None].astype(float)], axis=1)

    def residual_ca(self, p, nu, a):
        import casadi as ca

        R = cayley_ca(nu[0:3])
        e = p - (R @ a[0:3] + nu[3:6])
        n = R @ a[3:6]
        return e - a[6] * (e - ca.dot(n, e) * n)

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        """The pose fitted to the touches of holes (of ``fit_rows``); face touches get
        their foot on the face's plane in that pose."""
        face = self.is_face
        if not face.any():
            return super().fitted_targets(positions, fit_rows)
        positions = np.asarray(positions, dtype=float)
        out = np.full((len(self), 3), np.nan)
        use = ~face if fit_rows is None else ~face & np.asarray(fit_rows, dtype=bool)
        for rows in group_rows(self.group):
            fit = rows[use[rows]]
            if len(fit) < self.min_rows:
                continue
            R, t = kabsch(self.local[fit], positions[fit])
            out[rows] = self.local[rows] @ R.T + t
            f = rows[face[rows]]
            n = self.face_normal[f] @ R.T
            out[f] = positions[f] - np.einsum("ni,ni->n", n, positions[f] - out[f])[:, None] * n
        return out

    def holdout_groups(self) -> np.ndarray:
        """A placement's touches of holes together; each face at a placement apart (a
        surface)."""
        face = self.is_face
        labels = self.group.copy()
        if face.any():
            keys = list(dict.fromkeys(zip(self.group[face].tolist(),
                                          self.plane[face].tolist(), strict=True)))
            at = {k: self.n_groups + j for j, k in enumerate(keys)}
            labels[face] = [at[k] for k in zip(self.group[face].tolist(),
                                               self.plane[face].tolist(), strict=True)]
        return labels

    def alternatives(self, nuisance: np.ndarray, k: int) -> dict[str, np.ndarray]:
        R, t = self.pose(nuisance, int(self.group[k]))
        return {h: R @ c + t for h, c in self.seated.items()}

    # ----------------------------------------------------------------- live check
    @classmethod
    def live_coarse(cls, plate, placement: str, holes: list[str], centres: np.ndarray
                    ) -> tuple[np.ndarray, list[list[int]], Callable[[np.ndarray], dict]]:
        """Every touch gives the placement's offset ``c - R s_hole`` (R the plate file's
        placement rotation, s the hole's seated point): all the placement's touches are
        compared."""
        R = plate.placements[placement].T_world_plate()[:3, :3]
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate() @ R.T, strict=True))
        offsets = np.asarray(centres, dtype=float) - np.array([seated[h] for h in holes])

        def points(reference: np.ndarray) -> dict[str, np.ndarray]:
            return {h: point + reference for h, point in seated.items()}

        return offsets, [list(range(len(holes)))], points

    @classmethod
    def live_fit_rows(cls, plate, holes: list[str], min_touches: int) -> list[int]:
        """Every touch, once the placement has ``min_touches`` or every plate hole twice."""
        enough = len(holes) >= min_touches or (
            len(holes) >= 3 and all(holes.count(h) >= 2 for h in plate.hole_ids))
        return list(range(len(holes))) if enough else []

    @classmethod
    def live_points(cls, plate, holes: list[str], centres: np.ndarray, keep: np.ndarray
                    ) -> dict[str, np.ndarray]:
        """The plate's seated points rigidly fitted to the touches ``keep`` (all when fewer
        than three are kept)."""
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        source = np.array([seated[h] for h in holes])
        use = keep if keep.sum() >= 3 else np.ones(len(holes), dtype=bool)
        R, t = kabsch(source[use], centres[use])
        return dict(zip(plate.hole_ids, plate.seated_points_plate() @ R.T + t, strict=True))
