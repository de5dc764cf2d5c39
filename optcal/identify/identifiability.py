"""Which parameters a multi-hole data set can identify, and why the others cannot be.

Method:

1. The Jacobian ``d p_world_sphere / d p`` (all P = 5n + 9 parameters, and the joint terms
   of a layout with them, ``optcal.model.joint_terms``) is taken at the data set's joint values and
   at a slightly perturbed parameter point (seeded), because the exact nominal hides
   parameters a real robot shows (a probe exactly on the last axis, say).
2. The nuisance unknowns of the observations (``optcal.observations``) are eliminated: each
   hole's point (projector ``I - 11^T / k`` per group) or, with the plate pattern or an
   instrument, each placement's pose (projector onto the complement of ``[I, -[w]x]``, w the
   point relative to the placement's centroid).
3. Columns are scaled to common units (``column_scales``: angles times a characteristic
   length of the robot, mm per rad).
4. What is invisible whatever the data is taken out first, so that the touches' residuals
   cannot leak into the rank decision: the span of the base columns (a rigid motion of the
   world: touching holes cannot see the base) and, without a length reference, the uniform
   scaling of every length (``J @ lengths`` = the positions themselves, which the hole points
   absorb when the touches coincide).
5. The remaining columns are chosen tier by tier, by QR with column pivoting inside a tier,
   keeping a column while its residual norm exceeds ``tolerance`` times the largest singular
   value. The tiers put the natural parameters to fix last, so that they lose the ties:
   user-forced free parameters; ordinary parameters; then beta_i where axes i and i+1 are not
   parallel, d_i where they are, theta_n/d_n/beta_n (duplicates of tool_xyz); then the joint
   terms (the geometry explains what it can first); finally, without a length reference, the
   longest nominal link length (fixed for SCALE).

Each parameter gets a ``Reason``: IDENTIFIED, BASE (in the span of the base columns),
NOT_EXCITED (its column vanishes on this data), REDUNDANT (in the span of the kept columns;
``partner`` is the kept parameter carrying most of it), SCALE, USER_FIXED, NOT_INFORMED (a
fit found it not informed against its prior), NOT_MODELLED (a joint term the fit leaves
out).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from optcal.exceptions import ModelError
from optcal.model.joint_terms import term_basis
from optcal.model.kinematics import row_points, sphere_jacobian
from optcal.model.params import ParameterLayout, layout_for
from optcal.model.robot import Robot
from optcal.observations import ObservationSet

DEFAULT_TOLERANCE = 1e-8
PARALLEL_SIN = 1e-3  # |sin(alpha_{i+1})| below this: axes i and i+1 are parallel
ABSOLUTE_FLOOR = 1e-10  # scaled column norms (mm per mm) below this are round-off
PERTURB_LENGTH_MM = 0.05
PERTURB_ANGLE_RAD = 1e-3


class Reason(enum.Enum):
    """Why a parameter is fixed (or that it is identified)."""

    IDENTIFIED = "identified"
    BASE = "absorbed by the base"
    REDUNDANT = "redundant with another parameter"
    SCALE = "overall scale without a length reference"
    NOT_EXCITED = "not excited by this data"
    NOT_INFORMED = "not informed by these data (stays at its prior)"
    USER_FIXED = "fixed by the user"
    NOT_MODELLED = "joint term not in the model (--terms)"


@dataclass(frozen=True)
class Identifiability:
    """The identifiable parameter set of a data set (all arrays over the P parameters)."""

    names: tuple[str, ...]
    free: np.ndarray
    reasons: tuple[Reason, ...]
    partners: tuple[str | None, ...]
    rank: int
    tolerance: float
    singular_values: np.ndarray
    scales: np.ndarray
    scale_observable: bool

    @property
    def fixed(self) -> np.ndarray:
        """Indices of the parameters that are not identified."""
        return np.array([k for k, r in enumerate(self.reasons) if r is not Reason.IDENTIFIED],
                        dtype=int)

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(self.names[k] for k in self.free)

    def reason(self, name: str) -> Reason:
        return self.reasons[self.names.index(name)]

    def partner(self, name: str) -> str | None:
        return self.partners[self.names.index(name)]

    def table(self) -> str:
        """One line per parameter: name, status, partner."""
        lines = [f"rank {self.rank} of {len(self.names)} (tolerance {self.tolerance:g}), "
                 f"scale {'observable' if self.scale_observable else 'NOT observable'}"]
        for name, reason, partner in zip(self.names, self.reasons, self.partners, strict=True):
            extra = f" ({partner})" if partner else ""
            lines.append(f"  {name:<11} {reason.value}{extra}")
        return "\n".join(lines)

    __str__ = table


# --------------------------------------------------------------------- scales
def characteristic_length(robot: Robot) -> float:
    """mm per rad used to compare angle and length columns: sum of |a_i|, |d_i|, the largest
    |limit| of each prismatic joint and |tool_xyz|. Fixed per robot (nominal geometry)."""
    total = float(np.linalg.norm(robot.tool_xyz))
    for j in robot.joints:
        total += abs(j.a) + abs(j.d)
        if not j.is_revolute and j.limits is not None:
            total += max(abs(j.limits[0]), abs(j.limits[1]))
    return max(total, 1.0)


def column_scales(robot: Robot, layout: ParameterLayout | None = None) -> np.ndarray:
    """(P,) multipliers of the Jacobian's columns of ``layout`` (default the robot's
    geometric one): 1 for mm parameters, 1/L (rad per mm) for angles, L =
    ``characteristic_length`` (mm per rad), 1/(L tau0) for compliances (tau0 =
    ``optcal.model.params.COMPLIANCE_TORQUE_NM``).

    A scaled parameter is ``p / scale``: an angle counts as the arc (mm) it sweeps at the
    lever L, so every scaled column is in mm (at the sphere) per mm. Fixed per robot.
    """
    layout = layout or layout_for(robot.n_joints)
    return layout.scales(1.0 / characteristic_length(robot))


# --------------------------------------------------------------------- structure
def parallel_rows(robot: Robot) -> np.ndarray:
    """(n,) bool: axes i and i+1 are parallel (nominal |sin alpha_{i+1}| small); False for
    the last row, which has no next axis."""
    n = robot.n_joints
    out = np.zeros(n, dtype=bool)
    for i in range(n - 1):
        out[i] = abs(math.sin(robot.joints[i + 1].alpha)) < PARALLEL_SIN
    return out


def natural_fixed(robot: Robot) -> list[str]:
    """Names that lose ties (fixed when redundant): beta_i of non-parallel rows, d_i of
    parallel rows, and theta_n, d_n, beta_n (duplicates of tool_xyz)."""
    n = robot.n_joints
    par = parallel_rows(robot)
    names = []
    for i in range(1, n):
        names.append(f"d{i}" if par[i - 1] else f"beta{i}")
    names += [f"theta{n}", f"d{n}", f"beta{n}"]
    return names


def scale_reference(robot: Robot, exclude: Sequence[str] = ()) -> str:
    """The length kept at its nominal value without a length reference: the longest nominal
    link length |a_i| or |d_i| (not a natural-fixed one)."""
    best, best_len = None, -1.0
    for i, j in enumerate(robot.joints, start=1):
        for key, value in (("a", j.a), ("d", j.d)):
            name = f"{key}{i}"
            if name not in exclude and abs(value) > best_len:
                best, best_len = name, abs(value)
    if best is None or best_len <= 0.0:
        return "tool_z" if abs(robot.tool_xyz[2]) > 0 else "tool_x"
    return best


def perturbed_parameters(robot: Robot, rng: np.random.Generator,
                         layout: ParameterLayout | None = None) -> np.ndarray:
    """The robot's parameters (of ``layout``) plus small Gaussian offsets on every joint and
    tool parameter (PERTURB_LENGTH_MM, PERTURB_ANGLE_RAD), base and joint terms unchanged."""
    layout = layout or layout_for(robot.n_joints)
    p = robot.parameters(terms=bool(layout.term_joints))
    size = np.where(layout.is_angle(), PERTURB_ANGLE_RAD, PERTURB_LENGTH_MM)
    size[layout.base] = 0.0
    size[layout.terms] = 0.0
    return p + size * rng.normal(size=p.size)


# --------------------------------------------------------------------- the analysis
def eliminated_jacobian(robot: Robot, q: np.ndarray, observations: ObservationSet,
                        p: np.ndarray, layout: ParameterLayout | None = None,
                        basis: np.ndarray | None = None) -> np.ndarray:
    """The scaled, nuisance-eliminated Jacobian (3N, P) at parameters ``p`` (internal, of
    ``layout``; ``basis`` its joint-term basis at q) of the rows q (N, n) of
    ``observations`` (their start targets give the groups' geometry)."""
    _, J = row_points(robot, q, p, observations.probe_scale(), observations.flange_offset(),
                      layout=layout, basis=basis)
    A = observations.eliminate(J, observations.targets(observations.nuisance0()))
    return A.reshape(-1, J.shape[-1]) * column_scales(robot, layout)


def _orth(M: np.ndarray, rel: float = 1e-12) -> np.ndarray:
    if M.size == 0 or M.shape[1] == 0:
        return np.zeros((M.shape[0], 0))
    U, s, _ = np.linalg.svd(M, full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((M.shape[0], 0))
    return U[:, s > rel * s[0]]


def _project_out(Q: np.ndarray, M: np.ndarray) -> np.ndarray:
    if Q.shape[1] == 0:
        return M.copy()
    M = M - Q @ (Q.T @ M)
    return M - Q @ (Q.T @ M)  # twice is enough (Kahan)


def _rigid_columns(robot: Robot, q: np.ndarray, p: np.ndarray, base_idx: list[int],
                   layout: ParameterLayout, basis: np.ndarray | None) -> list[int]:
    """Parameters whose raw Jacobian column (all touches, no elimination) lies in the span of
    the base columns: a rigid motion of the world, whatever the data's residuals."""
    J = sphere_jacobian(robot, q, p, layout=layout, basis=basis)[1].reshape(-1, len(p)) \
        * column_scales(robot, layout)
    Q = _orth(J[:, base_idx])
    rest = _project_out(Q, J)
    norms = np.linalg.norm(J, axis=0)
    return [k for k in range(J.shape[1])
            if k in base_idx or np.linalg.norm(rest[:, k]) <= 1e-9 * max(norms[k], 1e-300)]


def analyse(robot: Robot, q: np.ndarray, observations: ObservationSet, *,
            rng: np.random.Generator | None = None, fixed: Sequence[str] = (),
            free: Sequence[str] = (), tolerance: float | None = None,
            at: np.ndarray | None = None, not_informed: Sequence[str] = (),
            layout: ParameterLayout | None = None, basis: np.ndarray | None = None,
            not_modelled: Sequence[str] = ()) -> Identifiability:
    """The identifiable parameter set of the rows ``q`` (N, n), internal units.

    Parameters
    ----------
    robot : the model being tested (its nominal parameters, perturbed slightly).
    q : (N, n) joint values, rad / mm.
    observations : what the rows measure (``optcal.observations.ObservationSet`` over the N
        rows): their nuisance unknowns are eliminated; hole points alone give no length
        reference (but a prismatic joint moving within a hole does), a plate pattern or
        instrument points do.
    rng : for the perturbed parameter point (default: seed 0).
    fixed, free : parameter names the user forces fixed or free.
    tolerance : relative rank tolerance on the scaled columns (default 1e-8).
    at : parameter vector (P,) to analyse at exactly (e.g. the solution), no perturbation.
    not_informed : parameter names a fit found not informed against their prior (kept at it).
    layout : the parameter layout (default the robot's geometric one); with joint terms,
        ``basis`` is their ``optcal.model.joint_terms.term_basis`` at q (computed when None) and
        ``not_modelled`` the terms the fit leaves out.
    """
    layout = layout or layout_for(robot.n_joints)
    if layout.term_joints and basis is None:
        basis = term_basis(robot, q)
    P = len(layout)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if q.shape[1] != robot.n_joints:
        raise ModelError(f"q must have {robot.n_joints} columns, got shape {q.shape}")
    if observations.n_rows != len(q):
        raise ModelError(f"the observations cover {observations.n_rows} rows, q has "
                         f"{len(q)}")
    tol = DEFAULT_TOLERANCE if tolerance is None else float(tolerance)
    if not tol > 0:
        raise ModelError(f"tolerance must be positive, got {tolerance}")
    fixed_idx = set(layout.indices(fixed).tolist())
    free_idx = [k for k in layout.indices(free).tolist() if k not in fixed_idx]
    p = _parameter_point(robot, rng, at, layout)
    scale_observable = observations.fixes_scale(robot, q)
    A = eliminated_jacobian(robot, q, observations, p, layout, basis)
    # Work on the R factor: same column relations, (P, P) instead of (3N, P).
    A = np.linalg.qr(A, mode="r") if A.shape[0] > P else A
    base_idx = layout.base_indices().tolist()
    Q_base = _orth(A[:, base_idx])
    Q_scale = np.zeros((A.shape[0], 0)) if scale_observable else \
        _scale_direction(A, Q_base, robot, p, layout)
    reasons: list[Reason | None] = [None] * P
    for k in fixed_idx:
        reasons[k] = Reason.USER_FIXED
    for k in layout.indices(not_modelled).tolist():
        if reasons[k] is None:
            reasons[k] = Reason.NOT_MODELLED
    for k in layout.indices(not_informed).tolist():
        if reasons[k] is None:
            reasons[k] = Reason.NOT_INFORMED
    # the rank of what the fit could free (not of terms it leaves out or of parameters a
    # fit found not informed)
    open_cols = [k for k in range(P) if reasons[k] not in (Reason.NOT_MODELLED,
                                                           Reason.NOT_INFORMED)]
    sv = np.linalg.svd(_project_out(np.hstack([Q_base, Q_scale]), A[:, open_cols]),
                       compute_uv=False)
    threshold = max(tol * (float(sv[0]) if sv.size else 0.0), ABSOLUTE_FLOOR)
    for k in _rigid_columns(robot, q, p, base_idx, layout, basis):
        if reasons[k] is None and k not in free_idx:
            reasons[k] = Reason.BASE
    ref_k = None if scale_observable else layout.index(
        scale_reference(robot, exclude=natural_fixed(robot)))
    kept = _choose(A, _tiers(robot, layout, reasons, free_idx, ref_k),
                   np.hstack([Q_base, Q_scale]), threshold)
    for k in kept:
        reasons[k] = Reason.IDENTIFIED
    partners = _explain(A, Q_base, kept, reasons, threshold, ref_k, layout.names)
    return Identifiability(names=layout.names, free=np.array(sorted(kept), dtype=int),
                           reasons=tuple(reasons), partners=tuple(partners),
                           rank=int(np.sum(sv > threshold)), tolerance=tol,
                           singular_values=sv, scales=column_scales(robot, layout),
                           scale_observable=bool(scale_observable))


def _parameter_point(robot: Robot, rng: np.random.Generator | None,
                     at: np.ndarray | None, layout: ParameterLayout) -> np.ndarray:
    """Where the analysis linearises: ``at``, or the nominal slightly perturbed."""
    if at is None:
        return perturbed_parameters(robot, np.random.default_rng(0) if rng is None else rng,
                                    layout)
    p = np.asarray(at, dtype=float).ravel()
    if p.size != len(layout):
        raise ModelError(f"'at' must have {len(layout)} entries, got {p.size}")
    return p


def _scale_direction(A: np.ndarray, Q_base: np.ndarray, robot: Robot, p: np.ndarray,
                     layout: ParameterLayout) -> np.ndarray:
    """The uniform scaling of every length (``A @ lengths``, the positions themselves), as
    a unit column outside the base's span (empty when it lies inside)."""
    lengths = np.where(layout.is_length(), p, 0.0) / column_scales(robot, layout)  # scaled
    s = _project_out(Q_base, (A @ lengths)[:, None])
    return s / np.linalg.norm(s) if np.linalg.norm(s) > 0 else s[:, :0]


def _tiers(robot: Robot, layout: ParameterLayout, reasons: list, free_idx: list[int],
           ref_k: int | None) -> list[list[int]]:
    """The parameters not yet explained, in the order they are tried: forced free; ordinary;
    the natural ones to fix (``natural_fixed``); the joint terms; the scale reference
    (without a length reference)."""
    natural = set(layout.indices(natural_fixed(robot)).tolist())
    terms = set(range(len(layout))[layout.terms])
    open_ = [k for k in range(len(layout)) if reasons[k] is None and k not in free_idx]
    tiers = [list(free_idx),
             [k for k in open_ if k not in natural and k not in terms and k != ref_k],
             [k for k in sorted(natural) if k in open_], [k for k in open_ if k in terms]]
    if ref_k is not None and ref_k in open_:
        tiers.append([ref_k])
    return tiers


def pivoted_qr(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """QR with column pivoting (Householder, Businger-Golub: the column of largest remaining
    norm first, the first of equal ones): ``(|diag R|, pivot order)`` of M (r, c)."""
    A = np.array(M, dtype=float)
    rows, cols = A.shape
    piv = np.arange(cols)
    diag = np.zeros(min(rows, cols))
    for k in range(diag.size):
        j = k + int(np.argmax(np.einsum("ij,ij->j", A[k:, k:], A[k:, k:])))
        A[:, [k, j]], piv[[k, j]] = A[:, [j, k]], piv[[j, k]]
        x = A[k:, k]
        norm = float(np.linalg.norm(x))
        diag[k] = norm
        if norm == 0.0:
            continue
        v = x.copy()
        v[0] += norm if x[0] >= 0 else -norm
        v /= np.linalg.norm(v)
        A[k:, k:] -= 2.0 * np.outer(v, v @ A[k:, k:])
    return diag, piv


def _choose(A: np.ndarray, tiers: list[list[int]], Q_invisible: np.ndarray,
            threshold: float) -> list[int]:
    """Tier by tier, the columns of A kept by QR with column pivoting (the first tier kept
    whatever its rank), each outside the span of the invisible directions and of the columns
    kept before."""
    kept: list[int] = []
    Q_kept = np.zeros((A.shape[0], 0))
    for t, tier in enumerate(tiers):
        if not tier:
            continue
        basis = np.hstack([Q_invisible, Q_kept])
        M = _project_out(basis, A[:, tier])
        if t == 0:  # forced free
            kept += tier
            Q_kept = np.hstack([Q_kept, _orth(M)])
            continue
        diag, piv = pivoted_qr(M)
        chosen = [tier[j] for j in piv[:int(np.sum(diag > threshold))]]
        kept += chosen
        Q_kept = np.hstack([Q_kept, _orth(_project_out(np.hstack([basis, Q_kept]),
                                                       A[:, chosen]))])
    return kept


def _explain(A: np.ndarray, Q_base: np.ndarray, kept: list[int], reasons: list,
             threshold: float, ref_k: int | None, names: tuple[str, ...]
             ) -> list[str | None]:
    """Sets the reason of every parameter left (NOT_EXCITED, SCALE or REDUNDANT) in
    ``reasons``; returns the partners (the kept parameter carrying most of a redundant one)."""
    partners: list[str | None] = [None] * len(reasons)
    Ab = _project_out(Q_base, A)
    Ak = Ab[:, kept] if kept else np.zeros((A.shape[0], 0))
    for k in range(len(reasons)):
        if reasons[k] is not None:
            continue
        col = Ab[:, k]
        if np.linalg.norm(col) <= threshold:
            reasons[k] = Reason.NOT_EXCITED
        elif k == ref_k:
            reasons[k] = Reason.SCALE
        else:
            reasons[k] = Reason.REDUNDANT
            if Ak.shape[1]:
                coef, *_ = np.linalg.lstsq(Ak, col, rcond=None)
                contrib = np.abs(coef) * np.linalg.norm(Ak, axis=0)
                if contrib.max() > 0:
                    partners[k] = names[kept[int(np.argmax(contrib))]]
    return partners


def observability_indices(singular_values: np.ndarray, n_touches: int) -> dict[str, float]:
    """Sun & Hollerbach's indices of the (scaled) identification Jacobian's singular values:
    O1 = geometric mean / sqrt(N), O2 = min/max, O3 = min, O4 = min^2/max,
    O5 = 1 / sum(1/s); all zero for a rank-deficient Jacobian (a zero singular value)."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0 or s.min() <= 0.0:
        return {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}
    return {"O1": float(np.exp(np.mean(np.log(s))) / math.sqrt(max(n_touches, 1))),
            "O2": float(s.min() / s.max()), "O3": float(s.min()),
            "O4": float(s.min() ** 2 / s.max()), "O5": float(1.0 / np.sum(1.0 / s))}
