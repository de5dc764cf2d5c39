"""Inverse kinematics: batched damped Newton (Levenberg-Marquardt) with joint limits.

Targets are the sphere centre (world, mm) and, optionally, the flange orientation
``R_world_flange``. Orientation errors are weighted by ``length_scale`` (mm per rad) so that
both parts are in mm. Many problems are solved at once: every array has a leading axis N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from optcal.model.kinematics import KinematicModel
from optcal.model.transforms import (  # noqa: F401 (frame_from_axis: re-exported)
    angular_jacobian,
    frame_from_axis,
    rotation_vector,
)


@dataclass(frozen=True)
class IKSolution:
    """Joint values (N, n) internal units, residuals and a convergence flag per problem."""

    q: np.ndarray
    position_error: np.ndarray  # (N,) mm
    orientation_error: np.ndarray  # (N,) rad (0 when no orientation target)
    converged: np.ndarray  # (N,) bool
    within_limits: np.ndarray  # (N,) bool
    iterations: int


def wrap_into_limits(q: np.ndarray, revolute: np.ndarray, lo: np.ndarray,
                     hi: np.ndarray) -> np.ndarray:
    """Shift revolute joints by multiples of 2 pi towards their limit interval."""
    q = np.array(q, dtype=float)
    rev = np.flatnonzero(revolute)
    if rev.size:
        lo, hi = np.asarray(lo, dtype=float)[rev], np.asarray(hi, dtype=float)[rev]
        bounded = np.isfinite(lo) & np.isfinite(hi)
        centre = np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0)
                                          + np.where(bounded, hi, 0.0)), 0.0)
        q[:, rev] = centre + (q[:, rev] - centre + np.pi) % (2.0 * np.pi) - np.pi
    return q


def rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rotation vector (N, 3) of R_target R^T, in the world frame (rad)."""
    return rotation_vector(R_target @ np.transpose(R, (0, 2, 1)))


def solve_ik(model: KinematicModel, p: np.ndarray, target_pos: np.ndarray,
             q0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
             target_rot: np.ndarray | None = None, revolute: np.ndarray | None = None,
             length_scale: float = 200.0, orientation_weight: float = 1.0,
             max_iter: int = 200, tol_pos: float = 1e-9, tol_rot: float = 1e-11
             ) -> IKSolution:
    """Solve N inverse-kinematics problems at once by projected Levenberg-Marquardt.

    Parameters
    ----------
    model, p : the kinematic model and its parameter vector (mm, rad).
    target_pos : (N, 3) sphere-centre targets, world, mm.
    q0 : (N, n) starting joint values, internal units (rad, mm).
    lo, hi : (n,) joint limits, internal units (+-inf where none).
    target_rot : (N, 3, 3) flange orientation targets R_world_flange, or None.
    revolute : (n,) bool mask; revolute joints are wrapped by 2 pi into their limits.
    length_scale : mm per rad weighting orientation errors against position errors.
    orientation_weight : extra weight on the orientation part (small = secondary goal).
    """
    target_pos = np.atleast_2d(np.asarray(target_pos, dtype=float))
    q = np.array(np.atleast_2d(q0), dtype=float)
    N, n = q.shape
    if revolute is None:
        revolute = np.array([t.value == "revolute" for t in model.joint_types])
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    q = np.clip(wrap_into_limits(q, revolute, lo, hi), lo, hi)
    target_pos = np.broadcast_to(target_pos, (N, 3))  # one target for all: rows of their own
    if target_rot is not None:
        target_rot = np.broadcast_to(target_rot, (N, 3, 3))
    w_rot = length_scale * orientation_weight

    rows = np.arange(N)  # the problems iterated on (shrunk as they finish, see below)
    tgt_pos, tgt_rot = target_pos, target_rot

    def residual(qq):
        ev = model.evaluate_joint(qq, p)
        r_pos = tgt_pos - ev["pos"]
        if tgt_rot is None:
            return r_pos, ev
        return np.concatenate([r_pos, w_rot * rotation_error(tgt_rot, ev["rot"])], axis=1), ev

    r, ev = residual(q)
    q_all, r_all = q, r
    cost = np.einsum("ni,ni->n", r, r)
    lam = np.full(N, 1e-3)
    active = np.ones(N, dtype=bool)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is the count returned)
        if 2 * active.sum() <= len(rows):
            # a finished problem never changes again and every problem's steps depend on
            # its own row only: iterate on the unfinished ones (halving the set at most
            # log2 N times, so a mapped CasADi function is built for few sizes)
            q_all[rows], r_all[rows] = q, r
            keep = np.flatnonzero(active)
            rows, q, r, cost, lam, active = (rows[keep], q[keep], r[keep], cost[keep],
                                             lam[keep], active[keep])
            ev = {key: value[keep] for key, value in ev.items()}
            tgt_pos = target_pos[rows]
            tgt_rot = None if target_rot is None else target_rot[rows]
        J = ev["Jq"]
        if target_rot is not None:
            J = np.concatenate([J, w_rot * angular_jacobian(ev["rot"], ev["Jrot_q"])], axis=1)
        JTJ = np.einsum("nki,nkj->nij", J, J)
        g = np.einsum("nki,nk->ni", J, r)
        diag = np.einsum("nii->ni", JTJ) + 1e-9
        A = JTJ + (lam[:, None] * diag)[:, :, None] * np.eye(n)[None]
        step = np.linalg.solve(A, g[:, :, None])[:, :, 0]
        step[~active] = 0.0
        q_try = np.clip(wrap_into_limits(q + step, revolute, lo, hi), lo, hi)
        r_try, ev_try = residual(q_try)
        cost_try = np.einsum("ni,ni->n", r_try, r_try)
        better = (cost_try < cost) & active
        q[better] = q_try[better]
        r[better] = r_try[better]
        cost[better] = cost_try[better]
        for key in ev:
            ev[key][better] = ev_try[key][better]
        lam = np.where(better, np.maximum(lam / 3.0, 1e-12), np.minimum(lam * 4.0, 1e8))
        pos_err = np.linalg.norm(r[:, :3], axis=1)
        rot_err = (np.linalg.norm(r[:, 3:], axis=1) / w_rot) if target_rot is not None \
            else np.zeros(len(rows))
        done = (pos_err < tol_pos) & (rot_err < tol_rot)
        stalled = lam >= 1e8
        active = ~(done | stalled)
        if not active.any():
            break
    q_all[rows], r_all[rows] = q, r
    q, r = q_all, r_all
    pos_err = np.linalg.norm(r[:, :3], axis=1)
    rot_err = (np.linalg.norm(r[:, 3:], axis=1) / w_rot) if target_rot is not None \
        else np.zeros(N)
    within = np.all((q >= lo - 1e-12) & (q <= hi + 1e-12), axis=1)
    converged = (pos_err < max(tol_pos, 1e-7)) & (rot_err < max(tol_rot, 1e-9))
    return IKSolution(q=q, position_error=pos_err, orientation_error=rot_err,
                      converged=converged, within_limits=within, iterations=it)


@dataclass(frozen=True)
class Reach:
    """The closest reachable points: joints (N, n) internal units, the position error left
    (N,) mm and the scaled joint change from the start (N,) (rad, prismatic mm divided by
    the length scale; largest component)."""

    q: np.ndarray
    position_error: np.ndarray
    joint_change: np.ndarray


def reach_position(model: KinematicModel, p: np.ndarray, target_pos: np.ndarray,
                   q_start: np.ndarray, lo: np.ndarray, hi: np.ndarray, D: np.ndarray,
                   target_rot: np.ndarray | None = None, rot_weights=(200.0, 200.0, 20.0),
                   max_step: float = 0.3, damping: tuple[float, float] = (1e3, 1e-4),
                   levels_per_decade: int = 1, steps_per_level: int = 3,
                   tol_pos: float = 1e-10) -> Reach:
    """The closest reachable sphere centre with the smallest joint change from ``q_start``.

    Minimises, for each of N rows, ``|e(q)|^2 + lam^2 |D (q - q_start)|^2`` over
    ``lo <= q <= hi``, where ``e`` is the position error ``target - p(q)`` (mm) and, with
    ``target_rot``, the flange orientation error too (rotation vector in the flange frame,
    weighted by ``rot_weights`` mm per rad about its x, y, z axes), by damped Gauss-Newton
    steps (each at most ``max_step`` per scaled joint, accepted only where they lower the
    objective, else halved), for ``lam`` falling geometrically from ``damping[0]`` to
    ``damping[1]`` mm per rad (continuation: each level starts where the last stopped).
    The large first damping keeps the joints at the start; as it falls, the error is
    removed along the path of smallest joint change, so that at a singular configuration
    (where the Jacobian loses rank and undamped steps explode) the joints move smoothly and
    only as far as reaching the target needs. Where the target is out of reach, the result
    is the closest point near the start: its error never exceeds the start's.

    Parameters: ``model, p`` the kinematic model and parameters (mm, rad); ``target_pos``
    (N, 3) mm; ``q_start`` (N, n) internal units; ``lo, hi`` (n,) limits; ``D`` (n,) joint
    scaling (1 for revolute joints, 1/length scale for prismatic ones, per mm);
    ``target_rot`` (N, 3, 3) flange orientations R_world_flange or None.
    """
    goal = _Goal(model, p, np.atleast_2d(np.asarray(target_pos, dtype=float)), target_rot,
                 np.asarray(rot_weights, dtype=float))
    anchor = np.clip(np.atleast_2d(np.asarray(q_start, dtype=float)), lo, hi)
    q = anchor.copy()
    N, n = q.shape
    e, J = goal(q, np.arange(N))
    decades = np.log10(damping[0] / damping[1])
    lams = np.geomspace(damping[0], damping[1], max(2, int(round(decades * levels_per_decade))
                                                   + 1))
    active = np.linalg.norm(e, axis=1) > tol_pos
    for lam in lams:
        for _ in range(steps_per_level):
            rows = np.flatnonzero(active)
            if rows.size == 0:
                break
            q[rows], e[rows], J[rows] = _reach_step(goal, rows, q[rows], anchor[rows], e[rows],
                                                    J[rows], lo, hi, D, lam, max_step)
            active[rows] = np.linalg.norm(e[rows], axis=1) > tol_pos
    change = np.abs((q - anchor) * D).max(axis=1) if n else np.zeros(N)
    return Reach(q=q, position_error=np.linalg.norm(e[:, :3], axis=1), joint_change=change)


@dataclass(frozen=True)
class _Goal:
    """The error ``e`` (M, 3 or 6) of ``reach_position`` and its joint Jacobian at joints
    q (M, n) of the rows ``idx``."""

    model: KinematicModel
    p: np.ndarray
    target_pos: np.ndarray
    target_rot: np.ndarray | None
    weights: np.ndarray

    def __call__(self, q: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = self.model.evaluate_joint(q, self.p)
        e, J = self.target_pos[idx] - ev["pos"], ev["Jq"]
        if self.target_rot is None:
            return e, J
        RT = np.transpose(ev["rot"], (0, 2, 1))
        e_rot = np.einsum("nij,nj->ni", RT, rotation_error(self.target_rot[idx], ev["rot"]))
        J_rot = np.einsum("nij,njk->nik", RT, angular_jacobian(ev["rot"], ev["Jrot_q"]))
        return (np.concatenate([e, e_rot * self.weights], axis=1),
                np.concatenate([J, J_rot * self.weights[None, :, None]], axis=1))


def _reach_step(goal, rows, q, anchor, e, J, lo, hi, D, lam, max_step):
    """One damped Gauss-Newton step of ``reach_position`` for the rows ``rows``: the
    joints, the error and its Jacobian after it."""
    Js = J / D
    dev = (q - anchor) * D
    # the linearised objective |e - Js dx|^2 + lam^2 |dev + dx|^2 in y = dev + dx, solved
    # through the SVD of Js (exact at any rank, any damping)
    U, S, Vt = np.linalg.svd(Js, full_matrices=False)
    b = e + np.einsum("nki,ni->nk", Js, dev)
    y = np.einsum("nki,nk->ni", Vt, S / (S ** 2 + lam ** 2) * np.einsum("nki,nk->ni", U, b))
    dx = y - dev
    big = np.abs(dx).max(axis=1, keepdims=True)
    dx *= np.minimum(1.0, max_step / np.maximum(big, 1e-300))
    f = np.einsum("ni,ni->n", e, e) + lam ** 2 * np.einsum("ni,ni->n", dev, dev)
    todo = np.arange(len(q))
    for _ in range(6):  # halve the step until the objective falls
        q_try = np.clip(q[todo] + dx[todo] / D, lo, hi)
        e_try, J_try = goal(q_try, rows[todo])
        dev_try = (q_try - anchor[todo]) * D
        f_try = np.einsum("ni,ni->n", e_try, e_try) \
            + lam ** 2 * np.einsum("ni,ni->n", dev_try, dev_try)
        ok = f_try < f[todo]
        acc = todo[ok]
        q[acc], e[acc], J[acc] = q_try[ok], e_try[ok], J_try[ok]
        todo = todo[~ok]
        if todo.size == 0:
            break
        dx[todo] *= 0.5
    return q, e, J
