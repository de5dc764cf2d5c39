"""Compensation: joint commands that make the calibrated robot go where the nominal one goes.

For joint targets ``q_target`` taught or computed on the nominal model, find ``q_cmd`` with

    p_cal(q_cmd) = p_nom(q_target)        (sphere centre, each robot's own base frame, exact)

within the calibrated robot's joint limits, keeping the flange orientation of the nominal at
``q_target`` as close as the joints allow (a weighted secondary goal; the rotation about the
flange z axis, the last joint's axis, gets a small weight because touching holes does not
identify it).

Both positions are compared in each robot's own base frame (``T_world_base`` of each file is
ignored): a calibrated model is only determined up to a rigid motion of the world, so its
base pose says nothing about where the nominal robot's targets are.

Method: sequential QP (Gauss-Newton SQP). Each step solves, for all rows at once, the QPs
(exactly by their KKT systems where no bound is active, the others as one sparse
block-diagonal QP with OSQP)::

    min_dq  || W R^T (e_rot - J_rot dq) ||^2 + s^2 ||D (q + dq - q_target)||^2 + mu ||D dq||^2
    s.t.    J_pos dq = p_target - p(q)                      (linearised position, equality)
            max(lo - q, -step) <= dq <= min(hi - q, step)   (joint limits, trust region)

where ``e_rot`` is the rotation vector from the current to the target flange orientation
(base frame), ``R`` the current flange rotation (so the weights ``W = diag(w, w, w_spin)`` act
in the flange frame), ``J_rot`` the angular Jacobian. The equality is solved exactly by the
QP, so the position error falls quadratically; the last steps are exact Newton projections of
the position onto the free joints. A calibrated model with joint terms
(``optcal.model.joint_terms``) is solved for where its joints must stand, and the commands are the
readings at which they stand there (``commanded_joints``).

Rows are a path in their order: where neighbouring targets get commands on two different
solutions (near a singularity two solutions can lie far apart), the later rows are solved
again from the earlier row's command, so consecutive commands change continuously.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from optcal.exceptions import ModelError
from optcal.model.ik import reach_position, rotation_error
from optcal.model.joint_terms import commanded_joints, effective_joints
from optcal.model.kinematics import model_for
from optcal.model.params import layout_for
from optcal.model.robot import Robot, check_same_joints
from optcal.model.transforms import angular_jacobian

# Exact-penalty weight of the position error in the step acceptance merit (mm^2 per mm).
PENALTY = 1e4


MIN_ORIENTATION_WEIGHT = 1e-6  # a weight of 0 is solved with this one (the steps stay regular)

# Consecutive rows whose commands change by more than JUMP_RATIO times their targets' change
# plus JUMP_RAD (largest scaled joint, rad) are solved again from the previous command.
JUMP_RATIO, JUMP_RAD = 3.0, math.radians(2.0)


@dataclass(frozen=True)
class CompensationSettings:
    """Weights and tolerances of the compensation.

    orientation_weight : weight of the flange orientation error (mm per rad, times the
        length scale below) against nothing: the position is a constraint, so only its
        ratio to ``spin_weight`` and to the regularisation matters.
    spin_weight : relative weight of the rotation about the flange z axis (the last joint's
        axis, not identified by touching holes).
    stay_weight : weight of the joint motion ``q - q_target`` (rad, prismatic mm divided by
        ``length_scale``) against the orientation error (rad): near a wrist singularity a
        swing of two aligned joints by 10 deg weighs like 0.1 deg of orientation.
    length_scale : mm per rad used to weight rotations and prismatic steps (mm).
    max_step : trust region per step, rad for revolute joints (times ``length_scale`` mm for
        prismatic joints).
    tol_mm : position tolerance (mm) for a row to count as compensated.
    max_iter : SQP iterations.
    """

    orientation_weight: float = 1.0
    spin_weight: float = 0.1
    length_scale: float = 200.0
    stay_weight: float = 0.01
    max_step: float = 0.3
    tol_mm: float = 1e-9
    max_iter: int = 40

    def __post_init__(self):
        """ModelError for a setting the command line would refuse, with its message."""
        for what, value, zero_ok in (("the orientation weight", self.orientation_weight, True),
                                     ("the spin weight", self.spin_weight, True),
                                     ("the stay weight", self.stay_weight, True),
                                     ("the length scale", self.length_scale, False),
                                     ("the step limit max_step", self.max_step, False),
                                     ("the tolerance tol_mm", self.tol_mm, False)):
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or \
                    not (math.isfinite(value) and (value >= 0 if zero_ok else value > 0)):
                raise ModelError(f"{what} must be a finite number {'>=' if zero_ok else '>'} "
                                 f"0, got {value!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, numbers.Integral) or \
                self.max_iter < 1:
            raise ModelError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")


@dataclass(frozen=True)
class Compensation:
    """Compensated joint values and how well each row met its goals.

    q : (N, n) joint commands, internal units (rad, mm).
    target_mm : (N, 3) sphere centres of the nominal at the targets, nominal base frame.
    position_error_mm : (N,) |p_cal(q) - p_nom(q_target)|, base frames, mm.
    orientation_error_deg : (N,) angle between the calibrated flange orientation at ``q``
        and the nominal one at ``q_target``, deg.
    stylus_error_deg : (N,) angle between the two stylus directions, deg.
    within_limits : (N,) the commands respect the calibrated robot's joint limits.
    ok : (N,) compensated: position within ``tol_mm`` and within the limits.
    iterations : SQP iterations used.
    """

    q: np.ndarray
    target_mm: np.ndarray
    position_error_mm: np.ndarray
    orientation_error_deg: np.ndarray
    stylus_error_deg: np.ndarray
    within_limits: np.ndarray
    ok: np.ndarray
    iterations: int

    def failed(self) -> np.ndarray:
        """Indices of the rows that could not be compensated."""
        return np.flatnonzero(~self.ok)

    def __str__(self) -> str:
        return (f"Compensation of {len(self.q)} rows: {int(self.ok.sum())} ok, max position "
                f"error {self.position_error_mm.max():.3g} mm, max orientation change "
                f"{self.orientation_error_deg.max():.3g} deg, {self.iterations} iterations")


def base_frame_parameters(robot: Robot) -> np.ndarray:
    """The robot's parameter vector with the base pose set to the identity (base frame)."""
    p = robot.parameters(include_base=True)
    p[layout_for(robot.n_joints).base] = 0.0
    return p


def compensate(calibrated: Robot, nominal: Robot, q_target: np.ndarray,
               settings: CompensationSettings | None = None, progress=None) -> Compensation:
    """Joint commands ``q_cmd`` with ``p_cal(q_cmd) = p_nom(q_target)`` (base frames).

    Parameters
    ----------
    calibrated, nominal : robots with the same joint structure.
    q_target : (N, n) joint targets of the nominal model, internal units (rad, mm).
    settings : weights and tolerances (``CompensationSettings()`` by default).
    progress : optional callable(done, total) after each iteration.

    Returns
    -------
    Compensation, with ``ok`` False for rows that cannot be compensated within the joint
    limits (their ``q`` is the best found, within the limits).
    """
    check_same_joints(calibrated, nominal, what=f"the nominal robot '{nominal.name}'")
    s = settings or CompensationSettings()
    q_target = np.atleast_2d(np.asarray(q_target, dtype=float))
    if q_target.shape[1] != nominal.n_joints:
        raise ModelError(f"q_target has {q_target.shape[1]} columns, the robot has "
                         f"{nominal.n_joints} joints")
    problem = _Problem.of(calibrated, nominal, q_target, s)
    q, iterations = _solve(problem, s, np.clip(q_target, problem.lo, problem.hi), progress)
    q = _keep_paths_continuous(problem, s, q)
    # the joints of a model with joint terms stand at q when they read the commands
    return _outcome(calibrated, nominal, problem, commanded_joints(calibrated, q), s,
                    iterations)


def _solve(problem: _Problem, s: CompensationSettings, start: np.ndarray,
           progress=None) -> tuple[np.ndarray, int]:
    """The joints (N, n) of every row from the starts ``start`` (N, n), and the SQP
    iterations used: first the closest reachable pose, then from there the closest
    reachable point, each with the smallest joint change (``reach_position``: robust at and
    near singular configurations), then the SQP that makes the position exact where it can
    and trades the flange orientation against the joint motion."""
    q = start
    for target_rot in (problem.target_rot, None):  # pose first, then the position alone
        q = reach_position(problem.model, problem.p_cal, problem.target_pos, q, problem.lo,
                           problem.hi, problem.D, target_rot=target_rot,
                           rot_weights=problem.weights, max_step=s.max_step,
                           tol_pos=0.1 * s.tol_mm).q
    q, iterations = _sqp(problem, s, q, progress)
    q = _project_position(problem.model, problem.p_cal, q, problem.target_pos, problem.lo,
                          problem.hi, problem.D, tol=s.tol_mm, max_step=s.max_step)
    # never farther from the point than the start: there, the closest point from the start
    error = [np.linalg.norm(problem.target_pos - problem.model.position(v, problem.p_cal),
                            axis=1) for v in (q, start)]
    worse = np.flatnonzero(error[0] > np.maximum(error[1], s.tol_mm))
    if worse.size:
        q[worse] = reach_position(problem.model, problem.p_cal, problem.target_pos[worse],
                                  start[worse], problem.lo, problem.hi, problem.D,
                                  max_step=s.max_step, tol_pos=0.1 * s.tol_mm).q
    return q, iterations


def _keep_paths_continuous(problem: _Problem, s: CompensationSettings,
                           q: np.ndarray) -> np.ndarray:
    """Rows in order as a path: where consecutive targets are neighbours (no joint moves
    more than ``max_step``) but their commands jump (near a singular configuration two
    solutions can lie far apart), solve that row and the following neighbours of the row
    before again, from that row's command plus the targets' change, and keep those that
    reach their points as closely, where that makes the jump smaller."""
    D, qt = problem.D, problem.q_target
    k = 1
    while k < len(q):
        jumps = _jumps(q[k - 1:], qt[k - 1:], D, s.max_step)
        if not jumps.size:
            break
        k += int(jumps[0]) - 1
        near = np.abs((qt[k:] - qt[k - 1]) * D).max(axis=1) <= s.max_step
        seg = k + np.arange(int(np.argmin(near)) if not near.all() else near.size)
        start = np.clip(q[k - 1] + qt[seg] - qt[k - 1], problem.lo, problem.hi)
        alt, _ = _solve(problem.rows(seg), s, start)
        err_alt, err = (np.linalg.norm(problem.target_pos[seg] - problem.model.position(
            v, problem.p_cal), axis=1) for v in (alt, q[seg]))
        smaller = np.abs((alt[0] - q[k - 1]) * D).max() < np.abs((q[k] - q[k - 1]) * D).max()
        keep = (err_alt <= err + s.tol_mm) & smaller
        q[seg[keep]] = alt[keep]
        k += 1
    return q


def _jumps(q: np.ndarray, qt: np.ndarray, D: np.ndarray, max_step: float) -> np.ndarray:
    """Indices k >= 1 where the commands q (M, n) jump from row k - 1 to row k although the
    targets qt there are neighbours."""
    d_target = np.abs(np.diff(qt, axis=0) * D).max(axis=1)
    d_command = np.abs(np.diff(q, axis=0) * D).max(axis=1)
    return 1 + np.flatnonzero((d_target <= max_step)
                              & (d_command > JUMP_RATIO * d_target + JUMP_RAD))


@dataclass(frozen=True)
class _Problem:
    """The compensation's SQP: the calibrated model (base frame), the nominal's targets
    (``target_pos`` (N, 3) mm, ``target_rot`` (N, 3, 3)) at ``q_target``, the joint limits,
    the scaling ``D`` of joint steps to rad-equivalents, the trust region ``step`` and the
    weights of the orientation (``weights``, flange frame) and of staying near the targets
    (``stay``)."""

    model: object
    p_cal: np.ndarray
    q_target: np.ndarray
    target_pos: np.ndarray
    target_rot: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    D: np.ndarray
    step: np.ndarray
    weights: np.ndarray
    stay: float
    mu0: float

    @classmethod
    def of(cls, calibrated: Robot, nominal: Robot, q_target: np.ndarray,
           s: CompensationSettings) -> _Problem:
        ev_nom = model_for(nominal).evaluate_joint(effective_joints(nominal, q_target),
                                                   base_frame_parameters(nominal))
        lo, hi = calibrated.joint_limits()
        D = np.where(calibrated.revolute_mask, 1.0, 1.0 / s.length_scale)
        scale = s.length_scale * max(s.orientation_weight, MIN_ORIENTATION_WEIGHT)
        return cls(model=model_for(calibrated), p_cal=base_frame_parameters(calibrated),
                   q_target=q_target, target_pos=ev_nom["pos"], target_rot=ev_nom["rot"],
                   lo=lo, hi=hi, D=D, step=s.max_step / D,
                   weights=scale * np.array([1.0, 1.0, s.spin_weight]),
                   stay=scale * s.stay_weight, mu0=1e-6 * scale ** 2)

    def rows(self, idx: np.ndarray) -> _Problem:
        """The same problem for the rows ``idx`` only."""
        return replace(self, q_target=self.q_target[idx], target_pos=self.target_pos[idx],
                       target_rot=self.target_rot[idx])

    def state(self, q: np.ndarray, idx: np.ndarray) -> dict[str, np.ndarray]:
        """At joints q (M, n) of the rows ``idx``: the weighted orientation and stay
        residuals ``e`` and their Jacobian ``A``, the position residual ``r`` (mm) and its
        Jacobian ``Jq``, and the merit of each row."""
        n = q.shape[1]
        ev = self.model.evaluate_joint(q, self.p_cal)
        R = ev["rot"]
        RT = np.transpose(R, (0, 2, 1))
        e = np.einsum("nij,nj->ni", RT, rotation_error(self.target_rot[idx], R)) * self.weights
        A = np.einsum("nij,njk->nik", RT, angular_jacobian(R, ev["Jrot_q"])) \
            * self.weights[None, :, None]
        # stay near the targets (decides the trade-offs near wrist singularities)
        e = np.concatenate([e, self.stay * (self.q_target[idx] - q) * self.D], axis=1)
        A = np.concatenate([A, np.broadcast_to(self.stay * np.diag(self.D), (len(idx), n, n))],
                           axis=1)
        r = self.target_pos[idx] - ev["pos"]
        merit = np.einsum("ni,ni->n", e, e) + PENALTY * np.linalg.norm(r, axis=1)
        return {"e": e, "A": A, "r": r, "Jq": ev["Jq"], "merit": merit}


def _sqp(problem: _Problem, s: CompensationSettings, q0: np.ndarray,
         progress) -> tuple[np.ndarray, int]:
    """The SQP iterations from the joints q0 (N, n) within the limits, every row until it
    converges or stalls: the joints (N, n) and the iterations used."""
    N = len(problem.q_target)
    q = q0.copy()
    mu = np.full(N, problem.mu0)
    active = np.ones(N, dtype=bool)
    cur = problem.state(q, np.arange(N))
    it = 0
    for it in range(1, s.max_iter + 1):
        rows = np.flatnonzero(active)
        if rows.size == 0:
            break
        done = _sqp_step(problem, s, q, cur, mu, rows)
        active[rows[done]] = False
        if progress is not None:
            progress(it, s.max_iter)
    return q, it


def _sqp_step(problem: _Problem, s: CompensationSettings, q: np.ndarray, cur: dict,
              mu: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """One SQP step of the rows ``rows``, updating ``q``, their state ``cur`` and their
    regularisation ``mu`` in place where the step is accepted: which rows are done."""
    lo, hi, D, mu0 = problem.lo, problem.hi, problem.D, problem.mu0
    sub = {k: v[rows] for k, v in cur.items()}
    A, e = sub["A"], sub["e"]
    H = np.einsum("nki,nkj->nij", A, A) + (mu[rows, None, None] * np.diag(D ** 2)[None])
    g = -np.einsum("nki,nk->ni", A, e)
    lower = np.maximum(lo - q[rows], -problem.step)
    upper = np.minimum(hi - q[rows], problem.step)
    dq, solved = _qp_steps(H, g, sub["Jq"], sub["r"], lower, upper)
    dq[~solved] = 0.0
    q_try = np.clip(q[rows] + dq, lo, hi)
    trial = problem.state(q_try, rows)
    # Second-order correction (against the Maratos effect): project the trial back onto
    # the position constraint before judging it.
    corr = np.linalg.pinv(trial["Jq"] / D) @ trial["r"][:, :, None]
    q_soc = np.clip(q_try + corr[:, :, 0] / D, lo, hi)
    soc = problem.state(q_soc, rows)
    use = soc["merit"] < trial["merit"]
    q_try[use] = q_soc[use]
    for key in trial:
        trial[key][use] = soc[key][use]
    better = solved & (trial["merit"] <= sub["merit"] * (1.0 + 1e-14) + 1e-18)
    acc = rows[better]
    q[acc] = q_try[better]
    for key in cur:
        cur[key][acc] = trial[key][better]
    mu[acc] = np.maximum(mu[acc] / 3.0, mu0)
    mu[rows[~better]] *= 10.0
    small = np.abs(dq * D).max(axis=1) < 1e-10
    pos_err = np.linalg.norm(cur["r"][rows], axis=1)
    stalled = better & (sub["merit"] - trial["merit"] <= 1e-10 * sub["merit"] + 1e-24)
    return ((small | stalled) & better & (pos_err < s.tol_mm)) | ~solved \
        | (mu[rows] > 1e8 * mu0)


def _outcome(calibrated: Robot, nominal: Robot, problem: _Problem, q: np.ndarray,
             s: CompensationSettings, iterations: int) -> Compensation:
    """How well the commands q (N, n) meet the goals: position, orientation, stylus
    direction, joint limits."""
    ev = problem.model.evaluate_joint(effective_joints(calibrated, q), problem.p_cal)
    target_pos, target_rot = problem.target_pos, problem.target_rot
    pos_err = np.linalg.norm(ev["pos"] - target_pos, axis=1)
    rot_err = np.degrees(np.linalg.norm(rotation_error(target_rot, ev["rot"]), axis=1))
    u_cal = ev["rot"] @ calibrated.tool_axis_unit()
    u_nom = target_rot @ nominal.tool_axis_unit()
    stylus = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", u_cal, u_nom), -1.0, 1.0)))
    within = np.all((q >= problem.lo - 1e-12) & (q <= problem.hi + 1e-12), axis=1)
    ok = (pos_err <= max(s.tol_mm, 1e-9)) & within
    return Compensation(q=q, target_mm=target_pos, position_error_mm=pos_err,
                        orientation_error_deg=rot_err, stylus_error_deg=stylus,
                        within_limits=within, ok=ok, iterations=iterations)


def _qp_steps(H, g, J, r, lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """Solve the M block QPs ``min 1/2 dq'H dq + g'dq, J dq = r, lower <= dq <= upper``.

    Rows where no bound is active are solved exactly from their KKT systems (batched); the
    rest together in one sparse OSQP problem; rows whose block is infeasible are then solved
    alone and flagged.

    Returns the steps (M, n) and a flag per row (False: no feasible step)."""
    M, n = g.shape
    # Rows whose bounds are not active: the equality-constrained QP's KKT system, exactly.
    K = np.zeros((M, n + 3, n + 3))
    K[:, :n, :n] = H
    K[:, :n, n:] = np.transpose(J, (0, 2, 1))
    K[:, n:, :n] = J
    rhs = np.concatenate([-g, r], axis=1)
    try:
        x = np.linalg.solve(K, rhs[:, :, None])[:, :n, 0]
    except np.linalg.LinAlgError:  # a singular position Jacobian somewhere: OSQP for all
        x = np.full((M, n), np.nan)
    xs = np.where(np.isfinite(x), x, 0.0)
    solved = np.ones(M, dtype=bool)
    bounded = ~(np.all(np.isfinite(x), axis=1)
                & np.all((x >= lower - 1e-15) & (x <= upper + 1e-15), axis=1))
    rows = np.flatnonzero(bounded)
    if rows.size == 0:
        return xs, solved
    # The others, with their joint-limit and trust-region boxes: one sparse OSQP problem.
    xb, ok = _osqp_block(H[rows], g[rows], J[rows], r[rows], lower[rows], upper[rows])
    if ok:
        xs[rows] = xb
        return xs, solved
    for k in rows:  # rare: some row has no feasible step; find which
        xk, okk = _osqp_block(H[k:k + 1], g[k:k + 1], J[k:k + 1], r[k:k + 1],
                              lower[k:k + 1], upper[k:k + 1])
        xs[k], solved[k] = (xk[0], True) if okk else (0.0, False)
    return xs, solved


def _osqp_block(H, g, J, r, lower, upper) -> tuple[np.ndarray, bool]:
    import osqp

    M, n = g.shape
    block = np.arange(M)[:, None]
    iu, ju = np.triu_indices(n)
    P = sp.csc_matrix((H[:, iu, ju].ravel(), ((block * n + iu).ravel(),
                                              (block * n + ju).ravel())), shape=(M * n, M * n))
    ia, ja = np.indices((3, n)).reshape(2, -1)
    rows = np.concatenate([(block * 3 + ia).ravel(), 3 * M + np.arange(M * n)])
    cols = np.concatenate([(block * n + ja).ravel(), np.arange(M * n)])
    data = np.concatenate([J.reshape(M, -1).ravel(), np.ones(M * n)])
    A = sp.csc_matrix((data, (rows, cols)), shape=(3 * M + M * n, M * n))
    eq = r.ravel()
    lo = np.concatenate([eq, lower.ravel()])
    hi = np.concatenate([eq, upper.ravel()])
    solver = osqp.OSQP()
    solver.setup(P, g.ravel(), A, lo, hi, verbose=False, eps_abs=1e-11, eps_rel=1e-11,
                 polishing=True, max_iter=20000)
    res = solver.solve(raise_error=False)
    status = str(res.info.status).lower()
    if not status.startswith("solved") or res.x is None or not np.all(np.isfinite(res.x)):
        return np.zeros((M, n)), False
    return np.asarray(res.x).reshape(M, n), True


def _project_position(model, p, q, target, lo, hi, D, tol, max_step,
                      iterations: int = 5) -> np.ndarray:
    """Newton projections of the position onto the joints not at a limit (minimum scaled
    step, well-conditioned directions only), to finish what the QP's accuracy leaves; a
    step is kept only where it is within ``max_step`` and lowers the position error."""
    q = q.copy()
    for _ in range(iterations):
        ev = model.evaluate_joint(q, p)
        r = target - ev["pos"]
        err = np.linalg.norm(r, axis=1)
        bad = np.flatnonzero(err > 0.1 * tol)
        if not bad.size:
            break
        trial = q[bad].copy()
        for i, k in enumerate(bad):
            free = (q[k] > lo + 1e-12) & (q[k] < hi - 1e-12)
            if free.sum() < 3:
                continue
            Js = ev["Jq"][k][:, free] / D[free]
            dx = np.linalg.pinv(Js, rcond=1e-6) @ r[k]
            if np.abs(dx).max() <= max_step:
                trial[i, free] += dx / D[free]
        trial = np.clip(trial, lo, hi)
        better = np.linalg.norm(target[bad] - model.position(trial, p), axis=1) < err[bad]
        q[bad[better]] = trial[better]
    return q


def load_targets(path: str | Path, robot: Robot, angle_unit: str | None = None):
    """Read a file of joint targets: any measurement-format file (any dialect that
    ``load_measurements`` reads), where (unlike for identification) the ``hole`` column is
    optional too; ``angle_unit`` that of its revolute joint values (default the robot
    file's). Returns ``Measurements`` whose ``table`` has exactly the file's columns.
    Raises DataError naming file, line, column."""
    from optcal.files.measurements import load_measurements

    return load_measurements(path, robot, hole_required=False, angle_unit=angle_unit)
