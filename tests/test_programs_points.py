"""optcal program on a point plan (``optcal plan --points``): a joint move to each planned
configuration and a stop to measure, in URScript, KRL and RAPID, read back exactly."""

from __future__ import annotations

import re

import numpy as np
import pytest

from optcal.files.measurements import load_measurements
from optcal.model.robot import load_robot
from optcal.programs import Language, dialect_for, parse_program, read_program
from optcal.programs.common import TargetKind
from optcal.programs.points import is_point_plan, point_program
from tests.conftest import any_robot_path, robot_path, run_cli

CASES = [("ur5", Language.URSCRIPT, ".script"), ("industrial6r", Language.KRL, ".src"),
         ("industrial6r", Language.RAPID, ".mod")]
STOPS = {Language.URSCRIPT: "popup(", Language.KRL: "HALT", Language.RAPID: "Stop;"}


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict:
    """A point plan per robot from ``optcal plan --points 4 --setups 2``."""
    d = tmp_path_factory.mktemp("point_plans")
    out = {}
    for name in ("ur5", "industrial6r"):
        plan = d / f"{name}.csv"
        done = run_cli("plan", robot_path(name), "--points", "4", "--setups", "2",
                       "--random-plans", "2", "--out", plan)
        assert done.returncode == 0, done.stderr
        out[name] = plan
    return out


@pytest.mark.parametrize("name, language, suffix", CASES)
def test_every_point_is_a_joint_move_and_a_stop(plans, tmp_path, cli, name, language,
                                                suffix):
    robot = load_robot(robot_path(name))
    plan_path = plans[name]
    out = tmp_path / f"points{suffix}"
    done = cli("program", plan_path, robot_path(name), "--format", language.value,
               "--out", out)
    assert done.returncode == 0, done.stderr
    assert "8 planned points, 8 joint moves" in done.stdout
    plan = load_measurements(plan_path, robot, hole_required=False)
    assert is_point_plan(plan) and "hole" not in plan.table.columns
    program = read_program(out)
    dialect = dialect_for(language)
    assert all(t.kind is TargetKind.JOINT for t in program.targets)
    q = np.array([dialect.joints(t) for t in program.targets])
    assert q.shape == plan.q.shape  # one move per point, in the plan's order
    assert np.degrees(np.abs(q - plan.q)).max() < 1e-9
    text = out.read_text()
    # a stop per point, and one before each set-up
    assert text.count(STOPS[language]) == len(plan) + 2
    for k in range(len(plan)):
        setup, point = plan.placement[k], int(plan.touch[k])
        assert f"easure point {point} of set-up {setup}" in text
        assert f"Set-up {setup}, point {point} (plan line {plan.lines[k]})" in text
    assert "et up the instrument for set-up T1" in text
    assert "et up the instrument for set-up T2" in text


def test_only_the_joint_targets_are_numeric_lists_of_six(plans, tmp_path):
    robot = load_robot(robot_path("industrial6r"))
    plan = load_measurements(plans["industrial6r"], robot, hole_required=False)
    for language in Language:
        text = point_program(robot, plan, language, str(tmp_path / "x"))
        lists = re.findall(r"[\[{]([^\[\]{}]*)[\]}]", text)
        six = [li for li in lists if len(li.split(",")) == 6]
        expected = {Language.URSCRIPT: 1, Language.KRL: 1, Language.RAPID: 2}[language]
        assert len(six) == expected * len(plan)  # RAPID: plus its unused external axes
        assert len(parse_program(text, language)) == len(plan)


def test_the_program_skeletons(plans):
    robot = load_robot(robot_path("industrial6r"))
    plan = load_measurements(plans["industrial6r"], robot, hole_required=False)
    ur = point_program(robot, plan, Language.URSCRIPT, "cell_1.script")
    assert "def cell_1():" in ur and ur.rstrip().endswith("end")
    assert "blocking=True" in ur and "approach" not in ur.split("def ")[1]
    krl = point_program(robot, plan, Language.KRL, "9points.src")
    assert "DEF p_9points( )\r\n" in krl and krl.count("\r\n") == krl.count("\n")
    assert "$VEL_AXIS[I]=PERCENT" in krl
    rapid = point_program(robot, plan, Language.RAPID, "Points.mod")
    assert rapid.startswith("MODULE Points\n") and rapid.rstrip().endswith("ENDMODULE")
    assert all(len(line) < 90 for line in rapid.splitlines() if "TPWrite" in line)


def test_approach_is_noted_and_touch_plans_are_unchanged(plans, tmp_path, cli):
    out = tmp_path / "p.script"
    done = cli("program", plans["ur5"], robot_path("ur5"), "--format", "urscript",
               "--out", out, "--approach", "30")
    assert done.returncode == 0, done.stderr
    assert "--approach is not used" in done.stdout
    touches = tmp_path / "touches.csv"
    touches.write_text(plans["ur5"].read_text().replace("placement,touch",
                                                         "placement,hole,touch", 1)
                       .replace("\nT1,", "\nT1,,"), encoding="utf-8")
    done = cli("program", touches, robot_path("ur5"), "--format", "urscript", "--out", out)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1


def test_a_robot_the_languages_cannot_drive(cli, tmp_path):
    robot = load_robot(any_robot_path("paper-p5r"))
    plan = tmp_path / "plan.csv"
    plan.write_text(f"placement,touch,{','.join(robot.joint_names)}\n"
                    f"T1,1,{','.join(['1'] * robot.n_joints)}\n")
    out = tmp_path / "p.mod"
    done = cli("program", plan, any_robot_path("paper-p5r"), "--format", "rapid", "--out", out)
    assert done.returncode == 2 and not out.exists()
    assert len(done.stderr.strip().splitlines()) == 1
    assert "drives 6 revolute joints" in done.stderr
