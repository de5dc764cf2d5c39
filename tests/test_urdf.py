"""URDF out and in, verified by Pinocchio: export then load, export then import, and a
hand-written URDF with odd axes, a fixed joint in the chain and a gripper branch."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from optcal.exceptions import DataError
from optcal.files.urdf import (
    UNLIMITED_M,
    load_urdf_chain,
    robot_from_chain,
    robot_to_urdf,
)
from optcal.model.kinematics import sphere_positions, stylus_directions
from optcal.model.robot import JointType, load_robot, save_robot
from optcal.model.transforms import rotation_to_rpy, rpy_matrix
from optcal.simulate import random_configurations
from tests.conftest import ALL_ROBOT_NAMES, TEST_DATA, any_robot_path

ODD_ARM = TEST_DATA / "odd_arm.urdf"


def _robot_from_urdf(path, base, tip):
    """The robot of a URDF's chain from link base to link tip, as import-urdf reads it."""
    return robot_from_chain(load_urdf_chain(path, base, tip))


def _pin_tip_positions(model, robot, q, tip="probe_tip"):
    """Tip origins (mm) of a URDF model loaded by Pinocchio, for the robot's internal q."""
    data = model.createData()
    frame = model.getFrameId(tip)
    scale = np.where(robot.revolute_mask, 1.0, 1e-3)
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk * scale)
        out.append(data.oMf[frame].translation * 1e3)
    return np.array(out)


def test_rotation_to_rpy_round_trips():

    rng = np.random.default_rng(1)
    cases = [rng.uniform(-math.pi, math.pi, 3) for _ in range(200)]
    cases += [np.array([0.3, s * math.pi / 2 + e, -1.0]) for s in (-1, 1)
              for e in (0.0, 1e-9, -1e-7)]
    for rpy in cases:
        R = rpy_matrix(rpy)
        np.testing.assert_allclose(rpy_matrix(rotation_to_rpy(R)), R, rtol=0, atol=1e-15)


@pytest.mark.parametrize("name", ALL_ROBOT_NAMES)
def test_export_loads_back_in_pinocchio(name, tmp_path):
    robot = load_robot(any_robot_path(name))
    text = robot_to_urdf(robot)
    root = ET.fromstring(text)
    joints = root.findall("joint")
    moving = [j for j in joints if j.get("type") != "fixed"]
    assert [j.get("name") for j in moving] == list(robot.joint_names)
    assert [j.get("type") for j in moving] == [j.type.value for j in robot.joints]
    assert "continuous" not in {j.get("type") for j in joints}
    links = [link.get("name") for link in root.findall("link")]
    assert links[0] == "base_link" and links[-1] == "probe_tip"
    assert joints[0].get("type") == "fixed" and joints[0].find("parent").get("link") == \
        "base_link"
    for el, j in zip(moving, robot.joints, strict=True):
        limit = el.find("limit")
        lo, hi = float(limit.get("lower")), float(limit.get("upper"))
        if j.is_revolute:
            assert (lo, hi) == j.limits  # rad
        else:
            assert (lo, hi) == pytest.approx((j.limits[0] / 1e3, j.limits[1] / 1e3), rel=1e-15)
    # both Pinocchio readers, from the string and from a file
    path = tmp_path / "r.urdf"
    path.write_text(text)
    q = random_configurations(robot, 100, np.random.default_rng(2))
    expected = sphere_positions(robot, q)
    for model in (pin.buildModelFromXML(text), pin.buildModelFromUrdf(str(path))):
        assert model.nq == robot.n_joints
        np.testing.assert_array_equal(model.lowerPositionLimit,
                                      robot.joint_limits()[0] * np.where(robot.revolute_mask,
                                                                         1, 1e-3))
        assert np.max(np.abs(_pin_tip_positions(model, robot, q) - expected)) < 1e-9
    # the probe_tip's z axis is the stylus direction
    model = pin.buildModelFromXML(text)
    data = model.createData()
    frame = model.getFrameId("probe_tip")
    scale = np.where(robot.revolute_mask, 1.0, 1e-3)
    stylus = stylus_directions(robot, q[:10])
    for k in range(10):
        pin.framesForwardKinematics(model, data, q[k] * scale)
        np.testing.assert_allclose(data.oMf[frame].rotation[:, 2], stylus[k], atol=1e-14)


def test_unlimited_prismatic_joint(tmp_path):
    robot = load_robot(any_robot_path("paper-p5r"))
    from dataclasses import replace

    free = replace(robot, joints=(replace(robot.joints[0], limits=None),) + robot.joints[1:])
    text = robot_to_urdf(free)
    limit = ET.fromstring(text).findall("joint")[1].find("limit")
    assert float(limit.get("upper")) == UNLIMITED_M
    path = tmp_path / "free.urdf"
    path.write_text(text)
    back = _robot_from_urdf(path, "base_link", "probe_tip")
    assert back.joints[0].limits is None


@pytest.mark.parametrize("name", ALL_ROBOT_NAMES)
def test_export_import_round_trip(name, tmp_path):
    robot = load_robot(any_robot_path(name))
    path = tmp_path / "r.urdf"
    path.write_text(robot_to_urdf(robot))
    back = _robot_from_urdf(path, "base_link", "probe_tip")
    assert back.joint_names == robot.joint_names
    assert [j.type for j in back.joints] == [j.type for j in robot.joints]
    np.testing.assert_allclose(back.joint_limits(), robot.joint_limits(), rtol=1e-15)
    q = random_configurations(robot, 200, np.random.default_rng(3))
    assert np.max(np.abs(sphere_positions(back, q) - sphere_positions(robot, q))) < 1e-9
    np.testing.assert_allclose(stylus_directions(back, q), stylus_directions(robot, q),
                               atol=1e-12)
    # link i is MDH frame i, so a robot comes back with its own parameters, unless it has a
    # beta where consecutive axes are not parallel (mixed_prismatic), which import never makes
    if name != "mixed_prismatic":
        assert back.parameters().tolist() == pytest.approx(robot.parameters().tolist(),
                                                           abs=1e-12)
        assert [j.beta_declared for j in back.joints] == [j.beta_declared
                                                          for j in robot.joints]
    # and through the YAML file (degrees)
    save_robot(back, tmp_path / "back.yaml")
    again = load_robot(tmp_path / "back.yaml")
    assert again == back and again.angle_unit == "deg"


def test_hand_written_urdf_with_odd_axes_and_a_gripper():
    chain = load_urdf_chain(ODD_ARM, "base_link", "probe")
    robot = _robot_from_urdf(ODD_ARM, "base_link", "probe")
    # the gripper fingers and the fixed joints are not joints of the robot
    assert robot.joint_names == ("turn", "lift", "elbow", "elbow_2", "roll", "slide", "flip")
    assert [j.type for j in robot.joints] == [JointType.REVOLUTE] * 5 + [
        JointType.PRISMATIC, JointType.REVOLUTE]
    # limits as in the URDF (prismatic m -> mm); the continuous joint gets the default
    assert robot.joints[0].limits == (-2.5, 2.5)
    assert robot.joints[5].limits == pytest.approx((-50.0, 120.0), rel=1e-15)
    assert robot.joints[4].limits == (-math.pi, math.pi)
    # beta where consecutive axes are parallel (lift, elbow) or nearly (elbow, elbow_2), d = 0
    assert [j.beta_declared for j in robot.joints] == [False, True, True, False, False, False,
                                                       False]
    assert robot.joints[1].beta == pytest.approx(0.0, abs=1e-12)
    assert abs(robot.joints[2].beta) > 1e-3
    assert robot.joints[1].d == 0.0 and robot.joints[2].d == 0.0
    # forward kinematics and stylus against Pinocchio on the URDF (the gripper moved too)
    q = random_configurations(robot, 300, np.random.default_rng(4))
    assert np.max(np.abs(sphere_positions(robot, q) - chain.positions(q))) < 1e-9
    model = chain.model
    data = model.createData()
    for k in range(20):
        qp = chain._q(q[k])
        qp[-2:] = [0.01, 0.03]  # fingers anywhere
        pin.framesForwardKinematics(model, data, qp)
        T = data.oMf[chain.base_frame].actInv(data.oMf[chain.tip_frame])
        np.testing.assert_allclose(sphere_positions(robot, q[k:k + 1])[0],
                                   T.translation * 1e3, atol=1e-9)
        np.testing.assert_allclose(stylus_directions(robot, q[k:k + 1])[0],
                                   T.rotation[:, 2], atol=1e-12)


def test_chain_from_an_intermediate_link():
    """From the shoulder link on, the first joint is not part of the robot."""
    chain = load_urdf_chain(ODD_ARM, "shoulder", "tool0")
    assert chain.names == ("lift", "elbow", "elbow_2", "roll", "slide", "flip")
    robot = _robot_from_urdf(ODD_ARM, "shoulder", "tool0")
    q = random_configurations(robot, 100, np.random.default_rng(5))
    assert np.max(np.abs(sphere_positions(robot, q) - chain.positions(q))) < 1e-9


@pytest.mark.parametrize("base, tip, words", [
    ("no_link", "probe", "no such link"),
    ("base_link", "nowhere", "no such link"),
    ("probe", "base_link", "does not hang"),
    ("left_finger", "probe", "does not hang"),
    ("tool0", "probe", "no moving joint"),
])
def test_bad_links(base, tip, words):
    with pytest.raises(DataError, match=words) as err:
        load_urdf_chain(ODD_ARM, base, tip)
    assert err.value.file == str(ODD_ARM)


def test_bad_urdf_files(tmp_path, capfd):
    with pytest.raises(DataError, match="not found"):
        load_urdf_chain(tmp_path / "none.urdf", "a", "b")
    broken = tmp_path / "broken.urdf"
    broken.write_text('<robot name="x"><link name="a"')
    with pytest.raises(DataError, match="not valid XML"):
        load_urdf_chain(broken, "a", "b")
    no_limits = tmp_path / "no_limits.urdf"
    no_limits.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute">'
                         '<parent link="a"/><child link="b"/></joint><link name="b"/></robot>')
    with pytest.raises(DataError, match="does not specify limits"):
        load_urdf_chain(no_limits, "a", "b")
    planar = tmp_path / "planar.urdf"
    planar.write_text('<robot name="x"><link name="a"/><joint name="p" type="planar">'
                      '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>'
                      '<link name="b"/></robot>')
    with pytest.raises(DataError, match="neither revolute nor prismatic"):
        load_urdf_chain(planar, "a", "b")
    assert capfd.readouterr().err == ""  # urdfdom's own messages were captured


def test_export_import_commands(cli, tmp_path):
    urdf, back = tmp_path / "ur5.urdf", tmp_path / "ur5.yaml"
    proc = cli("export-urdf", any_robot_path("ur5"), "--out", urdf)
    assert proc.returncode == 0, proc.stderr
    assert "agrees" in proc.stdout
    proc = cli("import-urdf", urdf, "--base", "base_link", "--tip", "probe_tip", "--out", back)
    assert proc.returncode == 0, proc.stderr
    assert load_robot(back).joint_names == load_robot(any_robot_path("ur5")).joint_names
    text = back.read_text()
    assert "angle: deg" in text and "d: 89.159" in text
    proc = cli("import-urdf", ODD_ARM, "--base", "base_link", "--tip", "probe", "--out",
               tmp_path / "odd.yaml")
    assert proc.returncode == 0, proc.stderr
    assert len(load_robot(tmp_path / "odd.yaml").joints) == 7


@pytest.mark.parametrize("args", [
    ("import-urdf", "{odd}", "--base", "base_link", "--tip", "gripper", "--out", "{out}"),
    ("import-urdf", "{bad}", "--base", "a", "--tip", "b", "--out", "{out}"),
    ("export-urdf", "{bad}", "--out", "{out}"),
])
def test_commands_fail_cleanly(args, cli, tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute">'
                   '<parent link="a"/><child link="b"/></joint><link name="b"/></robot>')
    out = tmp_path / "out"
    filled = [a.format(odd=ODD_ARM, bad=bad, out=out) for a in args]
    proc = cli(*filled)
    assert proc.returncode != 0
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def _random_chain_urdf(rng):
    """A random serial URDF: axes in random directions, some parallel, nearly parallel,
    colinear or intersecting with the previous one, fixed joints in between, a probe."""

    n = int(rng.integers(2, 9))
    parts = ['<robot name="random">', '<link name="base"/>']
    parent = "base"
    line = None  # the previous joint's axis (point, direction) in the parent link's frame
    for i in range(n):
        if rng.random() < 0.3:  # a fixed joint first
            f_xyz, f_rpy = rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1, 3)
            parts.append(f'<joint name="fix{i}" type="fixed"><parent link="{parent}"/>'
                         f'<child link="f{i}"/><origin xyz="{_xyz(f_xyz)}" '
                         f'rpy="{_xyz(f_rpy)}"/></joint><link name="f{i}"/>')
            parent = f"f{i}"
            if line is not None:
                R_f = rpy_matrix(f_rpy)
                line = (R_f.T @ (line[0] - f_xyz), R_f.T @ line[1])
        kind = "prismatic" if rng.random() < 0.25 else "revolute"
        style = "free" if line is None else rng.choice(
            ["free", "parallel", "nearly", "colinear", "intersecting"])
        xyz, rpy = rng.uniform(-0.3, 0.3, 3), rng.uniform(-math.pi, math.pi, 3)
        R = rpy_matrix(rpy)
        axis = rng.normal(size=3)
        if style in ("parallel", "colinear"):
            axis = R.T @ line[1]
        elif style == "nearly":
            axis = R.T @ (line[1] + 0.01 * rng.normal(size=3))
        if style in ("colinear", "intersecting"):
            xyz = line[0] + rng.uniform(-0.2, 0.2) * line[1]
        lo = rng.uniform(-2, 0)
        parts.append(f'<joint name="q{i}" type="{kind}"><parent link="{parent}"/>'
                     f'<child link="l{i}"/><origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>'
                     f'<axis xyz="{_xyz(axis)}"/><limit lower="{lo!r}" upper="{lo + 2.5!r}" '
                     f'effort="1" velocity="1"/></joint><link name="l{i}"/>')
        parent = f"l{i}"
        line = (np.zeros(3), np.asarray(axis, dtype=float) / np.linalg.norm(axis))
    parts.append(f'<joint name="probe_joint" type="fixed"><parent link="{parent}"/>'
                 f'<child link="tip"/><origin xyz="{_xyz(rng.uniform(-0.2, 0.2, 3))}" '
                 f'rpy="{_xyz(rng.uniform(-3, 3, 3))}"/></joint><link name="tip"/></robot>')
    return "".join(parts), n


def _xyz(v):
    return " ".join(repr(float(x)) for x in v)


def test_random_chains_import_exactly(tmp_path):
    rng = np.random.default_rng(21)
    worst, betas = 0.0, 0
    for trial in range(40):
        text, n = _random_chain_urdf(rng)
        path = tmp_path / f"random{trial}.urdf"
        path.write_text(text)
        chain = load_urdf_chain(path, "base", "tip")
        robot = _robot_from_urdf(path, "base", "tip")
        assert robot.n_joints == n
        q = random_configurations(robot, 50, rng)
        T = chain.tip_poses(q)
        error = np.max(np.abs(sphere_positions(robot, q) - T[:, :3, 3]))
        worst = max(worst, float(error))
        np.testing.assert_allclose(stylus_directions(robot, q), T[:, :3, 2], atol=1e-12)
        betas += sum(j.beta_declared for j in robot.joints)
    assert worst < 1e-9
    assert betas >= 10  # the generator did make parallel and nearly parallel pairs
