"""What a set of touches tells about the identifiable parameters.

Every touch i gives the sphere-centre Jacobian ``J_i = d p / d theta`` (3 x m) with respect to
the m identifiable parameters, columns multiplied by ``column_scales`` (fixed per robot, so
that every figure compares across plans). The touches of one group of an observation
(``optcal.observations``: a hole without the plate pattern, a placement with it) share a
nuisance whose directions are ``D_i = observation.directions(targets)_i`` (3 x k: ``I3`` for a
hole's point, ``[I3, -skew(y_i)]`` for a plate pose, ``y_i`` the seated point about the
placement's centroid).

The information of the group is the Schur complement ``A - B C^+ B^T`` with ``A = sum J^T J``,
``B = sum J^T D``, ``C = sum D^T D``; the plan's information ``M`` is the sum over groups.
The singular values of the nuisance-eliminated stacked Jacobian are ``sqrt(eig(M))``.

Predicted accuracy: with 1-sigma noise ``sigma`` (mm per coordinate of the sphere centre) the
parameters' covariance is ``sigma^2 M^-1``; the sphere-centre error at a configuration is
``G_k delta`` with ``G_k`` its scaled parameter Jacobian. Since a calibrated model is judged
after the best rigid alignment, the rigid motion (6 columns ``[I3, -skew(x_k - c)]``, stacked
over the sample configurations) is projected out of the stacked ``G`` first; the predicted
RMS 3-D error is ``sigma * sqrt(trace(Gram M^-1))`` with ``Gram = G_perp^T G_perp / S``.
The sample configurations are those of the region where the robot must be accurate
(``planning.region``) or, by default, random ones within the joint limits.

``InformationModel`` puts it together for one calibration (``Calibration``): the
identifiable set, the column scales, the predictor, and the per-touch blocks of any touches
with the shop floor's errors (``planning.shopfloor``): each touch whitened by its covariance
(seating noise and joint reading errors); ``expected_std`` the predicted error of touches
made with the operator's orientation error.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from optcal.defaults import WORKSPACE_SAMPLES, WORKSPACE_SEED
from optcal.files.plate import Plate
from optcal.identify.identifiability import analyse, observability_indices, perturbed_parameters
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.model.transforms import rigid_motion_basis
from optcal.observations import Observation, ObservationSet, kind_named
from optcal.simulate import random_configurations
from planning.shopfloor import ORIENTATION_DRAWS, ShopFloor


class Calibration(enum.Enum):
    """The calibration a plan is designed for: what ``optcal identify`` will run (each value
    the name of the touches' observation kind, ``optcal.observations.kind_named``)."""

    HOLE_POINTS = "hole points"  # without --plate: each hole's point unknown
    PLATE_PATTERN = "plate pattern"  # with --plate: one unknown pose per placement


def touch_observation(calibration: Calibration, placement, hole, plate: Plate,
                      positions: np.ndarray) -> Observation:
    """The observation of touches (placement and hole ids (N,), nominal seated positions
    (N, 3) as the start) for a calibration: its kind's own constructor."""
    return kind_named(Calibration(calibration).value).of_rows(
        placement=placement, hole=hole, positions=positions, plate=plate)


def scaled_jacobians(robot: Robot, q: np.ndarray, free: np.ndarray, scales: np.ndarray,
                     at: np.ndarray | None = None) -> np.ndarray:
    """Sphere-centre Jacobians (N, 3, m) w.r.t. the parameters ``free`` (indices into the
    P-vector), columns times ``scales[free]`` (mm per scaled unit), at the parameters ``at``
    (default the nominal robot's)."""
    Jp = model_for(robot).jacobian_p(q, robot.parameters() if at is None else at)
    free = np.asarray(free, dtype=int)
    return Jp[:, :, free] * np.asarray(scales, dtype=float)[free]


@dataclass(frozen=True)
class GroupBlocks:
    """Per-touch blocks ``J_i^T J_i`` (N, m, m), ``J_i^T D_i`` (N, m, k), ``D_i^T D_i``
    (N, k, k): the information of any subset of touches is built from sums of them.
    ``J`` (N, 3, m) and ``D`` (N, 3, k) themselves are kept too (the exchange's low-rank
    updates need them)."""

    JJ: np.ndarray
    JD: np.ndarray
    DD: np.ndarray
    group: np.ndarray
    J: np.ndarray | None = None
    D: np.ndarray | None = None

    @classmethod
    def build(cls, J: np.ndarray, D: np.ndarray, group: np.ndarray) -> GroupBlocks:
        return cls(np.einsum("nki,nkj->nij", J, J), np.einsum("nki,nkj->nij", J, D),
                   np.einsum("nki,nkj->nij", D, D), np.asarray(group), J, D)

    def subset(self, rows: np.ndarray) -> GroupBlocks:
        """The blocks of the touches ``rows`` only."""
        rows = np.asarray(rows, dtype=int)
        return GroupBlocks(self.JJ[rows], self.JD[rows], self.DD[rows], self.group[rows],
                           None if self.J is None else self.J[rows],
                           None if self.D is None else self.D[rows])

    def transformed(self, T: np.ndarray) -> GroupBlocks:
        """The blocks in the coordinates ``theta = T theta'`` (Jacobians ``J T``)."""
        return GroupBlocks(T.T @ self.JJ @ T, T.T @ self.JD, self.DD, self.group,
                           None if self.J is None else self.J @ T, self.D)

    def information(self, weights: np.ndarray | None = None) -> np.ndarray:
        """M (m, m) = sum over groups of the Schur complement, touches weighted (default 1;
        0 leaves a touch out)."""
        w = np.ones(len(self.JJ)) if weights is None else np.asarray(weights, dtype=float)
        A, B, C = self.group_sums(w)
        return information_of_sums(A, B, C)

    def group_sums(self, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Weighted sums (G, m, m), (G, m, k), (G, k, k) of the blocks per elimination
        group (labels 0..G-1 of ``group``; G = max label + 1)."""
        w = np.asarray(weights, dtype=float)
        N, m, k = self.JD.shape
        G = int(self.group.max()) + 1 if N else 0
        S = sp.csr_matrix((w, (self.group, np.arange(N))), shape=(G, N))
        return ((S @ self.JJ.reshape(N, m * m)).reshape(G, m, m),
                (S @ self.JD.reshape(N, m * k)).reshape(G, m, k),
                (S @ self.DD.reshape(N, k * k)).reshape(G, k, k))


def schur(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """A - B C^+ B^T (the nuisance's unobservable directions are left out of C^+)."""
    return A - B @ np.linalg.pinv(C, rcond=1e-12, hermitian=True) @ B.T


def information_of_sums(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """M (m, m) = sum over groups of ``A_g - B_g C_g^+ B_g^T`` from stacked group sums
    (G, m, m), (G, m, k), (G, k, k); empty groups (C = 0) add nothing."""
    if len(A) == 0:
        return np.zeros(A.shape[1:])
    used = np.einsum("gii->g", C) > 0.0  # an empty group (C = 0) adds nothing
    A, B, C = A[used], B[used], C[used]
    X = np.empty((len(C), C.shape[1], B.shape[1]))
    definite = _well_conditioned(C)  # most groups: Cholesky solves, cheaper than pinv
    if definite.any():
        X[definite] = np.linalg.solve(C[definite], B[definite].transpose(0, 2, 1))
    if not definite.all():
        X[~definite] = np.linalg.pinv(C[~definite], rcond=1e-12, hermitian=True) \
            @ B[~definite].transpose(0, 2, 1)
    M = (A - B @ X).sum(0)
    return 0.5 * (M + M.T)


def _well_conditioned(C: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """True (G,) where the symmetric C (G, k, k) is positive definite with Cholesky pivots
    above ``rcond`` times its largest diagonal entry."""
    out = np.zeros(len(C), dtype=bool)
    try:
        L = np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        return out
    pivots = np.einsum("gii->gi", L) ** 2
    return pivots.min(axis=1) > rcond * np.einsum("gii->gi", C).max(axis=1)


# --------------------------------------------------------------------- indices
def singular_values(M: np.ndarray) -> np.ndarray:
    """Singular values (descending) of the eliminated stacked Jacobian: sqrt(eig(M))."""
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))[::-1]
    return np.sqrt(np.maximum(ev, 0.0))


def observability(M: np.ndarray, n_touches: int) -> dict[str, float]:
    """Observability indices O1..O5 (``optcal.identify.identifiability.observability_indices``) of
    the information M of ``n_touches`` touches, and ``log_det`` = log det M (D criterion);
    a rank-deficient M gives zeros (and log_det -inf)."""
    s = singular_values(M)
    out = observability_indices(s, n_touches)
    out["log_det"] = float(2.0 * np.sum(np.log(s))) if s[-1] > 0.0 else -math.inf
    return out


# --------------------------------------------------------------------- prediction
def rigid_free_jacobians(G: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The sphere Jacobians G (S, 3, m) at points x (S, 3) with the rigid motions of the
    world (6 directions, over all S points at once) projected out, (S, 3, m)."""
    S, _, m = G.shape
    Rg = rigid_motion_basis(x).reshape(3 * S, 6)
    Gs = G.reshape(3 * S, m)
    coef, *_ = np.linalg.lstsq(Rg, Gs, rcond=None)
    return (Gs - Rg @ coef).reshape(S, 3, m)


@dataclass(frozen=True)
class Predictor:
    """Predicted 1-sigma RMS position error (mm) of a calibration from its information.

    ``gram_workspace`` over random configurations within the joint limits,
    ``gram_plate`` over configurations seating the probe on the plates (the candidates),
    ``gram_region`` over the region's configurations (``planning.region``; None without a
    region). The I criterion averages over the region, else the workspace
    (``gram_criterion``); ``points`` (S, 3) and ``G_points`` (S, 3, m) are the sphere
    centres and rigid-motion-free Jacobians of those configurations, for the error map.
    """

    gram_workspace: np.ndarray
    gram_plate: np.ndarray
    gram_region: np.ndarray | None = None
    points: np.ndarray | None = None
    G_points: np.ndarray | None = None

    @property
    def gram_criterion(self) -> np.ndarray:
        """The Gram matrix the I criterion averages: the region's, else the workspace's."""
        return self.gram_workspace if self.gram_region is None else self.gram_region

    @classmethod
    def build(cls, robot: Robot, free: np.ndarray, scales: np.ndarray,
              q_plate: np.ndarray, samples: int = WORKSPACE_SAMPLES,
              seed: int = WORKSPACE_SEED,
              at: np.ndarray | None = None, q_region: np.ndarray | None = None
              ) -> Predictor:
        """Sample ``samples`` configurations (fixed seed: the same for every plan); the
        Jacobians are taken at the parameters ``at`` (default nominal); ``q_region`` (S, n)
        the region's configurations (internal units) when the robot must be accurate
        there."""
        return cls.build_many(robot, [free], scales, q_plate, samples, seed, at,
                              q_region)[0]

    @classmethod
    def build_many(cls, robot: Robot, frees: list[np.ndarray], scales: np.ndarray,
                   q_plate: np.ndarray, samples: int = WORKSPACE_SAMPLES,
                   seed: int = WORKSPACE_SEED,
                   at: np.ndarray | None = None, q_region: np.ndarray | None = None
                   ) -> list[Predictor]:
        """One predictor per parameter set in ``frees``, the Jacobians computed once."""
        p = robot.parameters() if at is None else at
        model = model_for(robot)
        q_ws = random_configurations(robot, samples, np.random.default_rng(seed))
        every = np.arange(model.n_params)
        sets = [q_ws, q_plate] + ([] if q_region is None else [q_region])
        full = [(scaled_jacobians(robot, q, every, scales, at=p), model.position(q, p))
                for q in sets]
        out = []
        for free in frees:
            free = np.asarray(free, dtype=int)
            perp = [rigid_free_jacobians(G[:, :, free], x) for G, x in full]
            grams = [np.einsum("ski,skj->ij", Gp, Gp) / len(Gp) for Gp in perp]
            last = -1 if q_region is not None else 0
            out.append(cls(grams[0], grams[1], grams[2] if q_region is not None else None,
                           full[last][1], perp[last]))
        return out

    def std(self, M: np.ndarray, noise_mm: float) -> tuple[float, float]:
        """(workspace, plate) predicted RMS 3-D position error, mm, for noise ``noise_mm``."""
        return (self.std_over(self.gram_workspace, M, noise_mm),
                self.std_over(self.gram_plate, M, noise_mm))

    def criterion_std(self, M: np.ndarray, noise_mm: float) -> float:
        """Predicted RMS 3-D position error over the region (else the workspace), mm."""
        return self.std_over(self.gram_criterion, M, noise_mm)

    @staticmethod
    def std_over(gram: np.ndarray, M: np.ndarray, noise_mm: float) -> float:
        """``noise * sqrt(trace(gram M^-1))``, mm (inf for a singular M)."""
        try:
            Minv = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            return math.inf
        return noise_mm * math.sqrt(max(float(np.trace(gram @ Minv)), 0.0))

    def point_std(self, M: np.ndarray, noise_mm: float) -> np.ndarray:
        """Predicted 1-sigma 3-D position error (S,) mm at each of ``points``."""
        try:
            Minv = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            return np.full(len(self.points), math.inf)
        var = np.einsum("ski,ij,skj->s", self.G_points, Minv, self.G_points)
        return noise_mm * np.sqrt(np.maximum(var, 0.0))

    def median_workspace(self, M: np.ndarray, noise_mm: float, samples: int = 4000,
                         seed: int = 0, gram: np.ndarray | None = None) -> float:
        """Predicted MEDIAN (over calibrations) of the workspace RMS position error, mm
        (over ``gram``'s configurations when given), for the information M."""
        try:
            V = np.linalg.inv(M)
        except np.linalg.LinAlgError:
            return math.inf
        return self.median_of(V, noise_mm, samples, seed, gram)

    def median_of(self, V: np.ndarray, noise_mm: float, samples: int = 4000, seed: int = 0,
                  gram: np.ndarray | None = None) -> float:
        """Predicted MEDIAN over calibrations of the RMS position error (mm) for the
        covariance ``noise^2 V`` of the scaled corrections (default over the workspace).

        One calibration's squared error is ``noise^2 sum_k l_k z_k^2`` with ``l_k`` the
        eigenvalues of ``Gram V`` and ``z_k`` standard normal: its mean is the predicted
        1-sigma figure squared, its median smaller, the more so the fewer directions
        dominate. Monte Carlo with a fixed seed (the same draws for every plan)."""
        gram = self.gram_workspace if gram is None else gram
        if not np.all(np.isfinite(V)):
            return math.inf
        lam = np.linalg.eigvals(gram @ V).real
        z = np.random.default_rng(seed).standard_normal((samples, len(lam)))
        return float(noise_mm * np.median(np.sqrt(np.maximum(z ** 2 @ lam, 0.0))))


def summary(M: np.ndarray, n_touches: int, predictor: Predictor, noise_mm: float
            ) -> dict[str, float]:
    """A point plan's figures: O1..O5, log_det and ``pred_std_mm``, the predicted 1-sigma
    (RMS) position error over the workspace (mm)."""
    out = observability(M, n_touches)
    out["pred_std_mm"] = predictor.criterion_std(M, noise_mm)
    return out


# --------------------------------------------------------------------- identifiable set
def identifiable_set(robot: Robot, q: np.ndarray, observation: Observation
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(free indices, column scales) from ``optcal.identify.identifiability.analyse`` on the touches
    ``q`` (N, n) of ``observation``."""
    ident = analyse(robot, q, ObservationSet((observation,)))
    return np.asarray(ident.free, dtype=int), np.asarray(ident.scales, dtype=float)


# --------------------------------------------------------------------- the model
def noise_whitening(robot: Robot, q: np.ndarray, at: np.ndarray, noise_mm: float,
                    joint_sigmas: np.ndarray | float) -> np.ndarray:
    """Per-touch whitening (N, 3, 3) ``noise_mm * L_i^-1`` with ``L_i L_i^T = noise_mm^2 I +
    Jq_i Sq Jq_i^T``, ``Sq = diag(joint_sigmas^2)`` (internal units, rad or mm, per joint;
    a number: deg for revolute and mm for prismatic joints, as ``--joint-noise``): touches
    whitened by it have the seating noise ``noise_mm`` per coordinate, so predicted errors
    stay ``noise_mm * sqrt(trace(Gram M^-1))``."""
    if np.ndim(joint_sigmas) == 0:
        joint_sigmas = np.where(robot.revolute_mask, math.radians(float(joint_sigmas)),
                                float(joint_sigmas))
    Jq = model_for(robot).jacobian_q(q, at) * np.asarray(joint_sigmas, dtype=float)
    cov = noise_mm ** 2 * np.eye(3) + np.einsum("nij,nkj->nik", Jq, Jq)
    return noise_mm * np.linalg.inv(np.linalg.cholesky(cov))


@dataclass(frozen=True)
class InformationModel:
    """How touches inform one calibration: its identifiable set ``free`` (indices) and
    column ``scales``, the ``predictor`` of its accuracy, the ``shop`` floor's errors and the
    parameters ``at`` where the Jacobians are taken."""

    robot: Robot
    plate: Plate
    calibration: Calibration
    free: np.ndarray
    scales: np.ndarray
    predictor: Predictor
    shop: ShopFloor
    at: np.ndarray

    @classmethod
    def build(cls, robot: Robot, plate: Plate, calibration: Calibration, q: np.ndarray,
              placement, hole, positions: np.ndarray, shop: ShopFloor,
              q_plate: np.ndarray, q_region: np.ndarray | None = None,
              at: np.ndarray | None = None) -> InformationModel:
        """The identifiable set from the touches q (N, n) (placement and hole ids (N,),
        nominal seated positions (N, 3)); the predictor over ``q_plate`` (around the
        plates), the workspace and ``q_region``. The Jacobians are taken where the
        identifiability analysis takes them (``at``, default the nominal slightly perturbed,
        seed 0: the exact nominal hides parameters every real robot shows)."""
        at = perturbed_parameters(robot, np.random.default_rng(0)) if at is None else at
        obs = touch_observation(calibration, placement, hole, plate, positions)
        free, scales = identifiable_set(robot, q, obs)
        predictor = Predictor.build(robot, free, scales, q_plate, at=at, q_region=q_region)
        return cls(robot, plate, calibration, free, scales, predictor, shop, at)

    def blocks(self, q: np.ndarray, placement, hole, positions: np.ndarray) -> GroupBlocks:
        """The per-touch blocks of touches q (N, n) at (placement, hole) (N,) seated at
        ``positions`` (N, 3), whitened by their reading and seating errors."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        obs = touch_observation(self.calibration, placement, hole, self.plate, positions)
        D = np.asarray(obs.directions(obs.targets(obs.nuisance0)), dtype=float)
        W = noise_whitening(self.robot, q, self.at, self.shop.seat_noise_mm,
                            self.shop.joint_sigmas(self.robot))
        J = scaled_jacobians(self.robot, q, self.free, self.scales, at=self.at)
        return GroupBlocks.build(W @ J, W @ D, obs.group)

    def information(self, q: np.ndarray, placement, hole, positions: np.ndarray
                    ) -> np.ndarray:
        """The information M (m, m) of these touches."""
        return self.blocks(q, placement, hole, positions).information()

    def covariance(self, q: np.ndarray, placement, hole, positions: np.ndarray
                   ) -> np.ndarray:
        """The covariance (m, m) of the scaled corrections over ``seat_noise^2`` that
        ``optcal identify`` gives from these touches: its fit weighs every touch alike
        (least squares in mm, each group's nuisance fitted), so with the joint reading
        errors (per-touch covariance ``C_i = seat^2 I + Jq Sq Jq^T``) it is the sandwich
        ``A^-1 B A^-1``, ``A = sum E^T E``, ``B = sum E^T C E / seat^2``, E the Jacobian
        with the group's nuisance projected out; ``A^-1`` (the inverse information) when
        the readings are exact."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        obs = touch_observation(self.calibration, placement, hole, self.plate, positions)
        J = scaled_jacobians(self.robot, q, self.free, self.scales, at=self.at)
        E = obs.eliminate(J, obs.targets(obs.nuisance0))
        noise = self.shop.seat_noise_mm
        Jq = model_for(self.robot).jacobian_q(q, self.at) * self.shop.joint_sigmas(self.robot)
        C = np.eye(3) + np.einsum("nij,nkj->nik", Jq, Jq) / noise ** 2  # (N, 3, 3)
        A = np.einsum("nki,nkj->ij", E, E)
        try:
            Ainv = np.linalg.inv(0.5 * (A + A.T))
        except np.linalg.LinAlgError:
            return np.full(A.shape, np.inf)
        B = np.einsum("nki,nkl,nlj->ij", E, C, E)  # C is per touch: E carries the coupling
        V = Ainv @ B @ Ainv
        return 0.5 * (V + V.T)

    def expected_std(self, q: np.ndarray, placement, hole, positions: np.ndarray,
                     draws: int = ORIENTATION_DRAWS) -> float:
        """Predicted RMS position error (mm) over the region of ``optcal identify`` from
        these touches made with the operator's orientation error: ``seat_noise * sqrt(mean
        over draws of trace(Gram V))`` with V the ``covariance`` of each draw's touches
        (``planning.shopfloor``)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        qs = self.shop.orientation_draws(self.robot, q, self.at, draws)
        gram = self.predictor.gram_criterion
        var = [float(np.trace(gram @ self.covariance(qd, placement, hole, positions)))
               for qd in qs]
        return float(self.shop.seat_noise_mm * math.sqrt(max(np.mean(var), 0.0)))
