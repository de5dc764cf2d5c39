"""Identification: round trips perturb -> simulate -> identify -> truth, bounds, outliers,
wrong holes, the two solver paths, the per-touch CasADi functions."""

from __future__ import annotations

import json
import math
import warnings

import casadi as ca
import numpy as np
import pytest

from optcal.alignment import aligned_errors
from optcal.exceptions import ModelError
from optcal.files.measurements import parse_measurements
from optcal.files.plate import load_plate
from optcal.identify import (
    IdentificationResult,
    IdentifyOptions,
    Loss,
    Method,
    build_problem,
    identify,
    make_options,
)
from optcal.identify.problem import thin_rows
from optcal.identify.solvers.ipopt import (
    AUTO_LM_TOUCHES,
    IpoptSolver,
    _row_functions,
    auto_lm,
    nlp_for,
)
from optcal.model.kinematics import model_for, sphere_position_ca
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, random_configurations
from tests.conftest import PLATE_PATH, robot_path
from tests.sim_data import as_measurements, simulated

_CACHE: dict[tuple, tuple] = {}


def data(name="industrial6r", seed=11, noise=True, preset=ErrorPreset.INDUSTRIAL):
    """(nominal, plate, truth, experiment, measurements), simulated once per key."""
    key = (name, seed, noise, preset)
    if key not in _CACHE:
        nominal = load_robot(robot_path(name))
        plate = load_plate(PLATE_PATH)
        seat, joint = (0.01, 0.002) if noise else (0.0, 0.0)
        truth, exp, meas = simulated(nominal, plate, seed, preset, seat, joint)
        _CACHE[key] = (nominal, plate, truth, exp, meas)
    return _CACHE[key]


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def errors_against_truth(model, truth, q):
    """Position errors (N,) of model vs truth at q after the best rigid alignment."""
    return aligned_errors(model_for(model).position(q, model.parameters()),
                          model_for(truth).position(q, truth.parameters()))


def similarity_errors(model, truth, q):
    """Errors after the best similarity (rigid + uniform scale) alignment."""
    a = model_for(model).position(q, model.parameters())
    b = model_for(truth).position(q, truth.parameters())
    a0, b0 = a - a.mean(0), b - b.mean(0)
    U, S, Vt = np.linalg.svd(a0.T @ b0)
    D = np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    s = np.trace(np.diag(S) @ D) / np.sum(a0 ** 2)
    return np.linalg.norm(s * a0 @ R.T - b0, axis=1)


# --------------------------------------------------------------------- CasADi pieces
def test_sphere_position_expression_matches_the_model(industrial):
    q, p = ca.SX.sym("q", 6), ca.SX.sym("p", 39)
    types = tuple(j.type for j in industrial.joints)
    f = ca.Function("f", [q, p], [sphere_position_ca(types, q, p)])
    rng = np.random.default_rng(0)
    model = model_for(industrial)
    for _ in range(5):
        qq = rng.uniform(-2, 2, 6)
        pp = industrial.parameters() + rng.normal(size=39) * 0.05
        assert np.allclose(np.asarray(f(qq, pp)).ravel(), model.position(qq[None], pp)[0],
                           atol=1e-10)


@pytest.mark.parametrize("with_plate", [False, True])
def test_per_row_derivatives_match_finite_differences(with_plate):
    """The IPOPT path's per-row loss and its exact Hessian w.r.t. [x; nuisance] against
    finite differences, and the problem's residual Jacobians (the Gauss-Newton path's)."""
    nominal, plate, truth, exp, meas = data()
    problem = quiet(build_problem, nominal, meas, plate if with_plate else None,
                    make_options(loss="huber"))
    obs = problem.observations.observations[0]
    fun = _row_functions(problem, obs)
    rng = np.random.default_rng(1)
    m, k = problem.n_free, 0
    q, a = problem.q[k], obs.row_data()[k]
    x = rng.normal(size=m) * 0.1
    nu = obs.nuisance0[obs.group[k]] + rng.normal(size=obs.n_local) * 0.1
    z = np.concatenate([x, nu])

    def loss(z):
        return float(fun["loss"](q, z[:m], z[m:], a, 1.0, 0.5))

    H = np.asarray(fun["hess"](q, x, nu, a, 1.0, 0.5))
    h = 1e-4
    n = len(z)
    H_fd = np.zeros_like(H)
    for i in range(n):
        for j in range(i, n):
            e_i, e_j = np.eye(n)[i] * h, np.eye(n)[j] * h
            H_fd[i, j] = H_fd[j, i] = (loss(z + e_i + e_j) - loss(z + e_i - e_j)
                                       - loss(z - e_i + e_j) + loss(z - e_i - e_j)) / (4 * h * h)
    assert np.allclose(H, H_fd, atol=2e-5 * max(1.0, np.abs(H).max()))
    # residual Jacobians of linearise (corrections and own nuisance) by central differences
    xv = problem.x0 + np.concatenate([x, 0.01 * rng.normal(size=problem.n_nuisance)])
    r, Jx, Jn = problem.linearise(xv)
    for j in range(m):
        e = np.zeros_like(xv)
        e[j] = 1e-6
        fd = (problem.residuals(xv + e) - problem.residuals(xv - e)) / 2e-6
        assert np.abs(fd - Jx[:, :, j]).max() < 1e-6
    for g_col in range(obs.n_local):
        e = np.zeros_like(xv)
        e[m + obs.group[0] * obs.n_local + g_col] = 1e-6
        fd = (problem.residuals(xv + e) - problem.residuals(xv - e)) / 2e-6
        rows = obs.group == obs.group[0]
        assert np.abs(fd[rows] - Jn[0][rows, :, g_col]).max() < 1e-6


# --------------------------------------------------------------------- round trips
def test_zero_noise_with_plate_recovers_the_truth():
    nominal, plate, truth, exp, meas = data(noise=False)
    result = quiet(identify, nominal, meas, plate, validation=False)
    assert result.success and result.scale_observable
    for q in (exp.q_true, random_configurations(nominal, 200, np.random.default_rng(0))):
        err = errors_against_truth(result.robot, truth, q)
        assert err.max() < 1e-6
    assert result.fit["rms_after_mm"] < 1e-7


def test_zero_noise_without_plate_recovers_the_truth_up_to_scale():
    nominal, plate, truth, exp, meas = data(noise=False)
    result = quiet(identify, nominal, meas, None, validation=False)
    assert result.success and not result.scale_observable
    assert any("scale is not observable" in w for w in result.warnings)
    q = random_configurations(nominal, 200, np.random.default_rng(0))
    assert similarity_errors(result.robot, truth, q).max() < 1e-6
    assert errors_against_truth(result.robot, truth, q).max() > 1e-3  # the scale shows


def test_realistic_noise_is_within_the_predicted_uncertainty():
    nominal, plate, truth, exp, meas = data()
    result = quiet(identify, nominal, meas, plate, validation=False)
    err = errors_against_truth(result.robot, truth, exp.q_true)
    rms_err = math.sqrt(np.mean(err ** 2))
    predicted = result.uncertainty["plate_mm"]["mean"]
    assert 0.2 * predicted < rms_err < 3.0 * predicted
    nominal_err = math.sqrt(np.mean(errors_against_truth(nominal, truth, exp.q_true) ** 2))
    assert rms_err < nominal_err / 20
    sigma = result.fit["noise_sigma_mm"]
    assert 0.5 * 0.01 < sigma < 2.5 * 0.015  # seat 0.01 mm per axis plus the joint noise
    assert len(result.free_names) == 21
    std = {p.name: p.std for p in result.parameters if p.status == "identified"}
    assert all(v > 0 for v in std.values())


def test_paper_preset_converges_from_far():
    nominal, plate, truth, exp, meas = data(seed=5, preset=ErrorPreset.PAPER)
    result = quiet(identify, nominal, meas, plate, validation=False)
    assert result.success
    err = errors_against_truth(result.robot, truth, exp.q_true)
    nominal_err = errors_against_truth(nominal, truth, exp.q_true)
    assert math.sqrt(np.mean(err ** 2)) < math.sqrt(np.mean(nominal_err ** 2)) / 20


# --------------------------------------------------------------------- solver paths
def test_ipopt_and_lm_agree():
    nominal, plate, truth, exp, meas = data()
    q_ws = random_configurations(nominal, 300, np.random.default_rng(2))
    for p in (plate, None):
        a = quiet(identify, nominal, meas, p, validation=False, method="nlp")
        b = quiet(identify, nominal, meas, p, validation=False, method="lm")
        assert a.solver["name"] == "ipopt" and b.solver["name"] == "lm-osqp"
        pa = model_for(nominal).position(q_ws, a.robot.parameters())
        pb = model_for(nominal).position(q_ws, b.robot.parameters())
        assert np.linalg.norm(pa - pb, axis=1).max() < 1e-4


@pytest.mark.slow
def test_bounds_are_honoured_and_reported():
    nominal, plate, truth, exp, meas = data()
    free_result = quiet(identify, nominal, meas, plate, validation=False)
    best = max((p for p in free_result.parameters if p.status == "identified"
                and p.unit == "mm"), key=lambda p: abs(p.correction) / p.std)
    name, free_value = best.name, best.correction
    half = 0.3 * abs(free_value)
    tight = quiet(identify, nominal, meas, plate, validation=False, bounds={name: half})
    p = tight.parameter(name)
    assert p.at_bound and abs(abs(p.correction) - half) < 1e-6 * max(half, 1)
    assert p.bound == pytest.approx((-half, half))
    assert math.copysign(1, p.correction) == math.copysign(1, free_value)
    assert tight.at_bound() == (name,)
    assert any(f"at their bound: {name}" in w for w in tight.warnings)
    lm = quiet(identify, nominal, meas, plate, validation=False, bounds={name: half},
               method="lm")
    assert abs(lm.parameter(name).correction - p.correction) < 1e-6
    assert "OSQP" in lm.solver["stages"][-1]["status"]


def _with_q(meas, q, hole=None):
    from optcal.files.measurements import read_back_readings

    nominal = load_robot(robot_path("industrial6r"))
    return read_back_readings(nominal, meas.placement, meas.hole if hole is None else hole,
                              meas.touch, q, file="<sim>")


def test_a_mis_seated_touch_is_flagged_and_excluded():
    nominal, plate, truth, exp, meas = data()
    clean = quiet(identify, nominal, meas, plate, validation=False)
    q = meas.q.copy()
    k = 7
    pos = model_for(truth).position(exp.q_true[k:k + 1], truth.parameters())[0]
    q[k, 0] += 1.0 / math.hypot(pos[0], pos[1])  # the sphere 1 mm off, sideways
    bad = _with_q(meas, q)
    result = quiet(identify, nominal, bad, plate, validation=False)
    # flagged and named; excluded only where that predicts new poses better
    loss = result.fit["choices"]["loss"]
    named = loss.get("excluded_touches") or loss.get("kept_touches")
    assert len(named) == 1 and named[0].endswith(f"line {int(meas.lines[k])}")
    excluded = [o["line"] for o in result.outliers]
    assert excluded in ([], [int(meas.lines[k])])
    assert result.fit["n_used"] == len(meas) - len(excluded)
    err_bad = errors_against_truth(result.robot, truth, exp.q_true)
    err_clean = errors_against_truth(clean.robot, truth, exp.q_true)
    assert np.sqrt(np.mean(err_bad ** 2)) < 1.5 * np.sqrt(np.mean(err_clean ** 2))
    kept = quiet(identify, nominal, bad, plate, validation=False, keep_outliers=True)
    assert kept.outliers == () and kept.fit["n_used"] == len(meas)


def test_a_touch_under_the_wrong_hole_is_reported():
    nominal, plate, truth, exp, meas = data()
    hole = meas.hole.copy()
    k = int(np.flatnonzero((meas.placement == "A") & (meas.hole == "2"))[2])
    hole[k] = "3"
    wrong = _with_q(meas, meas.q, hole)
    for p in (plate, None):
        result = quiet(identify, nominal, wrong, p, validation=False)
        assert len(result.outliers) == 1
        out = result.outliers[0]
        assert out["line"] == int(meas.lines[k]) and out["hole"] == "3"
        assert out["better_hole"] == "2"
        assert any("wrong hole" in w for w in result.warnings)


def test_holes_touched_once_are_dropped_without_the_plate():
    nominal, plate, truth, exp, meas = data()
    keep = np.ones(len(meas), dtype=bool)
    rows = np.flatnonzero((meas.placement == "B") & (meas.hole == "4"))
    keep[rows[1:]] = False
    sub = meas.subset(np.flatnonzero(keep))
    with pytest.warns(UserWarning, match="hole 4 of placement B was touched once"):
        problem = build_problem(nominal, sub, None)
    assert "B/4" not in problem.observations.observations[0].labels
    assert problem.n_touches == len(sub) - 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with_plate = build_problem(nominal, sub, plate)
    assert with_plate.n_touches == len(sub)  # with the pattern a single touch counts


# --------------------------------------------------------------------- the problem object
def test_problem_is_inspectable_and_solver_is_cached():
    nominal, plate, truth, exp, meas = data()
    problem = quiet(build_problem, nominal, meas, plate)
    assert [o.kind for o in problem.observations] == ["plate pattern"]
    nlp = nlp_for(problem)
    assert nlp.nlp["x"].numel() == len(problem.free) + 6 * 2 == len(problem.x0)
    assert np.all(problem.lbx[:len(problem.free)] < 0)
    assert np.allclose(problem.bound_internal[problem.free_names.index("a2")], 20.0)
    assert np.allclose(problem.bound_internal[problem.free_names.index("alpha2")],
                       math.radians(10))
    again = quiet(build_problem, nominal, meas, plate)
    assert nlp_for(again).solver is nlp.solver
    outcome = IpoptSolver().fit(problem)
    assert outcome.stages[-1].success and outcome.refits == 0


def test_options_are_validated():
    with pytest.raises(ModelError, match="unknown identification option"):
        make_options(speed=3)
    opts = make_options(method="lm", loss="soft_l1", fixed=["a2"])
    assert opts.method is Method.LM and opts.loss is Loss.SOFT_L1 and opts.fixed == ("a2",)
    nominal, plate, truth, exp, meas = data()
    with pytest.raises(ModelError, match="unknown parameter"):
        quiet(build_problem, nominal, meas, plate, IdentifyOptions(bounds={"zz": 1.0}))


def test_user_fixed_parameters_stay_nominal():
    nominal, plate, truth, exp, meas = data()
    result = quiet(identify, nominal, meas, plate, validation=False, fixed=("a3",))
    p = result.parameter("a3")
    assert p.status == "fixed" and p.reason == "fixed by the user" and p.correction == 0.0


def test_soft_l1_and_squared_losses_fit_too():
    nominal, plate, truth, exp, meas = data()
    for loss in ("soft_l1", "squared"):
        result = quiet(identify, nominal, meas, plate, validation=False, loss=loss)
        assert result.success and result.fit["loss"] == loss
        err = errors_against_truth(result.robot, truth, exp.q_true)
        assert np.sqrt(np.mean(err ** 2)) < 0.05


# --------------------------------------------------------------------- the result
def test_result_dict_has_schema_b_and_round_trips():
    nominal, plate, truth, exp, meas = data()
    result = quiet(identify, nominal, meas, plate, truth=truth, leave_one_out=True)
    d = json.loads(json.dumps(result.to_dict()))
    for key in ("optcal_version", "created", "robot", "data", "method", "plate", "parameters",
                "identifiability", "fit", "touches", "outliers", "validation", "uncertainty",
                "truth", "solver", "warnings"):
        assert key in d
    assert set(d["parameters"][0]) >= {"name", "unit", "nominal", "correction", "calibrated",
                                       "std", "status", "reason", "partner", "at_bound",
                                       "bound"}
    assert set(d["identifiability"]) >= {"rank", "n_parameters", "tolerance",
                                         "singular_values", "scale_observable",
                                         "observability"}
    assert set(d["identifiability"]["observability"]) == {"O1", "O2", "O3", "O4", "O5"}
    assert set(d["fit"]) >= {"loss", "noise_sigma_mm", "rms_before_mm", "rms_after_mm",
                             "max_after_mm", "n_used"}
    assert set(d["solver"]) >= {"name", "status", "success", "iterations", "time_s",
                                "refits"}
    assert set(d["touches"][0]) == {"line", "placement", "hole", "touch",
                                    "residual_before_mm", "residual_after_mm", "outlier",
                                    "better_hole"}
    summary = d["validation"]["summary"]
    assert summary["after_third"]["max"] < 0.1 < summary["before_third"]["mean"]
    assert summary["leave_one_out_after"]["mean"] < 0.1
    assert d["truth"]["model"]["rms_mm"] < d["truth"]["nominal"]["rms_mm"] / 20
    back = IdentificationResult.from_dict(d)
    assert back.to_dict()["parameters"] == d["parameters"]
    assert np.allclose(back.robot.parameters(), result.robot.parameters(), rtol=0, atol=1e-12)
    text = result.table()
    assert "a3" in text and "identified" in text and "rank 21" in text
    # an IPOPT status other than plain success is explained on the terminal
    d["solver"]["status"] = "Solved_To_Acceptable_Level"
    d["solver"].pop("status_note", None)
    assert "optimality error stayed below 1e-6" in IdentificationResult.from_dict(d).table()


def test_paper_method_result():
    nominal, plate, truth, exp, meas = data()
    result = quiet(identify, nominal, meas, None, method="paper")
    assert result.method == "paper" and result.solver["iterations"] == 1
    d = json.loads(json.dumps(result.to_dict()))
    assert d["fit"]["rms_after_mm"] < d["fit"]["rms_before_mm"]
    assert any("shrink" in w for w in result.warnings)


def test_prior_pulls_corrections_towards_zero():
    nominal, plate, truth, exp, meas = data()
    free = quiet(identify, nominal, meas, plate, validation=False)
    prior = quiet(identify, nominal, meas, plate, validation=False, prior={"a6": 1e-3})
    assert abs(prior.parameter("a6").correction) < 0.1 * abs(free.parameter("a6").correction)


def test_seed_like_table_without_placements():
    nominal = load_robot(robot_path("paper-p5r"))
    plate = load_plate(PLATE_PATH)
    truth, exp, meas = simulated(nominal, plate, 4)
    rows = np.flatnonzero(meas.placement == "A")
    frame = meas.table.iloc[rows][["hole", "touch", *nominal.joint_names]].copy()
    frame.loc[frame["touch"] != "1", "hole"] = ""  # blank cells repeat the hole above
    seed_like = parse_measurements(frame.to_csv(index=False), nominal, "<seed-like>")
    assert not seed_like.has_placement
    result = quiet(identify, nominal, seed_like, None, validation=False)
    assert result.success and result.scale_observable  # the lift moves within a hole
    err = errors_against_truth(result.robot, truth, exp.q_true[rows])
    assert np.sqrt(np.mean(err ** 2)) < 0.05


def test_measurements_helper_round_trip():
    nominal, plate, truth, exp, meas = data()
    again = as_measurements(nominal, exp, plate)
    assert np.array_equal(again.q, meas.q)


def test_gauss_newton_hessian_reaches_the_same_optimum():
    nominal, plate, truth, exp, meas = data()
    exact = quiet(identify, nominal, meas, plate, validation=False, hessian="exact")
    gn = quiet(identify, nominal, meas, plate, validation=False, hessian="gauss-newton")
    q_ws = random_configurations(nominal, 200, np.random.default_rng(3))
    pa = model_for(nominal).position(q_ws, exact.robot.parameters())
    pb = model_for(nominal).position(q_ws, gn.robot.parameters())
    assert np.linalg.norm(pa - pb, axis=1).max() < 1e-4


def test_thinning_keeps_every_hole():
    group = np.repeat(np.arange(12), 900)
    rows = thin_rows(group, limit=1500)
    assert len(rows) <= 1500 + 12 and set(group[rows]) == set(range(12))
    assert np.all(np.bincount(group[rows]) >= 2)
    assert np.array_equal(thin_rows(group[:50], limit=1500), np.arange(50))


def test_chunked_evaluation_equals_one_map():
    from optcal.model.buffered import CHUNK, Buffered, Chunked, buffered

    q, x = ca.SX.sym("q", 3), ca.SX.sym("x", 2)
    f = ca.Function("f", [q, x], [ca.densify(q * x[0] + x[1]),
                                  ca.densify(ca.jacobian(q * x[0] ** 2, x))])
    rng = np.random.default_rng(3)
    N = 2 * CHUNK + 37  # a padded last chunk
    Q = rng.normal(size=(N, 3))
    assert isinstance(buffered(f, N), Chunked)
    for X in (np.array([1.5, -2.0]), rng.normal(size=(N, 2))):  # shared / per column
        for got, ref in zip(Chunked(f, N)(Q, X), Buffered(f, N)(Q, X), strict=True):
            assert got.shape == ref.shape
            np.testing.assert_array_equal(got, ref)


def test_large_data_sets_use_the_lm_path_and_say_so():
    nominal, plate, truth, exp, meas = data(seed=12)
    copies = AUTO_LM_TOUCHES // len(meas) + 1
    big = meas.subset(np.tile(np.arange(len(meas)), copies))
    assert len(big) > AUTO_LM_TOUCHES
    problem = quiet(build_problem, nominal, big, plate)
    assert auto_lm(problem)
    kept = quiet(build_problem, nominal, big, plate, make_options(hessian="gauss-newton"))
    assert not auto_lm(kept)
    result = quiet(identify, nominal, big, plate, validation=False, method="nlp")
    solver = result.to_dict()["solver"]
    assert solver["name"] == "lm-osqp" and "automatically" in solver["choice"]
    ipopt = quiet(identify, nominal, big, plate, validation=False, method="nlp",
                  hessian="gauss-newton")
    assert ipopt.to_dict()["solver"]["name"] == "ipopt"
    assert "choice" not in ipopt.to_dict()["solver"]
    q = random_configurations(nominal, 200, np.random.default_rng(0))
    # the same objective, so the same optimum (the paths' agreement target)
    assert np.max(errors_against_truth(result.robot, ipopt.robot, q)) < 1e-4
