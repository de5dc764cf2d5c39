"""6D poses measured by an external instrument (a laser tracker's 6D probe, a camera's
marker): the target frame's position and orientation in the instrument's frame, one unknown
instrument pose per set-up and the target frame's unknown rotation relative to the flange,
one for the tool (the target is fixed on the flange), shared by every set-up.

Each 6D row gives one position row, ``w_i (p(q_i) - (R(v) R0 a_i + t))``, and three
orientation rows, ``L_i (R_world_flange(q_i) e_k - R(v) B_i R(-u) e_k)`` for the flange axes
e_k (k = x, y, z), with ``B_i = R0 R_measured_i W0^T`` and the target-to-flange rotation
``W = R(u) W0`` (``R`` the Cayley rotation, ``u`` its 3 unknowns). The three orientation rows
of a row sum to ``2 L_i^2 |omega_i|^2`` (omega the rotation error, rad), so ``L_i =
lambda_i / sqrt(2)`` weighs an orientation error of ``1 / lambda_i`` rad like 1 mm of
position: ``lambda`` (mm per rad) is the ratio of the position and orientation sigmas, from
the rows' sigma columns and the noise they do not explain, estimated from the residuals
(``optcal.identify.orientation``). Rows of a
set-up without an orientation are position rows only. The unknowns (v, t) belong to each
set-up, u to them all: the rows form one group whose nuisance is ``(v_0, t_0, ..., v_S-1,
t_S-1, u)``, 6 S + 3 values."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from optcal.model.transforms import cayley, cayley_apply, kabsch, rotation_vector, skew
from optcal.observations.base import indices_of
from optcal.observations.instrument_points import InstrumentPoints, oriented_setups
from optcal.observations.rigid import RigidPoses

AXES = np.eye(3)
START_NOISE = (0.1, math.radians(0.01))  # mm, rad per axis before they are estimated


def project_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) nearest to M (3, 3) (chordal mean of summed rotations)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def rotation_residual_deg(R_model: np.ndarray, R_measured: np.ndarray) -> np.ndarray:
    """Angles (N,) deg between rotations (N, 3, 3) (accurate near 0)."""
    relative = np.einsum("nji,njk->nik", R_model, R_measured)
    return np.degrees(np.linalg.norm(rotation_vector(relative), axis=1))


@dataclass(frozen=True)
class InstrumentPoses(RigidPoses):
    """6D rows of an instrument: per row ``axis`` (-1 a position row, 0..2 the flange axis of
    an orientation row), ``weight`` (a position row's, 0 on orientation rows), ``lever``
    (mm, an orientation row's L, 0 on position rows), ``B`` (N, 3, 3) (identity on position
    rows), ``measured`` (N, 3, 3) the measured rotation, ``sigma`` (N, 6) the rows' sigma
    columns (mm, deg; NaN where not given), ``source`` (N,) the 6D row each comes from
    (0..), ``setup`` (N,) its set-up (0..S-1, named by ``setups``); ``R0`` (S, 3, 3) the
    set-ups' start rotations, ``W0`` (3, 3) the start target-to-flange rotation and
    ``noise`` (mm, rad) the per-axis sigmas beyond the rows' own that weight them. All
    rows are one group (the shared target rotation couples the set-ups)."""

    kind: ClassVar[str] = "instrument poses"
    holdout_unit: ClassVar[str] = "set-up"
    folds_within_groups: ClassVar[bool] = True

    axis: np.ndarray = None  # type: ignore[assignment]
    weight: np.ndarray = None  # type: ignore[assignment]
    lever: np.ndarray = None  # type: ignore[assignment]
    B: np.ndarray = None  # type: ignore[assignment]
    measured: np.ndarray = None  # type: ignore[assignment]
    sigma: np.ndarray = None  # type: ignore[assignment]
    source: np.ndarray = None  # type: ignore[assignment]
    W0: np.ndarray = None  # type: ignore[assignment]
    setup: np.ndarray = None  # type: ignore[assignment]
    setups: tuple[str, ...] = ()
    noise: tuple[float, float] = START_NOISE
    _per_row: ClassVar[tuple[str, ...]] = ("group", "placement", "local", "axis", "weight",
                                           "lever", "B", "measured", "sigma", "source",
                                           "setup")

    @property
    def n_local(self) -> int:  # type: ignore[override]
        """v (Cayley, about R0), t (mm) per set-up, then u (Cayley, about W0)."""
        return 6 * len(self.setups) + 3

    # ----------------------------------------------------------------- building
    @classmethod
    def of(cls, placement, measured_point: np.ndarray, measured_rotation: np.ndarray,
           positions: np.ndarray, flange_rotation: np.ndarray, sigma: np.ndarray | None = None,
           noise: tuple[float, float] = START_NOISE) -> InstrumentPoses:
        """From the 6D rows' set-up names (M,), measured points (M, 3) mm and rotations
        (M, 3, 3) (NaN: a row without orientation), the nominal probe points (M, 3) and
        flange rotations (M, 3, 3) (the start), the sigma columns (M, 6)."""
        placement = np.asarray(placement, dtype=object)
        M = len(placement)
        sigma = np.full((M, 6), np.nan) if sigma is None else np.asarray(sigma, dtype=float)
        has = np.all(np.isfinite(measured_rotation), axis=(1, 2))
        names = list(dict.fromkeys(placement.tolist()))
        group6 = indices_of(placement, names)
        base = InstrumentPoints._fitted(group6, names, placement,
                                        np.asarray(measured_point, dtype=float),
                                        np.asarray(positions, dtype=float))
        R0 = base.R0
        rows = np.flatnonzero(has)
        acc = np.einsum("nji,njk,nkl->il", measured_rotation[rows], R0[group6[rows]]
                        .transpose(0, 2, 1), flange_rotation[rows]) if rows.size else np.eye(3)
        W0 = project_rotation(acc).T  # W^T = R_meas^T R0^T R_flange, over every set-up
        # the rows: one position row per 6D row, then three orientation rows per orientation
        src = np.concatenate([np.arange(M), np.repeat(np.flatnonzero(has), 3)])
        axis = np.concatenate([np.full(M, -1), np.tile(np.arange(3), int(has.sum()))])
        order = np.lexsort((axis, src))
        src, axis = src[order], axis[order]
        rot = np.where(has[:, None, None], measured_rotation, np.eye(3))
        B = np.where((axis >= 0)[:, None, None],
                     np.einsum("nij,njk,lk->nil", R0[group6[src]], rot[src], W0), np.eye(3))
        local = np.where((axis < 0)[:, None], base.local[src], 0.0)
        start = np.concatenate([base.nuisance0.ravel(), np.zeros(3)])[None, :]
        out = cls(group=np.zeros(len(src), dtype=int), labels=(", ".join(map(str, names)),),
                  placement=placement[src], nuisance0=start, local=local, R0=R0, axis=axis,
                  weight=np.ones(len(src)), lever=np.zeros(len(src)), B=B,
                  measured=rot[src], sigma=sigma[src], source=src, W0=W0,
                  setup=group6[src], setups=tuple(map(str, names)))
        return out.weighted(*noise)

    def weighted(self, noise_mm: float, noise_rad: float) -> InstrumentPoses:
        """The same rows weighted by their sigmas: a row's position sigma ``sqrt(s_i^2 +
        noise_mm^2)`` and orientation sigma ``sqrt(s_r_i^2 + noise_rad^2)``, ``s`` the RMS of
        its sigma columns (0 where not given) and the noise what the instrument's sigmas do
        not explain (the model's own error; estimated from the residuals by
        ``optcal.identify.orientation``). A position row's weight is ``ref / sigma_i``, an
        orientation row's lever ``ref / sigma_r_i / sqrt(2)``, ``ref`` the median position
        sigma (so that residuals stay about mm)."""
        pos_rows, ori_rows = self.axis < 0, self.axis >= 0
        s_pos, s_rot = self.instrument_sigmas()
        sigma_p = np.sqrt(s_pos ** 2 + float(noise_mm) ** 2)
        sigma_r = np.sqrt(s_rot ** 2 + float(noise_rad) ** 2)
        ref = float(np.median(sigma_p[pos_rows])) if pos_rows.any() else float(noise_mm)
        weight = np.where(pos_rows, ref / np.where(pos_rows, sigma_p, 1.0), 0.0)
        lever = np.where(ori_rows, ref / np.where(ori_rows, sigma_r, 1.0) / math.sqrt(2.0),
                         0.0)
        return replace(self, weight=weight, lever=lever,
                       noise=(float(noise_mm), float(noise_rad)))

    def instrument_sigmas(self) -> tuple[np.ndarray, np.ndarray]:
        """(position sigma (N,) mm, orientation sigma (N,) rad) of each row's sigma columns
        (RMS over the axes, 0 where not given)."""
        s_pos = np.nan_to_num(np.sqrt(np.mean(self.sigma[:, :3] ** 2, axis=1)))
        s_rot = np.nan_to_num(np.radians(np.sqrt(np.mean(self.sigma[:, 3:] ** 2, axis=1))))
        return s_pos, s_rot

    @classmethod
    def of_rows(cls, *, placement, positions, hole=None, point=None, plate=None
                ) -> InstrumentPoses:
        """Positions only (no orientation): the rows as 6D rows of a set-up without
        orientations."""
        n = len(np.asarray(placement))
        return cls.of(placement, point, np.full((n, 3, 3), np.nan), positions,
                      np.broadcast_to(np.eye(3), (n, 3, 3)))

    @classmethod
    def claims(cls, meas, plate) -> np.ndarray:
        """The point rows of the set-ups where some row carries an orientation."""
        return oriented_setups(meas)

    @classmethod
    def from_measurements(cls, robot, meas, rows, plate, positions):
        from optcal.model.joint_terms import effective_joints
        from optcal.model.kinematics import model_for

        q = effective_joints(robot, meas.q[rows])
        flange = model_for(robot).pose(q, robot.parameters())[:, :3, :3]
        obs = cls.of(meas.placement[rows], meas.point[rows], meas.rotation[rows],
                     positions[rows], flange, meas.sigma[rows])
        return np.asarray(rows)[obs.source], obs, []

    # ----------------------------------------------------------------- the rows' robot side
    def probe_scale(self) -> np.ndarray:
        return self.weight

    def flange_offset(self) -> np.ndarray:
        return AXES[np.maximum(self.axis, 0)] * self.lever[:, None]

    def position_rows(self) -> np.ndarray:
        return self.axis < 0

    def residual_dims(self) -> np.ndarray:
        return np.where(self.axis < 0, 3, 1)

    # ----------------------------------------------------------------- residual
    def _parts(self, nuisance: np.ndarray):
        nu = np.asarray(nuisance, dtype=float).reshape(-1)
        poses = nu[:-3].reshape(-1, 6)[self.setup]
        return poses[:, :3], poses[:, 3:], np.broadcast_to(nu[-3:], (len(self), 3))

    def _spread(self, J9: np.ndarray) -> np.ndarray:
        """(N, 3, n_local) from per-row columns (N, 3, 9): (v, t) into the row's set-up's
        six, u into the last three."""
        out = np.zeros(J9.shape[:2] + (self.n_local,))
        for s in np.unique(self.setup):
            rows = self.setup == s
            out[rows, :, 6 * s:6 * s + 6] = J9[rows, :, :6]
        out[:, :, -3:] = J9[:, :, 6:]
        return out

    def targets(self, nuisance: np.ndarray) -> np.ndarray:
        v, t, u = self._parts(nuisance)
        pos = self.weight[:, None] * (cayley_apply(v, self.local)[0] + t)
        e = AXES[np.maximum(self.axis, 0)]
        inner = cayley_apply(-u, e)[0]  # R(-u) e_k
        y = np.einsum("nij,nj->ni", self.B, inner)
        ori = self.lever[:, None] * cayley_apply(v, y)[0]
        return np.where((self.axis < 0)[:, None], pos, ori)

    def target_jacobian(self, nuisance: np.ndarray) -> np.ndarray:
        v, _, u = self._parts(nuisance)
        N = len(self)
        J = np.zeros((N, 3, 9))
        pos = self.axis < 0
        w = self.weight[:, None, None]
        J[:, :, 0:3] = np.where(pos[:, None, None], w * cayley_apply(v, self.local)[1], 0.0)
        J[:, :, 3:6] = np.where(pos[:, None, None], w * np.eye(3), 0.0)
        e = AXES[np.maximum(self.axis, 0)]
        inner, d_inner = cayley_apply(-u, e)
        y = np.einsum("nij,nj->ni", self.B, inner)
        Ry = cayley(v)
        L = self.lever[:, None, None]
        J_v = L * cayley_apply(v, y)[1]
        J_u = -L * np.einsum("nij,njk,nkl->nil", Ry, self.B, d_inner)
        J[:, :, 0:3] += np.where(pos[:, None, None], 0.0, J_v)
        J[:, :, 6:9] = np.where(pos[:, None, None], 0.0, J_u)
        return self._spread(J)

    flange_rows: ClassVar[bool] = True

    def row_data(self) -> np.ndarray:
        """Per row (N, 17 + S): local point (3), weight, lever, flange axis e_k (3), B (9,
        row-major), the set-up one-hot (S)."""
        e = AXES[np.maximum(self.axis, 0)]
        onehot = np.eye(len(self.setups))[self.setup]
        return np.column_stack([self.local, self.weight, self.lever, e,
                                self.B.reshape(-1, 9), onehot])

    def _ca_parts(self, nu, a):
        import casadi as ca

        S = len(self.setups)
        pose = sum((a[17 + s] * nu[6 * s:6 * s + 6] for s in range(S)), ca.SX.zeros(6))
        return pose[0:3], pose[3:6], nu[6 * S:6 * S + 3]

    def target_ca(self, nu, a):
        import casadi as ca

        from optcal.model.transforms import cayley_ca

        v, t, u = self._ca_parts(nu, a)
        B = ca.reshape(a[8:17], 3, 3).T  # row-major
        Rv = cayley_ca(v)
        return a[3] * (Rv @ a[0:3] + t) + a[4] * (Rv @ (B @ (cayley_ca(-u) @ a[5:8])))

    def robot_side_ca(self, p, R_flange, a):
        return a[3] * p + R_flange @ (a[4] * a[5:8])

    def directions(self, targets: np.ndarray) -> np.ndarray:
        """Translation and rotation of each set-up's world about its position rows'
        centroid for every row, and the target rotation's directions of the orientation
        rows (shared by the set-ups)."""
        out = np.zeros((len(self), 3, 9))
        pos = self.axis < 0
        e = AXES[np.maximum(self.axis, 0)]
        for s in np.unique(self.setup):
            rows = np.flatnonzero(self.setup == s)
            p = rows[pos[rows]]
            centre = targets[p].mean(axis=0) if p.size else np.zeros(3)
            out[p, :, 0:3] = np.eye(3)
            out[p, :, 3:6] = -skew(targets[p] - centre)
            o = rows[~pos[rows]]
            out[o, :, 3:6] = -skew(targets[o])
            out[o, :, 6:9] = -self.lever[o, None, None] * np.einsum(
                "nij,njk->nik", self.B[o], -skew(e[o]))
        return self._spread(out)

    def protect(self, excluded: np.ndarray, norms: np.ndarray) -> np.ndarray:
        """``excluded`` (N,) with rows put back so that every set-up keeps ``min_rows``
        position rows (its best fitting ones)."""
        excluded = np.array(excluded, dtype=bool)
        pos = self.axis < 0
        for s in np.unique(self.setup[excluded]):
            rows = np.flatnonzero((self.setup == s) & pos)
            if np.sum(~excluded[rows]) < self.min_rows:
                excluded[rows[np.argsort(norms[rows])[:self.min_rows]]] = False
        return excluded

    def holdout_groups(self) -> np.ndarray:
        """The set-up of each row: a set-up is held out whole."""
        return self.setup

    def fitted_targets(self, positions: np.ndarray, fit_rows: np.ndarray | None = None
                       ) -> np.ndarray:
        """Each set-up's pose fitted to its position rows (Kabsch), then the shared target
        rotation to every set-up's orientation rows (Procrustes)."""
        out = np.full((len(self), 3), np.nan)
        pos = self.axis < 0
        e = AXES[np.maximum(self.axis, 0)]
        fit_all = np.ones(len(self), bool) if fit_rows is None else np.asarray(fit_rows)
        R_of, acc = {}, np.zeros((3, 3))
        for s in np.unique(self.setup):
            rows = np.flatnonzero(self.setup == s)
            fit = rows[fit_all[rows]]
            fp = fit[pos[fit]]
            if len(fp) < self.min_rows:
                continue
            w = self.weight[fp, None]
            R, t = kabsch(self.local[fp], positions[fp] / w)
            R_of[s] = R
            p_rows = rows[pos[rows]]
            out[p_rows] = self.weight[p_rows, None] * (self.local[p_rows] @ R.T + t)
            fo = fit[~pos[fit]]
            # L R B C e = position  ->  C = argmin sum |R B C e - position / L|^2
            target_dirs = np.einsum("nji,kj,nk->ni", self.B[fo], R,
                                    positions[fo] / self.lever[fo, None])  # B^T R^T P / L
            acc += np.einsum("ni,nj->ij", target_dirs, e[fo])
        if not np.any(acc):
            return out
        C = project_rotation(acc)
        for s, R in R_of.items():
            o_rows = np.flatnonzero((self.setup == s) & ~pos)
            out[o_rows] = self.lever[o_rows, None] * np.einsum(
                "ij,njk,kl,nl->ni", R, self.B[o_rows], C, e[o_rows])
        return out

    def _whole_orientations(self, used: np.ndarray | None) -> np.ndarray:
        """(N,) bool: the orientation rows of the 6D rows whose three are all used."""
        ori = self.axis >= 0
        if used is None:
            return ori
        ori = ori & np.asarray(used, dtype=bool)
        count = np.bincount(self.source[ori], minlength=int(self.source.max()) + 1)
        return ori & (count[self.source] == 3)

    def rotation_sigmas(self, used: np.ndarray | None = None) -> np.ndarray:
        """The rows' own orientation sigma (rad, 0 where none) of each error
        ``rotation_errors_deg`` gives, in its order."""
        return self.instrument_sigmas()[1][self._whole_orientations(used)][::3]

    # ----------------------------------------------------------------- the frames
    def frame_poses(self, nuisance: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return [(name, *self.pose(nuisance, g)) for g, name in enumerate(self.setups)]

    def pose(self, nuisance: np.ndarray, g: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of set-up g: ``T_world_instrument`` for the nuisance (1, n_local)."""
        nu = np.asarray(nuisance, dtype=float).reshape(-1)
        return cayley(nu[6 * g:6 * g + 3]) @ self.R0[g], nu[6 * g + 3:6 * g + 6].copy()

    def target_rotation(self, nuisance: np.ndarray, g: int = 0) -> np.ndarray:
        """The target frame's rotation relative to the flange (3, 3), one for every set-up:
        ``R_flange_target = R(u) W0``."""
        return cayley(np.asarray(nuisance, dtype=float).reshape(-1)[-3:]) @ self.W0

    # ----------------------------------------------------------------- for people
    def rotation_errors_deg(self, positions: np.ndarray, nuisance: np.ndarray,
                            used: np.ndarray | None = None) -> np.ndarray:
        """The orientation error (deg) of each 6D row with an orientation whose three rows
        are used (``used`` (N,) bool, default all), (K,) in the order of ``source``, from
        the rows' robot side ``positions`` (N, 3) and the nuisance (1, n_local)."""
        ori = self._whole_orientations(used)
        if not ori.any():
            return np.zeros(0)
        lever = self.lever[ori].reshape(-1, 3)[:, :, None]
        model = positions[ori].reshape(-1, 3, 3) / lever  # rows: the flange axes' images
        target = self.targets(nuisance)[ori].reshape(-1, 3, 3) / lever
        return rotation_residual_deg(np.transpose(model, (0, 2, 1)),
                                     np.transpose(target, (0, 2, 1)))
