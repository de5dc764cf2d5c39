import math

import numpy as np
import pandas as pd
import pytest

from optcal.files.measurements import load_measurements
from optcal.model.kinematics import sphere_positions, stylus_directions
from optcal.model.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches, tilt_of
from tests.conftest import PLATE_PATH, robot_path


def _setups(meas):
    """(placement, row indices) of each instrument set-up (point rows), in order."""
    return [(pl, np.flatnonzero(meas.is_point & (meas.placement == pl)))
            for pl in meas.placements() if (meas.is_point & (meas.placement == pl)).any()]


def test_perturb_robot_has_the_preset_size(industrial):
    rng = np.random.default_rng(0)
    deltas = []
    for _ in range(200):
        truth = perturb_robot(industrial, rng, ErrorPreset.PAPER)
        deltas.append(truth.parameters() - industrial.parameters())
    deltas = np.array(deltas)
    n = industrial.n_joints
    a_cols = [5 * i + 1 for i in range(n)]
    alpha_cols = [5 * i for i in range(n)]
    assert np.std(deltas[:, a_cols]) == pytest.approx(3.0, rel=0.1)
    assert np.degrees(np.std(deltas[:, alpha_cols])) == pytest.approx(1.5, rel=0.1)
    assert np.std(deltas[:, 5 * n:5 * n + 3]) == pytest.approx(3.0, rel=0.15)
    # beta only on rows that declare it (row 2 of this robot), base never
    undeclared = [5 * i + 4 for i, j in enumerate(industrial.joints) if not j.beta_declared]
    assert np.all(deltas[:, undeclared] == 0)
    assert np.all(deltas[:, 5 * n + 3:] == 0)
    assert np.std(deltas[:, 5 * 1 + 4]) > 0


def test_touches_coincide_on_the_true_robot(robot, plate):
    rng = np.random.default_rng(7)
    truth = perturb_robot(robot, rng, ErrorPreset.INDUSTRIAL)
    exp = simulate_touches(truth, plate, rng, touches=5, seat_noise=0.0, joint_noise=0.0)
    assert len(exp.q_true) == 2 * 6 * 5
    pos = sphere_positions(truth, exp.q_true)
    for name in plate.placements:
        seated = dict(zip(plate.hole_ids, plate.seated_points_world(name), strict=True))
        for hole in plate.hole_ids:
            rows = (exp.placement == name) & (exp.hole == hole)
            assert rows.sum() == 5
            assert np.abs(pos[rows] - seated[hole]).max() < 1e-6
    lo, hi = robot.joint_limits()
    assert np.all(exp.q_true >= lo - 1e-12) and np.all(exp.q_true <= hi + 1e-12)
    for name in plate.placements:
        rows = exp.placement == name
        tilt = tilt_of(plate, name, stylus_directions(truth, exp.q_true[rows]))
        assert tilt.max() <= plate.max_tilt + 1e-9
        # five different orientations per hole
        assert np.ptp(tilt) > math.radians(1)


def test_noise_has_the_asked_size(industrial, plate):
    rng = np.random.default_rng(3)
    truth = perturb_robot(industrial, rng)
    exp = simulate_touches(truth, plate, rng, seat_noise=0.05, joint_noise=0.01)
    noise = np.degrees(exp.q_recorded - exp.q_true)
    assert np.std(noise) == pytest.approx(0.01, rel=0.25)
    seated = np.concatenate([plate.seated_points_world(n) for n in plate.placements])
    offsets = exp.seated_true - np.repeat(seated, 5, axis=0)
    assert np.std(offsets) == pytest.approx(0.05, rel=0.25)


def test_simulate_then_fk_with_the_truth(cli, tmp_path):
    data, truth, pos = tmp_path / "d.csv", tmp_path / "t.yaml", tmp_path / "p.csv"
    robot = robot_path("paper-p5r")
    done = cli("simulate", robot, PLATE_PATH, "--out", data, "--truth", truth, "--seed", "5",
               "--seat-noise", "0", "--joint-noise", "0", "--preset", "paper")
    assert done.returncode == 0, done.stderr
    done = cli("fk", truth, data, "--out", pos)
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(pos)
    spread = table.groupby(["placement", "hole"])[["x", "y", "z"]].std().to_numpy()
    assert spread.max() < 1e-6
    # the truth is not the nominal: the nominal scatters
    nominal = load_robot(robot)
    meas = load_measurements(data, nominal)
    p_nom = sphere_positions(nominal, meas.q)
    frame = pd.DataFrame(p_nom, columns=list("xyz")).assign(h=meas.hole, pl=meas.placement)
    assert frame.groupby(["pl", "h"])[["x", "y", "z"]].std().to_numpy().max() > 0.1


def test_same_seed_same_files(cli, tmp_path):
    outs = []
    for k in range(2):
        data, truth = tmp_path / f"d{k}.csv", tmp_path / f"t{k}.yaml"
        done = cli("simulate", robot_path("ur5"), PLATE_PATH, "--out", data, "--truth", truth,
                   "--seed", "11", "--placements", "A")
        assert done.returncode == 0, done.stderr
        outs.append((data.read_text(), truth.read_text()))
    assert outs[0] == outs[1]
    assert set(pd.read_csv(tmp_path / "d0.csv")["placement"]) == {"A"}


def test_seat_from_reference_seats_on_the_reference_branch(industrial, plate):
    from optcal.simulate import reference_configuration, seat_from_reference

    rng = np.random.default_rng(4)
    targets = np.repeat(plate.seated_points_world("A"), 4, axis=0)
    q_ref = reference_configuration(industrial, plate, "A", rng)
    q = seat_from_reference(industrial, plate, "A", targets, q_ref, rng)
    reached = np.all(np.isfinite(q), axis=1)
    assert reached.mean() > 0.8
    pos = sphere_positions(industrial, q[reached])
    assert np.abs(pos - targets[reached]).max() < 1e-7
    tilt = tilt_of(plate, "A", stylus_directions(industrial, q[reached]))
    assert tilt.max() <= plate.max_tilt + 1e-9


def test_a_planned_orientation_the_truth_cannot_reproduce_is_touched_nearby(industrial,
                                                                            plate):
    """A joint limit right where the true robot would need to go to reproduce the planned
    flange orientation: it touches at the nearest orientation it reaches instead (warned),
    the sphere still exactly seated, within the limits."""
    import dataclasses

    from optcal.model.ik import solve_ik
    from optcal.model.kinematics import model_for

    rng = np.random.default_rng(11)
    first = simulate_touches(industrial, plate, rng, touches=1, placements=["A"],
                             seat_noise=0.0, joint_noise=0.0)
    q_plan, hole = first.q_true[:1], first.hole[0]
    seated = plate.seated_points_world("A")[plate.hole_ids.index(hole)][None]
    free_truth = perturb_robot(industrial, rng, ErrorPreset.INDUSTRIAL)
    R = model_for(industrial).pose(q_plan, industrial.parameters())[:, :3, :3]
    inf = np.full(6, np.inf)
    exact = solve_ik(model_for(free_truth), free_truth.parameters(), seated, q_plan, -inf,
                     inf, target_rot=R, tol_pos=1e-10).q[0]
    # joint 5 (the wrist bend) blocked at the planned value, on the side the truth needs;
    # joint 4 kept near the plan (no wrist flip)
    k, width = 4, math.radians(30)
    q5 = float(q_plan[0, k])
    block = (q5, q5 + width) if exact[k] < q5 else (q5 - width, q5)

    def limited(robot):
        joints = list(robot.joints)
        joints[k] = dataclasses.replace(joints[k], limits=block)
        joints[3] = dataclasses.replace(joints[3], limits=(float(q_plan[0, 3]) - width,
                                                           float(q_plan[0, 3]) + width))
        return dataclasses.replace(robot, joints=tuple(joints))

    nominal, truth = limited(industrial), limited(free_truth)
    with pytest.warns(UserWarning, match="nearest orientation"):
        exp = simulate_touches(truth, plate, rng, plan={("A", hole): q_plan},
                               nominal=nominal, seat_noise=0.0, joint_noise=0.0)
    assert np.abs(sphere_positions(truth, exp.q_true) - seated).max() < 1e-6
    lo, hi = truth.joint_limits()
    assert np.all(exp.q_true >= lo - 1e-12) and np.all(exp.q_true <= hi + 1e-12)
    turned = np.degrees(np.arccos(np.clip(exp.directions[0] @ stylus_directions(
        nominal, q_plan)[0], -1, 1)))
    assert 0.0 < turned < 2.0


# ------------------------------------------------------------------ tracker points
def _in_instrument_frame(T_world_instrument, p_world):
    """An independent route: the inverse transform applied to homogeneous points."""
    homogeneous = np.c_[p_world, np.ones(len(p_world))]
    return (np.linalg.inv(T_world_instrument) @ homogeneous.T).T[:, :3]


def test_points_at_zero_noise_are_the_true_fk_in_the_instrument_frame(any_robot):
    from optcal.simulate import simulate_points

    rng = np.random.default_rng(21)
    truth = perturb_robot(any_robot, rng)
    exp = simulate_points(truth, rng, poses=30, instruments=2, noise_mm=0.0, joint_noise=0.0)
    assert list(exp.instruments) == ["T1", "T2"]
    assert len(exp.q_true) == 60 and list(exp.placement[[0, 29, 30]]) == ["T1", "T1", "T2"]
    np.testing.assert_array_equal(exp.touch[:30], np.arange(1, 31))
    np.testing.assert_array_equal(exp.q_recorded, exp.q_true)
    lo, hi = truth.joint_limits()
    assert np.all(exp.q_true >= lo) and np.all(exp.q_true <= hi)
    p_world = sphere_positions(truth, exp.q_true)
    for name, T in exp.instruments.items():
        rows = exp.placement == name
        expected = _in_instrument_frame(T, p_world[rows])
        assert np.abs(exp.point_measured[rows] - expected).max() < 1e-9
    assert np.array_equal(exp.point_measured, exp.point_true)


def test_point_and_joint_noise_have_the_asked_size(industrial):
    from optcal.simulate import simulate_points

    rng = np.random.default_rng(5)
    exp = simulate_points(industrial, rng, poses=400, instruments=3, noise_mm=0.05,
                          joint_noise=0.01)
    assert np.std(exp.point_measured - exp.point_true) == pytest.approx(0.05, rel=0.1)
    assert np.mean(exp.point_measured - exp.point_true) == pytest.approx(0.0, abs=0.01)
    assert np.std(np.degrees(exp.q_recorded - exp.q_true)) == pytest.approx(0.01, rel=0.1)


def test_instrument_poses_follow_the_documented_rule(industrial):
    from optcal.simulate import (
        INSTRUMENT_DISTANCE_MM,
        INSTRUMENT_HEIGHT_MM,
        INSTRUMENT_TILT_DEG,
        draw_instrument_poses,
    )

    centre = np.array([100.0, -50.0, 20.0])
    poses = draw_instrument_poses(np.random.default_rng(1), 200, centre)
    T = np.array([p.matrix() for p in poses])
    offset = T[:, :3, 3] - centre
    distance = np.hypot(offset[:, 0], offset[:, 1])
    assert distance.min() >= INSTRUMENT_DISTANCE_MM[0] and \
        distance.max() <= INSTRUMENT_DISTANCE_MM[1]
    assert offset[:, 2].min() >= INSTRUMENT_HEIGHT_MM[0] and \
        offset[:, 2].max() <= INSTRUMENT_HEIGHT_MM[1]
    tilt = np.degrees(np.arccos(np.clip(T[:, 2, 2], -1, 1)))  # instrument z against world z
    assert tilt.max() <= INSTRUMENT_TILT_DEG * math.sqrt(2) + 1e-9 and tilt.max() > 2.0
    yaw = np.degrees([p.rpy[2] for p in poses])
    assert np.ptp(yaw) > 300  # any heading
    np.testing.assert_allclose(T[:, :3, :3] @ T[:, :3, :3].transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), (200, 3, 3)), atol=1e-12)
    again = draw_instrument_poses(np.random.default_rng(1), 200, centre)
    assert again == poses


def test_points_at_given_configurations_and_poses(industrial):
    from optcal.exceptions import ModelError
    from optcal.simulate import random_configurations, simulate_points

    rng = np.random.default_rng(8)
    plan = [random_configurations(industrial, 4, rng), random_configurations(industrial, 2, rng)]
    T = np.eye(4)
    T[:3, 3] = [3000.0, 0.0, 500.0]
    exp = simulate_points(industrial, rng, instruments={"east": T, "west": np.eye(4)},
                          configurations=plan, noise_mm=0.0, joint_noise=0.0)
    assert list(exp.placement) == ["east"] * 4 + ["west"] * 2
    np.testing.assert_array_equal(exp.q_true, np.concatenate(plan))
    p_world = sphere_positions(industrial, exp.q_true)
    np.testing.assert_allclose(exp.point_measured[:4], p_world[:4] - T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(exp.point_measured[4:], p_world[4:], atol=0)
    shared = simulate_points(industrial, rng, instruments=[T, T], configurations=plan[0])
    assert len(shared.q_true) == 8 and list(shared.instruments) == ["T1", "T2"]
    with pytest.raises(ModelError, match="configuration sets"):
        simulate_points(industrial, rng, instruments=3, configurations=plan)
    with pytest.raises(ModelError, match="rigid transform"):
        simulate_points(industrial, rng, instruments=[2 * np.eye(4)])


def _truth_instruments(path):
    import yaml

    doc = yaml.safe_load(path.read_text())["simulation"]["points"]["instruments"]
    return {name: np.array(pose["T_world_instrument"]) for name, pose in doc.items()}, doc


def test_cli_points_read_back_and_agree_with_the_truth(cli, tmp_path):
    from optcal.model.transforms import pose_matrix

    robot = robot_path("ur5")
    data, truth_file = tmp_path / "points.csv", tmp_path / "true.yaml"
    done = cli("simulate", robot, "--out", data, "--truth", truth_file, "--points", "25",
               "--instruments", "2", "--seed", "4", "--joint-noise", "0")
    assert done.returncode == 0, done.stderr
    assert "50 instrument points (2 set-ups)" in done.stdout
    assert data.read_text().splitlines()[0] == "placement,touch," + ",".join(
        load_robot(robot).joint_names) + ",x,y,z"
    truth = load_robot(truth_file)
    meas = load_measurements(data, truth)
    assert meas.is_point.all() and [pl for pl, _ in _setups(meas)] == ["T1", "T2"]
    instruments, doc = _truth_instruments(truth_file)
    p_world = sphere_positions(truth, meas.q)
    errors = []
    for name, rows in _setups(meas):
        T = instruments[name]
        # the readable pose is the same transform
        np.testing.assert_allclose(pose_matrix(doc[name]["xyz"], np.radians(doc[name]["rpy"])),
                                   T, atol=1e-12)
        errors.append(meas.point[rows] - _in_instrument_frame(T, p_world[rows]))
    errors = np.concatenate(errors)
    # the default point noise, 0.02 mm per axis (150 values: about 6 % sampling error)
    assert np.sqrt(np.mean(errors ** 2)) == pytest.approx(0.02, rel=0.2)
    assert np.abs(errors).max() < 5 * 0.02
    # at zero noise, exact
    done = cli("simulate", robot, "--out", data, "--truth", truth_file, "--points", "10",
               "--point-noise", "0", "--joint-noise", "0", "--seed", "4")
    assert done.returncode == 0, done.stderr
    meas = load_measurements(data, truth)
    instruments, _ = _truth_instruments(truth_file)
    expected = _in_instrument_frame(instruments["T1"], sphere_positions(truth, meas.q))
    assert np.abs(meas.point - expected).max() < 1e-9


def test_cli_hybrid_file_has_touches_and_points(cli, tmp_path):
    robot = robot_path("industrial6r")
    data, truth_file = tmp_path / "hybrid.csv", tmp_path / "true.yaml"
    done = cli("simulate", robot, PLATE_PATH, "--out", data, "--truth", truth_file,
               "--placements", "A", "--touches", "2", "--points", "4", "--instruments", "2",
               "--seat-noise", "0", "--joint-noise", "0", "--point-noise", "0")
    assert done.returncode == 0, done.stderr
    truth = load_robot(truth_file)
    meas = load_measurements(data, truth)
    assert [(pl, h, len(r)) for pl, h, r in meas.groups()] == [("A", h, 2) for h in "123456"]
    assert [(pl, len(r)) for pl, r in _setups(meas)] == [("T1", 4), ("T2", 4)]
    touches = sphere_positions(truth, meas.q[~meas.is_point])
    seated = np.repeat(load_plate_seated("A"), 2, axis=0)
    assert np.abs(touches - seated).max() < 1e-6
    instruments, _ = _truth_instruments(truth_file)
    for name, rows in _setups(meas):
        expected = _in_instrument_frame(instruments[name], sphere_positions(truth, meas.q[rows]))
        assert np.abs(meas.point[rows] - expected).max() < 1e-9
    # fk on a file with x,y,z appends fk_x, fk_y, fk_z and keeps the measured points
    out = tmp_path / "fk.csv"
    done = cli("fk", truth_file, data, "--out", out)
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out)
    assert list(table.columns[-6:]) == ["x", "y", "z", "fk_x", "fk_y", "fk_z"]
    np.testing.assert_array_equal(table[["x", "y", "z"]].to_numpy()[meas.is_point],
                                  meas.point[meas.is_point])
    np.testing.assert_array_equal(table[["fk_x", "fk_y", "fk_z"]].to_numpy(),
                                  sphere_positions(truth, meas.q))


def load_plate_seated(placement):
    from optcal.files.plate import load_plate

    return load_plate(PLATE_PATH).seated_points_world(placement)


@pytest.mark.parametrize(("args", "words"), [
    ((), "give PLATE.yaml"),
    (("--instruments", "2"), "--instruments needs --points"),
    (("--points", "0"), "--points must be at least 1"),
    (("--points", "3", "--point-noise", "-1"), "--point-noise must be"),
    (("--points", "3", "--plan", "plan.csv"), "plan.csv: measurement file not found"),
    (("--points", "3", "--placements", "A"), "--placements needs PLATE.yaml"),
])
def test_cli_point_options_are_checked(args, words, tmp_path, capsys):
    from optcal.cli import main

    code = main(["simulate", str(robot_path("ur5")), "--out", str(tmp_path / "d.csv"),
                 "--truth", str(tmp_path / "t.yaml"), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.splitlines()) == 1 and words in err
    assert list(tmp_path.iterdir()) == []


def test_cli_plate_may_follow_the_options(cli, tmp_path):
    """The old form's PLATE.yaml is accepted after the options too."""
    done = cli("simulate", robot_path("ur5"), "--out", tmp_path / "d.csv", "--truth",
               tmp_path / "t.yaml", "--placements", "A", "--touches", "1", PLATE_PATH)
    assert done.returncode == 0, done.stderr
    assert len(pd.read_csv(tmp_path / "d.csv")) == 6


def _digest(exp) -> str:
    import hashlib

    h = hashlib.sha256()
    for a in (exp.q_recorded, exp.q_true, exp.directions, exp.seated_true):
        h.update(np.round(a, 9).tobytes())
    h.update("|".join(f"{p}/{o}/{t}" for p, o, t in
                      zip(exp.placement, exp.hole, exp.touch, strict=True)).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("seed, plain, planned", [(0, "51623e1b20f095e2", "cc83039bad2b0016"),
                                                  (1, "fb02ea7ed10f8971", "29891f1a76e02c0f")])
def test_simulate_touches_output_is_unchanged_by_its_split_into_stages(seed, plain, planned):
    # digests of the seeded output of simulate_touches before it was split into its stages
    import warnings

    from optcal.files.plate import load_plate

    robot = load_robot(robot_path("ur5"))
    plate = load_plate(PLATE_PATH)
    rng = np.random.default_rng(seed)
    truth = perturb_robot(robot, rng, ErrorPreset.PAPER)
    exp = simulate_touches(truth, plate, rng, touches=3, joint_decimals=3 if seed else None)
    assert _digest(exp) == plain
    plan: dict = {}
    for p, h, q in zip(exp.placement, exp.hole, exp.q_recorded, strict=True):
        plan.setdefault((p, h), []).append(q)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = simulate_touches(truth, plate, np.random.default_rng(seed + 10),
                                 plan={k: np.array(v) for k, v in plan.items()}, nominal=robot)
    assert _digest(again) == planned


def test_real_preset_true_robot_has_compliance_harmonics_and_geometric_errors():
    from optcal.simulate import REAL

    robot = load_robot(robot_path("ur5"))
    truth = REAL.true_robot(robot, np.random.default_rng(0))
    compliances = [j.compliance for j in truth.joints]
    harmonics = np.array([j.harmonic for j in truth.joints])
    assert all(c > 0 for c in compliances)  # ur5.yaml has link masses
    assert np.abs(harmonics).max() > 0
    delta = truth.parameters() - robot.parameters()
    assert 0 < np.abs(delta).max() < 50


def test_real_preset_seating_is_student_t_of_the_preset_size_with_a_tilt_bias(plate):
    from optcal.simulate import REAL, Seating

    seating = REAL.seating(np.random.default_rng(1))
    noise = seating.draw(20000, np.random.default_rng(2))
    assert noise.std() == pytest.approx(REAL.seat_noise, rel=0.05)
    z = noise.ravel() / noise.std()
    assert np.mean(z ** 4) - 3.0 > 0.3  # heavier tails than Gaussian (t with 11.5 dof: 0.8)
    name = next(iter(plate.placements))
    down = -plate.placements[name].T_world_plate()[:3, 2]
    assert np.allclose(seating.offset(plate, name, down[None]), 0.0)  # no tilt, no bias
    tilted = down + 0.3 * np.cross(down, [1.0, 0.0, 0.0])
    assert np.abs(seating.offset(plate, name, tilted[None])).max() > 1e-4
    iso = Seating(noise=0.0, bias=0.1).offset(plate, name, tilted[None])[0]
    u = tilted / np.linalg.norm(tilted)
    assert np.allclose(iso, 0.1 * (u - (u @ down) * down))


def test_simulate_cli_real_preset_writes_its_seating_to_the_truth(tmp_path):
    import yaml

    from optcal.cli import main

    out, truth = tmp_path / "d.csv", tmp_path / "t.yaml"
    assert main(["simulate", str(robot_path("ur5")), str(PLATE_PATH), "--out", str(out),
                 "--truth", str(truth), "--preset", "real", "--touches", "2"]) == 0
    doc = yaml.safe_load(truth.read_text())
    assert doc["simulation"]["preset"] == "real"
    assert doc["simulation"]["seat_noise_mm"] == pytest.approx(0.09)
    assert doc["simulation"]["seating"]["student_t_dof"] == pytest.approx(11.5)
    assert any(j.get("harmonic") for j in doc["joints"])


@pytest.mark.parametrize("plane", [None, ["f1"] * 3 + [""] * 3])
def test_read_back_text_is_what_pandas_writes(plane):
    from optcal.files.measurements import measurements_csv, measurements_frame

    robot = load_robot(robot_path("industrial6r"))
    q = np.random.default_rng(3).normal(size=(6, robot.n_joints)) * [1e-6, 1e-3, 1, 3, 1e3, 1]
    q[0, 0], q[1, 0] = 0.0, -0.0
    placement, hole, touch = ["A", "B,2", 'C"3'] * 2, [f"H{k}" for k in range(6)], range(1, 7)
    frame = measurements_frame(robot, placement, hole, touch, q, plane=plane)
    assert measurements_csv(robot, placement, hole, touch, q, plane) == \
        frame.to_csv(index=False, lineterminator="\n")


def test_batched_inverse_kinematics_solves_each_problem_as_alone():
    """Problems finish at different iterations; the batch drops the finished ones and every
    problem ends where it would alone (one target may serve every start)."""
    from optcal.model.ik import solve_ik
    from optcal.model.kinematics import model_for
    from optcal.simulate import random_configurations

    robot = load_robot(robot_path("industrial6r"))
    model, p, (lo, hi) = model_for(robot), robot.parameters(), robot.joint_limits()
    rng = np.random.default_rng(5)
    q_goal, q0 = (random_configurations(robot, 12, rng) for _ in range(2))
    pose = model.pose(q_goal, p)
    target = pose[:, :3, :3] @ np.asarray(robot.tool_xyz) + pose[:, :3, 3]
    batch = solve_ik(model, p, target, q0, lo, hi, target_rot=pose[:, :3, :3],
                     revolute=robot.revolute_mask)
    assert 0 < batch.converged.sum() < 12  # some finish, some do not
    for k in range(12):
        alone = solve_ik(model, p, target[k:k + 1], q0[k:k + 1], lo, hi,
                         target_rot=pose[k:k + 1, :3, :3], revolute=robot.revolute_mask)
        assert np.abs(alone.q[0] - batch.q[k]).max() < 1e-9
    one = solve_ik(model, p, target[:1], q0, lo, hi, revolute=robot.revolute_mask)
    assert np.array_equal(one.q, solve_ik(model, p, np.repeat(target[:1], 12, 0), q0, lo, hi,
                                          revolute=robot.revolute_mask).q)
