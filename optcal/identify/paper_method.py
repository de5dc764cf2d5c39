"""The seed paper's identification method, as published: our baseline in every comparison.

All touches of a hole put the sphere centre at one point, so the difference of consecutive
touches (1,2), (2,3), (3,4), (4,5) of each hole must vanish. Linearised at the nominal
parameters p0::

    p(q_{k+1}; p0) - p(q_k; p0) + (J_{k+1} - J_k) dp = 0,     J_k = d p(q_k; p) / d p at p0

stacked over every hole, solved ONCE for the minimum-norm correction ``dp`` of the joint and
tool parameters (alpha, a, theta, d of every row, beta of the rows that declare it, tool xyz;
never the base, which differences cannot see). The minimum norm is taken with angle columns
in mm (multiplied by the robot's characteristic length,
``optcal.identify.identifiability.characteristic_length``), singular values below
``rcond`` times the largest being treated as zero.

It is kept as the paper describes it, not patched. Two things follow, and the tests and the
benchmark show both:

- the step is linear: with large errors (the ``paper`` preset) one step is not enough;
- on an all-revolute robot, positions are homogeneous of degree 1 in the lengths (a, d,
  tool), so the lengths vector L satisfies ``(J_{k+1} - J_k) L = p(q_{k+1}) - p(q_k)``
  exactly: ``dp = -L`` (a robot shrunk to a point) solves the difference equations exactly,
  whatever the data. The least-squares solution therefore removes every component of L that
  the equations can see, and the corrected robot comes out shrunk (see ``length_scale``).
  With a prismatic joint moving between touches the homogeneity is broken and the scale is
  seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optcal.exceptions import UnidentifiableError
from optcal.files.measurements import Measurements
from optcal.hole_spacing import hole_touch_rows
from optcal.identify.identifiability import characteristic_length
from optcal.model.kinematics import model_for
from optcal.model.params import layout_for
from optcal.model.robot import Robot

DEFAULT_RCOND = 1e-10


def paper_parameter_names(robot: Robot) -> tuple[str, ...]:
    """The parameters the paper's step solves for: alpha, a, theta, d of every row, beta of
    the rows that declare it, tool xyz (never the base)."""
    names = []
    for i, joint in enumerate(robot.joints, start=1):
        names += [f"alpha{i}", f"a{i}", f"theta{i}", f"d{i}"]
        if joint.beta_declared:
            names.append(f"beta{i}")
    return tuple(names) + ("tool_x", "tool_y", "tool_z")


def length_indices(robot: Robot) -> np.ndarray:
    """Indices of the length parameters a_i, d_i and tool xyz in the full parameter vector."""
    layout = layout_for(robot.n_joints)
    names = [f"{k}{i}" for i in range(1, robot.n_joints + 1) for k in ("a", "d")]
    return layout.indices(names + ["tool_x", "tool_y", "tool_z"])


def length_scale(model: Robot, reference: Robot) -> float:
    """The factor s minimising ``|L_model - s L_reference|`` over the lengths vectors
    (a_i, d_i, tool xyz, mm): 1 for a model of the right size, < 1 for a shrunk one."""
    idx = length_indices(reference)
    lm, lr = model.parameters()[idx], reference.parameters()[idx]
    return float(lm @ lr / (lr @ lr))


def consecutive_pairs(meas: Measurements) -> tuple[np.ndarray, np.ndarray, list]:
    """Row indices (M,) of touches k and k+1 of every hole (touch order), and the holes with
    fewer than two touches (placement, hole), which give no difference."""
    first, second, dropped = [], [], []
    for key, rows in hole_touch_rows(meas).items():
        if len(rows) < 2:
            dropped.append(key)
            continue
        first += list(rows[:-1])
        second += list(rows[1:])
    return np.array(first, dtype=int), np.array(second, dtype=int), dropped


def difference_rms(robot: Robot, meas: Measurements) -> float:
    """RMS (mm) of |p(q_{k+1}) - p(q_k)| over consecutive touches of each hole, with robot."""
    i, j, _ = consecutive_pairs(meas)
    if i.size == 0:
        return math.nan
    pos = model_for(robot).position(meas.q, robot.parameters())
    return float(np.sqrt(np.mean(np.sum((pos[j] - pos[i]) ** 2, axis=1))))


@dataclass(frozen=True)
class PaperResult:
    """The corrected robot of the paper's one linear step, and what the step saw.

    ``correction`` is in internal units (mm, rad), one entry per ``names``.
    """

    robot: Robot
    nominal: Robot
    names: tuple[str, ...]
    correction: np.ndarray
    rank: int
    singular_values: np.ndarray  # of the column-scaled design matrix
    rcond: float
    column_length_mm: float  # mm per rad used for the angle columns
    n_equations: int  # 3 per consecutive pair
    dropped_holes: tuple[tuple[str, str], ...]
    rms_before_mm: float  # difference_rms with the nominal
    rms_after_mm: float  # difference_rms with the corrected robot

    @property
    def n_parameters(self) -> int:
        return len(self.names)

    @property
    def full_correction(self) -> np.ndarray:
        """The correction as a full parameter vector (5n + 9), zeros where not solved."""
        layout = layout_for(self.nominal.n_joints)
        out = np.zeros(len(layout))
        out[layout.indices(self.names)] = self.correction
        return out

    def length_scale(self, reference: Robot) -> float:
        """``length_scale(self.robot, reference)``."""
        return length_scale(self.robot, reference)

    def table(self) -> str:
        """The corrections in mm and deg."""
        layout = layout_for(self.nominal.n_joints)
        kinds = [layout.kinds[layout.index(n)] for n in self.names]
        lines = [f"paper method: rank {self.rank} of {self.n_parameters}, "
                 f"{self.n_equations} equations, consecutive-touch RMS "
                 f"{self.rms_before_mm:.4f} -> {self.rms_after_mm:.4f} mm",
                 f"{'parameter':<10}{'correction':>14}  unit"]
        for name, kind, value in zip(self.names, kinds, self.correction, strict=True):
            shown, unit = (math.degrees(value), "deg") if kind.unit == "rad" else (value, "mm")
            lines.append(f"{name:<10}{shown:>14.6f}  {unit}")
        return "\n".join(lines)


def identify_paper(robot: Robot, meas: Measurements, rcond: float = DEFAULT_RCOND
                   ) -> PaperResult:
    """One linearised least-squares step at the nominal on consecutive-touch differences.

    Parameters
    ----------
    robot : the nominal robot (the linearisation point).
    meas : the touches; holes with fewer than two touches give no equation.
    rcond : relative singular-value tolerance of the minimum-norm solution.

    Returns
    -------
    PaperResult with the corrected robot ``nominal + dp`` (base unchanged).

    Raises
    ------
    UnidentifiableError when no hole has two touches.
    """
    i, j, dropped = consecutive_pairs(meas)
    if i.size == 0:
        raise UnidentifiableError((), "the paper's method needs a hole touched at least "
                                  "twice; no consecutive touches in the data")
    names = paper_parameter_names(robot)
    layout = layout_for(robot.n_joints)
    cols = layout.indices(names)
    length = characteristic_length(robot)
    scale = layout.scales(length)[cols]
    p0 = robot.parameters()
    model = model_for(robot)
    pos = model.position(meas.q, p0)
    jac = model.jacobian_p(meas.q, p0)[:, :, cols]
    A = ((jac[j] - jac[i]) * scale).reshape(-1, len(cols))
    b = (pos[j] - pos[i]).reshape(-1)
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    keep = s > rcond * s[0]
    step_scaled = -(Vt[keep].T @ ((U[:, keep].T @ b) / s[keep]))
    correction = step_scaled * scale
    p = p0.copy()
    p[cols] += correction
    corrected = robot.with_parameters(p)
    return PaperResult(robot=corrected, nominal=robot, names=names, correction=correction,
                       rank=int(keep.sum()), singular_values=s, rcond=rcond,
                       column_length_mm=length, n_equations=int(b.size),
                       dropped_holes=tuple(dropped),
                       rms_before_mm=difference_rms(robot, meas),
                       rms_after_mm=difference_rms(corrected, meas))
