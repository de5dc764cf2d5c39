"""Reading the user's files: the checks made before any work, and messages that say what to
do (unknown YAML keys, another robot's data file, a file without holes, joint values in
another angle unit)."""

import pytest
import yaml

from optcal.exceptions import DataError
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from tests.conftest import PLATE_PATH, SEED_TABLE, robot_path


def _yaml_with(path, tmp_path, change):
    doc = yaml.safe_load(path.read_text())
    change(doc)
    out = tmp_path / path.name
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


@pytest.mark.parametrize("change, key, hint", [
    (lambda d: d.update(base={"xyz": [0, 0, 0], "rqy": [0, 0, 5]}), "base.rqy", "rpy"),
    (lambda d: d["joints"][1].update(limts=[-90, 90]), "joints[2].limts", "limits"),
    (lambda d: d["tool"].update(axs=[0, 0, 1]), "tool.axs", "axis"),
    (lambda d: d.update(untis={"angle": "rad"}), "untis", "units"),
    (lambda d: d["units"].update(angel="rad"), "units.angel", "angle"),
])
def test_unknown_robot_key_names_the_closest(change, key, hint, tmp_path):
    path = _yaml_with(robot_path("ur5"), tmp_path, change)
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert err.value.key == key
    assert f"key '{key}'" in str(err.value) and f"'{hint}'" in str(err.value)
    assert "column" not in str(err.value)


@pytest.mark.parametrize("change, key, hint", [
    (lambda d: d["placements"]["A"].update(rqy=[0, 0, 5]), "placements.A.rqy", "rpy"),
    (lambda d: d["probe"].update(max_tlt=30), "probe.max_tlt", "max_tilt"),
    (lambda d: d.update(hols={}), "hols", "holes"),
])
def test_unknown_plate_key_names_the_closest(change, key, hint, tmp_path):
    path = _yaml_with(PLATE_PATH, tmp_path, change)
    with pytest.raises(DataError) as err:
        load_plate(path)
    assert err.value.key == key
    assert f"key '{key}'" in str(err.value) and f"'{hint}'" in str(err.value)


def test_yaml_messages_say_key_not_column(tmp_path):
    path = _yaml_with(robot_path("ur5"), tmp_path, lambda d: d["tool"].update(xyz=[1, 2]))
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert "key 'tool.xyz'" in str(err.value) and "column" not in str(err.value)


# ------------------------------------------------------------------ data against the robot
def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n"
                                                      for r in rows))
    return path


SIX = ["j1", "j2", "j3", "j4", "j5", "j6"]


def test_a_six_axis_file_for_a_five_axis_robot_is_refused_before_any_work(cli, tmp_path):
    robot = _yaml_with(robot_path("paper-p5r"), tmp_path, lambda d: d["joints"].pop())
    data = tmp_path / "six.csv"
    data.write_text(SEED_TABLE.read_text())
    out = tmp_path / "cal.yaml"
    proc = cli("identify", robot, data, "--out", out)
    assert proc.returncode == 2 and not out.exists()
    assert len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "column 'j6'" in proc.stderr and "another robot" in proc.stderr
    assert "(5 joints: j1..j5) lacks" in proc.stderr


def test_extra_joint_columns_are_named(tmp_path):
    from optcal.files.measurements import load_measurements

    data = _csv(tmp_path / "q.csv", ["hole", "q1", "q2", "q3", "q4", "q5", "q6", "q7", "note"],
                [[1, 0, 0, 0, 0, 0, 0, 0, "ok"]])
    with pytest.raises(DataError) as err:
        load_measurements(data, load_robot(robot_path("ur5")))
    assert err.value.column == "q7" and err.value.line == 1


def test_a_five_axis_file_for_a_six_axis_robot_names_what_it_has(tmp_path):
    from optcal.files.measurements import load_measurements

    data = _csv(tmp_path / "five.csv", ["hole", *SIX[:5]], [[1, 0, 0, 0, 0, 0]])
    with pytest.raises(DataError) as err:
        load_measurements(data, load_robot(robot_path("industrial6r")))
    assert err.value.column == "j6" and "the file has j1..j5" in str(err.value)


def test_fk_keeps_rows_without_a_hole_column(cli, tmp_path):
    data = _csv(tmp_path / "targets.csv", SIX, [[50, 10, 20, 30, 40, 0], [60, 0, 0, 0, 0, 0]])
    out = tmp_path / "pos.csv"
    proc = cli("fk", robot_path("paper-p5r"), data, "--out", out)
    assert proc.returncode == 0, proc.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "j1,j2,j3,j4,j5,j6,x,y,z" and len(lines) == 3


def test_same_joint_structure_is_one_check(tmp_path):
    from optcal.exceptions import ModelError
    from optcal.model.robot import check_same_joints

    p5r, ur5 = load_robot(robot_path("paper-p5r")), load_robot(robot_path("ur5"))
    check_same_joints(ur5, ur5, "a.yaml", names=True)
    with pytest.raises(DataError) as err:
        check_same_joints(p5r, ur5, "a.yaml", "b.yaml")
    assert err.value.key == "joints" and "PRRRR" in str(err.value) and "b.yaml" in str(err)
    with pytest.raises(ModelError):
        check_same_joints(p5r, ur5)


# ------------------------------------------------------------------ the data's angle unit
@pytest.fixture(scope="module")
def touches():
    from optcal.simulate import ErrorPreset
    from tests.sim_data import simulated

    nominal = load_robot(robot_path("industrial6r"))
    plate = load_plate(PLATE_PATH)
    truth, exp, meas = simulated(nominal, plate, 21, ErrorPreset.INDUSTRIAL)
    return nominal, plate, exp, meas


def _radians_file(touches, path, joints):
    import numpy as np

    from optcal.files.measurements import measurements_frame, write_table

    nominal, _, exp, meas = touches
    frame = measurements_frame(nominal, exp.placement, exp.hole, exp.touch, meas.q)
    for name in joints:
        frame[name] = np.radians(frame[name])
    write_table(frame, path)
    return path


def test_radian_data_for_a_degree_robot_file_read_with_angle_unit(touches, tmp_path, cli):
    data = _radians_file(touches, tmp_path / "rad.csv", touches[0].joint_names)
    out = tmp_path / "cal.yaml"
    done = cli("identify", robot_path("industrial6r"), data, "--plate", PLATE_PATH,
               "--out", out)
    assert done.returncode == 2 and "look like radians" in done.stderr
    assert "--angle-unit rad" in done.stderr and "units: {angle: rad}" not in done.stderr
    done = cli("identify", robot_path("industrial6r"), data, "--plate", PLATE_PATH,
               "--out", out, "--angle-unit", "rad", "--no-leave-one-out")
    assert done.returncode == 0, done.stderr
    assert load_robot(out).angle_unit == "deg"  # the robot file keeps its own unit


def test_the_one_joint_in_radians_is_named(touches, tmp_path):
    import warnings

    from optcal.files.measurements import load_measurements
    from optcal.identify import identify

    nominal, plate, _, _ = touches
    data = _radians_file(touches, tmp_path / "j4rad.csv", ["j4"])
    meas = load_measurements(data, nominal, plate)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = identify(nominal, meas, plate, validation=False)
    assert not result.writable
    assert "joint j4 look like radians" in result.refusal


def test_fk_and_compensate_read_and_write_the_stated_unit(touches, tmp_path, cli):
    import numpy as np

    from optcal.files.measurements import measurements_frame, write_table

    nominal, _, exp, meas = touches
    deg = tmp_path / "deg.csv"
    write_table(measurements_frame(nominal, exp.placement, exp.hole, exp.touch, meas.q)[:6],
                deg)
    rad = _radians_file(touches, tmp_path / "rad.csv", nominal.joint_names)
    rad.write_text("".join(rad.read_text().splitlines(keepends=True)[:7]))
    for name, args in (("deg", (deg,)), ("rad", (rad, "--angle-unit", "rad"))):
        done = cli("fk", robot_path("industrial6r"), args[0], "--out", tmp_path / f"{name}.pos",
                   *args[1:])
        assert done.returncode == 0, done.stderr
    xyz = [np.loadtxt(tmp_path / f"{n}.pos", delimiter=",", skiprows=1, usecols=(-3, -2, -1),
                      dtype=float) for n in ("deg", "rad")]
    np.testing.assert_allclose(xyz[1], xyz[0], atol=1e-9)
    out = tmp_path / "cmd.csv"
    done = cli("compensate", robot_path("industrial6r"), robot_path("industrial6r"), rad,
               "--out", out, "--angle-unit", "rad")
    assert done.returncode == 0, done.stderr
    written = np.loadtxt(out, delimiter=",", skiprows=1, usecols=range(3, 9))
    given = np.loadtxt(rad, delimiter=",", skiprows=1, usecols=range(3, 9))
    np.testing.assert_allclose(written, given, atol=1e-9)  # the same robot: the same joints


@pytest.mark.parametrize("header, words", [
    (["placement", "X", "Y", "Z", *SIX], "name the measured point's columns ('X', 'Y', 'Z') "
     "x, y, z"),
    (["placement", "measurement_x", "measurement_std_x", "measurement_y", "measurement_std_y",
      "measurement_z", "measurement_std_z", *SIX],
     "('measurement_x', 'measurement_y', 'measurement_z') x, y, z"),
    (["placement", *SIX], "a row with x, y, z filled is a point and needs none"),
])
def test_a_file_without_holes_says_what_makes_a_point(header, words, tmp_path):
    from optcal.files.measurements import load_measurements

    rows = [["T1"] + [1.5] * (len(header) - 1)]
    data = _csv(tmp_path / "export.csv", header, rows)
    with pytest.raises(DataError) as err:
        load_measurements(data, load_robot(robot_path("industrial6r")))
    assert "missing column 'hole'" in str(err.value) and words in str(err.value)


# ------------------------------------------------------------------ settings check themselves
@pytest.mark.parametrize("kwargs, words", [
    ({"bounds": {"a2": 0.0}}, "the bound of a2 must be a finite number > 0, got 0 mm"),
    ({"bounds": {"theta2": -0.5 * 3.141592653589793 / 180}}, "got -0.5 deg"),
    ({"prior": {"d1": float("nan")}}, "the prior 1-sigma of d1"),
    ({"huber_k": -1.0}, "huber_k must be a finite number > 0"),
    ({"max_iter": 0}, "max_iter must be an integer >= 1"),
    ({"seed": -1}, "the seed must be an integer >= 0"),
    ({"method": "fast"}, "method must be one of"),
    ({"prior_class": "tight"}, "unknown prior class"),
])
def test_identify_options_refuse_what_the_command_line_refuses(kwargs, words):
    from optcal.exceptions import ModelError
    from optcal.identify.options import IdentifyOptions

    with pytest.raises(ModelError) as err:
        IdentifyOptions(**kwargs)
    assert words in str(err.value)


def test_identify_cli_shows_the_options_message(cli, tmp_path):
    data = tmp_path / "data.csv"
    data.write_text(SEED_TABLE.read_text())
    done = cli("identify", robot_path("paper-p5r"), data, "--out", tmp_path / "c.yaml",
               "--bound", "theta2=-0.5")
    assert done.returncode == 2
    assert "the bound of theta2 must be a finite number > 0, got -0.5 deg" in done.stderr


@pytest.mark.parametrize("kwargs, words", [
    ({"seat_noise_mm": -0.01}, "the seat noise (mm) must be a finite number >= 0"),
    ({"joint_noise": float("inf")}, "the joint noise must be a finite number >= 0"),
    ({"error_scale": -1.0}, "the error scale must be"),
    ({"joint_decimals": 13}, "the joint decimals must be a whole number 0..12"),
    ({"preset": "huge"}, "the error preset must be one of"),
    ({"eval_count": 2}, "eval_count"),
])
def test_study_settings_refuse_what_the_command_line_refuses(kwargs, words):
    from optcal.exceptions import OptcalError
    from optcal.study import StudySettings

    with pytest.raises(OptcalError) as err:
        StudySettings(**kwargs)
    assert words in str(err.value)


def test_study_cli_shows_the_settings_message(cli, tmp_path):
    done = cli("study", robot_path("ur5"), PLATE_PATH, tmp_path / "missing.csv",
               "--seat-noise", "-1", "--workers", "1")
    assert done.returncode == 2
    assert "the seat noise (mm) must be a finite number >= 0, got -1.0" in done.stderr


@pytest.mark.parametrize("kwargs, words", [
    ({"orientation_weight": -1.0}, "the orientation weight must be a finite number >= 0"),
    ({"spin_weight": float("nan")}, "the spin weight"),
    ({"max_iter": 0}, "max_iter must be an integer >= 1"),
])
def test_compensation_settings_check_themselves(kwargs, words, cli, tmp_path):
    from optcal.compensate import CompensationSettings
    from optcal.exceptions import ModelError

    with pytest.raises(ModelError) as err:
        CompensationSettings(**kwargs)
    assert words in str(err.value)
    if "orientation_weight" in kwargs:
        targets = tmp_path / "t.csv"
        targets.write_text(SEED_TABLE.read_text())
        done = cli("compensate", robot_path("paper-p5r"), robot_path("paper-p5r"), targets,
                   "--out", tmp_path / "o.csv", "--orientation-weight", "-1")
        assert done.returncode == 2 and words in done.stderr


def test_real_tracker_rows_in_radians_for_a_robot_file_in_degrees(cli, tmp_path):
    """IPA's UR10 (datasets/ipa_ur10, Series B): joints recorded in radians, the robot file
    in degrees; the raw export gets the point hint, the converted file the unit advice."""
    import csv

    from tests.conftest import REPO

    folder = REPO / "datasets" / "ipa_ur10"
    raw = folder / "Series_B" / "measurements_joint_configurations.csv"
    done = cli("identify", folder / "ur10.yaml", raw, "--out", tmp_path / "c.yaml")
    assert done.returncode == 2
    assert "or 'measurement_x', 'measurement_y', 'measurement_z') x, y, z" in done.stderr
    rows = list(csv.reader(raw.open(), delimiter=";"))
    joints = [c for c in rows[0] if c.endswith("_joint")]
    data = tmp_path / "b.csv"
    with data.open("w") as fh:  # 200 rows, as the shop floor writes them (';', decimal commas)
        fh.write(";".join(["placement", "x", "y", "z", *joints]) + "\n")
        for row in rows[1:201]:
            cell = dict(zip(rows[0], row, strict=True))
            fh.write(";".join(["B", *(cell[f"measurement_{a}"] for a in "xyz"),
                               *(cell[j] for j in joints)]) + "\n")
    done = cli("fk", folder / "ur10.yaml", data, "--out", tmp_path / "fk.csv")
    assert done.returncode == 0 and "--angle-unit rad reads them so" in done.stderr
    done = cli("identify", folder / "ur10.yaml", data, "--out", tmp_path / "c.yaml")
    assert done.returncode == 2 and "--angle-unit rad" in done.stderr
    done = cli("identify", folder / "ur10.yaml", data, "--out", tmp_path / "c.yaml",
               "--angle-unit", "rad")
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("command", ["fk", "identify", "compensate", "evaluate", "simulate",
                                     "program", "study"])
def test_every_command_that_reads_joints_refuses_another_robots_file(command, cli, tmp_path):
    """A 7-joint file for the 6-joint industrial6r: the one check, before any work, the same
    one-line error from every command that reads joint values."""
    rows = [["A", hole, touch, 10, -20, 30, 5, 40, 0, 7] for hole in range(1, 7)
            for touch in (1, 2)]
    data = _csv(tmp_path / "seven.csv", ["placement", "hole", "touch", *SIX, "j7"], rows)
    robot, out = robot_path("industrial6r"), tmp_path / "out"
    args = {"fk": (robot, data, "--out", out),
            "identify": (robot, data, "--out", out),
            "compensate": (robot, robot, data, "--out", out),
            "evaluate": (robot, robot, robot, "--data", data, "--json", out),
            "simulate": (robot, PLATE_PATH, "--plan", data, "--out", out, "--truth",
                         tmp_path / "t.yaml"),
            "program": (data, robot, "--format", "krl", "--out", out),
            "study": (robot, PLATE_PATH, data, "--trials", "1", "--workers", "1",
                      "--json", out)}[command]
    done = cli(command, *args)
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert "column 'j7': a joint column that the robot 'industrial6r'" in done.stderr
    assert not out.exists()


def test_an_unknown_key_with_a_line_break_is_one_line(tmp_path):
    path = _yaml_with(robot_path("ur5"), tmp_path, lambda d: d["units"].update({"\n\n": None}))
    with pytest.raises(DataError) as err:
        load_robot(path)
    assert "\n" not in str(err.value) and "units.'\\n\\n'" in str(err.value)
