"""6D point rows: orientation columns read (Euler or quaternion, sigmas), their errors, the
target frame's rotation identified with the robot, fk's orientation columns."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from optcal.exceptions import DataError
from optcal.files.measurements import parse_measurements

HEADER = "placement,x,y,z,rx,ry,rz,j1,j2,j3,j4,j5,j6"
JOINTS = "37.5,-13.5,31.6,30.4,-51.4,86.3"


def parse(text, robot):
    return parse_measurements(text, robot, file="d.csv")


def test_euler_and_quaternion_rows_give_the_same_rotation(industrial):
    angles = [12.5, -33.0, 141.0]
    w_last = Rotation.from_euler("XYZ", angles, degrees=True).as_quat()
    quat = [float(v) for v in (w_last[3], *w_last[:3])]
    euler = parse(f"{HEADER}\nT,1,2,3,{','.join(map(str, angles))},{JOINTS}\n", industrial)
    text = "placement,x,y,z,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    q_meas = parse(text + f"T,1,2,3,{','.join(map(repr, quat))},{JOINTS}\n", industrial)
    expected = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()
    assert np.abs(euler.rotation[0] - expected).max() < 1e-12
    assert np.abs(q_meas.rotation[0] - expected).max() < 1e-12
    assert euler.has_orientation.tolist() == [True]
    # within 1e-6 of unit length: normalised
    near = [v * (1 + 5e-7) for v in quat]
    again = parse(text + f"T,1,2,3,{','.join(map(repr, near))},{JOINTS}\n", industrial)
    assert np.abs(again.rotation[0] - expected).max() < 1e-12


def test_sigma_columns_are_read(industrial):
    text = (f"{HEADER},sx,sy,sz,srx,sry,srz\nT,1,2,3,0,0,0,{JOINTS},0.01,0.02,0.03,0.001,"
            f"0.002,0.003\nT,4,5,6,,,,{JOINTS},0.01,,,,,\n")
    meas = parse(text, industrial)
    assert meas.sigma[0].tolist() == [0.01, 0.02, 0.03, 0.001, 0.002, 0.003]
    assert meas.sigma[1, 0] == 0.01 and np.isnan(meas.sigma[1, 1:]).all()
    assert meas.has_orientation.tolist() == [True, False]
    sub = meas.subset([1])
    assert not sub.has_orientation.any() and sub.sigma[0, 0] == 0.01


@pytest.mark.parametrize("row, column, words", [
    ("T,1,2,3,10,,30", "ry", "is empty"),
    ("T,1,2,3,10,abc,30", "ry", "not a number"),
    ("T,1,2,3,10,inf,30", "ry", "finite"),
    (",,,,10,20,30", "rx", "needs the point"),
])
def test_bad_euler_cells_name_line_and_column(industrial, row, column, words):
    text = f"{HEADER},hole\nT,1,2,3,0,0,0,{JOINTS},\n{row},{JOINTS},1\n"
    with pytest.raises(DataError) as err:
        parse(text, industrial)
    message = str(err.value)
    assert "d.csv" in message and "line 3" in message and column in message
    assert words in message


def test_bad_quaternions_and_sigmas(industrial):
    text = "placement,x,y,z,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    with pytest.raises(DataError, match=r"line 2.*qw.*length"):
        parse(text + f"T,1,2,3,1,0,0,0.01,{JOINTS}\n", industrial)
    both = "placement,x,y,z,rx,ry,rz,qw,qx,qy,qz,j1,j2,j3,j4,j5,j6\n"
    with pytest.raises(DataError, match="once"):
        parse(both + f"T,1,2,3,0,0,0,1,0,0,0,{JOINTS}\n", industrial)
    with pytest.raises(DataError, match=r"line 2.*srx.*positive"):
        parse(f"{HEADER},srx\nT,1,2,3,0,0,0,{JOINTS},-1\n", industrial)
    with pytest.raises(DataError, match=r"line 2.*srx.*without an orientation"):
        parse(f"{HEADER},srx\nT,1,2,3,,,,{JOINTS},0.1\n", industrial)
    with pytest.raises(DataError, match=r"line 1.*'rx'.*'rz' is missing"):
        parse(f"placement,x,y,z,rx,ry,j1,j2,j3,j4,j5,j6\nT,1,2,3,0,0,{JOINTS}\n", industrial)


# --------------------------------------------------------------------- identification
def _quiet(fn, *args, **kwargs):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def test_target_and_problem_derivatives_match_finite_differences(industrial):
    from optcal.identify import build_problem
    from tests.pose6d_data import sim6d

    _, meas, _ = sim6d(industrial, poses=12)
    problem = _quiet(build_problem, industrial, meas)
    obs = problem.observations.observations[0]
    assert obs.kind == "instrument poses" and obs.n_local == 9
    rng = np.random.default_rng(0)
    nu = obs.nuisance0 + 1e-2 * rng.normal(size=obs.nuisance0.shape)
    h = 1e-6
    J = obs.target_jacobian(nu)
    for k in range(9):
        d = np.zeros_like(nu)
        d[:, k] = h
        fd = (obs.targets(nu + d) - obs.targets(nu - d)) / (2 * h)
        assert np.abs(fd - J[:, :, k]).max() < 1e-5 * max(1.0, np.abs(J).max())
    x = problem.x0 + 1e-3 * rng.normal(size=problem.x0.size)
    _, Jx, Jn = problem.linearise(x)
    for k in list(range(0, problem.n_free, 4)) + [problem.n_free + j for j in range(9)]:
        d = np.zeros_like(x)
        d[k] = h
        fd = (problem.residuals(x + d) - problem.residuals(x - d)) / (2 * h)
        exact = Jx[:, :, k] if k < problem.n_free else Jn[0][:, :, k - problem.n_free]
        assert np.abs(fd - exact).max() < 1e-5 * max(1.0, np.abs(exact).max())


def test_zero_noise_6d_rows_recover_the_robot_and_the_target_frame(industrial):
    from optcal.identify import identify
    from optcal.model.joint_terms import effective_joints
    from optcal.model.kinematics import model_for
    from tests.pose6d_data import sim6d

    truth, meas, W = sim6d(industrial, poses=40)
    result = _quiet(identify, industrial, meas, validation=False)
    problem, outcome = result.fit_state
    obs = problem.observations.observations[0]
    W_fit = obs.target_rotation(problem.nuisance_of(outcome.x), 0)
    q = meas.q[:10]

    def world_target(robot, Wr):
        R = model_for(robot).pose(effective_joints(robot, q), robot.parameters())[:, :3, :3]
        return R @ Wr

    # the target frame's orientation as the model predicts it, up to the set-up's rotation
    R_set = problem.observations.observations[0].pose(problem.nuisance_of(outcome.x), 0)[0]
    measured = R_set @ meas.rotation[:10]
    assert np.abs(world_target(result.robot, W_fit) - measured).max() < 1e-8
    assert result.fit["rms_after_mm"] < 1e-8
    o = result.fit["orientation"]
    assert o["orientation_rms_after_deg"] < 1e-6 < 0.05 < o["orientation_rms_before_deg"]
    assert o["rows"] == 40 and o["weighting"]["source"] == "estimated"
    assert "identifiable_only_with_orientation" in o["adds"]
    assert "orientation of 40 6D rows" in result.table()


def test_two_setups_share_one_target_rotation(industrial):
    from optcal.identify import build_problem, identify
    from optcal.model.joint_terms import effective_joints
    from optcal.model.kinematics import model_for
    from tests.pose6d_data import sim6d_setups

    _, meas, _ = sim6d_setups(industrial, poses=30)
    problem = _quiet(build_problem, industrial, meas)
    obs = problem.observations.observations[0]
    assert obs.setups == ("S1", "S2") and obs.n_local == 6 * 2 + 3 and obs.n_groups == 1
    rng = np.random.default_rng(1)
    nu = obs.nuisance0 + 1e-2 * rng.normal(size=obs.nuisance0.shape)
    h, J = 1e-6, obs.target_jacobian(nu)
    for k in range(obs.n_local):  # both set-ups' poses and the shared rotation
        d = np.zeros_like(nu)
        d[:, k] = h
        fd = (obs.targets(nu + d) - obs.targets(nu - d)) / (2 * h)
        assert np.abs(fd - J[:, :, k]).max() < 1e-5 * max(1.0, np.abs(J).max())
    x = problem.x0 + 1e-3 * rng.normal(size=problem.x0.size)
    _, _, Jn = problem.linearise(x)
    for k in range(problem.n_free, problem.x0.size):
        d = np.zeros_like(x)
        d[k] = h
        fd = (problem.residuals(x + d) - problem.residuals(x - d)) / (2 * h)
        exact = Jn[0][:, :, k - problem.n_free]
        assert np.abs(fd - exact).max() < 1e-5 * max(1.0, np.abs(exact).max())

    result = _quiet(identify, industrial, meas, validation=False)
    problem, outcome = result.fit_state
    obs, nu = problem.observations.observations[0], problem.nuisance_of(outcome.x)
    W_fit = obs.target_rotation(nu)
    q = meas.q
    R = model_for(result.robot).pose(effective_joints(result.robot, q),
                                     result.robot.parameters())[:, :3, :3]
    for g, name in enumerate(obs.setups):  # one rotation explains both set-ups exactly
        rows = meas.placement == name
        measured = obs.pose(nu, g)[0] @ meas.rotation[rows]
        assert np.abs(R[rows] @ W_fit - measured).max() < 1e-8
    assert result.fit["orientation"]["orientation_rms_after_deg"] < 1e-6
    (shared,) = result.fit["orientation"]["target_rotation"]
    assert shared["placement"] == "S1, S2"
    poses = [p for p in result.poses if "set-up" in p["kind"]]
    assert [p["placement"] for p in poses] == ["S1", "S2"] and poses[0]["rows"] == 30 * 4


def test_noisy_6d_rows_estimate_the_weighting_and_orientation_adds(industrial):
    from optcal.identify import identify
    from tests.pose6d_data import sim6d

    _, meas, _ = sim6d(industrial, poses=80, noise=0.02, rot_noise_deg=0.005)
    result = _quiet(identify, industrial, meas, validation=False)
    w = result.fit["orientation"]["weighting"]
    assert 0.015 < w["noise_position_mm"] < 0.025  # 0.02 mm per axis simulated
    assert 0.004 < w["noise_orientation_deg"] < 0.006  # 0.005 deg per axis simulated
    adds = result.fit["orientation"]["adds"]
    u = adds["uncertainty"]
    assert u["with_orientation"]["workspace_mean_mm"] < u["positions_only"]["workspace_mean_mm"]
    # sigmas given on every row: they explain the residuals, little noise is left beyond
    sig = np.tile([0.02, 0.02, 0.02, 0.005, 0.005, 0.005], (len(meas), 1))
    from dataclasses import replace

    weighted = _quiet(identify, industrial, replace(meas, sigma=sig), validation=False)
    w = weighted.fit["orientation"]["weighting"]
    assert w["rows_sigmas"] == {"position": True, "orientation": True}
    assert w["noise_position_mm"] < 0.01 and w["noise_orientation_deg"] < 0.002
    assert weighted.fit["orientation"]["orientation_rms_after_deg"] < 0.012


def test_fk_appends_orientation_columns_and_validate_scores_them(industrial, tmp_path, cli):
    import json

    from optcal.model.transforms import rotation_to_euler_xyz
    from tests.conftest import robot_path
    from tests.pose6d_data import sim6d

    truth, meas, _ = sim6d(industrial, poses=8)
    angles = np.degrees(rotation_to_euler_xyz(meas.rotation))
    q = industrial.to_file_units(meas.q)
    lines = ["placement,x,y,z,rx,ry,rz," + ",".join(industrial.joint_names)]
    for k in range(len(meas)):
        lines.append(",".join(["T", *map(repr, meas.point[k].tolist()),
                               *map(repr, angles[k].tolist()), *map(repr, q[k].tolist())]))
    data = tmp_path / "d.csv"
    data.write_text("\n".join(lines) + "\n")
    out = tmp_path / "fk.csv"
    done = cli("fk", robot_path("industrial6r"), data, "--out", out, "--target", "10,20,30")
    assert done.returncode == 0, done.stderr
    header = out.read_text().splitlines()[0].split(",")
    assert header[-6:] == ["fk_x", "fk_y", "fk_z", "fk_rx", "fk_ry", "fk_rz"]
    from optcal.files.measurements import parse_measurements
    from optcal.model.joint_terms import effective_joints
    from optcal.model.kinematics import model_for
    from optcal.model.transforms import euler_xyz_matrix

    back = parse_measurements(out.read_text(), industrial)
    rows = np.array([line.split(",")[1:] for line in out.read_text().splitlines()[1:]], float)
    R = model_for(industrial).pose(effective_joints(industrial, back.q),
                                   industrial.parameters())[:, :3, :3]
    expected = R @ euler_xyz_matrix(np.radians([10, 20, 30]))
    assert np.abs(euler_xyz_matrix(np.radians(rows[:, -3:])) - expected).max() < 1e-9
    bad = cli("fk", robot_path("industrial6r"), data, "--out", out, "--target", "1,2")
    assert bad.returncode == 2 and "--target" in bad.stderr
    from optcal.validate import score_model

    true_score = score_model(truth, meas)["placements"]["T"]
    nominal_score = score_model(industrial, meas)["placements"]["T"]
    assert true_score["orientation_rms_deg"] < 1e-8
    assert nominal_score["orientation_rms_deg"] > 0.01
    report = tmp_path / "v.json"
    done = cli("validate", robot_path("industrial6r"), data, "--json", report)
    assert done.returncode == 0, done.stderr
    figures = json.loads(report.read_text())["models"][0]["placements"]["T"]
    assert figures["orientation_rms_deg"] == pytest.approx(nominal_score["orientation_rms_deg"])


def test_held_out_folds_keep_a_6d_row_whole_and_score_positions(industrial):
    from optcal.identify import identify
    from optcal.identify.crossval import blocked_folds
    from tests.pose6d_data import sim6d

    _, meas, _ = sim6d(industrial, poses=60, noise=0.02, rot_noise_deg=0.005)
    result = _quiet(identify, industrial, meas, validation=True)
    problem, outcome = result.fit_state
    folds = blocked_folds(problem, outcome.weights > 0)
    assert folds.kind == "joint-space regions"
    source = problem.rows  # the data row of every problem row
    for held in folds.held:  # a data row's position and orientation rows in one fold
        assert set(source[held].tolist()).isdisjoint(source[~held].tolist())
    held_points = result.validation["held_out_points"]
    assert held_points["points"] == 60  # positions only, not the orientation rows
    assert 0.015 < held_points["rms_mm"] / np.sqrt(3) < 0.03


def test_orientation_weight_is_chosen_by_held_out_positions_or_given(industrial):
    from optcal.identify import identify
    from optcal.identify.orientation import WEIGHT_FACTORS
    from tests.pose6d_data import sim6d

    _, meas, _ = sim6d(industrial, poses=60, noise=0.02, rot_noise_deg=0.005)
    result = _quiet(identify, industrial, meas, validation=False, terms=())
    w = result.fit["orientation"]["weighting"]
    choice = result.fit["choices"]["orientation_weight"]
    assert [c["label"].split(" x")[0] for c in choice["candidates"]] == \
        [f"{f:g}" for f in WEIGHT_FACTORS]
    assert all(c["predicted_rms_mm"] > 0 for c in choice["candidates"])
    assert choice["folds"] == "joint-space regions" and w["factor_source"] == "chosen"
    assert w["orientation_sigma_factor"] == float(choice["chosen"].split(" x")[0])
    # one set-up: its folds share the session's orientation error, so positions first stays
    assert w["orientation_sigma_factor"] == 10.0 and "one set-up" in choice["reason"]
    assert "choice of orientation_weight" in result.table()
    given = _quiet(identify, industrial, meas, validation=False, terms=(),
                   orientation_sigma_factor=3.0)
    w = given.fit["orientation"]["weighting"]
    assert w["orientation_sigma_factor"] == 3.0 and w["factor_source"] == "given"
    assert "orientation_weight" not in (given.fit.get("choices") or {})
    assert w["weighted_orientation_deg"] == pytest.approx(3 * w["noise_orientation_deg"])


def write_6d(robot, meas, path):
    from optcal.model.transforms import rotation_to_euler_xyz

    angles = np.degrees(rotation_to_euler_xyz(meas.rotation))
    q = robot.to_file_units(meas.q)
    lines = ["placement,x,y,z,rx,ry,rz," + ",".join(robot.joint_names)]
    for k in range(len(meas)):
        lines.append(",".join([str(meas.placement[k]), *map(repr, meas.point[k].tolist()),
                               *map(repr, angles[k].tolist()), *map(repr, q[k].tolist())]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_identify_cli_takes_the_orientation_weight(industrial, tmp_path, cli):
    import json

    from tests.conftest import robot_path
    from tests.pose6d_data import sim6d

    _, meas, _ = sim6d(industrial, poses=30, noise=0.02, rot_noise_deg=0.005)
    data = write_6d(industrial, meas, tmp_path / "d.csv")
    out = cli("identify", robot_path("industrial6r"), data, "--out", tmp_path / "c.yaml",
              "--json", tmp_path / "r.json", "--terms", "none", "--orientation-weight", "30")
    assert out.returncode == 0, out.stderr
    w = json.loads((tmp_path / "r.json").read_text())["fit"]["orientation"]["weighting"]
    assert w["orientation_sigma_factor"] == 30.0 and w["factor_source"] == "given"
    assert "30 times its noise, given" in out.stdout


def test_ipopt_and_gauss_newton_agree_on_6d_rows(industrial):
    from optcal.identify import identify
    from tests.pose6d_data import sim6d_setups

    _, meas, _ = sim6d_setups(industrial, poses=15, noise=0.02)
    kw = dict(validation=False, terms=(), orientation_sigma_factor=1.0, choose_loss=False)
    lm = _quiet(identify, industrial, meas, method="lm", **kw)
    nlp = _quiet(identify, industrial, meas, method="nlp", **kw)
    assert nlp.solver["name"] == "ipopt" and nlp.solver["success"]
    assert np.abs(lm.robot.parameters() - nlp.robot.parameters()).max() < 1e-6
    assert nlp.fit["orientation"]["orientation_rms_after_deg"] == pytest.approx(
        lm.fit["orientation"]["orientation_rms_after_deg"], rel=1e-4)
    assert nlp.fit["n_used_orientation_rows"] == 3 * 30
    assert "30 data rows and 90 orientation rows (30 orientations, 3 rows each) used" \
        in nlp.table()


def test_the_weighting_counts_a_face_touch_by_its_distance_to_the_plane(tmp_path):
    """Plane touches beside 6D rows: their residual is the distance along the face's normal
    (one dimension), not the offset in the plane from their start, so the position noise
    the weighting estimates is the data's and the fit flags nothing."""
    from benchmarks.bench_mixed import ROBOT, write_files
    from benchmarks.harness import robot_path
    from optcal.files.measurements import load_measurements
    from optcal.files.plate import load_plate
    from optcal.identify import identify
    from optcal.model.robot import load_robot

    data, plate_file, rows = write_files(tmp_path)
    robot, plate = load_robot(robot_path(ROBOT)), load_plate(plate_file)
    meas = load_measurements(data, robot, plate)
    assert meas.is_plane.any() and meas.has_orientation.any() and meas.is_hole.any()
    result = _quiet(identify, robot, meas, plate, validation=False)
    w = result.fit["orientation"]["weighting"]
    assert w["noise_position_mm"] < 0.05  # the simulated noise is 0.01-0.02 mm per axis
    assert int(np.sum(result.fit_state[1].weights == 0)) <= rows // 100
