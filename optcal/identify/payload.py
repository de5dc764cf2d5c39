"""The tool's (probe's, payload's) mass identified where the robot file does not give it.

Joint compliance deflects a joint by ``c_j tau_j`` with ``tau_j`` the gravity torque of the
links and of the tool's mass ``m`` at the probe point (``optcal.model.joint_terms``). A robot
file with link masses but no tool mass leaves ``m`` unknown; a fit with compliance then
identifies it as one more unknown (kg, ``PAYLOAD_NAME``): its column is
``payload_column`` (zero where no joint is compliant, so it is scored at the compliance fit's
solution, not at the nominal), its prior zero-mean with 1-sigma ``PRIOR_SHARE`` of the
links' total mass, its value within ``[0, BOUND_SHARE`` of that total]``.

Chosen like a joint-term family: kept only where, freed at the compliance fit, it explains
``SIGNAL_MIN`` times what noise explains with one parameter and predicts the held-out poses
(the same blocked folds, ``optcal.identify.crossval``) better than the mass fixed at zero by
``TERMS_SE`` standard errors. Kept, the fit is repeated with the robot's tool mass at the
estimate (Gauss-Newton steps on the mass, one fit each, at most ``REFITS``) and the mass
with its 1-sigma goes into the result (the calibrated robot carries it as its tool mass).

The prior and bound: a probe or a tool weighs a small part of the arm (a UR10's links weigh
28 kg, its rated payload 10 kg; a Panda's 18 kg and 3 kg): 1-sigma 10 % of the links' mass,
at most half of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from optcal.files.measurements import Measurements
from optcal.files.plate import Plate
from optcal.identify.choices import SIGNAL_MIN, TERMS_SE, Candidate, Fit, choice_doc, pick, signal
from optcal.identify.crossval import CrossValidation
from optcal.identify.downdate import Downdates
from optcal.identify.options import IdentifyOptions
from optcal.identify.result import IdentificationResult
from optcal.model.joint_terms import TermFamily, payload_column, payload_torques
from optcal.model.kinematics import sphere_jacobian
from optcal.model.robot import Robot

PAYLOAD_NAME = "payload_mass"
PRIOR_SHARE = 0.1  # the mass's prior 1-sigma, as a share of the links' total mass
BOUND_SHARE = 0.5  # its upper bound, likewise
REFITS = 3  # fits at the updated mass at most
CONVERGED_SD = 0.1  # a step below this many standard deviations ends the refits


def applies(robot: Robot, opts: IdentifyOptions) -> bool:
    """The robot file has link masses but no tool mass, and the fit has compliance."""
    return (robot.tool_mass == 0.0 and any(j.mass > 0 for j in robot.joints)
            and TermFamily.COMPLIANCE in {TermFamily(f) for f in opts.terms})


def links_mass(robot: Robot) -> float:
    """The links' total mass (kg)."""
    return float(sum(j.mass for j in robot.joints))


class WithPayload:
    """A fit's problem with the tool mass as one more free correction (kg, the last of the
    corrections, at the robot's tool mass): what ``Downdates`` and ``CrossValidation`` take."""

    def __init__(self, problem, sigma_kg: float):
        self.problem = problem
        self.m = problem.n_free
        self.n_free = self.m + 1
        self.free_names = (*problem.free_names, PAYLOAD_NAME)
        self.prior_precision = np.append(problem.prior_precision, 1.0 / sigma_kg ** 2)
        self.unit_torques = payload_torques(problem.robot, problem.q)

    def __getattr__(self, name):
        return getattr(self.problem, name)

    def _own(self, x: np.ndarray) -> np.ndarray:
        return np.delete(np.asarray(x, dtype=float), self.m)

    def targets(self, x: np.ndarray) -> np.ndarray:
        return self.problem.targets(self._own(x))

    def column(self, x: np.ndarray) -> np.ndarray:
        """d probe point / d tool mass (N, 3) mm per kg at the problem's variables x."""
        return mass_column(self.problem, x, self.unit_torques)

    def linearise(self, x: np.ndarray):
        own = self._own(x)
        r, Jx, Jn = self.problem.linearise(own)
        return r, np.concatenate([Jx, self.column(own)[:, :, None]], axis=2), Jn


def mass_column(problem, x: np.ndarray, unit_torques: np.ndarray | None = None
                ) -> np.ndarray:
    """d probe point / d tool mass (N, 3) mm per kg of a problem with joint terms at its
    variables x."""
    layout = problem.layout
    p = problem.parameters_of(x)
    _, J = sphere_jacobian(problem.robot, problem.q, p, layout=layout, basis=problem.basis)
    unit = payload_torques(problem.robot, problem.q) if unit_torques is None else unit_torques
    return payload_column(layout, J[:, :, :layout.geometric.stop], p[layout.term("compliance")],
                          unit)


@dataclass(frozen=True)
class MassStep:
    """The Gauss-Newton step on the tool mass at a fit (every other correction refitted)."""

    mass: float  # kg, after the step, within the bound
    sd: float  # kg, 1-sigma
    step: float  # kg, before the bound
    signal: float | None  # what freeing the mass explains over what noise explains
    problem: WithPayload
    outcome: object


def mass_step(result: IdentificationResult, robot: Robot) -> MassStep | None:
    """The step on the tool mass from the fit ``result`` (with compliance) of ``robot``;
    None without a fit state or a compliance among its free corrections."""
    if result.fit_state is None:
        return None
    problem, outcome = result.fit_state
    if not any(n.startswith("compliance") for n in problem.free_names):
        return None
    total = links_mass(robot)
    aug = WithPayload(problem, PRIOR_SHARE * total)
    m = aug.m
    mass = float(problem.robot.tool_mass)
    x = np.insert(np.asarray(outcome.x, dtype=float), m, mass)
    aug_outcome = replace(outcome, x=x)
    dd = Downdates(aug, aug_outcome)
    S, b = dd.reduced(np.zeros(0, dtype=int))
    try:
        cov = np.linalg.inv(S)
    except np.linalg.LinAlgError:
        return None
    step = float(-(cov @ b)[m])
    sd = float(outcome.sigma) * math.sqrt(max(cov[m, m], 0.0))
    gain = signal(dd, 1, float(outcome.sigma))
    return MassStep(float(np.clip(mass + step, 0.0, BOUND_SHARE * total)), sd, step, gain,
                    aug, aug_outcome)


def choose_payload(robot: Robot, meas: Measurements, plate: Plate | None,
                   opts: IdentifyOptions, result: IdentificationResult, fit: Fit
                   ) -> tuple[IdentificationResult, dict | None]:
    """(result, choice) of the tool mass (module docstring) from the fit ``result`` with the
    options ``opts``; nothing to choose (None) where the robot file gives the mass or the
    fit has no compliance."""
    if not applies(robot, opts):
        return result, None
    first = mass_step(result, robot)
    if first is None:
        return result, None
    total = links_mass(robot)
    doc: dict = {"prior_sigma_kg": PRIOR_SHARE * total, "bound_kg": BOUND_SHARE * total,
                 "signal": first.signal}
    cv = CrossValidation(first.problem, first.outcome)
    fixed = Candidate("tool mass 0 kg (the robot file's)", opts,
                      extra=cv.pinning((PAYLOAD_NAME,)))
    free = Candidate(f"tool mass identified (prior 1-sigma {PRIOR_SHARE * total:.2g} kg)",
                     opts)
    scores = cv.scores([fixed.extra, free.extra])
    if first.signal is not None and first.signal < SIGNAL_MIN:
        chosen, why = 0, (f"no tool-mass signal: freeing it would explain {first.signal:.2g} "
                          "times what noise explains with one parameter")
    elif first.mass <= 0.0:
        chosen, why = 0, "the mass estimate is not positive"
    else:
        chosen, why = pick(scores, default=0, z=TERMS_SE)
    doc.update(choice_doc([fixed, free], scores, chosen, why, cv.folds))
    if chosen == 0:
        return result, doc
    mass, step = first.mass, first
    for _ in range(REFITS):
        result = fit(replace(robot, tool_mass=mass), meas, plate, opts)
        step = mass_step(result, robot)
        if step is None:
            break
        if abs(step.mass - mass) < CONVERGED_SD * max(step.sd, 1e-9):
            break
        mass = step.mass
    sd = step.sd if step is not None else float("nan")
    doc.update(payload_mass_kg=float(result.robot.tool_mass), payload_sd_kg=sd)
    return result, doc

