"""Prior knowledge of a robot's parameters: 1-sigma deviations from the nominal.

Identification is maximum a posteriori: each parameter's correction has a Gaussian prior of
zero mean and a standard deviation from a tolerance class, which the robot file
(``prior: {class: NAME, sigma: {PARAM: VALUE}}``, mm and the file's angle unit) and the
command line (``--prior NAME=SIGMA``, ``--prior-class``) can set. The bounds stay hard limits.

Classes (1 sigma; joint lengths and angles of every row, and the tool point):

- ``precision``: 0.2 mm, 0.05 deg, tool 2 mm (a machined, metrology-grade arm);
- ``industrial``: 1 mm, 0.25 deg, tool 5 mm;
- ``standard``: 2 mm, 1 deg, tool 10 mm (weak: a robot whose file comes from its drawings,
  a probe mounted by hand);
- ``loose``: 10 mm, 5 deg, tool 50 mm;
- ``none``: no prior (maximum likelihood);
- ``evidence`` (the default): one 1-sigma per group of parameters (``PRIOR_GROUPS``: joint
  lengths, joint angles, tool, compliances, harmonics) estimated from the data by maximising
  the marginal likelihood of the linearised fit (``optcal.identify.prior_scales``), within
  ``GROUP_RANGES``; the fit starts from ``standard``'s sizes, and a group the data do not
  inform keeps them.

Joint terms (``optcal.model.joint_terms``) get their own 1-sigma per class (``term_sigmas``:
compliance in deg per N m, harmonic in deg).

A fixed class pulls a robot whose errors are larger than its sizes back toward the nominal
(the seed paper's 3 mm, 1.5 deg errors under ``standard``: 1.25x the error of an
unregularised fit); the estimated scales follow the errors the data show.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from optcal.exceptions import DataError, ModelError
from optcal.model.params import TERM_PARAMS, layout_for


class ToleranceClass(enum.Enum):
    PRECISION = "precision"
    INDUSTRIAL = "industrial"
    STANDARD = "standard"
    LOOSE = "loose"
    NONE = "none"
    EVIDENCE = "evidence"

    @property
    def estimated(self) -> bool:
        """Whether the sizes are estimated from the data (the class's sizes only start it)."""
        return self is ToleranceClass.EVIDENCE

    @property
    def sigmas(self) -> tuple[float, float, float] | None:
        """(length mm, angle deg, tool mm), None for no prior."""
        match self:
            case ToleranceClass.PRECISION:
                return 0.2, 0.05, 2.0
            case ToleranceClass.INDUSTRIAL:
                return 1.0, 0.25, 5.0
            case ToleranceClass.STANDARD | ToleranceClass.EVIDENCE:
                return 2.0, 1.0, 10.0
            case ToleranceClass.LOOSE:
                return 10.0, 5.0, 50.0
            case ToleranceClass.NONE:
                return None
        raise ModelError(f"unknown tolerance class {self!r}")

    @property
    def term_sigmas(self) -> tuple[float, float] | None:
        """(compliance deg/Nm, harmonic deg) of the joint terms, None for no prior."""
        match self:
            case ToleranceClass.PRECISION:
                return 0.001, 0.002
            case ToleranceClass.INDUSTRIAL:
                return 0.003, 0.005
            # 1e-4 rad/Nm: tens of um at the tool per 10 Nm
            case ToleranceClass.STANDARD | ToleranceClass.EVIDENCE:
                return 0.006, 0.01
            case ToleranceClass.LOOSE:
                return 0.03, 0.05
            case ToleranceClass.NONE:
                return None
        raise ModelError(f"unknown tolerance class {self!r}")


DEFAULT_CLASS = ToleranceClass.EVIDENCE

# the groups of parameters that share one estimated 1-sigma, and the range (internal units:
# mm, rad, rad/Nm) each is searched in
PRIOR_GROUPS = ("lengths", "angles", "tool", "compliance", "harmonic")
GROUP_RANGES = {"lengths": (0.005, 20.0), "angles": (math.radians(1e-4), math.radians(5.0)),
                "tool": (0.005, 50.0),
                "compliance": (math.radians(1e-6), math.radians(0.05)),
                "harmonic": (math.radians(1e-5), math.radians(0.1))}
GROUP_UNITS = {"lengths": "mm", "angles": "deg", "tool": "mm", "compliance": "deg/Nm",
               "harmonic": "deg"}


def tolerance_class(name: str | ToleranceClass | None) -> ToleranceClass:
    """The class of a name (``None``: the default)."""
    if name is None:
        return DEFAULT_CLASS
    if isinstance(name, ToleranceClass):
        return name
    try:
        return ToleranceClass(str(name).strip().lower())
    except ValueError:
        known = ", ".join(c.value for c in ToleranceClass)
        raise ModelError(f"unknown prior class {name!r} (known: {known})") from None


@dataclass(frozen=True)
class PriorSpec:
    """A robot's prior: its class and per-parameter 1-sigma overrides (internal units:
    mm, rad)."""

    tolerance: ToleranceClass = DEFAULT_CLASS
    sigma: Mapping[str, float] = field(default_factory=dict)

    def to_file(self, angle_unit: str) -> dict:
        """The robot file's ``prior:`` mapping (mm, the file's angle unit)."""
        out: dict = {"class": self.tolerance.value}
        if self.sigma:
            out["sigma"] = {name: math.degrees(v) if is_angle_name(name) and angle_unit == "deg"
                            else float(v) for name, v in self.sigma.items()}
        return out


def is_angle_name(name: str) -> bool:
    """A parameter whose value is an angle or a compliance (angle per N m): in the file's
    angle unit in files, in degrees in messages."""
    return name.startswith(("alpha", "theta", "beta", "base_roll", "base_pitch", "base_yaw",
                            "compliance", "hsin", "hcos", "h2sin", "h2cos"))


def prior_from_file(doc, file: str, angle_to_rad: float) -> PriorSpec | None:
    """The ``prior:`` mapping of a robot file (DataError naming the key otherwise)."""
    if doc is None:
        return None
    if not isinstance(doc, dict):
        raise DataError(file, "must be a mapping such as {class: industrial, sigma: {a2: 0.3}}",
                        key="prior")
    try:
        tol = tolerance_class(doc.get("class"))
    except ModelError as exc:
        raise DataError(file, str(exc), key="prior.class") from None
    sigma_doc = doc.get("sigma") or {}
    if not isinstance(sigma_doc, dict):
        raise DataError(file, "must be a mapping of parameter name to 1-sigma",
                        key="prior.sigma")
    sigma = {}
    for name, value in sigma_doc.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not (math.isfinite(value) and value > 0):
            raise DataError(file, f"{value!r} is not a positive number",
                            key=f"prior.sigma.{name}")
        sigma[str(name)] = float(value) * (angle_to_rad if is_angle_name(str(name)) else 1.0)
    return PriorSpec(tol, sigma)


def resolved_class(robot, tolerance: str | ToleranceClass | None = None) -> ToleranceClass:
    """The class a fit uses: ``tolerance``, else the robot file's, else the default."""
    if tolerance is not None:
        return tolerance_class(tolerance)
    return (robot.prior or PriorSpec()).tolerance


def prior_groups(robot, layout, overrides: Mapping[str, float] | None = None) -> np.ndarray:
    """The index into ``PRIOR_GROUPS`` of every parameter of ``layout`` (P,), -1 for those
    whose 1-sigma is not estimated: the base, and those the robot file or ``overrides`` set."""
    out = np.full(len(layout), -1)
    rows = np.zeros(len(layout), dtype=bool)
    rows[layout.rows] = True
    angle = layout.is_angle()
    out[rows & ~angle] = PRIOR_GROUPS.index("lengths")
    out[rows & angle] = PRIOR_GROUPS.index("angles")
    out[layout.tool] = PRIOR_GROUPS.index("tool")
    out[layout.term("compliance")] = PRIOR_GROUPS.index("compliance")
    out[layout.term("hsin")] = out[layout.term("hcos")] = PRIOR_GROUPS.index("harmonic")
    spec = robot.prior or PriorSpec()
    names = set(layout.names)
    for name in list(spec.sigma) + list(overrides or {}):
        if name in names:
            out[layout.index(name)] = -1
    return out


def prior_sigmas(robot, spec: PriorSpec | None = None,
                 overrides: Mapping[str, float] | None = None,
                 tolerance: str | ToleranceClass | None = None,
                 layout=None) -> np.ndarray | None:
    """1-sigma of every parameter's correction (P,) of ``layout`` (default the robot's
    geometric one), internal units (mm, rad, rad/Nm), or None for no prior: from
    ``tolerance`` (default the robot's class, else ``standard``), the robot's per-parameter
    values, then ``overrides``; the base parameters get none (inf)."""
    spec = spec if spec is not None else (robot.prior or PriorSpec())
    tol = tolerance_class(tolerance) if tolerance is not None else spec.tolerance
    sizes = tol.sigmas
    if sizes is None and not (overrides or {}):
        return None
    layout = layout or layout_for(robot.n_joints)
    out = np.full(len(layout), np.inf)
    if sizes is not None:
        length, angle_deg, tool = sizes
        out[layout.rows] = np.where(layout.is_angle()[layout.rows], math.radians(angle_deg),
                                    length)
        out[layout.tool] = tool
        compliance, harmonic = (math.radians(v) for v in tol.term_sigmas)
        out[layout.term("compliance")] = compliance
        for key in ("hsin", "hcos", "h2sin", "h2cos"):
            out[layout.term(key)] = harmonic
    names = set(layout.names)
    for source in (spec.sigma, overrides or {}):
        for name, value in source.items():
            if name in names or not name.startswith(TERM_PARAMS):
                out[layout.index(name)] = float(value)
    return out
