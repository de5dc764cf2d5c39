"""A small MAP calibration of the Panda for research on the shared MUKCa data (numpy only).

Not optcal's identification: a prototype to measure which model terms and priors make a
calibration hold on held-out placements. Pieces:

- ``mdh_fk``: numpy MDH forward kinematics (optcal's convention, base = identity) with the
  exact Jacobians of the sphere centre w.r.t. every alpha, a, theta, d, the tool xyz and the
  joint values (screw axes of the frame chain); checked against ``optcal.model.kinematics``;
- joint-space terms on top of the geometry, ``q_model = q + dq(q)``:
  compliance under gravity ``dq_j = -c_j tau_j(q)`` (tau the generalised gravity of the
  Panda of ``example-robot-data``, hand included, by Pinocchio; optionally plus an unknown
  payload m at the ball: ``tau += m g dz_ball/dq``), and first-harmonic errors
  ``dq_j = s_j sin(q_j) + k_j cos(q_j)``;
- the plate pattern of two (or more) sockets on a line: per placement the mid point (3) and
  the direction (azimuth, elevation) of the line (5 unknowns; the roll about the line is
  not observable with two sockets);
- ``fit``: Levenberg-Marquardt on ``[r / sigma_n ; (x - x0) / sigma_prior]`` (MAP with a
  Gaussian prior on every model correction, none on the placements), squared or Huber loss
  (IRLS), the noise sigma_n re-estimated from the residuals; the posterior covariance.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

threadpool_limits(limits=1)  # small dense algebra: one BLAS thread is 5x faster here

BENCH = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(BENCH))
sys.path.insert(0, str(BENCH.parent))

import mukca  # noqa: E402  (benchmarks/mukca.py)

from optcal.model.robot import Robot  # noqa: E402

G = 9.81
GEOMETRY_KEYS = ("alpha", "a", "theta", "d")


# --------------------------------------------------------------------- numpy MDH
def rows_of(robot: Robot) -> np.ndarray:
    return np.array([[j.alpha, j.a, j.theta, j.d, j.beta] for j in robot.joints])


def mdh_fk(rows: np.ndarray, tool: np.ndarray, q: np.ndarray, jacobians: bool = True):
    """Sphere centres (N, 3) mm and, with ``jacobians``, d p / d [alpha, a, theta, d] per
    row (N, 3, n, 4), d p / d tool (N, 3, 3) and d p / d q (N, 3, n). Base = identity."""
    N, n = q.shape
    T = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    saved = []
    for i in range(n):
        alpha, a, theta, d, beta = rows[i]
        ca_, sa = math.cos(alpha), math.sin(alpha)
        A = np.array([[1, 0, 0, a], [0, ca_, -sa, 0], [0, sa, ca_, 0], [0, 0, 0, 1.0]])
        Tp = T
        T1 = Tp @ A  # after Rx(alpha) Tx(a): the joint axis frame before Rz
        th = theta + q[:, i]
        c, s = np.cos(th), np.sin(th)
        Rz = np.zeros((N, 4, 4))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
        Rz[:, 2, 3] = d
        cb, sb = math.cos(beta), math.sin(beta)
        Ry = np.array([[cb, 0, sb, 0], [0, 1, 0, 0], [-sb, 0, cb, 0], [0, 0, 0, 1.0]])
        T = T1 @ Rz @ Ry
        saved.append((Tp, T1))
    p = T[:, :3, :3] @ tool + T[:, :3, 3]
    if not jacobians:
        return p
    J = np.empty((N, 3, n, 4))
    Jq = np.empty((N, 3, n))
    for i, (Tp, T1) in enumerate(saved):
        x0, o0 = Tp[:, :3, 0], Tp[:, :3, 3]
        z1, o1 = T1[:, :3, 2], T1[:, :3, 3]
        J[:, :, i, 0] = np.cross(x0, p - o0)
        J[:, :, i, 1] = x0
        J[:, :, i, 2] = Jq[:, :, i] = np.cross(z1, p - o1)
        J[:, :, i, 3] = z1
    return p, J, T[:, :3, :3], Jq


# --------------------------------------------------------------------- gravity torques
def erd_panda_urdf() -> Path:
    """The Panda URDF of the ``example-robot-data`` package (with inertials)."""
    import pinocchio

    share = Path(pinocchio.__file__).resolve()
    for parent in share.parents:
        candidate = parent / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / \
            "panda_description" / "urdf" / "panda.urdf"
        if candidate.is_file():
            return candidate
    raise SystemExit("example-robot-data is not installed: pip install example-robot-data")


@lru_cache(maxsize=1)
def _erd_model():
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(erd_panda_urdf()))
    return model, model.createData()


def gravity_torques(q: np.ndarray) -> np.ndarray:
    """Generalised gravity (N, 7) Nm of the arm with the hand (example-robot-data), q rad."""
    import pinocchio as pin

    model, data = _erd_model()
    out = np.empty((len(q), 7))
    full = pin.neutral(model)
    for k, qk in enumerate(q):
        full[:7] = qk
        out[k] = pin.computeGeneralizedGravity(model, data, full)[:7]
    return out


def check_erd_kinematics(nominal: Robot, count: int = 200) -> float:
    """Largest distance (mm) between panda_hand_tcp of the example-robot-data URDF and of
    the shared nominal URDF over random configurations (same kinematics to the hand)."""
    from optcal.files.urdf import load_urdf_chain

    ours = load_urdf_chain(mukca.MUKCA / "urdf" / "panda.urdf", "panda_link0", "panda_hand_tcp")
    theirs = load_urdf_chain(erd_panda_urdf(), "panda_link0", "panda_hand_tcp")
    rng = np.random.default_rng(0)
    lo, hi = nominal.joint_limits()
    q = lo + (hi - lo) * rng.random((count, 7))
    return float(np.max(np.linalg.norm(ours.tip_poses(q)[:, :3, 3] - theirs.tip_poses(q)[:, :3, 3],
                                       axis=1)))


# --------------------------------------------------------------------- model terms
@dataclass(frozen=True)
class Terms:
    """Which terms the model has, and the prior 1-sigmas of their corrections.

    sigma_length mm (a, d, tool), sigma_angle rad (alpha, theta); compliance joints (0-based)
    with prior sigma_compliance rad/Nm and an optional payload (kg, prior sigma_payload);
    harmonic joints with prior sigma_harmonic rad. ``fixed`` geometry names stay nominal."""

    sigma_length: float = 1e3
    sigma_angle: float = math.radians(60.0)
    compliance: tuple[int, ...] = ()
    sigma_compliance: float = 1e-3
    payload: bool = False
    sigma_payload: float = 1.0
    harmonic: tuple[int, ...] = ()
    sigma_harmonic: float = math.radians(1.0)
    fixed: tuple[str, ...] = ()
    sigma_tool: float | None = None  # prior of tool_x, y, z (mm); None: sigma_length
    compliance_mean: tuple[float, ...] | None = None  # prior means of the c_j (rad/Nm)

    def label(self) -> str:
        out = []
        if self.sigma_length < 100:
            out.append(f"MAP {self.sigma_length:g} mm/{math.degrees(self.sigma_angle):g} deg")
        else:
            out.append("ML")
        if self.compliance:
            out.append("C" + "".join(str(j + 1) for j in self.compliance)
                       + ("+m" if self.payload else ""))
        if self.harmonic:
            out.append("H" + "".join(str(j + 1) for j in self.harmonic))
        return " ".join(out)


@dataclass
class Layout:
    """Index ranges of the unknown vector: geometry (4n + 3), compliance, payload,
    harmonics (2 per joint), then 5 per placement."""

    n: int
    terms: Terms
    placements: tuple[str, ...]
    names: list[str] = field(default_factory=list)

    def __post_init__(self):
        for i in range(self.n):
            self.names += [f"{k}{i + 1}" for k in GEOMETRY_KEYS]
        self.names += ["tool_x", "tool_y", "tool_z"]
        self.geo = slice(0, len(self.names))
        self.names += [f"c{j + 1}" for j in self.terms.compliance]
        self.comp = slice(self.geo.stop, len(self.names))
        self.names += ["payload"] if self.terms.payload else []
        self.pay = slice(self.comp.stop, len(self.names))
        for j in self.terms.harmonic:
            self.names += [f"sin{j + 1}", f"cos{j + 1}"]
        self.harm = slice(self.pay.stop, len(self.names))
        self.model_size = len(self.names)
        for pl in self.placements:
            self.names += [f"{pl}.{k}" for k in ("mx", "my", "mz", "az", "el")]

    def prior_mean(self) -> np.ndarray:
        """Prior mean of every unknown (0 but for ``compliance_mean``)."""
        m = np.zeros(len(self.names))
        if self.terms.compliance_mean is not None:
            m[self.comp] = self.terms.compliance_mean
        return m

    def prior_sigma(self) -> np.ndarray:
        """Prior 1-sigma of every model unknown (inf for the placements)."""
        t = self.terms
        s = np.full(len(self.names), np.inf)
        for k, name in enumerate(self.names[self.geo]):
            angle = name.startswith(("alpha", "theta"))
            s[k] = t.sigma_angle if angle else t.sigma_length
            if name.startswith("tool") and t.sigma_tool is not None:
                s[k] = t.sigma_tool
            if name in t.fixed:
                s[k] = 1e-9
        s[self.comp] = t.sigma_compliance
        s[self.pay] = t.sigma_payload
        s[self.harm] = t.sigma_harmonic
        return s


@dataclass(frozen=True)
class Data:
    """Touches of some placements: joint values, placement index, hole position on the
    plate's line (mm), gravity torques."""

    q: np.ndarray
    placement: np.ndarray
    along: np.ndarray
    names: tuple[str, ...]
    tau: np.ndarray
    lines: np.ndarray

    @staticmethod
    def of(robot_data: mukca.RobotData, placements: Sequence[str]) -> Data:
        rows = robot_data.rows(placements)
        meas = robot_data.meas.subset(rows)
        names = tuple(dict.fromkeys(meas.placement.tolist()))
        index = np.array([names.index(p) for p in meas.placement])
        x = np.array([robot_data.plate.holes[h][0] for h in meas.hole])
        return Data(meas.q, index, x, names, _tau(robot_data.name)[rows], meas.lines)


@cache
def _tau(name: str) -> np.ndarray:
    return gravity_torques(mukca.load_robot_data(name).meas.q)


class Model:
    """The nominal robot plus corrections ``x[:layout.model_size]`` (see Layout)."""

    def __init__(self, nominal: Robot, layout: Layout, x: np.ndarray):
        self.nominal, self.layout, self.x = nominal, layout, np.asarray(x, dtype=float)

    def rows_tool(self):
        L, x = self.layout, self.x
        rows = rows_of(self.nominal).copy()
        rows[:, :4] += x[L.geo][:4 * L.n].reshape(L.n, 4)
        tool = np.array(self.nominal.tool_xyz) + x[L.geo][4 * L.n:]
        return rows, tool

    def dq(self, q: np.ndarray, tau: np.ndarray | None) -> tuple[np.ndarray, dict]:
        """Joint-space correction (N, n) and its derivatives w.r.t. the term unknowns."""
        L, x, t = self.layout, self.x, self.layout.terms
        dq = np.zeros_like(q)
        parts = {}
        if t.compliance or t.payload:
            if tau is None:
                tau = gravity_torques(q)
            load = tau.copy()
            if t.payload:
                _, _, _, Jq = mdh_fk(*self.rows_tool(), q)
                unit = G * Jq[:, 2, :] / 1000.0  # Nm per kg at the ball (z up, mm -> m)
                load = load + x[L.pay][0] * unit
                parts["payload_unit"] = unit
            c = np.zeros(L.n)
            c[list(t.compliance)] = x[L.comp]
            dq -= c * load
            parts["load"], parts["c"] = load, c
        if t.harmonic:
            h = x[L.harm].reshape(-1, 2)
            for k, j in enumerate(t.harmonic):
                dq[:, j] += h[k, 0] * np.sin(q[:, j]) + h[k, 1] * np.cos(q[:, j])
        return dq, parts

    def positions(self, q: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        dq, _ = self.dq(q, tau)
        return mdh_fk(*self.rows_tool(), q + dq, jacobians=False)

    def residuals(self, data: Data, jacobian: bool = True):
        """Touch residuals (N, 3) mm and d r / d x (N, 3, len(x))."""
        L, x, t = self.layout, self.x, self.layout.terms
        rows, tool = self.rows_tool()
        dq, parts = self.dq(data.q, data.tau)
        p, Jg, R, Jq = mdh_fk(rows, tool, data.q + dq)
        K = len(L.placements)
        P = x[L.model_size:].reshape(K, 5)
        m, az, el = P[data.placement, :3], P[data.placement, 3], P[data.placement, 4]
        u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        r = p - m - data.along[:, None] * u
        if not jacobian:
            return r, None
        N = len(r)
        J = np.zeros((N, 3, len(x)))
        J[:, :, :4 * L.n] = Jg.reshape(N, 3, 4 * L.n)
        J[:, :, 4 * L.n:L.geo.stop] = R
        if t.compliance:
            cols = np.arange(L.comp.start, L.comp.stop)
            J[:, :, cols] = -Jq[:, :, list(t.compliance)] * parts["load"][:, None,
                                                                          list(t.compliance)]
        if t.payload:
            J[:, :, L.pay.start] = -np.einsum("nij,nj->ni", Jq,
                                              parts["c"] * parts["payload_unit"])
        for k, j in enumerate(t.harmonic):
            J[:, :, L.harm.start + 2 * k] = Jq[:, :, j] * np.sin(data.q[:, j])[:, None]
            J[:, :, L.harm.start + 2 * k + 1] = Jq[:, :, j] * np.cos(data.q[:, j])[:, None]
        du_az = np.column_stack([-np.cos(el) * np.sin(az), np.cos(el) * np.cos(az),
                                 np.zeros(N)])
        du_el = np.column_stack([-np.sin(el) * np.cos(az), -np.sin(el) * np.sin(az), np.cos(el)])
        base = L.model_size + 5 * data.placement
        idx = np.arange(N)
        for a in range(3):
            J[idx, a, base + a] = -1.0
        J[idx, :, base + 3] = -data.along[:, None] * du_az
        J[idx, :, base + 4] = -data.along[:, None] * du_el
        return r, J


# --------------------------------------------------------------------- the fit
@dataclass
class FitResult:
    model: Model
    sigma_noise: float  # per axis, mm
    residual_rms: float  # per touch (3D), mm
    covariance: np.ndarray  # posterior, all unknowns
    weights: np.ndarray  # per touch (IRLS)
    iterations: int
    residuals: np.ndarray = None


def initial_placements(nominal: Robot, data: Data) -> np.ndarray:
    out = []
    for k in range(len(data.names)):
        mine = data.placement == k
        p = mdh_fk(rows_of(nominal), np.array(nominal.tool_xyz), data.q[mine], jacobians=False)
        xs = np.unique(data.along[mine])
        centres = np.array([p[data.along[mine] == v].mean(axis=0) for v in xs])
        d = centres[-1] - centres[0]
        az, el = math.atan2(d[1], d[0]), math.atan2(d[2], math.hypot(d[0], d[1]))
        mid = centres.mean(axis=0) - np.mean(xs) * d / np.linalg.norm(d)
        out += [*mid, az, el]
    return np.array(out)


def fit(nominal: Robot, data: Data, terms: Terms, *, loss: str = "squared",
        huber_k: float = 2.0, sigma_noise: float | None = None, max_iter: int = 60,
        x0: np.ndarray | None = None) -> FitResult:
    """MAP fit (see the module docstring). ``sigma_noise`` fixed, or estimated (None)."""
    layout = Layout(nominal.n_joints, terms, data.names)
    prior = layout.prior_sigma()
    has_prior = np.isfinite(prior)
    x = np.zeros(len(layout.names)) if x0 is None else x0.copy()
    if x0 is None:
        x[layout.model_size:] = initial_placements(nominal, data)
    sigma = 0.1 if sigma_noise is None else sigma_noise
    weights = np.ones(len(data.q))
    it_total = 0
    for _outer in range(4):  # sigma and IRLS weights, then the LM solve at fixed weights
        x, it, _ = _lm(nominal, layout, data, x, prior, has_prior, sigma, weights, max_iter,
                       layout.prior_mean())
        it_total += it
        r, _ = Model(nominal, layout, x).residuals(data, jacobian=False)
        norm = np.linalg.norm(r, axis=1)
        dof = max(3 * len(r) - _effective_params(nominal, layout, data, x, prior, has_prior,
                                                 sigma, weights), 1)
        new_weights = np.ones(len(r))
        if loss == "huber":
            scale = huber_k * sigma * math.sqrt(3)
            new_weights = np.where(norm <= scale, 1.0, scale / np.maximum(norm, 1e-300))
        new_sigma = math.sqrt(np.sum(new_weights * norm ** 2) / dof) if sigma_noise is None \
            else sigma
        done = abs(new_sigma - sigma) < 1e-4 * sigma and np.allclose(new_weights, weights,
                                                                       atol=1e-3)
        sigma, weights = new_sigma, new_weights
        if done:
            break
    model = Model(nominal, layout, x)
    r, J = model.residuals(data)
    A = _normal_matrix(J, weights, sigma, prior, has_prior)
    cov = np.linalg.pinv(A)
    return FitResult(model, sigma, float(np.sqrt(np.mean(np.sum(r ** 2, axis=1)))), cov,
                     weights, it_total, r)


def _normal_matrix(J, weights, sigma, prior, has_prior):
    N, _, P = J.shape
    Jw = (J * np.sqrt(weights)[:, None, None]).reshape(3 * N, P) / sigma
    A = Jw.T @ Jw
    A[has_prior, has_prior] += 1.0 / prior[has_prior] ** 2
    return A


def _effective_params(nominal, layout, data, x, prior, has_prior, sigma, weights) -> float:
    """Effective number of parameters (trace of the hat matrix) of the MAP fit."""
    _, J = Model(nominal, layout, x).residuals(data)
    N, _, P = J.shape
    Jw = (J * np.sqrt(weights)[:, None, None]).reshape(3 * N, P) / sigma
    A = Jw.T @ Jw
    B = A.copy()
    B[has_prior, has_prior] += 1.0 / prior[has_prior] ** 2
    return float(np.trace(np.linalg.solve(B, A)))


def _lm(nominal, layout, data, x, prior, has_prior, sigma, weights, max_iter, mean):
    def stacked(xv, jac=True):
        r, J = Model(nominal, layout, xv).residuals(data, jacobian=jac)
        w = np.sqrt(weights)[:, None]
        res = np.concatenate([(r * w).ravel() / sigma,
                              (xv - mean)[has_prior] / prior[has_prior]])
        if not jac:
            return res, None
        N, _, P = J.shape
        Jp = np.zeros((int(has_prior.sum()), P))
        Jp[np.arange(Jp.shape[0]), np.flatnonzero(has_prior)] = 1.0 / prior[has_prior]
        return res, np.vstack([(J * w[:, :, None]).reshape(3 * N, P) / sigma, Jp])

    res, J = stacked(x)
    cost = 0.5 * res @ res
    lam = 1e-3
    it = 0
    while it < max_iter:
        it += 1
        g = J.T @ res
        H = J.T @ J
        scale = np.sqrt(np.maximum(np.diag(H), 1e-12))
        Hs = H / np.outer(scale, scale)
        step = None
        for _ in range(30):
            try:
                step = -np.linalg.solve(Hs + lam * np.eye(len(x)), g / scale) / scale
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            new_res, _ = stacked(x + step, jac=False)
            new_cost = 0.5 * new_res @ new_res
            if new_cost < cost:
                lam = max(lam / 5, 1e-9)
                break
            lam *= 10
        else:
            break
        x = x + step
        improvement = cost - new_cost
        res, J = stacked(x)
        cost = 0.5 * res @ res
        if improvement < 1e-12 * max(cost, 1.0):
            break
    return x, it, cost


# --------------------------------------------------------------------- protocols
def fit_function(robot_data: mukca.RobotData, terms: Terms, **options):
    """``fit(placements) -> positions(q)`` for ``mukca.run_protocols``."""

    def fitted(placements: tuple[str, ...]):
        result = fit(robot_data.nominal, Data.of(robot_data, placements), terms, **options)
        return result.model.positions

    return fitted
