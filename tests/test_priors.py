"""The prior: tolerance classes, and the default's scales estimated from the data (evidence)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from optcal.files.plate import load_plate
from optcal.identify import identify
from optcal.identify.prior_scales import log_evidence
from optcal.model.params import layout_for
from optcal.model.priors import (
    DEFAULT_CLASS,
    PRIOR_GROUPS,
    ToleranceClass,
    prior_groups,
    tolerance_class,
)
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import as_measurements


def _fit(name: str, seed: int, preset: ErrorPreset, scale: float = 1.0, **options):
    robot = load_robot(robot_path(name))
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, rng, preset, scale)
    meas = as_measurements(robot, simulate_touches(truth, plate, rng, touches=5), plate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return identify(robot, meas, plate, truth=truth, validation=False, **options)


def test_the_default_class_is_estimated_from_the_data():
    assert DEFAULT_CLASS is ToleranceClass.EVIDENCE and tolerance_class(None).estimated
    assert not tolerance_class("standard").estimated
    assert tolerance_class("evidence").sigmas == tolerance_class("standard").sigmas


def test_log_evidence_is_the_gaussian_marginal_likelihood():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(60, 4))
    sigma = 0.3
    y = A @ rng.normal(scale=2.0, size=4) + sigma * rng.normal(size=60)
    G, g = A.T @ A, A.T @ y

    def direct(s):
        C = sigma ** 2 * np.eye(60) + s ** 2 * A @ A.T
        return -0.5 * (y @ np.linalg.solve(C, y) + np.linalg.slogdet(C)[1])

    ours = [log_evidence(G, g, sigma, np.full(4, s))[0] for s in (0.5, 2.0, 8.0)]
    theirs = [direct(s) for s in (0.5, 2.0, 8.0)]
    assert np.allclose(np.diff(ours), np.diff(theirs), atol=1e-8)  # equal up to a constant


def test_log_evidence_peaks_near_the_true_prior_scale():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(400, 30))
    sigma, true_s = 0.05, 1.5
    y = A @ (true_s * rng.normal(size=30)) + sigma * rng.normal(size=400)
    grid = np.exp(np.linspace(math.log(0.1), math.log(20.0), 200))
    values = [log_evidence(A.T @ A, A.T @ y, sigma, np.full(30, s))[0] for s in grid]
    assert grid[int(np.argmax(values))] == pytest.approx(true_s, rel=0.3)


def test_prior_groups_leave_out_the_base_and_the_overridden_parameters():
    robot = load_robot(robot_path("ur5"))
    layout = layout_for(robot.n_joints)
    groups = prior_groups(robot, layout, {"a2": 0.1})
    assert groups[layout.index("a2")] == -1
    assert groups[layout.index("a3")] == PRIOR_GROUPS.index("lengths")
    assert groups[layout.index("alpha3")] == PRIOR_GROUPS.index("angles")
    assert groups[layout.index("tool_z")] == PRIOR_GROUPS.index("tool")
    assert np.all(groups[layout.base] == -1)


def test_estimated_scales_follow_the_size_of_the_robot_errors():
    small = _fit("industrial6r", 3, ErrorPreset.INDUSTRIAL).fit["prior_scales"]
    large = _fit("industrial6r", 3, ErrorPreset.PAPER, 2.0).fit["prior_scales"]
    assert small["lengths"]["sigma"] < 1.0 < 3.0 < large["lengths"]["sigma"]
    assert small["angles"]["sigma"] < 0.3 < 1.5 < large["angles"]["sigma"]
    assert large["lengths"]["why"] == "evidence maximum"


def test_default_prior_does_not_pull_a_large_error_robot_toward_the_nominal():
    # 2x the paper's errors (6 mm, 3 deg): the standard class (2 mm, 1 deg) is 1.18x the
    # error of the unregularised fit on this case; the estimated prior follows the errors
    standard = _fit("industrial6r", 3, ErrorPreset.PAPER, 2.0, prior_class="standard")
    free = _fit("industrial6r", 3, ErrorPreset.PAPER, 2.0, prior_class="none")
    default = _fit("industrial6r", 3, ErrorPreset.PAPER, 2.0)
    model = {k: r.truth["model"]["rms_mm"] for k, r in
             (("standard", standard), ("none", free), ("default", default))}
    assert model["standard"] > 1.1 * model["none"]
    assert model["default"] < 1.05 * model["none"]


def test_a_fixed_class_is_used_as_it_is_and_the_estimate_is_reported():
    fixed = _fit("ur5", 0, ErrorPreset.INDUSTRIAL, prior_class="standard")
    assert fixed.fit["prior_scales"] is None
    assert all(p.prior_std == pytest.approx(2.0) for p in fixed.parameters
               if p.status == "identified" and p.name.startswith(("a", "d")) and
               not p.name.startswith("alpha"))
    default = _fit("ur5", 0, ErrorPreset.INDUSTRIAL)
    scales = default.fit["prior_scales"]
    assert set(scales) == {"lengths", "angles", "tool"}
    summary = default.table()
    assert "prior 1-sigma estimated from the data" in summary
    a3 = next(p for p in default.parameters if p.name == "a3")
    assert a3.prior_std == pytest.approx(scales["lengths"]["sigma"], rel=0.1)


def test_identify_cli_says_which_scales_it_chose(tmp_path, capsys):
    from optcal.cli import main

    robot = str(robot_path("ur5"))
    data, truth = tmp_path / "d.csv", tmp_path / "t.yaml"
    assert main(["simulate", robot, str(PLATE_PATH), "--out", str(data), "--truth",
                 str(truth), "--preset", "paper", "--touches", "4"]) == 0
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        main(["identify", robot, str(data), "--plate", str(PLATE_PATH), "--out",
              str(tmp_path / "c.yaml"), "--no-leave-one-out"])
        default = capsys.readouterr().out
        main(["identify", robot, str(data), "--plate", str(PLATE_PATH), "--out",
              str(tmp_path / "s.yaml"), "--no-leave-one-out", "--prior-class", "standard"])
        fixed = capsys.readouterr().out
    assert "prior 1-sigma estimated from the data" in default and "lengths" in default
    assert "prior 1-sigma estimated" not in fixed


def test_the_evidence_folds_in_only_the_parameters_the_robot_has():
    """A redundant beta of a row that declares none is no error of the robot: it adds
    nothing to the prior variance of the parameters that carry it."""
    from optcal.identify.prior_scales import linear_system, modelled

    result = _fit("industrial6r", 1, ErrorPreset.INDUSTRIAL)
    problem, outcome = result.fit_state
    layout = problem.layout
    have = modelled(problem.robot, layout)
    assert have[layout.index("beta2")] and not have[layout.index("beta3")]
    _, _, fold = linear_system(problem, outcome.x, outcome.weights)
    betas = [layout.index(f"beta{i}") for i in (1, 3, 4, 5, 6)]
    assert not np.any(fold[:, betas]) and np.any(fold[:, layout.index("d2")])
