"""optcal program: the plan as a URScript, KRL or RAPID program, read back exactly."""

from __future__ import annotations

import re

import numpy as np
import pytest

from optcal.exceptions import ModelError, PlanningError
from optcal.files.measurements import load_measurements
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.programs import Language, dialect_for, read_program
from optcal.programs.common import TargetKind
from optcal.programs.touches import touch_program
from tests.conftest import any_robot_path, robot_path
from tests.program_data import small_plan

CASES = [("ur5", Language.URSCRIPT, ".script"), ("industrial6r", Language.KRL, ".src"),
         ("industrial6r", Language.RAPID, ".mod"), ("ur5", Language.KRL, ".src")]


@pytest.mark.parametrize("name, language, suffix", CASES)
def test_every_target_reads_back_as_the_plan(tmp_path, cli, name, language, suffix):
    robot = load_robot(robot_path(name))
    plan_path = small_plan(name)
    out = tmp_path / f"touches{suffix}"
    done = cli("program", plan_path, robot_path(name), "--format", language.value,
               "--out", out)
    assert done.returncode == 0, done.stderr
    plan = load_measurements(plan_path, robot)
    program = read_program(out)
    dialect = dialect_for(language)
    assert all(t.kind is TargetKind.JOINT for t in program.targets)
    q = np.array([dialect.joints(t) for t in program.targets])
    assert len(q) == 3 * len(plan)
    approach, touch, back = q[0::3], q[1::3], q[2::3]
    assert np.degrees(np.abs(touch - plan.q)).max() < 1e-6
    assert np.array_equal(approach, back)
    # the approach: 20 mm back along the stylus, the same flange orientation
    model, p = model_for(robot), robot.parameters()
    T_touch, T_app = model.pose(touch, p), model.pose(approach, p)
    stylus = T_touch[:, :3, :3] @ robot.tool_axis_unit()
    expected = model.position(touch, p) - 20.0 * stylus
    assert np.linalg.norm(model.position(approach, p) - expected, axis=1).max() < 0.05
    assert np.abs(T_app[:, :3, :3] - T_touch[:, :3, :3]).max() < 1e-6
    lo, hi = robot.joint_limits()
    assert np.all((approach >= lo) & (approach <= hi))
    # comments name the placement, hole and touch of each
    text = out.read_text()
    for k in (0, len(plan) - 1):
        assert f"placement {plan.placement[k]}, hole {plan.hole[k]}, touch" in text
        assert f"(plan line {plan.lines[k]})" in text


def test_only_the_joint_targets_are_numeric_lists_of_six(tmp_path):
    robot = load_robot(robot_path("industrial6r"))
    plan = load_measurements(small_plan("industrial6r"), robot)
    for language in Language:
        text = touch_program(robot, plan, language, str(tmp_path / "x"))
        lists = re.findall(r"[\[{]([^\[\]{}]*)[\]}]", text)
        six = [li for li in lists if len(li.split(",")) == 6]
        expected = {Language.URSCRIPT: 3, Language.KRL: 3, Language.RAPID: 6}[language]
        assert len(six) == expected * len(plan)  # RAPID: plus its unused external axes
        assert len(read_program_text(text, language)) == 3 * len(plan)


def read_program_text(text, language):
    from optcal.programs import parse_program

    return parse_program(text, language)


def test_the_program_skeletons():
    robot = load_robot(robot_path("industrial6r"))
    plan = load_measurements(small_plan("industrial6r"), robot)
    ur = touch_program(robot, plan, Language.URSCRIPT, "cell_1.script")
    assert ur.splitlines()[4] == "def cell_1():" and ur.rstrip().endswith("end")
    assert ur.count("popup(") == len(plan) and "blocking=True" in ur
    krl = touch_program(robot, plan, Language.KRL, "9touch.src")
    assert "DEF p_9touch( )\r\n" in krl and krl.count("HALT") == len(plan)
    assert "$VEL_AXIS[I]=PERCENT" in krl and krl.count("\r\n") == krl.count("\n")
    rapid = touch_program(robot, plan, Language.RAPID, "Touches.mod")
    assert rapid.startswith("MODULE Touches\n") and rapid.rstrip().endswith("ENDMODULE")
    assert rapid.count("Stop;") == len(plan) and "PROC main()" in rapid
    assert all(len(line) < 90 for line in rapid.splitlines() if "TPWrite" in line)


def test_unreachable_approach_names_the_touch(tmp_path):
    robot = load_robot(robot_path("industrial6r"))
    plan = load_measurements(small_plan("industrial6r"), robot)
    with pytest.raises(PlanningError) as err:
        touch_program(robot, plan, Language.KRL, "x.src", approach_mm=2000.0)
    message = str(err.value)
    assert message.startswith(f"hole {plan.hole[0]}: placement {plan.placement[0]}, touch 1 "
                              f"(plan line {plan.lines[0]})")
    assert "not reachable within the joint limits" in message


@pytest.mark.parametrize("name", ["paper-p5r", "seven_axis"])
def test_robots_the_languages_cannot_drive(cli, tmp_path, name):
    robot = load_robot(any_robot_path(name))
    with pytest.raises(ModelError, match="drives 6 revolute joints"):
        dialect_for(Language.RAPID).check_robot(robot)
    plan = tmp_path / "plan.csv"
    names = ",".join(robot.joint_names)
    plan.write_text(f"placement,hole,touch,{names}\nA,1,1,{','.join(['1'] * robot.n_joints)}\n")
    out = tmp_path / "p.script"
    done = cli("program", plan, any_robot_path(name), "--format", "urscript", "--out", out)
    assert done.returncode == 2 and not out.exists()
    assert len(done.stderr.strip().splitlines()) == 1
    assert "drives 6 revolute joints" in done.stderr


def test_cli_errors_are_one_line(cli, tmp_path):
    out = tmp_path / "p.mod"
    done = cli("program", small_plan("industrial6r"), robot_path("industrial6r"), "--format",
               "rapid", "--out", out, "--approach", "1500")
    assert done.returncode == 2 and not out.exists()
    assert len(done.stderr.strip().splitlines()) == 1 and "plan line 2" in done.stderr


def test_approach_configurations_for_a_planner():
    from optcal.programs.touches import approach_configurations

    robot = load_robot(robot_path("ur5"))
    q = load_measurements(small_plan("ur5"), robot).q
    near = approach_configurations(robot, q, 20.0)
    assert near.reachable.all() and near.position_error_mm.max() < 1e-6
    assert near.swing_deg.max() < 20
    far = approach_configurations(robot, q[:5], 3000.0)  # beyond the UR5's reach
    assert not far.reachable.any() and far.position_error_mm.min() > 100
