"""Compensation: exact positions in the base frames, orientation kept, limits, the CLI."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from optcal.compensate import compensate
from optcal.files.measurements import load_measurements, measurements_frame, write_table
from optcal.files.plate import pose_matrix
from optcal.model.kinematics import sphere_positions, stylus_directions
from optcal.model.robot import load_robot, save_robot
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations
from tests.conftest import robot_path


def inner_configurations(robot, count, rng, shrink=0.8):
    """Random joint values well inside the limits (internal units)."""
    lo, hi = robot.joint_limits()
    q = random_configurations(robot, count, rng)
    mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    return mid + shrink * (q - mid)


def in_base_frame(robot, q):
    """Sphere centres in the robot's own base frame, through the world (independent route)."""
    T = pose_matrix(robot.base_xyz, robot.base_rpy)
    p_world = sphere_positions(robot, q)
    return (p_world - T[:3, 3]) @ T[:3, :3]


def with_base(robot, xyz, rpy_deg):
    return replace(robot, base_xyz=tuple(xyz), base_rpy=tuple(math.radians(v) for v in rpy_deg))


def rigid_fit(source, target):
    """R, t minimising |R source + t - target| (Kabsch)."""
    cs, ct = source.mean(0), target.mean(0)
    U, _, Vt = np.linalg.svd((source - cs).T @ (target - ct))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ S @ U.T
    return R, ct - R @ cs


def test_exact_in_base_frames_on_every_bundled_robot(robot, rng):
    nominal = with_base(robot, [10.0, -5.0, 3.0], [1.0, -2.0, 30.0])
    calibrated = with_base(perturb_robot(robot, rng), [500.0, 200.0, -40.0], [0.5, 0.2, -60.0])
    q_target = inner_configurations(robot, 120, rng)
    result = compensate(calibrated, nominal, q_target)
    assert result.ok.all()
    # independent check: world positions mapped into each robot's own base frame
    gap = np.linalg.norm(in_base_frame(calibrated, result.q) - in_base_frame(nominal, q_target),
                         axis=1)
    assert gap.max() < 1e-6
    lo, hi = calibrated.joint_limits()
    assert np.all(result.q >= lo) and np.all(result.q <= hi)
    # the compensation is a correction, not a different arm branch (near singularities,
    # which random configurations do hit, joints may swing, so not for every row)
    limit = np.where(robot.revolute_mask, math.radians(10), 20.0)  # rad, mm
    assert np.mean(np.all(np.abs(result.q - q_target) < limit, axis=1)) > 0.9
    # orientation kept where the joints allow: the stylus nearly always, the flange closely
    assert np.median(result.stylus_error_deg) < 0.005
    assert np.mean(result.stylus_error_deg < 0.1) > 0.9
    assert np.median(result.orientation_error_deg) < 0.05
    # the uncompensated targets would miss by the calibration errors (so the test can fail)
    miss = np.linalg.norm(in_base_frame(calibrated, q_target) - in_base_frame(nominal, q_target),
                          axis=1)
    assert miss.mean() > 0.1


def test_identical_models_give_back_the_targets(industrial, rng):
    q_target = inner_configurations(industrial, 30, rng)
    result = compensate(industrial, industrial, q_target)
    assert np.abs(result.q - q_target).max() < 1e-9
    assert result.orientation_error_deg.max() < 1e-6


@pytest.mark.parametrize("name", ["industrial6r", "paper-p5r"])
def test_compensated_targets_land_on_the_true_robot(name):
    rng = np.random.default_rng(7)
    nominal = load_robot(robot_path(name))
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    # a slightly wrong calibration, with its own (arbitrary) base pose
    wrong = with_base(perturb_robot(truth, rng, ErrorPreset.INDUSTRIAL, scale=0.02),
                      [3.0, -2.0, 1.0], [0.1, 0.0, 0.3])
    q_target = inner_configurations(nominal, 80, rng, shrink=0.6)
    workspace = inner_configurations(nominal, 400, rng)
    for model in (truth, wrong):
        # the calibration's own error: model vs truth after the best rigid alignment
        R, t = rigid_fit(sphere_positions(truth, workspace), in_base_frame(model, workspace))
        own = np.linalg.norm(sphere_positions(truth, workspace) @ R.T + t
                             - in_base_frame(model, workspace), axis=1).max()
        result = compensate(model, nominal, q_target)
        assert result.ok.all()
        landed = sphere_positions(truth, result.q) @ R.T + t  # truth, in the model's frame
        intended = in_base_frame(nominal, q_target)
        error = np.linalg.norm(landed - intended, axis=1)
        assert error.max() <= 2.0 * own + 0.01
        # and far better than sending the targets unchanged
        raw = np.linalg.norm(sphere_positions(truth, q_target) @ R.T + t - intended, axis=1)
        assert error.max() < 0.2 * raw.max()
    assert own > 1e-3  # the wrong model is really wrong


def test_unreachable_within_limits_is_flagged(industrial, rng):
    q_target = inner_configurations(industrial, 3, rng)
    calibrated = perturb_robot(industrial, rng)
    # limits of the calibrated robot: a tiny box around the second target
    box = math.radians(1e-3)
    joints = tuple(replace(j, limits=(float(q_target[1, k] - box), float(q_target[1, k] + box)))
                   for k, j in enumerate(calibrated.joints))
    narrow = replace(calibrated, joints=joints)
    result = compensate(narrow, industrial, q_target[1:2])
    assert not result.ok[0]
    assert result.within_limits[0]
    assert result.position_error_mm[0] > 1e-3
    lo, hi = narrow.joint_limits()
    assert np.all(result.q >= lo) and np.all(result.q <= hi)


def _targets_file(tmp_path, robot, rng, count=8):
    q = inner_configurations(robot, count, rng)
    frame = measurements_frame(robot, ["A"] * count, [str(k % 3 + 1) for k in range(count)],
                               np.arange(1, count + 1), q)
    frame["note"] = [f"pose {k}" for k in range(count)]
    frame.loc[1:, "placement"] = ""  # blank cells repeat the row above and must stay blank
    path = tmp_path / "targets.csv"
    write_table(frame, path)
    return path, q


def test_cli_keeps_rows_and_columns_and_is_exact(tmp_path, cli, industrial, rng):
    calibrated = with_base(perturb_robot(industrial, rng), [1.0, 2.0, 3.0], [0.0, 0.0, 5.0])
    save_robot(calibrated, tmp_path / "cal.yaml")
    targets, q_target = _targets_file(tmp_path, industrial, rng)
    out = tmp_path / "commands.csv"
    proc = cli("compensate", tmp_path / "cal.yaml", robot_path("industrial6r"), targets,
               "--out", out)
    assert proc.returncode == 0, proc.stderr
    before = pd.read_csv(targets, dtype=str, keep_default_na=False)
    after = pd.read_csv(out, dtype=str, keep_default_na=False)
    assert list(after.columns) == list(before.columns)
    for col in ("placement", "hole", "touch", "note"):
        assert after[col].tolist() == before[col].tolist()
    cal = load_robot(tmp_path / "cal.yaml")
    commands = load_measurements(out, cal)
    gap = np.linalg.norm(in_base_frame(cal, commands.q) - in_base_frame(industrial, q_target),
                         axis=1)
    assert gap.max() < 1e-6  # exact through the file (17 significant digits)
    assert not np.allclose(commands.q, q_target)
    # stylus directions kept (in each base frame the rotations agree closely)
    u_cal = stylus_directions(cal, commands.q) @ pose_matrix(cal.base_xyz, cal.base_rpy)[:3, :3]
    u_nom = stylus_directions(industrial, q_target)
    assert np.degrees(np.arccos(np.clip((u_cal * u_nom).sum(1), -1, 1))).max() < 0.05


def test_cli_failing_row_names_the_line(tmp_path, cli, industrial, rng):
    targets, q_target = _targets_file(tmp_path, industrial, rng, count=4)
    calibrated = perturb_robot(industrial, rng)
    # j1 of the calibrated robot limited to a tiny window around the first target's value
    lim = math.radians(1e-4)
    j1 = replace(calibrated.joints[0], limits=(float(q_target[0, 0] - lim),
                                               float(q_target[0, 0] + lim)))
    narrow = replace(calibrated, joints=(j1,) + calibrated.joints[1:])
    save_robot(narrow, tmp_path / "cal.yaml")
    out = tmp_path / "commands.csv"
    proc = cli("compensate", tmp_path / "cal.yaml", robot_path("industrial6r"), targets,
               "--out", out)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "targets.csv" in lines[0] and "line 3" in lines[0], lines
    assert not out.exists()
    proc = cli("compensate", tmp_path / "cal.yaml", robot_path("industrial6r"), targets,
               "--out", out, "--keep-failed")
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(out)
    assert table["compensated"].tolist()[0] == 1  # row 1 sits inside j1's window
    assert set(table["compensated"].tolist()[1:]) == {0}
    assert (table["compensation_error_mm"][1:] > 1e-9).all()
    lo, hi = narrow.joint_limits()
    assert np.all(np.radians(table["j1"]) >= lo[0] - 1e-12)
    assert np.all(np.radians(table["j1"]) <= hi[0] + 1e-12)


def test_cli_rejects_robots_with_other_joints(tmp_path, cli, rng):
    targets, _ = _targets_file(tmp_path, load_robot(robot_path("industrial6r")), rng, count=2)
    out = tmp_path / "commands.csv"
    proc = cli("compensate", robot_path("ur5"), robot_path("industrial6r"), targets,
               "--out", out)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "joints" in proc.stderr
    assert not out.exists()


def test_cli_targets_without_hole_column(tmp_path, cli, industrial, rng):
    q = inner_configurations(industrial, 3, rng)
    q_file = industrial.to_file_units(q)
    lines = ["j1,j2,j3,j4,j5,j6,label"] + [",".join(repr(float(v)) for v in row) + f",p{k}"
                                           for k, row in enumerate(q_file)]
    targets = tmp_path / "targets.csv"
    targets.write_text("\n".join(lines) + "\n", encoding="utf-8")
    calibrated = perturb_robot(industrial, rng)
    save_robot(calibrated, tmp_path / "cal.yaml")
    out = tmp_path / "commands.csv"
    proc = cli("compensate", tmp_path / "cal.yaml", robot_path("industrial6r"), targets,
               "--out", out)
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(out, dtype=str)
    assert list(table.columns) == ["j1", "j2", "j3", "j4", "j5", "j6", "label"]
    assert table["label"].tolist() == ["p0", "p1", "p2"]
    q_cmd = industrial.to_internal(table[[f"j{k}" for k in range(1, 7)]].astype(float)
                                   .to_numpy())
    gap = np.linalg.norm(in_base_frame(calibrated, q_cmd) - in_base_frame(industrial, q), axis=1)
    assert gap.max() < 1e-6
    # bad input still names the line and the column
    targets.write_text("\n".join(lines[:2] + ["1,2,x,4,5,6,p"]) + "\n", encoding="utf-8")
    proc = cli("compensate", tmp_path / "cal.yaml", robot_path("industrial6r"), targets,
               "--out", tmp_path / "bad.csv")
    assert proc.returncode == 2 and "line 3" in proc.stderr and "'j3'" in proc.stderr
    assert not (tmp_path / "bad.csv").exists()
