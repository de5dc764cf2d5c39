import math

import numpy as np
import pandas as pd
import pytest

from optcal.kinematics import sphere_positions, stylus_directions
from optcal.measurements import load_measurements
from optcal.robot import load_robot
from optcal.simulate import ErrorPreset, perturb_robot, simulate_touches, tilt_of
from tests.conftest import PLATE_PATH, robot_path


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

    from optcal.ik import solve_ik
    from optcal.kinematics import model_for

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
