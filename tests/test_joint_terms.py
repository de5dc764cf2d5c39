"""Joint terms: gravity torques against an independent sum, derivatives against finite
differences, the robot file, simulation, identification, compensation and URDF inertials."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml

from optcal.compensate import compensate
from optcal.exceptions import DataError, ModelError
from optcal.files.urdf import (
    gravity_check,
    load_urdf_chain,
    robot_from_chain,
    robot_to_urdf,
    same_joints_chain,
    with_chain_inertials,
)
from optcal.identify import add_truth, identify
from optcal.model.joint_terms import commanded_joints, effective_joints, term_basis
from optcal.model.kinematics import mdh_transform, sphere_jacobian, sphere_positions
from optcal.model.pinocchio_model import gravity_torques
from optcal.model.robot import load_robot, robot_from_dict, robot_to_dict, robot_to_yaml
from optcal.model.transforms import pose_matrix
from optcal.simulate import perturb_robot, perturb_terms, random_configurations
from tests.conftest import PLATE_PATH, SEED_TABLE, robot_path
from tests.sim_data import as_measurements

COMPLIANCE = math.radians(5.0) / 1e3  # 5 deg per kN m, rad/Nm
HARMONIC = math.radians(0.01)


def with_terms(robot, rng):
    return perturb_terms(robot, rng, COMPLIANCE, HARMONIC)


def with_both_harmonics(robot, rng):
    """Joint terms with a second harmonic as well (the file's ``harmonic2``)."""
    robot = with_terms(robot, rng)
    return replace(robot, joints=tuple(
        replace(j, harmonic2=tuple(HARMONIC * rng.normal(size=2))) if j.is_revolute else j
        for j in robot.joints))


def manual_torques(robot, q):
    """Torques gravity exerts, summed link by link from the MDH frames (N m)."""
    g = np.asarray(robot.gravity)
    out = []
    for qk in q:
        T = pose_matrix(robot.base_xyz, robot.base_rpy)
        frames = []
        for j, v in zip(robot.joints, qk, strict=True):
            T = T @ mdh_transform(j.alpha, j.a, j.theta + v, j.d, j.beta)
            frames.append(T)
        masses = [(j.mass, (F @ [*j.com, 1.0])[:3]) for j, F in zip(robot.joints, frames,
                                                                   strict=True)]
        masses.append((robot.tool_mass, (frames[-1] @ [*robot.tool_xyz, 1.0])[:3]))
        row = []
        for i, F in enumerate(frames):
            z, o = F[:3, 2], F[:3, 3]
            row.append(sum(z @ np.cross((c - o) * 1e-3, m * g)
                           for m, c in masses[i:]))
        out.append(row)
    return np.array(out)


@pytest.mark.parametrize("name", ["ur5", "industrial6r"])
def test_gravity_torques_match_an_independent_sum(name, rng):
    robot = load_robot(robot_path(name))
    tilted = replace(robot, gravity=(1.0, -2.0, -9.0), base_rpy=(0.1, -0.2, 0.3))
    for r in (robot, tilted):
        q = random_configurations(r, 20, rng)
        tau = gravity_torques(r, q)
        assert np.abs(tau).max() > 5.0
        np.testing.assert_allclose(tau, manual_torques(r, q), atol=1e-10)
    assert np.abs(gravity_torques(robot, q)[:, 0]).max() < 1e-12  # vertical first axis


def test_jacobian_with_terms_matches_finite_differences(rng):
    robot = with_both_harmonics(load_robot(robot_path("ur5")), rng)
    layout = robot.layout(terms=True)
    p = robot.parameters(terms=True)
    q = random_configurations(robot, 6, rng)
    pos, J = sphere_jacobian(robot, q, p, layout=layout)
    np.testing.assert_allclose(pos, sphere_positions(robot, q), atol=1e-9)
    basis = term_basis(robot, q)
    for k in range(len(p)):
        step = 1e-6 if layout.kinds[k].value != "compliance" else 1e-7
        up, down = p.copy(), p.copy()
        up[k] += step
        down[k] -= step
        fd = (sphere_jacobian(robot, q, up, layout=layout, basis=basis)[0]
              - sphere_jacobian(robot, q, down, layout=layout, basis=basis)[0]) / (2 * step)
        np.testing.assert_allclose(J[:, :, k], fd, rtol=1e-5, atol=1e-5 * np.abs(J).max(),
                                   err_msg=layout.names[k])


def test_commanded_joints_invert_effective_joints(rng):
    robot = with_both_harmonics(load_robot(robot_path("ur5")), rng)
    q_eff = random_configurations(robot, 50, rng)
    q = commanded_joints(robot, q_eff)
    assert np.abs(q - q_eff).max() > 1e-4  # the terms move the joints
    np.testing.assert_allclose(effective_joints(robot, q), q_eff, atol=1e-13)
    plain = load_robot(robot_path("ur5"))
    assert effective_joints(plain, q_eff) is not None
    np.testing.assert_array_equal(effective_joints(plain, q_eff), q_eff)


def test_robot_file_round_trips_terms_masses_and_gravity(rng):
    robot = replace(with_both_harmonics(load_robot(robot_path("ur5")), rng),
                    gravity=(0.0, 9.81, 0.0))
    back = robot_from_dict(yaml.safe_load(robot_to_yaml(robot)))
    # within an ulp (degrees in the file)
    np.testing.assert_allclose(back.parameters(terms=True), robot.parameters(terms=True),
                               rtol=1e-15, atol=0)
    assert back.with_parameters(robot.parameters(terms=True)) == robot
    assert back.with_parameters(back.parameters(terms=True)) == back
    assert robot.joints[1].mass == 8.393 and robot.tool_mass == 0.3


def test_robot_file_rejects_bad_joint_terms():
    doc = robot_to_dict(load_robot(robot_path("paper-p5r")))
    prismatic = next(i for i, j in enumerate(doc["joints"]) if j["type"] == "prismatic")
    bad = yaml.safe_load(yaml.safe_dump(doc))
    bad["joints"][prismatic]["compliance"] = 0.001
    with pytest.raises(DataError, match="revolute joints only"):
        robot_from_dict(bad)
    bad = yaml.safe_load(yaml.safe_dump(doc))
    bad["joints"][0]["mass"] = -1.0
    with pytest.raises(DataError, match="mass"):
        robot_from_dict(bad)


def test_perturb_terms_needs_masses_for_compliance(rng):
    robot = load_robot(robot_path("paper-p5r"))
    with pytest.raises(ModelError, match="no link masses"):
        perturb_terms(robot, rng, COMPLIANCE, 0.0)
    assert perturb_terms(robot, rng, 0.0, HARMONIC).has_terms


def _sim(truth, nominal, plate, seed):
    from optcal.simulate import simulate_touches

    exp = simulate_touches(truth, plate, np.random.default_rng(seed), touches=5,
                           seat_noise=0.01, joint_noise=0.002)
    return as_measurements(nominal, exp, plate)


def _four_placement_plate():
    from optcal.files.plate import Placement, load_plate

    plate = load_plate(PLATE_PATH)
    extra = {"C": Placement("C", (250.0, 250.0, 150.0), (0.0, math.radians(10), -0.35)),
             "D": Placement("D", (400.0, -50.0, 250.0), (0.17, 0.0, math.radians(60)))}
    return replace(plate, placements={**plate.placements, **extra})


def test_identify_recovers_joint_terms_that_geometry_misses():
    nominal = load_robot(robot_path("ur5"))
    plate = _four_placement_plate()
    rng = np.random.default_rng(3)
    truth = with_terms(perturb_robot(nominal, rng), rng)
    meas = _sim(truth, nominal, plate, 4)
    geometry = add_truth(identify(nominal, meas, plate, terms=()), truth, plate)
    auto = add_truth(identify(nominal, meas, plate), truth, plate)  # the default: auto
    err = {k: r.truth["regions"]["workspace"]["model"]["rms_mm"]
           for k, r in (("geometry", geometry), ("auto", auto))}
    choice = auto.fit["choices"]["terms"]
    assert choice["chosen"] != "geometry only", choice
    assert err["auto"] < 0.5 * err["geometry"], err
    assert auto.robot.has_terms and "choice of terms:" in auto.table()
    kept = [p for p in auto.parameters if p.name.startswith("compliance")
            and p.status == "identified"]
    assert kept and all(p.unit == "deg/Nm" for p in kept)


def test_terms_auto_keeps_a_plain_robot_geometric_and_says_why():
    nominal = load_robot(robot_path("ur5"))
    plate = _four_placement_plate()
    truth = perturb_robot(nominal, np.random.default_rng(5))
    meas = _sim(truth, nominal, plate, 6)
    auto = identify(nominal, meas, plate, terms=("compliance", "harmonic"), choose_terms=True)
    choice = auto.fit["choices"]["terms"]
    assert choice["chosen"] == "geometry only" and not auto.robot.has_terms
    assert choice["signal"] < 1.0
    assert "no joint-term signal" in choice["reason"] and not choice["candidates"]
    # with a signal, two placements: chosen by the held-out placements, side by side
    rng = np.random.default_rng(8)
    truth = with_terms(perturb_robot(nominal, rng), rng)
    two = _sim(truth, nominal, plate, 9)
    two = two.subset(np.flatnonzero(np.isin(two.placement, ["A", "B"])))
    few = identify(nominal, two, plate)
    assert [c["label"] for c in few.fit["choices"]["terms"]["candidates"]] == \
        ["geometry only", "harmonic", "compliance", "harmonic+compliance"]
    assert all(c["predicted_rms_mm"] > 0 for c in few.fit["choices"]["terms"]["candidates"])


def test_compensation_with_terms_is_exact(rng):
    nominal = load_robot(robot_path("ur5"))
    calibrated = with_terms(perturb_robot(nominal, rng), rng)
    q = random_configurations(nominal, 30, rng)
    comp = compensate(calibrated, nominal, q)
    assert comp.ok.all()
    origin = {"base_xyz": (0.0, 0.0, 0.0), "base_rpy": (0.0, 0.0, 0.0)}
    np.testing.assert_allclose(sphere_positions(replace(calibrated, **origin), comp.q),
                               sphere_positions(replace(nominal, **origin), q), atol=1e-8)


def test_urdf_carries_inertials_both_ways(tmp_path, rng):
    robot = load_robot(robot_path("ur5"))
    path = tmp_path / "ur5.urdf"
    path.write_text(robot_to_urdf(robot))
    chain = load_urdf_chain(path, "base_link", "probe_tip")
    back = robot_from_chain(chain)
    error, size = gravity_check(back, chain, rng)
    assert size > 10 and error < 1e-9
    np.testing.assert_allclose(gravity_torques(back, np.zeros((1, 6))),
                               gravity_torques(robot, np.zeros((1, 6))), atol=1e-9)
    # a URDF without inertials takes them from another of the same arm
    bare = replace(robot, joints=tuple(replace(j, mass=0.0) for j in robot.joints),
                   tool_mass=0.0)
    bare_path = tmp_path / "bare.urdf"
    bare_path.write_text(robot_to_urdf(bare))
    bare_chain = load_urdf_chain(bare_path, "base_link", "probe_tip")
    imported = robot_from_chain(bare_chain)
    assert not imported.has_inertials
    filled = with_chain_inertials(imported, same_joints_chain(path, bare_chain))
    q = random_configurations(robot, 10, rng)
    np.testing.assert_allclose(gravity_torques(filled, q), gravity_torques(robot, q),
                               atol=1e-9)


def test_cli_terms_from_simulation_to_urdf(tmp_path, cli):
    plate = _four_placement_plate()
    from optcal.files.plate import plate_to_yaml

    (tmp_path / "plate.yaml").write_text(plate_to_yaml(plate))
    robot = robot_path("ur5")
    done = cli("simulate", robot, "plate.yaml", "--out", "d.csv", "--truth", "t.yaml",
               "--compliance", "5", "--harmonic", "0.01", "--seed", "3", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert load_robot(tmp_path / "t.yaml").has_terms
    done = cli("identify", robot, "d.csv", "--plate", "plate.yaml", "--out", "c.yaml",
               "--truth", "t.yaml", "--terms", "auto", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "choice of terms: " in done.stdout
    assert load_robot(tmp_path / "c.yaml").has_terms
    done = cli("export-urdf", "c.yaml", "--out", "c.urdf", cwd=tmp_path)
    assert done.returncode == 0 and "no place for joint terms" in done.stdout
    bad = cli("simulate", robot_path("paper-p5r"), PLATE_PATH, "--out", "x.csv", "--truth",
              "x.yaml", "--compliance", "5", cwd=tmp_path)
    assert bad.returncode != 0 and "no link masses" in bad.stderr
    bad = cli("identify", robot_path("paper-p5r"), SEED_TABLE, "--out", "x.yaml", "--terms",
              "compliance", cwd=tmp_path)
    assert bad.returncode != 0 and "link masses" in bad.stderr


def test_a_second_harmonic_is_fitted_and_kept_in_the_file(tmp_path):
    nominal = load_robot(robot_path("ur5"))
    plate = _four_placement_plate()
    rng = np.random.default_rng(11)
    truth = perturb_robot(nominal, rng)
    truth = replace(truth, joints=tuple(
        replace(j, harmonic2=(math.radians(0.02), -math.radians(0.015))) for j in truth.joints))
    meas = _sim(truth, nominal, plate, 12)
    geometry = add_truth(identify(nominal, meas, plate, terms=()), truth, plate)
    wide = {f"{k}{j}": math.radians(0.02) for k in ("h2sin", "h2cos")
            for j in nominal.term_joints}  # the truth's size, not the physical prior's
    second = add_truth(identify(nominal, meas, plate, terms=("harmonic2",), prior=wide),
                       truth, plate)
    err = {k: r.truth["regions"]["workspace"]["model"]["rms_mm"]
           for k, r in (("geometry", geometry), ("second", second))}
    assert err["second"] < 0.7 * err["geometry"], err
    assert any(j.harmonic2 != (0.0, 0.0) for j in second.robot.joints)
    assert "harmonic2" in robot_to_yaml(second.robot)
