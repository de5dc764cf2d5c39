"""The settings of an identification: modes as Enums, one frozen record of options."""

from __future__ import annotations

import enum
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field

from optcal.exceptions import ModelError
from optcal.identify.losses import Loss
from optcal.model.joint_terms import TermFamily
from optcal.model.priors import is_angle_name, tolerance_class

DEFAULT_LENGTH_BOUND_MM = 20.0
DEFAULT_ANGLE_BOUND_DEG = 10.0
DEFAULT_COMPLIANCE_BOUND_DEG_PER_NM = 0.05


class Method(enum.Enum):
    """Which solver fits the problem (``optcal.identify.solvers``)."""

    LM = "lm"  # bounded Gauss-Newton / Levenberg-Marquardt, OSQP steps (the default)
    NLP = "nlp"  # IPOPT through CasADi
    PAPER = "paper"  # the seed paper's one linear step


class Hessian(enum.Enum):
    """The Hessian IPOPT gets."""

    AUTO = "auto"  # exact up to EXACT_HESSIAN_MAX_TOUCHES rows; above, the LM path solves
    EXACT = "exact"
    GAUSS_NEWTON = "gauss-newton"  # exact loss curvature times J^T J


class FirstStage(enum.Enum):
    """How the coarse first stage of method nlp is solved."""

    LM = "lm"  # Gauss-Newton steps (fast)
    NLP = "nlp"  # IPOPT


@dataclass(frozen=True)
class IdentifyOptions:
    """Settings of an identification (internal units: mm, rad).

    bounds : per-parameter half-width of the correction's box, overriding the defaults.
    fixed, free : parameter names forced fixed / free (see ``optcal.identify.identifiability``).
    prior : per-parameter 1-sigma of the Gaussian prior on the corrections (mm, rad),
        overriding the prior class's and the robot file's (``optcal.model.priors``).
    prior_class : the tolerance class of the prior (default: the robot file's, else
        ``standard``; ``none``: no prior, maximum likelihood).
    terms : joint-term families fitted with the geometry (``optcal.model.joint_terms``); with
        ``choose_terms`` each family is kept only where it
        pays on held-out poses (``optcal.identify.choices``).
    choose_loss : whether excluding the touches beyond ``outlier_sigma`` must pay on held-out
        poses (``optcal.identify.choices``; False: they are excluded, as a quick fit does).
    """

    method: Method = Method.LM
    loss: Loss = Loss.HUBER
    huber_k: float = 3.0
    length_bound: float = DEFAULT_LENGTH_BOUND_MM
    angle_bound: float = math.radians(DEFAULT_ANGLE_BOUND_DEG)
    bounds: Mapping[str, float] = field(default_factory=dict)
    fixed: tuple[str, ...] = ()
    free: tuple[str, ...] = ()
    prior: Mapping[str, float] = field(default_factory=dict)
    prior_class: str | None = None
    keep_outliers: bool = False
    outlier_sigma: float = 5.0
    max_refits: int = 3
    rank_tolerance: float | None = None
    seed: int = 0
    max_iter: int | None = None  # per solver stage; None: the solver's own limit
    tol: float = 1e-10
    hessian: Hessian = Hessian.AUTO
    first_stage: FirstStage = FirstStage.LM
    terms: tuple[TermFamily, ...] = ()
    choose_terms: bool = False
    choose_loss: bool = True
    choose_planes: bool = True  # plane touches kept only where held-out surfaces support them
    compliance_bound: float = math.radians(DEFAULT_COMPLIANCE_BOUND_DEG_PER_NM)
    orientation_noise: tuple[float, float] | None = None  # 6D rows: per-axis position (mm)
    # and orientation (rad) sigma beyond the rows' own (None: the observation's start)
    orientation_sigma_factor: float | None = None  # 6D rows: the estimated orientation
    # noise weighted as this many times itself (1: variance components as is); None: chosen
    # by the blocked held-out validation (``optcal.identify.orientation``)

    def __post_init__(self):
        """Modes given as text become their enums; anything the command line would refuse
        is a ModelError with the message the command line shows."""
        for key, kind in _ENUMS.items():
            value = getattr(self, key)
            if not isinstance(value, kind):
                try:
                    object.__setattr__(self, key, kind(str(value)))
                except ValueError:
                    allowed = ", ".join(repr(m.value) for m in kind)
                    raise ModelError(f"{key} must be one of {allowed}, got {value!r}") from None
        for key in ("fixed", "free"):
            object.__setattr__(self, key, tuple(str(n) for n in getattr(self, key)))
        try:
            object.__setattr__(self, "terms", tuple(dict.fromkeys(
                TermFamily(str(getattr(t, "value", t))) for t in self.terms)))
        except ValueError:
            allowed = ", ".join(repr(m.value) for m in TermFamily)
            raise ModelError(f"terms must be among {allowed}, got {self.terms!r}") from None
        if self.prior_class is not None:
            tolerance_class(self.prior_class)
        for what, value in (("the Huber constant huber_k", self.huber_k),
                            ("the outlier threshold outlier_sigma", self.outlier_sigma),
                            ("the tolerance tol", self.tol),
                            ("the rank tolerance", self.rank_tolerance)):
            if value is not None:
                _check_positive(what, value)
        for name, value in (("length_bound", self.length_bound),
                            ("angle_bound", self.angle_bound),
                            ("compliance_bound", self.compliance_bound)):
            _check_positive(f"the default bound {name}", value,
                            {"length_bound": "a", "angle_bound": "alpha"}.get(name, "compliance"))
        for what, mapping in (("bound", self.bounds), ("prior 1-sigma", self.prior)):
            for name, value in mapping.items():
                _check_positive(f"the {what} of {name}", value, name)
        for what, value, low in (("max_iter", self.max_iter, 1),
                                 ("max_refits", self.max_refits, 0), ("the seed", self.seed, 0)):
            if value is None and what == "max_iter":
                continue  # the solver's own limit
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
                raise ModelError(f"{what} must be an integer >= {low}, got {value!r}")


def _check_positive(what: str, value, name: str | None = None) -> None:
    """ModelError unless ``value`` is a finite number > 0; an angle parameter's (``name``)
    value is shown in degrees, as it is given on the command line."""
    ok = not isinstance(value, bool) and isinstance(value, numbers.Real) and \
        math.isfinite(value) and value > 0
    if ok:
        return
    shown = repr(value)
    if name is not None and isinstance(value, numbers.Real) and not isinstance(value, bool):
        unit = "deg/Nm" if name.startswith("compliance") else "deg"
        shown = (f"{math.degrees(value):.6g} {unit}" if is_angle_name(name)
                 else f"{value:.6g} mm")
    raise ModelError(f"{what} must be a finite number > 0, got {shown}")


_ENUMS = {"method": Method, "loss": Loss, "hessian": Hessian, "first_stage": FirstStage}


def make_options(**kwargs) -> IdentifyOptions:
    """IdentifyOptions from keywords (the modes also accept their text values); the options
    check themselves. ModelError for an unknown keyword."""
    unknown = set(kwargs) - set(IdentifyOptions.__dataclass_fields__)
    if unknown:
        raise ModelError(f"unknown identification option(s): {', '.join(sorted(unknown))}")
    return IdentifyOptions(**kwargs)
