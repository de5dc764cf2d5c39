"""What a fit returns before its result is assembled: its stages and its outcome."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FitStage:
    """One solve: the variables reached, status, iterations, time, objective."""

    x: np.ndarray
    status: str
    success: bool
    iterations: int
    time_s: float
    objective: float


@dataclass(frozen=True)
class FitOutcome:
    """The raw outcome of the staged fit (before the result is assembled)."""

    x: np.ndarray
    weights: np.ndarray  # (N,) 1 used, 0 excluded as outlier
    sigma: float  # robust per-axis noise, mm
    loss_scale: float  # the loss scale of the last stage, mm
    stages: tuple[FitStage, ...]
    refits: int
    solver_name: str
    choice: str = ""  # why this solver, when it was chosen automatically
    prior_sigma: float = 1.0  # the noise that weighed the prior in the last stage, mm
    prior_precision: np.ndarray | None = None  # (m,) the estimated prior's, None: the problem's
    prior_scales: dict | None = None  # the estimated scales (optcal.identify.prior_scales)
