"""Robot files: exact round trips, units, any number of joints, and every kind of bad input."""

import math

import numpy as np
import pytest
import yaml

from optcal.exceptions import DataError, ModelError
from optcal.model.robot import JointType, load_robot, robot_from_dict, robot_to_yaml, save_robot
from tests.conftest import ALL_ROBOT_NAMES, any_robot_path


@pytest.mark.parametrize("name", ALL_ROBOT_NAMES)
def test_round_trip_is_exact(name, tmp_path):
    robot = load_robot(any_robot_path(name))
    out = tmp_path / "robot.yaml"
    save_robot(robot, out)
    again = load_robot(out)
    assert again == robot
    assert again.parameters().tobytes() == robot.parameters().tobytes()
    assert again.joint_limits()[0].tobytes() == robot.joint_limits()[0].tobytes()
    # and writing it again gives the same text
    assert robot_to_yaml(again) == out.read_text()


def _random_doc(rng, n, unit):
    span = 180.0 if unit == "deg" else math.pi
    joints = []
    for i in range(n):
        kind = "prismatic" if rng.random() < 0.3 else "revolute"
        row = {"name": f"q{i + 1}x", "type": kind}
        for key in ("alpha", "theta", "beta"):
            row[key] = float(np.round(rng.uniform(-span, span), int(rng.integers(0, 17))))
        for key in ("a", "d"):
            row[key] = float(rng.uniform(-500, 500))
        lo = float(rng.uniform(-span, 0)) if kind == "revolute" else float(rng.uniform(-500, 0))
        row["limits"] = [lo, lo + float(rng.uniform(1, 300))]
        joints.append(row)
    return {"name": "random", "units": {"length": "mm", "angle": unit}, "joints": joints,
            "tool": {"xyz": rng.uniform(-100, 100, 3).tolist(),
                     "axis": rng.uniform(-1, 1, 3).tolist()},
            "base": {"xyz": rng.uniform(-100, 100, 3).tolist(),
                     "rpy": rng.uniform(-span, span, 3).tolist()}}


@pytest.mark.parametrize("unit", ["deg", "rad"])
def test_random_robots_round_trip_exactly(unit, tmp_path):
    """Angles read in degrees and written back must give the same doubles (a naive
    rad -> deg conversion changes about 5 % of them by an ulp)."""
    rng = np.random.default_rng(3)
    for trial in range(40):
        doc = _random_doc(rng, int(rng.integers(1, 9)), unit)
        robot = robot_from_dict(doc, "random.yaml")
        out = tmp_path / f"r{trial}.yaml"
        save_robot(robot, out)
        again = load_robot(out)
        assert again == robot
        assert again.parameters().tobytes() == robot.parameters().tobytes()
        # the file values come back (to the ulp: two doubles in degrees can give one in rad;
        # the shorter text is written)
        written = yaml.safe_load(out.read_text())
        for row_in, row_out in zip(doc["joints"], written["joints"], strict=True):
            for key in ("alpha", "a", "theta", "d", "beta"):
                assert row_out[key] == pytest.approx(row_in[key], rel=1e-15, abs=1e-300)
                if len(repr(row_in[key])) <= 8:
                    assert row_out[key] == row_in[key]


def test_degrees_and_radians_files_mean_the_same(tmp_path):
    deg = load_robot(any_robot_path("industrial6r"))
    doc = yaml.safe_load(robot_to_yaml(deg))
    doc["units"]["angle"] = "rad"
    for row in doc["joints"]:
        for key in ("alpha", "theta", "beta"):
            if key in row:
                row[key] = math.radians(row[key])
        row["limits"] = [math.radians(v) for v in row["limits"]]
    rad = robot_from_dict(doc, "rad.yaml")
    assert rad.angle_unit == "rad"
    np.testing.assert_allclose(rad.parameters(), deg.parameters(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(rad.joint_limits(), deg.joint_limits(), rtol=0, atol=1e-15)
    # joint values in file units: deg for the deg file, rad for the rad file
    q = np.array([[90.0, 0, 0, 0, 0, 180.0]])
    np.testing.assert_allclose(deg.to_internal(q), [[math.pi / 2, 0, 0, 0, 0, math.pi]])
    np.testing.assert_allclose(rad.to_internal(q), q)
    np.testing.assert_allclose(deg.to_file_units(deg.to_internal(q)), q)


def test_seven_axes_and_mixed_joints():
    seven = load_robot(any_robot_path("seven_axis"))
    assert seven.n_joints == 7
    assert seven.parameters().size == 5 * 7 + 9
    mixed = load_robot(any_robot_path("mixed_prismatic"))
    assert [j.type for j in mixed.joints][2] is JointType.PRISMATIC
    assert mixed.has_prismatic and not seven.has_prismatic
    lo, hi = mixed.joint_limits()
    assert (lo[2], hi[2]) == (-50.0, 400.0)  # prismatic limits in mm, unscaled
    np.testing.assert_array_equal(mixed.joint_scale(), [1, 1, 1, 1, 1, 1])
    assert mixed.base_rpy == (0.1, -0.2, 0.3)


def test_defaults():
    doc = {"joints": [{"type": "revolute", "alpha": 0, "a": 0, "theta": 0, "d": 0},
                      {"type": "prismatic", "alpha": 0, "a": 0, "theta": 0, "d": 0}],
           "tool": {"xyz": [0, 0, 10]}}
    robot = robot_from_dict(doc, "my_robot.yaml")
    assert robot.name == "my_robot"
    assert robot.joint_names == ("j1", "j2")
    assert robot.joints[0].limits == (-math.pi, math.pi)
    assert robot.joints[1].limits is None
    assert robot.joints[0].beta == 0.0 and not robot.joints[0].beta_declared
    assert robot.tool_axis == (0.0, 0.0, 1.0)
    assert robot.base_xyz == (0.0, 0.0, 0.0) and robot.base_rpy == (0.0, 0.0, 0.0)


def test_parameters_round_trip(industrial):
    p = industrial.parameters()
    q = p + np.arange(p.size) * 1e-3
    assert np.array_equal(industrial.with_parameters(q).parameters(), q)
    short = industrial.with_parameters(q[:-6])
    assert np.array_equal(short.parameters(include_base=False), q[:-6])
    with pytest.raises(ModelError):
        industrial.with_parameters(q[:-1])


def test_calibration_block_is_kept_but_ignored(tmp_path):
    robot = load_robot(any_robot_path("ur5"))
    save_robot(robot, tmp_path / "c.yaml", calibration={"dataset": "x.csv", "rms_mm": 0.01})
    again = load_robot(tmp_path / "c.yaml")
    assert again == robot
    assert again.calibration == {"dataset": "x.csv", "rms_mm": 0.01}


GOOD = {"name": "g", "joints": [{"name": "j1", "type": "revolute", "alpha": 0, "a": 0,
                                  "theta": 0, "d": 0}], "tool": {"xyz": [0, 0, 1]}}


def _with(path, value):
    """GOOD with the entry at ``path`` (tuple of keys) replaced (or removed if value is ...)."""
    import copy

    doc = copy.deepcopy(GOOD)
    target = doc
    for key in path[:-1]:
        target = target[key]
    if value is Ellipsis:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return yaml.safe_dump(doc)


BAD_TEXTS = {
    "empty": ("", None),
    "blank": ("   \n\n", None),
    "not yaml": ("joints: [a, b\n  tool: {", None),
    "not a mapping": ("- 1\n- 2\n", None),
    "no joints key": (_with(("joints",), ...), "joints"),
    "empty joints": (_with(("joints",), []), "joints"),
    "joints not a list": (_with(("joints",), "j1"), "joints"),
    "joint not a mapping": (_with(("joints",), [5]), "joints[1]"),
    "unknown type": (_with(("joints", 0, "type"), "helical"), "joints[1].type"),
    "missing type": (_with(("joints", 0, "type"), ...), "joints[1].type"),
    "non-numeric alpha": (_with(("joints", 0, "alpha"), "ninety"), "joints[1].alpha"),
    "list as d": (_with(("joints", 0, "d"), [1, 2]), "joints[1].d"),
    "boolean a": (_with(("joints", 0, "a"), True), "joints[1].a"),
    "nan theta": (_with(("joints", 0, "theta"), float("nan")), "joints[1].theta"),
    "missing a": (_with(("joints", 0, "a"), ...), "joints[1].a"),
    "missing d": (_with(("joints", 0, "d"), ...), "joints[1].d"),
    "bad limits": (_with(("joints", 0, "limits"), [10, -10]), "joints[1].limits"),
    "short limits": (_with(("joints", 0, "limits"), [10]), "joints[1].limits"),
    "no tool": (_with(("tool",), ...), "tool"),
    "no tool xyz": (_with(("tool", "xyz"), ...), "tool.xyz"),
    "short tool xyz": (_with(("tool", "xyz"), [1, 2]), "tool.xyz"),
    "text in tool xyz": (_with(("tool", "xyz"), [1, "x", 2]), "tool.xyz[1]"),
    "zero tool axis": (_with(("tool", "axis"), [0, 0, 0]), "tool.axis"),
    "bad base rpy": (_with(("base",), {"rpy": [0, 0]}), "base.rpy"),
    "base not a mapping": (_with(("base",), [0, 0, 0]), "base"),
    "inch": (_with(("units",), {"length": "inch"}), "units.length"),
    "gradians": (_with(("units",), {"angle": "grad"}), "units.angle"),
}


@pytest.mark.parametrize("case", list(BAD_TEXTS))
def test_bad_robot_files_name_file_and_key(case, tmp_path):
    text, key = BAD_TEXTS[case]
    path = tmp_path / "bad_robot.yaml"
    path.write_text(text)
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert err.value.file == str(path)
    assert str(path) in str(err.value)
    assert err.value.key == key
    if key is not None:
        assert f"'{key}'" in str(err.value)
    assert "\n" not in str(err.value)


def test_duplicated_joint_name(tmp_path):
    doc = dict(GOOD, joints=GOOD["joints"] * 2)
    path = tmp_path / "dup.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(DataError, match="duplicated joint name") as err:
        load_robot(path)
    assert err.value.key == "joints[2].name"


def test_missing_and_unreadable_robot_files(tmp_path):
    with pytest.raises(DataError, match="not found") as err:
        load_robot(tmp_path / "nope.yaml")
    assert err.value.file == str(tmp_path / "nope.yaml")
    with pytest.raises(DataError, match="not found"):
        load_robot(tmp_path)  # a folder
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(DataError, match="cannot read"):
        load_robot(binary)


def test_yaml_error_gives_the_line(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("name: x\njoints:\n  - {name: j1, type: revolute\n")
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert err.value.line is not None and err.value.line >= 3
