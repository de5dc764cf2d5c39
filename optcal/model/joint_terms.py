"""Joint terms: what a revolute joint does beyond its MDH geometry.

A joint j that reads ``q_j`` stands at the effective value

    q_eff_j = q_j + c_j tau_j(q) + s_j sin q_j + h_j cos q_j + s2_j sin 2q_j + h2_j cos 2q_j

- ``c_j`` (rad per N m) the joint's compliance and ``tau_j(q)`` the torque gravity exerts on it
  (``optcal.model.pinocchio_model.gravity_torques``: link masses and centres of mass, the tool's
  mass, the robot's gravity vector), taken at the read values;
- ``s_j, h_j`` (rad) a first-harmonic error of the joint's reading (an eccentric encoder or
  gear), the constant part being ``theta_j``; ``s2_j, h2_j`` (rad) the second harmonic (an
  elliptical encoder disc or flexspline: twice per turn).

The kinematic functions take ``q_eff``. The terms are linear in their parameters: the
Jacobian of the sphere centre w.r.t. ``c_j`` is its Jacobian w.r.t. ``theta_j`` (the same
as w.r.t. ``q_j``) times ``tau_j``, and likewise with ``sin q_j``, ``cos q_j``
(``term_columns``). Term families (``TermFamily``) are what a fit can switch on.

The tool's (probe's, payload's) mass ``m`` (kg at the probe point, ``Robot.tool_mass``) is
part of ``tau_j``: ``tau_j = tau_links_j + m u_j`` with ``u_j`` the torque per kg
(``payload_torques``). Where the robot file does not give it, a fit can identify it
(``optcal.identify.payload``): d pos / d m is ``sum_j (d pos / d q_j) c_j u_j``
(``payload_column``), nonzero only where the joints are compliant.
"""

from __future__ import annotations

import enum
from dataclasses import replace

import numpy as np

from optcal.exceptions import ModelError
from optcal.model.params import TERM_PARAMS, ParameterLayout
from optcal.model.pinocchio_model import gravity_torques
from optcal.model.robot import Robot

COMMAND_ITERATIONS = 12  # fixed-point steps of ``commanded_joints`` (offsets << 1 rad)


class TermFamily(enum.Enum):
    """A kind of joint term a fit can add."""

    COMPLIANCE = "compliance"  # c_j, needs the robot's masses
    HARMONIC = "harmonic"  # s_j and h_j
    HARMONIC2 = "harmonic2"  # the second harmonic's sin 2q and cos 2q coefficients

    @property
    def keys(self) -> tuple[str, ...]:
        """The parameter name prefixes of the family (``optcal.model.params.TERM_PARAMS``)."""
        return {TermFamily.COMPLIANCE: ("compliance",), TermFamily.HARMONIC: ("hsin", "hcos"),
                TermFamily.HARMONIC2: ("h2sin", "h2cos")}[self]


def term_basis(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(N, k, 5): for each term joint (``robot.term_joints``, k of them) the multipliers of
    its (compliance, hsin, hcos, h2sin, h2cos): the gravity torque (N m; 0 without masses),
    sin q, cos q, sin 2q, cos 2q."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    cols = np.asarray(robot.term_joints, dtype=int) - 1
    tau = gravity_torques(robot, q)[:, cols] if robot.has_inertials and len(q) \
        else np.zeros((len(q), cols.size))
    qc = q[:, cols]
    return np.stack([tau, np.sin(qc), np.cos(qc), np.sin(2.0 * qc), np.cos(2.0 * qc)], axis=2)


def term_values(robot: Robot) -> np.ndarray:
    """(k, 5) the robot's (compliance, hsin, hcos, h2sin, h2cos) of each term joint."""
    return np.array([[robot.joints[i - 1].compliance, *robot.joints[i - 1].harmonic,
                      *robot.joints[i - 1].harmonic2]
                     for i in robot.term_joints]).reshape(-1, len(TERM_PARAMS))


def offsets_of(robot: Robot, q: np.ndarray, values: np.ndarray,
               basis: np.ndarray | None = None) -> np.ndarray:
    """Joint offsets (N, n) of the term values (k, 5) at the read values q (N, n)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    basis = term_basis(robot, q) if basis is None else basis
    out = np.zeros_like(q)
    out[:, np.asarray(robot.term_joints, dtype=int) - 1] = np.einsum("nkt,kt->nk", basis,
                                                                      values)
    return out


def effective_joints(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Where the joints stand (N, n) when they read q (N, n): q itself without terms."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    if not robot.has_terms:
        return q
    return q + offsets_of(robot, q, term_values(robot))


def commanded_joints(robot: Robot, q_eff: np.ndarray) -> np.ndarray:
    """The readings q (N, n) at which the joints stand at q_eff (N, n): the inverse of
    ``effective_joints`` by fixed-point steps (the offsets change slowly with q)."""
    q_eff = np.atleast_2d(np.asarray(q_eff, dtype=float))
    if not robot.has_terms:
        return q_eff
    values = term_values(robot)
    q = q_eff.copy()
    for _ in range(COMMAND_ITERATIONS):
        q = q_eff - offsets_of(robot, q, values)
    return q


def split_parameters(layout: ParameterLayout, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(geometric part (P_g,), term values (k, 5)) of a parameter vector of ``layout``."""
    p = np.asarray(p, dtype=float).ravel()
    if p.size != len(layout):
        raise ModelError(f"the parameter vector has {p.size} entries, the layout {len(layout)}")
    values = np.stack([p[layout.term(key)] for key in TERM_PARAMS], axis=1)
    return p[layout.geometric], values


def term_columns(layout: ParameterLayout, J_geometric: np.ndarray, basis: np.ndarray
                 ) -> np.ndarray:
    """d pos / d terms (N, 3, 5k) in the layout's term order, from the geometric Jacobian
    (N, 3, P_g) at the effective joints and the term basis (N, k, 5)."""
    theta = np.array([layout.row(j).start + 2 for j in layout.term_joints], dtype=int)
    Jq = J_geometric[:, :, theta]  # d pos / d q_j of the term joints
    return np.concatenate([Jq * basis[:, None, :, t] for t in range(len(TERM_PARAMS))], axis=2)


def term_names(robot: Robot, families) -> tuple[str, ...]:
    """The term parameters of the families over the robot's term joints."""
    keys = [k for f in families for k in TermFamily(f).keys]
    return tuple(f"{key}{j}" for key in TERM_PARAMS if key in keys for j in robot.term_joints)


def payload_torques(robot: Robot, q: np.ndarray) -> np.ndarray:
    """(N, k) the gravity torque (N m per kg) one more kg at the probe point puts on each
    term joint at the read values q (N, n): torques are linear in the tool's mass."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    cols = np.asarray(robot.term_joints, dtype=int) - 1
    heavier = replace(robot, tool_mass=robot.tool_mass + 1.0)
    return (gravity_torques(heavier, q) - gravity_torques(robot, q))[:, cols]


def payload_column(layout: ParameterLayout, J_geometric: np.ndarray, compliance: np.ndarray,
                   unit_torques: np.ndarray) -> np.ndarray:
    """d pos / d tool mass (N, 3) mm per kg from the geometric Jacobian (N, 3, P_g) at the
    effective joints, the term joints' compliances (k,) rad/Nm and ``payload_torques``
    (N, k)."""
    theta = np.array([layout.row(j).start + 2 for j in layout.term_joints], dtype=int)
    return np.einsum("nik,nk->ni", J_geometric[:, :, theta], unit_torques * compliance)
