"""What the shop floor does to a planned touch, as the predicted accuracy models it.

- Seating noise: the seated sphere centre is off by ``seat_noise_mm`` (1 sigma per axis).
- Joint readings: each reading has 1-sigma noise ``joint_noise`` (deg for revolute, mm for
  prismatic joints, as ``optcal simulate --joint-noise``) and, when the operator copies them
  from a teach pendant that shows ``joint_decimals`` decimals, a rounding error uniform over
  one unit of the last decimal, ``10^-K / sqrt(12)`` (1 sigma) in the robot file's units,
  independent of the noise: the two variances add. At the sphere a joint reading error moves
  the centre by ``Jq dq``; the information whitens each touch by its covariance
  ``seat^2 I + Jq Sq Jq^T`` (``planning.information``).
- The operator's orientation error: a touch is made ``orientation_error_deg`` off the
  planned flange orientation (the stylus leant or spun a little differently), about an axis
  uniform on the sphere, the sphere still seated; the joints to first order,
  ``q + J6^+ [0; omega]`` with ``J6`` the 6 x n Jacobian of the sphere centre and of the
  flange rotation. The plan's information is then random, and so is its predicted error:
  the predicted accuracy is the mean over ``ORIENTATION_DRAWS`` such draws of the whole plan
  (common random numbers: the same draws for every plan) of the predicted squared error,
  ``E[trace(Gram M^-1)]``. Not the error of the mean information ``trace(Gram E[M]^-1)``:
  that is smaller (the inverse is matrix-convex), and a touch's information averaged over
  nearby orientations has rank 12 instead of 3, as if one touch were four: on industrial6r
  a 3 deg error made random plans' predicted error 4 % smaller that way, 10 deg 45 %. The
  design itself chooses on the planned orientations' information; the candidates keep their
  stylus within ``max_tilt`` less the same angle
  (``planning.candidates.CandidateOptions.tilt_margin_deg``), so that a touch made that far
  off still seats.
- The approach: every planned touch must be reachable from ``approach_mm`` back along the
  stylus (what ``optcal program`` drives; ``planning.candidates.drivable``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from optcal.defaults import JOINT_NOISE, SEAT_NOISE_MM
from optcal.exceptions import PlanningError
from optcal.model.kinematics import model_for
from optcal.model.robot import Robot
from optcal.model.transforms import angular_jacobian

DEFAULT_ORIENTATION_ERROR_DEG = 3.0
ORIENTATION_DRAWS = 4  # draws of the operator's orientation error for a predicted figure


@dataclass(frozen=True)
class ShopFloor:
    """The errors of a real calibration that the plan's predicted accuracy includes.

    seat_noise_mm : 1-sigma seating noise of the sphere centre, mm per axis.
    joint_noise : 1-sigma joint reading noise, deg (revolute) or mm (prismatic).
    joint_decimals : decimals the readings are recorded with (robot file's units), or None
        for readings at full resolution (read from the controller).
    orientation_error_deg : how far off the planned orientation an operator makes a touch.
    approach_mm : the approach distance every planned touch must be reachable from (None or
        0: not required).
    """

    seat_noise_mm: float = SEAT_NOISE_MM
    joint_noise: float = JOINT_NOISE
    joint_decimals: int | None = None
    orientation_error_deg: float = DEFAULT_ORIENTATION_ERROR_DEG
    approach_mm: float | None = 20.0

    def __post_init__(self):
        checks = (("seat noise", self.seat_noise_mm, 0.0, False),
                  ("joint noise", self.joint_noise, 0.0, True),
                  ("orientation error", self.orientation_error_deg, 0.0, True))
        for name, value, low, inclusive in checks:
            if not (math.isfinite(value) and (value >= low if inclusive else value > low)):
                raise PlanningError(None, f"the {name} must be a finite number "
                                    f"{'>=' if inclusive else '>'} {low:g}, got {value}")
        if self.joint_decimals is not None and (int(self.joint_decimals) != self.joint_decimals
                                                or self.joint_decimals < 0):
            raise PlanningError(None, "the joint decimals must be a whole number >= 0, got "
                                f"{self.joint_decimals}")
        if self.approach_mm is not None and not (math.isfinite(self.approach_mm)
                                                 and self.approach_mm >= 0):
            raise PlanningError(None, f"the approach must be a number >= 0 mm, got "
                                f"{self.approach_mm}")

    def quantisation_sigma(self, robot: Robot) -> np.ndarray:
        """1-sigma rounding error of each joint reading (n,), internal units (rad, mm)."""
        if self.joint_decimals is None:
            return np.zeros(robot.n_joints)
        return robot.to_internal(np.full(robot.n_joints, 10.0 ** -self.joint_decimals)
                                 / math.sqrt(12.0))

    def joint_sigmas(self, robot: Robot) -> np.ndarray:
        """1-sigma error of each joint reading (n,), internal units: noise and rounding."""
        noise = np.where(robot.revolute_mask, math.radians(self.joint_noise), self.joint_noise)
        return np.sqrt(noise ** 2 + self.quantisation_sigma(robot) ** 2)

    def orientation_draws(self, robot: Robot, q: np.ndarray, at: np.ndarray | None = None,
                          draws: int = 8, seed: int = 0) -> np.ndarray:
        """The joints (draws, N, n) of the touches q (N, n) each made
        ``orientation_error_deg`` off about a random axis (uniform on the sphere, a fixed
        seed), to first order; (1, N, n) = q itself without an error."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if self.orientation_error_deg <= 0.0 or draws < 1:
            return q[None]
        p = robot.parameters() if at is None else at
        ev = model_for(robot).evaluate_joint(q, p)
        J6 = np.concatenate([ev["Jq"], angular_jacobian(ev["rot"], ev["Jrot_q"])], axis=1)
        scale = np.where(robot.revolute_mask, 1.0, 100.0)  # prismatic: 100 mm ~ 1 rad
        pinv = np.linalg.pinv(J6 * scale[None, None, :]) * scale[None, :, None]  # (N, n, 6)
        axes = np.random.default_rng(seed).standard_normal((draws, len(q), 3))
        axes /= np.linalg.norm(axes, axis=2, keepdims=True)
        omega = math.radians(self.orientation_error_deg) * axes  # (draws, N, 3), world
        twist = np.concatenate([np.zeros_like(omega), omega], axis=2)
        return q[None] + np.einsum("nij,dnj->dni", pinv, twist)

    def to_dict(self) -> dict:
        return {"seat_noise_mm": self.seat_noise_mm, "joint_noise": self.joint_noise,
                "joint_decimals": self.joint_decimals,
                "orientation_error_deg": self.orientation_error_deg,
                "approach_mm": self.approach_mm}
