"""Identification: the parameter corrections that make all touches of each hole coincide.

Build apart from solve: ``build_problem(robot, meas, plate, options)`` returns an inspectable
``IdentificationProblem`` (the identifiable set, bounds, initial guess, the CasADi NLP and its
functions); ``solve(problem)`` runs the fit and returns an ``IdentificationResult``;
``identify(robot, meas, plate=None, **options)`` does both.

The NLP (IPOPT through CasADi, exact derivatives, sparse):

- decision variables: ``x`` = the corrections of the identifiable parameters in scaled units
  (``delta = column_scales * x``: mm, and angles as the arc in mm at the robot's
  characteristic length), bounded (default +-20 mm, +-10 deg, per parameter overridable),
  and the nuisance unknowns: one world point per hole or, with the plate pattern, one pose per
  placement (rotation vector ``v`` of the Cayley/quaternion map ``R(v) R0`` around the
  initial Kabsch rotation ``R0``, and a translation ``t``);
- residual of touch i: ``r_i = p_world_sphere(q_i, p0 + E delta) - c_i`` (mm), with ``c_i``
  its hole's point, or ``R(v_k) R0_k c_plate_j + t_k`` with ``c_plate_j`` the seated centre;
- objective: ``sum_i w_i s^2 rho(r_i / s)`` (mm^2) with the loss ``rho`` of ``Loss`` (per
  component pseudo-Huber by default, ``s`` = ``huber_k`` times the estimated noise) plus an
  optional Gaussian prior ``sigma^2 / 2 sum (delta_k / prior_k)^2``.

The fit runs in stages: a first robust fit at a coarse scale (1 mm) from the nominal (by the
Gauss-Newton path of ``optcal.lm`` unless ``first_stage='nlp'``: it only provides the noise
scale and the starting point; on at most SUBSAMPLE_TOUCHES touches), the noise estimate from
its residuals, the fit at the noise's scale (IPOPT, warm started from Gauss-Newton steps on
the same problem; both are listed as stages in the result); then touches whose residual
stays above ``outlier_sigma`` times the robust noise are flagged, excluded (weight 0) and the
fit is repeated, until no new touch is flagged.
"""

from __future__ import annotations

import enum
import logging
import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import partial

import casadi as ca
import numpy as np

from optcal.exceptions import ModelError, OptcalError, UnidentifiableError
from optcal.identifiability import (
    Identifiability,
    Reason,
    analyse,
    column_scales,
    eliminate_points,
    eliminate_poses,
    rigid_fit,
)
from optcal.measurements import Measurements
from optcal.params import layout_for
from optcal.plate import Plate
from optcal.robot import Robot
from optcal.sphere import sphere_jacobian, sphere_position_expr

log = logging.getLogger(__name__)

DEFAULT_LENGTH_BOUND_MM = 20.0
DEFAULT_ANGLE_BOUND_DEG = 10.0
COARSE_SCALE_MM = 1.0  # loss scale of the first fit, before the noise is known
COARSE_COST_TOL = 1e-6  # relative (predicted) decrease that ends the Gauss-Newton warm start
#                         before IPOPT in method nlp (IPOPT finishes from its point)
NOISE_FLOOR_MM = 1e-4  # the loss scale never goes below huber_k times this
OUTLIER_FLOOR_MM = 1e-3  # a touch closer than this to its point is never an outlier
EXACT_HESSIAN_MAX_TOUCHES = 2000  # above: Gauss-Newton Hessian for IPOPT (hessian='auto')
SUBSAMPLE_TOUCHES = 1500  # above: the first (coarse) stage uses at most about this many
#                           touches, every hole kept (evenly thinned)
AUTO_LM_TOUCHES = EXACT_HESSIAN_MAX_TOUCHES  # above: method nlp with hessian='auto' is solved
#                           by the Gauss-Newton / LM path (linear in N), IPOPT took 4x longer
ANALYSIS_TOUCHES = 600  # likewise for the rank analysis (at the perturbed point and the solution)


class Method(enum.Enum):
    NLP = "nlp"  # IPOPT through CasADi
    LM = "lm"  # bounded Gauss-Newton / Levenberg-Marquardt, OSQP steps (optcal.lm)
    PAPER = "paper"  # the seed paper's one linear step (optcal.paper_method)


class Loss(enum.Enum):
    SQUARED = "squared"  # rho(u) = u^2 / 2
    HUBER = "huber"  # pseudo-Huber per component: sqrt(1 + u^2) - 1
    SOFT_L1 = "soft_l1"  # per touch, z = |u|^2: sqrt(1 + z) - 1

    def weight(self, u: np.ndarray) -> np.ndarray:
        """IRLS weights (N, 3) rho'(u)/u for scaled residuals u (N, 3)."""
        match self:
            case Loss.SQUARED:
                return np.ones_like(u)
            case Loss.HUBER:
                return 1.0 / np.sqrt(1.0 + u * u)
            case Loss.SOFT_L1:
                z = np.sum(u * u, axis=1, keepdims=True)
                return np.broadcast_to(1.0 / np.sqrt(1.0 + z), u.shape).copy()

    def curvature(self, u: np.ndarray) -> np.ndarray:
        """(N, 3) second derivative of s^2 rho(r/s) w.r.t. each residual component (the
        exact loss curvature for SQUARED and HUBER; for SOFT_L1, whose Hessian per touch is
        not diagonal, its IRLS weight; ``optcal.lm`` uses the full 3 x 3 block)."""
        match self:
            case Loss.SQUARED:
                return np.ones_like(u)
            case Loss.HUBER:
                return (1.0 + u * u) ** -1.5
            case Loss.SOFT_L1:
                return self.weight(u)

    def rho(self, u: np.ndarray) -> np.ndarray:
        """rho per touch (N,) for scaled residuals u (N, 3)."""
        match self:
            case Loss.SQUARED:
                return 0.5 * np.sum(u * u, axis=1)
            case Loss.HUBER:
                return np.sum(np.sqrt(1.0 + u * u) - 1.0, axis=1)
            case Loss.SOFT_L1:
                return np.sqrt(1.0 + np.sum(u * u, axis=1)) - 1.0


@dataclass(frozen=True)
class IdentifyOptions:
    """Settings of an identification (internal units: mm, rad).

    bounds : per-parameter half-width of the correction's box, overriding the defaults.
    fixed, free : parameter names forced fixed / free (see ``optcal.identifiability``).
    prior : per-parameter 1-sigma of an optional Gaussian prior on the corrections.
    """

    method: Method = Method.NLP
    loss: Loss = Loss.HUBER
    huber_k: float = 3.0
    length_bound: float = DEFAULT_LENGTH_BOUND_MM
    angle_bound: float = math.radians(DEFAULT_ANGLE_BOUND_DEG)
    bounds: Mapping[str, float] = field(default_factory=dict)
    fixed: tuple[str, ...] = ()
    free: tuple[str, ...] = ()
    prior: Mapping[str, float] = field(default_factory=dict)
    keep_outliers: bool = False
    outlier_sigma: float = 5.0
    max_refits: int = 3
    rank_tolerance: float | None = None
    seed: int = 0
    max_iter: int = 300
    tol: float = 1e-10
    hessian: str = "auto"  # "exact" | "gauss-newton" | "auto" (exact up to 2000 touches;
    #                        above, method nlp is solved by the LM path, said in the result)
    first_stage: str = "lm"  # coarse first stage of method nlp: "lm" (Gauss-Newton) | "nlp"


def make_options(**kwargs) -> IdentifyOptions:
    """IdentifyOptions from keywords; ``method`` and ``loss`` also accept their text values."""
    names = set(IdentifyOptions.__dataclass_fields__)
    unknown = set(kwargs) - names
    if unknown:
        raise ModelError(f"unknown identification option(s): {', '.join(sorted(unknown))}")
    if "method" in kwargs and not isinstance(kwargs["method"], Method):
        kwargs["method"] = Method(str(kwargs["method"]))
    if "loss" in kwargs and not isinstance(kwargs["loss"], Loss):
        kwargs["loss"] = Loss(str(kwargs["loss"]))
    for key in ("fixed", "free"):
        if key in kwargs:
            kwargs[key] = tuple(kwargs[key])
    return IdentifyOptions(**kwargs)


# --------------------------------------------------------------------- symbolic pieces
def _rho_sx(loss: Loss, u):
    match loss:
        case Loss.SQUARED:
            return 0.5 * ca.sumsqr(u)
        case Loss.HUBER:
            return ca.sum1(ca.sqrt(1 + u * u) - 1)
        case Loss.SOFT_L1:
            return ca.sqrt(1 + ca.sumsqr(u)) - 1


def cayley_rotation(v):
    """R(v) from the quaternion (1, v/2) / |.|: smooth, R(0) = I, dR/dv(0) = [v]x."""
    u = v / 2
    K = ca.vertcat(ca.horzcat(0, -u[2], u[1]), ca.horzcat(u[2], 0, -u[0]),
                   ca.horzcat(-u[1], u[0], 0))
    return ca.SX.eye(3) + 2 * (K + K @ K) / (1 + ca.sumsqr(u))


def cayley_rotation_np(v: np.ndarray) -> np.ndarray:
    u = np.asarray(v, dtype=float) / 2
    K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return np.eye(3) + 2 * (K + K @ K) / (1 + u @ u)


def touch_functions(robot: Robot, free: np.ndarray, scales: np.ndarray, p0: np.ndarray,
                    loss: Loss) -> dict[str, ca.Function]:
    """Per-touch CasADi functions (SX) with the fixed parameters' values built in.

    ``x`` are the scaled corrections of the free parameters (``p = p0 + E diag(scales) x``).
    ``point_loss(q, x, c, w, s)``: ``w s^2 rho((p_sphere(q, p) - c) / s)``;
    ``pose_loss(q, x, v, t, a, w, s)``: the same with ``c = R(v) a + t``;
    ``residual(q, x, c)``: ``p_sphere - c``; ``res_jac_t(q, x, c)``: the residual and its
    Jacobian w.r.t. x, transposed; ``pose_res_jac_t(q, x, v, t, a)`` the same with
    ``c = R(v) a + t`` and also ``(d r / d v)^T``; the hessians: see below.
    """
    n, m = robot.n_joints, len(free)
    q = ca.SX.sym("q", n)
    x = ca.SX.sym("x", m)
    p = ca.SX(ca.DM(np.asarray(p0, dtype=float)))
    for j, k in enumerate(free):
        p[int(k)] = float(p0[k]) + float(scales[j]) * x[j]
    pos = sphere_position_expr(robot, q, p)
    c = ca.SX.sym("c", 3)
    v, t, a = ca.SX.sym("v", 3), ca.SX.sym("t", 3), ca.SX.sym("a", 3)
    w, s = ca.SX.sym("w"), ca.SX.sym("s")
    point_loss = ca.Function("point_loss", [q, x, c, w, s],
                             [w * s * s * _rho_sx(loss, (pos - c) / s)],
                             ["q", "x", "c", "w", "s"], ["loss"])
    world = cayley_rotation(v) @ a + t
    pose_loss = ca.Function("pose_loss", [q, x, v, t, a, w, s],
                            [w * s * s * _rho_sx(loss, (pos - world) / s)],
                            ["q", "x", "v", "t", "a", "w", "s"], ["loss"])
    residual = ca.Function("residual", [q, x, c], [ca.densify(pos - c)], ["q", "x", "c"],
                           ["r"])
    # Exact Hessians of one touch's loss w.r.t. its local variables [x; c] or [x; v; t].
    z_point = ca.vertcat(x, c)
    lp = point_loss(q, x, c, w, s)
    point_hess = ca.Function("point_hess", [q, x, c, w, s], [ca.hessian(lp, z_point)[0]],
                             ["q", "x", "c", "w", "s"], ["H"])
    z_pose = ca.vertcat(x, v, t)
    lq = pose_loss(q, x, v, t, a, w, s)
    pose_hess = ca.Function("pose_hess", [q, x, v, t, a, w, s], [ca.hessian(lq, z_pose)[0]],
                            ["q", "x", "v", "t", "a", "w", "s"], ["H"])
    # Gauss-Newton Hessians (exact loss curvature, residual second derivatives dropped):
    # the Hessian given to IPOPT for large data sets.
    for name, r_loc, z in (("point_gn_hess", pos - c, z_point), ("pose_gn_hess", pos - world,
                                                                  z_pose)):
        u = r_loc / s
        match loss:
            case Loss.SQUARED:
                kappa = ca.SX.ones(3)
            case Loss.HUBER:
                kappa = (1 + u * u) ** -1.5
            case Loss.SOFT_L1:
                kappa = ca.SX.ones(3) / ca.sqrt(1 + ca.sumsqr(u))
        Jz = ca.jacobian(r_loc, z)
        H_gn = w * ca.mtimes(Jz.T, ca.mtimes(ca.diag(kappa), Jz))
        ins = [q, x, c, w, s] if name == "point_gn_hess" else [q, x, v, t, a, w, s]
        names = ["q", "x", "c", "w", "s"] if name == "point_gn_hess" else \
            ["q", "x", "v", "t", "a", "w", "s"]
        if name == "point_gn_hess":
            point_gn_hess = ca.Function(name, ins, [H_gn], names, ["H"])
        else:
            pose_gn_hess = ca.Function(name, ins, [H_gn], names, ["H"])
    # Residuals and their Jacobians, transposed: the column-major storage of (d r / d x)^T
    # is the row-major (3, m) d r / d x the Gauss-Newton path (optcal.lm) uses, compiled
    # to C there (optcal.compiled).
    res_jac_t = ca.Function("res_jac_t", [q, x, c],
                            [ca.densify(pos - c), ca.densify(ca.jacobian(pos, x).T)],
                            ["q", "x", "c"], ["r", "JT"])
    pose_res_jac_t = ca.Function("pose_res_jac_t", [q, x, v, t, a],
                                 [ca.densify(pos - world), ca.densify(ca.jacobian(pos, x).T),
                                  ca.densify(-ca.jacobian(world, v).T)],
                                 ["q", "x", "v", "t", "a"], ["r", "JT", "JvT"])
    return {"point_loss": point_loss, "pose_loss": pose_loss, "residual": residual,
            "point_hess": point_hess, "pose_hess": pose_hess,
            "point_gn_hess": point_gn_hess, "pose_gn_hess": pose_gn_hess,
            "res_jac_t": res_jac_t, "pose_res_jac_t": pose_res_jac_t}


_TOUCH_CACHE: dict[tuple, dict] = {}


def touch_functions_for(problem) -> dict[str, ca.Function]:
    """``touch_functions`` of a problem, cached per robot, free set and loss."""
    key = (tuple(j.type for j in problem.robot.joints), tuple(problem.p0.tolist()),
           tuple(problem.free.tolist()), tuple(problem.scales.tolist()), problem.options.loss)
    fun = _TOUCH_CACHE.get(key)
    if fun is None:
        if len(_TOUCH_CACHE) > 32:
            _TOUCH_CACHE.clear()
        fun = touch_functions(problem.robot, problem.free, problem.scales, problem.p0,
                              problem.options.loss)
        _TOUCH_CACHE[key] = fun
    return fun


def _assemble_hessian(H_local, sel: ca.DM, m: int, local: int, groups: int):
    """Sum per-touch Hessians (k x kN, k = m + local) into the NLP's sparse Hessian over
    [x (m); nuisance (local * groups)]: dense x-x and x-nuisance blocks, block-diagonal
    nuisance-nuisance (one block per hole or placement)."""
    k = m + local
    N = sel.shape[1]
    flat = ca.reshape(H_local, k * k, N)
    total = ca.reshape(ca.mtimes(flat, ca.DM.ones(N, 1)), k, k)
    per_group = ca.reshape(ca.mtimes(flat, sel.T), k, k * groups)
    cols = [j * k + m + i for j in range(groups) for i in range(local)]
    H_xn = per_group[:m, cols]
    B = per_group[m:, cols]
    H_nn = ca.diagcat(*[B[:, j * local:(j + 1) * local] for j in range(groups)])
    return ca.vertcat(ca.horzcat(total[:m, :m], H_xn), ca.horzcat(H_xn.T, H_nn))


# --------------------------------------------------------------------- the problem
@dataclass(frozen=True)
class NLPSolver:
    """The CasADi NLP of one problem shape: ``nlp`` (x, p, f expressions), ``solver`` (IPOPT),
    the layout of ``x`` (``n_delta`` corrections then the nuisance block) and of ``p``."""

    nlp: dict
    solver: ca.Function
    warm_solver: ca.Function
    functions: dict
    n_delta: int
    n_nuisance: int
    build_time_s: float


_SOLVER_CACHE: dict[tuple, NLPSolver] = {}


@dataclass(frozen=True)
class IdentificationProblem:
    """Everything a fit needs, inspectable before solving.

    Arrays over the used touches (N): ``q`` (N, n) internal, ``group`` (N,) hole index,
    ``placement_index`` (N,). ``hole_keys`` (H,) (placement, hole). ``free`` indices into the
    P-vector; ``scales`` (m,) column scales of the free parameters (delta = scales * x);
    ``lbx``/``ubx`` bounds of x; ``bound_internal`` (m,) half-widths in mm/rad; ``x0`` the
    initial guess of all NLP variables; ``prior_precision`` (m,) in scaled units (0: none).
    """

    robot: Robot
    meas: Measurements
    plate: Plate | None
    options: IdentifyOptions
    rows: np.ndarray
    q: np.ndarray
    group: np.ndarray
    hole_keys: tuple[tuple[str, str], ...]
    placements: tuple[str, ...]
    placement_index: np.ndarray
    identifiability: Identifiability
    free: np.ndarray
    p0: np.ndarray
    scales: np.ndarray
    bound_internal: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    x0: np.ndarray
    prior_precision: np.ndarray
    plate_points: np.ndarray | None  # (N, 3) R0 c_j per touch (plate mode)
    R0: np.ndarray | None  # (K, 3, 3) initial placement rotations
    dropped_holes: tuple[dict, ...]
    warnings: tuple[str, ...]
    nlp: NLPSolver | None

    @property
    def n_touches(self) -> int:
        return len(self.q)

    @property
    def uses_plate(self) -> bool:
        return self.plate is not None

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(self.identifiability.names[k] for k in self.free)

    @property
    def n_nuisance(self) -> int:
        return 6 * len(self.placements) if self.uses_plate else 3 * len(self.hole_keys)

    def parameters_of(self, x: np.ndarray) -> np.ndarray:
        """The full parameter vector (P,) of NLP variables x."""
        p = self.p0.copy()
        p[self.free] += self.scales * np.asarray(x)[:len(self.free)]
        return p

    def points_of(self, x: np.ndarray) -> np.ndarray:
        """The world point (N, 3) each touch should be at, for NLP variables x."""
        m = len(self.free)
        nuis = np.asarray(x, dtype=float)[m:]
        if not self.uses_plate:
            return nuis.reshape(-1, 3)[self.group]
        poses = nuis.reshape(-1, 6)
        out = np.empty((self.n_touches, 3))
        for k in range(len(self.placements)):
            rows = self.placement_index == k
            R = cayley_rotation_np(poses[k, :3])
            out[rows] = self.plate_points[rows] @ R.T + poses[k, 3:]
        return out

    def placement_pose(self, x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """T_world_plate of placement k as (R, t) for NLP variables x (plate mode)."""
        poses = np.asarray(x, dtype=float)[len(self.free):].reshape(-1, 6)
        return cayley_rotation_np(poses[k, :3]) @ self.R0[k], poses[k, 3:].copy()

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Touch residuals (N, 3) mm: sphere centre minus its point."""
        from optcal.buffered import buffered

        fun = touch_functions_for(self)["residual"]
        m = len(self.free)
        return buffered(fun, self.n_touches)(self.q, np.asarray(x)[:m], self.points_of(x))[0]

    def nlp_parameters(self, weights: np.ndarray, loss_scale: float, sigma: float
                       ) -> np.ndarray:
        """The NLP's parameter vector p for touch weights (N,), loss scale and noise (mm)."""
        parts = [self.q.ravel(), np.asarray(weights, dtype=float), [loss_scale],
                 sigma ** 2 * self.prior_precision]
        if self.uses_plate:
            parts.insert(2, self.plate_points.ravel())
        return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])


def _bounds(robot: Robot, free: np.ndarray, options: IdentifyOptions) -> np.ndarray:
    layout = layout_for(robot.n_joints)
    for name in options.bounds:
        layout.index(name)  # raises for an unknown name
    out = []
    for k in free:
        name = layout.names[k]
        if name in options.bounds:
            value = float(options.bounds[name])
        else:
            value = options.angle_bound if layout.is_angle()[k] else options.length_bound
        if not (math.isfinite(value) and value > 0):
            raise ModelError(f"the bound of {name} must be a positive number, got {value}")
        out.append(value)
    return np.array(out)


def _groups(meas: Measurements, plate: Plate | None):
    """Used rows, hole index per used row, hole keys and dropped holes."""
    rows, group, keys, dropped = [], [], [], []
    for placement, hole, idx in meas.groups():
        if plate is None and len(idx) < 2:
            dropped.append({"placement": placement, "hole": hole,
                            "reason": f"touched {'once' if len(idx) == 1 else 'never'}"})
            continue
        keys.append((placement, hole))
        rows += idx.tolist()
        group += [len(keys) - 1] * len(idx)
    order = np.argsort(rows, kind="stable")
    return (np.array(rows, dtype=int)[order], np.array(group, dtype=int)[order], keys,
            dropped)


def thin_rows(group: np.ndarray, limit: int = SUBSAMPLE_TOUCHES) -> np.ndarray:
    """Indices of at most about ``limit`` touches, every group (hole) kept with at least 2 of
    its touches (or all it has), evenly spaced within the group; all rows when few."""
    group = np.asarray(group)
    if len(group) <= limit:
        return np.arange(len(group))
    labels = np.unique(group)
    per = max(2, int(math.ceil(limit / len(labels))))
    keep = []
    for g in labels:
        rows = np.flatnonzero(group == g)
        if len(rows) > per:
            rows = rows[np.unique(np.linspace(0, len(rows) - 1, per).round().astype(int))]
        keep.append(rows)
    return np.sort(np.concatenate(keep))


def subproblem(problem: IdentificationProblem, rows: np.ndarray) -> IdentificationProblem:
    """The same problem (identifiable set, bounds, nuisance layout) on a subset of its
    touches that keeps every hole / placement: its NLP variables are the full problem's."""
    return replace(problem, rows=problem.rows[rows], q=problem.q[rows],
                   group=problem.group[rows], placement_index=problem.placement_index[rows],
                   plate_points=None if problem.plate_points is None
                   else problem.plate_points[rows], nlp=None)


def build_problem(robot: Robot, meas: Measurements, plate: Plate | None = None,
                  options: IdentifyOptions | None = None, *, build_nlp: bool = True
                  ) -> IdentificationProblem:
    """The identification problem of the touches ``meas`` on the model ``robot``.

    Decides the identifiable parameters (``optcal.identifiability.analyse``), drops holes
    touched fewer than twice (without the plate; with a warning), sets bounds, the initial
    guess (corrections 0; hole points from the nominal model, or placement poses by Kabsch of
    the pattern onto the nominal points) and builds (or reuses, per problem shape) the NLP.
    """
    options = options or IdentifyOptions()
    notes: list[str] = []
    if plate is not None:
        for name in meas.placements():
            if name not in plate.placements and meas.has_placement:
                raise OptcalError(f"{meas.file}: placement '{name}' is not in the plate file "
                                  f"(known: {', '.join(plate.placements)})")
        for h in set(meas.hole.tolist()):
            if h not in plate.holes:
                raise OptcalError(f"{meas.file}: hole '{h}' is not in the plate file")
    rows, group, keys, dropped = _groups(meas, plate)
    for d in dropped:
        msg = (f"hole {d['hole']} of placement {d['placement']} was {d['reason']}: "
               "it carries no information without the plate pattern and is dropped")
        warnings.warn(msg, stacklevel=2)
        notes.append(msg)
    if len(rows) == 0:
        raise UnidentifiableError([], "no hole is touched twice or more: nothing to identify")
    q = meas.q[rows]
    placement_names = tuple(dict.fromkeys(meas.placement[rows].tolist()))
    placement_index = np.array([placement_names.index(v) for v in meas.placement[rows]])
    holes = meas.hole[rows]
    few = thin_rows(group, ANALYSIS_TOUCHES)  # the rank needs the geometry, not every touch
    ident = analyse(robot, q[few], group[few], plate=plate,
                    placement=meas.placement[rows][few] if plate else None,
                    hole=holes[few] if plate else None,
                    rng=np.random.default_rng(options.seed), fixed=options.fixed,
                    free=options.free, tolerance=options.rank_tolerance)
    free = ident.free
    if free.size == 0:
        raise UnidentifiableError([], "no parameter is identifiable from these touches")
    if not ident.scale_observable:
        kept = [n for n, r in zip(ident.names, ident.reasons, strict=True)
                if r is Reason.SCALE]
        notes.append("the overall scale is not observable: no plate pattern and no prismatic "
                     f"joint moving within a hole's touches; {', '.join(kept)} "
                     "kept at the nominal value, so the calibrated lengths keep the nominal's "
                     "overall scale (use --plate for a length reference)")
    p0 = robot.parameters()
    scales = column_scales(robot)[free]
    bound = _bounds(robot, free, options)
    layout = layout_for(robot.n_joints)
    precision = np.zeros(len(free))
    for name, sig in options.prior.items():
        k = layout.index(name)
        if k in free:
            precision[list(free).index(k)] = (scales[list(free).index(k)] / float(sig)) ** 2
    pos0 = sphere_jacobian(robot, q, p0)[0]
    H = len(keys)
    means = np.zeros((H, 3))
    np.add.at(means, group, pos0)
    means /= np.bincount(group, minlength=H)[:, None]
    if plate is None:
        nuisance0 = means.ravel()
        plate_points, R0 = None, None
    else:
        seated = dict(zip(plate.hole_ids, plate.seated_points_plate(), strict=True))
        c_plate = np.array([seated[h] for h in holes])
        R0 = np.zeros((len(placement_names), 3, 3))
        nuisance0 = np.zeros(6 * len(placement_names))
        plate_points = np.empty_like(c_plate)
        hole_of_key = np.array([k[1] for k in keys], dtype=object)
        place_of_key = np.array([k[0] for k in keys], dtype=object)
        for k, name in enumerate(placement_names):
            sel = place_of_key == name
            src = np.array([seated[h] for h in hole_of_key[sel]])
            if sel.sum() >= 3:
                R, t = rigid_fit(src, means[sel])
            else:  # too few holes for Kabsch: the plate file's rotation
                R = plate.placements[name].T_world_plate()[:3, :3] if name in \
                    plate.placements else np.eye(3)
                t = means[sel].mean(axis=0) - R @ src.mean(axis=0)
            R0[k] = R
            nuisance0[6 * k + 3:6 * k + 6] = t
            rsel = placement_index == k
            plate_points[rsel] = c_plate[rsel] @ R.T
    x0 = np.concatenate([np.zeros(len(free)), nuisance0])
    lbx = np.concatenate([-bound / scales, np.full(nuisance0.size, -np.inf)])
    ubx = np.concatenate([bound / scales, np.full(nuisance0.size, np.inf)])
    problem = IdentificationProblem(
        robot=robot, meas=meas, plate=plate, options=options, rows=rows, q=q, group=group,
        hole_keys=tuple(keys), placements=placement_names, placement_index=placement_index,
        identifiability=ident, free=free, p0=p0, scales=scales, bound_internal=bound,
        lbx=lbx, ubx=ubx, x0=x0, prior_precision=precision, plate_points=plate_points,
        R0=R0, dropped_holes=tuple(dropped), warnings=tuple(notes), nlp=None)
    if build_nlp and options.method is Method.NLP and not auto_lm(problem):
        problem = replace(problem, nlp=nlp_for(problem))
    return problem


def auto_lm(problem: IdentificationProblem) -> bool:
    """Whether method nlp is solved by the LM path: hessian 'auto' and more than
    AUTO_LM_TOUCHES touches (the IPOPT NLP is then not built at all)."""
    return (problem.options.method is Method.NLP and problem.options.hessian == "auto"
            and problem.n_touches > AUTO_LM_TOUCHES)


def exact_hessian(problem: IdentificationProblem) -> bool:
    """Whether IPOPT gets the exact Hessian of the Lagrangian (``hessian='exact'``, or
    'auto' up to EXACT_HESSIAN_MAX_TOUCHES touches) or its Gauss-Newton part (exact loss
    curvature times J^T J; the gradient is exact either way, so is the optimum)."""
    match problem.options.hessian:
        case "exact":
            return True
        case "gauss-newton":
            return False
        case "auto":
            return problem.n_touches <= EXACT_HESSIAN_MAX_TOUCHES
        case other:
            raise ModelError(f"hessian must be 'auto', 'exact' or 'gauss-newton', not {other!r}")


def nlp_for(problem: IdentificationProblem) -> NLPSolver:
    """The (cached) IPOPT solver of the problem's shape: robot (structure and the fixed
    parameters' values), loss, free set, touches per hole/placement, nuisance kind."""
    robot, opts = problem.robot, problem.options
    key = (tuple(j.type for j in robot.joints), tuple(problem.p0.tolist()), opts.loss,
           exact_hessian(problem),
           problem.uses_plate, tuple(problem.free.tolist()), tuple(problem.scales.tolist()),
           problem.n_touches, tuple(problem.group.tolist()) if not problem.uses_plate
           else tuple(problem.placement_index.tolist()), opts.max_iter, opts.tol)
    cached = _SOLVER_CACHE.get(key)
    if cached is not None:
        return cached
    t0 = time.perf_counter()
    N, n, m = problem.n_touches, robot.n_joints, len(problem.free)
    fun = touch_functions_for(problem)
    hess_kind = "hess" if exact_hessian(problem) else "gn_hess"
    x_d = ca.MX.sym("x", m)
    Q = ca.MX.sym("q", n, N)
    W = ca.MX.sym("w", N)
    s = ca.MX.sym("s")
    prior = ca.MX.sym("prior", m)
    if not problem.uses_plate:
        H = len(problem.hole_keys)
        C = ca.MX.sym("points", 3, H)
        sel = ca.DM(ca.Sparsity.triplet(H, N, problem.group.tolist(), list(range(N))),
                    [1.0] * N)
        Ct = ca.mtimes(C, sel)
        losses = fun["point_loss"].map(N, "serial")(Q, x_d, Ct, W.T, s)
        H_local = fun["point_" + hess_kind].map(N, "serial")(Q, x_d, Ct, W.T, s)
        hess = _assemble_hessian(H_local, sel, m, 3, H)
        nuis = ca.vec(C)
        params = [ca.vec(Q), W, s, prior]
    else:
        K = len(problem.placements)
        V = ca.MX.sym("poses", 6, K)
        sel = ca.DM(ca.Sparsity.triplet(K, N, problem.placement_index.tolist(),
                                        list(range(N))), [1.0] * N)
        Vt = ca.mtimes(V, sel)
        Aplate = ca.MX.sym("plate_points", 3, N)
        losses = fun["pose_loss"].map(N, "serial")(Q, x_d, Vt[0:3, :], Vt[3:6, :], Aplate,
                                                   W.T, s)
        H_local = fun["pose_" + hess_kind].map(N, "serial")(Q, x_d, Vt[0:3, :], Vt[3:6, :],
                                                           Aplate,
                                                    W.T, s)
        hess = _assemble_hessian(H_local, sel, m, 6, K)
        nuis = ca.vec(V)
        params = [ca.vec(Q), W, ca.vec(Aplate), s, prior]
    f = ca.sum2(losses) + 0.5 * ca.dot(prior, x_d * x_d)
    xv, pv = ca.vertcat(x_d, nuis), ca.vertcat(*params)
    nlp = {"x": xv, "p": pv, "f": f}
    n_x = int(xv.numel())
    hess = hess + ca.diagcat(ca.diag(prior), ca.MX(n_x - m, n_x - m))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
    hess_lag = ca.Function("nlp_hess_l", [xv, pv, lam_f, lam_g], [ca.triu(lam_f * hess)],
                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    ipopt = {"print_level": 0, "sb": "yes", "tol": opts.tol, "max_iter": opts.max_iter,
             "acceptable_tol": 1e-6, "acceptable_obj_change_tol": 1e-14, "acceptable_iter": 2,
             "mu_strategy": "adaptive",
             "hessian_approximation": "exact"}
    solver = ca.nlpsol("identify", "ipopt", nlp, {"hess_lag": hess_lag, "print_time": False,
                                                  "ipopt": ipopt})
    # Later stages start at the previous solution with its multipliers: a small barrier
    # parameter and no push away from the bounds (IPOPT's warm start).
    warm = dict(ipopt, warm_start_init_point="yes", mu_init=1e-8, mu_strategy="monotone",
                warm_start_bound_push=1e-9, warm_start_mult_bound_push=1e-9)
    warm_solver = ca.nlpsol("identify_warm", "ipopt", nlp, {
        "hess_lag": hess_lag, "print_time": False, "ipopt": warm})
    out = NLPSolver(nlp=nlp, solver=solver, warm_solver=warm_solver, functions=fun,
                    n_delta=m, n_nuisance=int(nuis.numel()),
                    build_time_s=time.perf_counter() - t0)
    if len(_SOLVER_CACHE) > 32:
        _SOLVER_CACHE.clear()
    _SOLVER_CACHE[key] = out
    return out


# --------------------------------------------------------------------- solving
@dataclass(frozen=True)
class FitStage:
    """One NLP solve: status, iterations, time, objective."""

    x: np.ndarray
    status: str
    success: bool
    iterations: int
    time_s: float
    objective: float


def _solve_nlp(problem: IdentificationProblem, x0: np.ndarray, weights: np.ndarray,
               loss_scale: float, sigma: float, lam_x0: np.ndarray | None = None
               ) -> tuple[FitStage, np.ndarray]:
    nlp = problem.nlp if problem.nlp is not None else nlp_for(problem)
    args = {"x0": x0, "p": problem.nlp_parameters(weights, loss_scale, sigma),
            "lbx": problem.lbx, "ubx": problem.ubx}
    solver = nlp.solver
    if lam_x0 is not None:
        args["lam_x0"] = lam_x0
        solver = nlp.warm_solver
    t0 = time.perf_counter()
    sol = solver(**args)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    if lam_x0 is not None and not stats.get("success"):  # the warm start failed: cold
        args.pop("lam_x0")
        sol = nlp.solver(**args)
        elapsed = time.perf_counter() - t0
        stats = nlp.solver.stats()
    return FitStage(x=np.asarray(sol["x"]).ravel(), status=str(stats.get("return_status")),
                    success=bool(stats.get("success")), iterations=int(stats.get("iter_count",
                                                                                   0)),
                    time_s=elapsed, objective=float(sol["f"])), np.asarray(sol["lam_x"]).ravel()


def noise_dof(problem: IdentificationProblem, n_used: int) -> int:
    """Degrees of freedom of the residuals: 3 N_used - m - nuisance."""
    return max(3 * n_used - len(problem.free) - problem.n_nuisance, 1)


def robust_sigma(res: np.ndarray, used: np.ndarray, dof: int) -> float:
    """Robust per-axis noise (mm): 1.4826 MAD of the residual components of the used touches,
    corrected for the fitted degrees of freedom."""
    comp = res[used].ravel()
    if comp.size == 0:
        return 0.0
    mad = 1.4826 * float(np.median(np.abs(comp - np.median(comp))))
    return mad * math.sqrt(comp.size / max(dof, 1))


def rms_sigma(res: np.ndarray, used: np.ndarray, dof: int) -> float:
    """Per-axis noise (mm) from the sum of squares with the degrees of freedom."""
    return math.sqrt(float(np.sum(res[used] ** 2)) / max(dof, 1))


@dataclass(frozen=True)
class FitOutcome:
    """The raw outcome of the staged fit (before the result is assembled)."""

    x: np.ndarray
    weights: np.ndarray  # (N,) 1 used, 0 excluded as outlier
    sigma: float
    loss_scale: float
    stages: tuple[FitStage, ...]
    refits: int
    solver_name: str
    choice: str = ""  # why this solver, when it was chosen automatically


def fit(problem: IdentificationProblem, stage_solver=None) -> FitOutcome:
    """The staged robust fit with outlier exclusion (see the module docstring).

    ``stage_solver(problem, x0, weights, loss_scale, sigma, lam) -> (FitStage, lam)`` solves
    one stage (default IPOPT; ``optcal.lm`` passes its own).
    """
    solve_stage = stage_solver or _solve_nlp
    opts = problem.options
    N = problem.n_touches
    weights = np.ones(N)
    stages = []
    few = thin_rows(problem.group)
    first = problem if len(few) == N else subproblem(problem, few)
    mixed = stage_solver is None and opts.first_stage == "lm"
    first_solver = _lm_stage() if mixed else solve_stage
    warm_solver = partial(_lm_stage(), cost_tol=COARSE_COST_TOL)
    stage, lam = first_solver(first, problem.x0, np.ones(len(few)), COARSE_SCALE_MM,
                              COARSE_SCALE_MM, None)
    if mixed:  # IPOPT's warm start from the Gauss-Newton point: no active bound expected
        lam = np.zeros(len(problem.x0))
        stage = replace(stage, status="lm: " + stage.status)
    stages.append(stage)
    x = stage.x
    dof = noise_dof(problem, N)
    res = problem.residuals(x)
    sigma = max(robust_sigma(res, weights > 0, dof), NOISE_FLOOR_MM)
    refits = 0
    excluded = np.zeros(N, dtype=bool)
    while True:
        scale = opts.huber_k * sigma if opts.loss is not Loss.SQUARED else 1.0
        if mixed:  # Gauss-Newton steps on this stage's problem first: IPOPT starts at its point
            pre, _ = warm_solver(problem, x, weights, scale, sigma, 1e-6)
            stages.append(replace(pre, status="lm (warm start): " + pre.status))
            x = pre.x
        stage, lam = solve_stage(problem, x, weights, scale, sigma, lam)
        stages.append(stage)
        x = stage.x
        res = problem.residuals(x)
        used = weights > 0
        dof = noise_dof(problem, int(used.sum()))
        sigma_r = max(robust_sigma(res, used, dof), NOISE_FLOOR_MM)
        if opts.keep_outliers or refits >= opts.max_refits:
            sigma = sigma_r
            break
        norm = np.linalg.norm(res, axis=1)
        limit = max(opts.outlier_sigma * sigma_r * math.sqrt(3.0), OUTLIER_FLOOR_MM)
        new = (norm > limit) & ~excluded
        if not new.any():
            sigma = sigma_r
            break
        excluded |= new
        if problem.plate is None:  # never leave a hole with fewer than 2 used touches
            for g in np.unique(problem.group[excluded]):
                rows = problem.group == g
                if np.sum(rows & ~excluded) < 2:
                    keep = np.flatnonzero(rows)[np.argsort(norm[rows])[:2]]
                    excluded[keep] = False
        weights = np.where(excluded, 0.0, 1.0)
        refits += 1
        sigma = sigma_r
        if not (weights > 0).any():
            break
    return FitOutcome(x=x, weights=weights, sigma=sigma,
                      loss_scale=opts.huber_k * sigma if opts.loss is not Loss.SQUARED
                      else 1.0, stages=tuple(stages), refits=refits,
                      solver_name="ipopt" if stage_solver is None else "lm-osqp")


def solve(problem: IdentificationProblem):
    """Fit the problem (by its options' method) and assemble the IdentificationResult."""
    from optcal.result import assemble_result

    t0 = time.perf_counter()
    match problem.options.method:
        case Method.NLP if auto_lm(problem):
            from optcal.lm import lm_stage

            outcome = replace(fit(problem, stage_solver=lm_stage), choice=(
                f"lm-osqp chosen automatically: {problem.n_touches} touches > "
                f"{AUTO_LM_TOUCHES} with method nlp and hessian 'auto' (the same objective and "
                "optimum; hessian='gauss-newton' or 'exact' keeps IPOPT)"))
        case Method.NLP:
            outcome = fit(problem)
        case Method.LM:
            from optcal.lm import lm_stage

            outcome = fit(problem, stage_solver=lm_stage)
        case Method.PAPER:
            raise ModelError("the paper method is run by identify(), not solve()")
    return assemble_result(problem, outcome, total_time_s=time.perf_counter() - t0)


_BLAS = None


def one_blas_thread():
    """A context with BLAS/LAPACK limited to one thread. The dense algebra here is on tall,
    thin matrices (at most a few 10k x 40): threads give nothing, and on a busy machine
    OpenBLAS's threads made an SVD or QR 10x slower (0.03 s single-threaded against 0.3-0.5 s
    for a 30000 x 20 SVD on 2 loaded cores)."""
    global _BLAS
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - a declared dependency
        import contextlib

        return contextlib.nullcontext()
    if _BLAS is None:
        _BLAS = ThreadpoolController()
    return _BLAS.limit(limits=1, user_api="blas")


def identify(robot: Robot, meas: Measurements, plate: Plate | None = None, *,
             validation: bool = True, leave_one_out: bool = False, truth: Robot | None = None,
             **options):
    """Identify the parameter corrections of ``robot`` from the touches ``meas``.

    Keywords are the fields of ``IdentifyOptions`` (``method='nlp'|'lm'|'paper'``,
    ``loss``, ``bounds``, ``fixed``, ``free``, ``keep_outliers``, ``prior``, ...), plus
    ``validation`` (the hole-spacing figures, ``optcal.validation``), ``leave_one_out``
    (with the plate: refit without each hole in turn) and ``truth`` (a true robot, for
    simulations: errors after rigid alignment, ``optcal.alignment``).
    Returns an ``optcal.result.IdentificationResult`` (``.robot`` the calibrated robot).
    """
    with one_blas_thread():
        return _identify(robot, meas, plate, validation=validation,
                         leave_one_out=leave_one_out, truth=truth, **options)


def _identify(robot: Robot, meas: Measurements, plate: Plate | None, *, validation: bool,
              leave_one_out: bool, truth: Robot | None, **options):
    opts = make_options(**options)
    if opts.method is Method.PAPER:
        from optcal.result import paper_result

        result = paper_result(robot, meas, plate, opts)
    else:
        result = solve(build_problem(robot, meas, plate, opts))
    if validation:
        result = add_validation(result, meas, plate, opts if leave_one_out else None)
    if truth is not None:
        result = add_truth(result, truth, plate, seed=opts.seed)
    return result


def add_validation(result, meas: Measurements, plate: Plate | None,
                   leave_one_out: IdentifyOptions | None = None, progress=None):
    """The result with schema B's ``validation`` (hole spacing before/after; with
    ``leave_one_out`` options and a plate, also refits without each hole in turn)."""
    from optcal.validation import ValidationWarning, leave_one_hole_out, validate

    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ValidationWarning)
        loo = None
        if leave_one_out is not None and plate is not None and result.fit_state is not None:
            loo = leave_one_hole_out(meas, plate, _held_out_refit(*result.fit_state),
                                     progress=progress)
        figures = validate(result.nominal, result.robot, meas, plate, leave_one_out=loo)
    notes += list(dict.fromkeys(str(w.message) for w in caught))
    return result.with_sections(validation=figures.to_dict(),
                                warnings=tuple(dict.fromkeys(result.warnings + tuple(notes))))


def _held_out_refit(problem: IdentificationProblem, outcome: FitOutcome):
    """``refit(subset) -> Robot`` for leave-one-hole-out: the same problem (same identifiable
    set, loss scale and outliers) with the touches missing from ``subset`` given weight 0,
    solved by the Gauss-Newton path (``optcal.lm``) from the full fit's solution."""
    lines = problem.meas.lines[problem.rows]

    def refit(subset: Measurements) -> Robot:
        kept = np.isin(lines, subset.lines)
        weights = outcome.weights * kept
        # The Gauss-Newton path from the full fit's optimum: a few cheap steps (both paths
        # reach the same optimum, to 1e-4 mm; tested).
        stage, _ = _lm_stage()(problem, outcome.x, weights, outcome.loss_scale,
                               outcome.sigma, 1e-6)
        return problem.robot.with_parameters(problem.parameters_of(stage.x))

    return refit


def _lm_stage():
    from optcal.lm import lm_stage

    return lm_stage


def add_truth(result, truth: Robot, plate: Plate | None, seed: int = 0):
    """The result with schema B's ``truth``: errors of the nominal and of the calibrated
    model against ``truth`` after the best rigid alignment (plate region with a plate, the
    workspace otherwise; both regions are given)."""
    from optcal.alignment import evaluate_models

    evaluation = evaluate_models(result.nominal, truth, result.robot, plate,
                                 rng=np.random.default_rng(seed))
    regions = evaluation.to_dict()
    main = "plate" if plate is not None else "workspace"
    doc = {"file": None, "region": main, "nominal": regions[main]["nominal"],
           "model": regions[main]["model"], "regions": regions}
    return result.with_sections(truth=doc)


# --------------------------------------------------------------------- after the fit
def information_jacobian(problem: IdentificationProblem, x: np.ndarray,
                         rows: np.ndarray | None = None) -> np.ndarray:
    """The nuisance-eliminated Jacobian (3N', m) of the used touches w.r.t. the internal
    corrections of the free parameters (mm per mm / rad), at NLP variables x."""
    from optcal.result import position_jacobian

    rows = np.arange(problem.n_touches) if rows is None else rows
    pos, J = position_jacobian(problem, x, problem.q[rows])
    if problem.uses_plate:
        A = eliminate_poses(J, problem.placement_index[rows], problem.points_of(x)[rows])
    else:
        A = eliminate_points(J, problem.group[rows])
    return A.reshape(-1, len(problem.free))
