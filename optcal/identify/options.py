"""The settings of an identification: modes as Enums, one frozen record of options."""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from optcal.exceptions import ModelError
from optcal.identify.losses import Loss
from optcal.model.joint_terms import TermFamily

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
    max_iter: int = 300
    tol: float = 1e-10
    hessian: Hessian = Hessian.AUTO
    first_stage: FirstStage = FirstStage.LM
    terms: tuple[TermFamily, ...] = ()
    choose_terms: bool = False
    compliance_bound: float = math.radians(DEFAULT_COMPLIANCE_BOUND_DEG_PER_NM)


_ENUMS = {"method": Method, "loss": Loss, "hessian": Hessian, "first_stage": FirstStage}


def make_options(**kwargs) -> IdentifyOptions:
    """IdentifyOptions from keywords; the modes also accept their text values."""
    names = set(IdentifyOptions.__dataclass_fields__)
    unknown = set(kwargs) - names
    if unknown:
        raise ModelError(f"unknown identification option(s): {', '.join(sorted(unknown))}")
    for key, kind in _ENUMS.items():
        if key in kwargs and not isinstance(kwargs[key], kind):
            try:
                kwargs[key] = kind(str(kwargs[key]))
            except ValueError:
                allowed = ", ".join(repr(m.value) for m in kind)
                raise ModelError(f"{key} must be one of {allowed}, got {kwargs[key]!r}") \
                    from None
    for key in ("fixed", "free"):
        if key in kwargs:
            kwargs[key] = tuple(kwargs[key])
    if "terms" in kwargs:
        try:
            kwargs["terms"] = tuple(dict.fromkeys(TermFamily(str(getattr(t, "value", t)))
                                                  for t in kwargs["terms"]))
        except ValueError:
            allowed = ", ".join(repr(m.value) for m in TermFamily)
            raise ModelError(f"terms must be among {allowed}, got {kwargs['terms']!r}") \
                from None
    return IdentifyOptions(**kwargs)
