"""optcal program on plans with face touches: face rows approach along the face's normal
and ask to rest the probe on the face; hole rows are as before."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from optcal.exceptions import PlanningError
from optcal.files.measurements import load_measurements
from optcal.files.plate import Face, load_plate
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.programs import Language, dialect_for, read_program
from optcal.programs.touches import touch_program
from planning.plan import make_plan
from tests.conftest import PLATE_PATH, robot_path

CASES = [("ur5", Language.URSCRIPT, ".script"), ("industrial6r", Language.KRL, ".src"),
         ("industrial6r", Language.RAPID, ".mod")]
STEP = {Language.URSCRIPT: 'popup("Rest the probe on the face top and record the joints: '
                           'placement {p}, face top, touch {t}"',
        Language.KRL: "HALT ; rest the probe on the face top and record the joints: "
                      "placement {p}, face top, touch {t}",
        Language.RAPID: 'TPWrite "Rest the probe on the face top: placement {p}, face top, '
                        'touch {t}"'}


def top_plate():
    return replace(load_plate(PLATE_PATH), faces={"top": Face("top", (0, 0, 0), (0, 0, 1))})


@functools.lru_cache(maxsize=4)
def face_plan_text(name: str) -> str:
    """A plan of the bundled plate with its top face: the planner's hole touches and
    (whatever the design chose) three face candidates of each placement, written by the
    planner's plan file writer."""
    robot = load_robot(robot_path(name))
    res = make_plan(robot, top_plate(), touches=2, candidates=20, seed=3, random_plans=1,
                    operator_plans=1)
    fc = res.face_candidates
    chosen = np.concatenate([np.flatnonzero(fc.placement == pl)[:3]
                             for pl in res.plate.placements])
    return replace(res, face_selection=chosen).csv_text()


def face_plan(tmp_path, name: str):
    path = tmp_path / f"plan_{name}.csv"
    path.write_text(face_plan_text(name))
    return path


@pytest.mark.parametrize("name, language, suffix", CASES)
def test_face_rows_approach_along_the_normal(tmp_path, cli, name, language, suffix):
    robot = load_robot(robot_path(name))
    plan_path = face_plan(tmp_path, name)
    out = tmp_path / f"touches{suffix}"
    done = cli("program", plan_path, robot_path(name), "--format", language.value,
               "--out", out, "--approach", "15")
    assert done.returncode == 0, done.stderr
    plan = load_measurements(plan_path, robot)
    plane = plan.plane
    assert (plane == "top").sum() == 6 and (plane == "").sum() >= 12
    dialect = dialect_for(language)
    q = np.array([dialect.joints(t) for t in read_program(out).targets])
    assert len(q) == 3 * len(plan)
    approach, touch, back = q[0::3], q[1::3], q[2::3]
    assert np.degrees(np.abs(touch - plan.q)).max() < 1e-6
    assert np.array_equal(approach, back)
    model, p = model_for(robot), robot.parameters()
    T_touch, T_app = model.pose(touch, p), model.pose(approach, p)
    stylus = T_touch[:, :3, :3] @ robot.tool_axis_unit()
    plate = top_plate()
    normal = np.array([plate.face_plane_world("top", pl)[0] if f else np.full(3, np.nan)
                       for pl, f in zip(plan.placement, plane, strict=True)])
    face = plane != ""
    expected = model.position(touch, p) - 15.0 * stylus
    expected[face] = model.position(touch[face], p) + 15.0 * normal[face]
    assert np.linalg.norm(model.position(approach, p) - expected, axis=1).max() < 0.05
    assert np.abs(T_app[:, :3, :3] - T_touch[:, :3, :3]).max() < 1e-6
    text = out.read_text()
    for k in np.flatnonzero(face):
        assert STEP[language].format(p=plan.placement[k], t=int(plan.touch[k])) in text
    assert text.count("face top") == 3 * 6  # the comment, the step and its title
    hole = int(np.flatnonzero(~face)[0])
    assert f"placement {plan.placement[hole]}, hole {plan.hole[hole]}, touch" in text
    if language is Language.RAPID:
        assert all(len(line) < 90 for line in text.splitlines() if "TPWrite" in line)


def test_a_face_row_without_its_normal_names_the_line(tmp_path):
    robot = load_robot(robot_path("industrial6r"))
    lines = face_plan(tmp_path, "industrial6r").read_text().splitlines()
    header = lines[0].split(",")
    k = next(i for i, line in enumerate(lines[1:], 2) if line.split(",")[2] == "top")
    cells = lines[k - 1].split(",")
    cells[header.index("normal_z")] = ""
    lines[k - 1] = ",".join(cells)
    path = tmp_path / "broken.csv"
    path.write_text("\n".join(lines) + "\n")
    plan = load_measurements(path, robot)
    with pytest.raises(PlanningError, match=f"line {k}: the face touch of 'top' needs"):
        touch_program(robot, plan, Language.KRL, "x.src")
