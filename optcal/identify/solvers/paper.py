"""The seed paper's one linear step as a solver (``method='paper'``): our baseline.

The method itself is ``optcal.identify.paper_method``; this turns its outcome into an
``IdentificationResult`` (no bounds, no outlier handling, no uncertainty: the paper has none).
"""

from __future__ import annotations

import time

import numpy as np

from optcal.identify.identifiability import observability_indices
from optcal.identify.paper_method import identify_paper
from optcal.identify.problem import IdentificationProblem
from optcal.identify.result import IdentificationResult, ParameterEstimate, data_section
from optcal.model.params import layout_for


class PaperSolver:
    """The paper's one-step method on the problem's touches."""

    name = "paper (numpy lstsq)"

    def solve(self, problem: IdentificationProblem) -> IdentificationResult:
        robot, meas = problem.robot, problem.meas
        t0 = time.perf_counter()
        paper = identify_paper(robot, meas)
        elapsed = time.perf_counter() - t0
        layout = layout_for(robot.n_joints)
        p0, p1 = robot.parameters(), paper.robot.parameters()
        units = layout.display_units()
        solved = set(paper.names)
        nominal_d, cal_d = layout.to_display(p0), layout.to_display(p1)
        estimates = tuple(ParameterEstimate(
            name=n, unit=units[k], nominal=float(nominal_d[k]),
            correction=float(cal_d[k] - nominal_d[k]), calibrated=float(cal_d[k]), std=None,
            status="identified" if n in solved else "fixed",
            reason="identified" if n in solved else "not in the paper's parameter set",
            partner=None, at_bound=False, bound=None) for k, n in enumerate(layout.names))
        notes = [f"the paper's method: one linear least-squares step on consecutive-touch "
                 f"differences (rank {paper.rank} of {paper.n_parameters}); no bounds, no "
                 "outlier handling, no uncertainty"]
        if problem.plate is not None:
            notes.append("the paper's method does not use the plate pattern (only the "
                         "consecutive-touch differences)")
        if not robot.has_prismatic:
            notes.append("without a length reference the overall scale is not observable by "
                         "the paper's equations: its minimum-norm step may shrink the robot")
        return IdentificationResult(
            robot=paper.robot, nominal=robot, parameters=estimates,
            free_names=tuple(paper.names), covariance=np.zeros((0, 0)), method="paper",
            robot_info={"name": robot.name, "file": None},
            data=data_section(meas, dropped=[{"placement": a, "hole": b,
                                              "reason": "touched once"}
                                             for a, b in paper.dropped_holes]),
            plate=None,
            identifiability={"rank": int(paper.rank), "n_parameters": len(layout),
                             "tolerance": paper.rcond,
                             "singular_values": [float(s) for s in paper.singular_values],
                             "scale_observable": bool(robot.has_prismatic),
                             "observability": observability_indices(paper.singular_values,
                                                                    len(meas))},
            fit={"loss": "squared", "noise_sigma_mm": None,
                 "rms_before_mm": paper.rms_before_mm, "rms_after_mm": paper.rms_after_mm,
                 "max_after_mm": None, "n_used": int(len(meas)),
                 "residual": "consecutive-touch differences"},
            touches=(), outliers=(), validation=None, uncertainty={}, truth=None,
            solver={"name": self.name, "status": "one step", "success": True,
                    "iterations": 1, "time_s": elapsed, "refits": 0},
            warnings=tuple(notes))
