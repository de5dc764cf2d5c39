"""``optcal plan --points N --cover DATA.csv``: configurations planned beyond where data
already measured reach, on IPA's real UR10 series C (shoulder_pan -302 to -180 deg in its
first 300 rows, elbow and wrist on one branch only)."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from optcal.files.measurements import load_measurements
from optcal.identify.crossval import coverage, outside
from optcal.model.robot import load_robot
from optcal.simulate import random_configurations
from planning.points import plan_points
from tests.conftest import PLATE_PATH, REPO, robot_path, run_cli

IPA = REPO / "datasets" / "ipa_ur10"
IPA_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
ROWS = 300


def ipa_series_c(path, rows: int = ROWS) -> None:
    """The first ``rows`` of IPA's series C as a measurement file: one tracker set-up T1,
    points in mm, joints in degrees (the robot file's unit)."""
    raw = pd.read_csv(IPA / "Series_C" / "measurements_random_poses.csv", sep=";",
                      decimal=",").iloc[:rows]
    frame = pd.DataFrame({"placement": "T1", "x": raw["measurement_x"],
                          "y": raw["measurement_y"], "z": raw["measurement_z"]})
    for joint in IPA_JOINTS:
        frame[joint] = np.degrees(raw[joint])
    frame.to_csv(path, index=False)


def narrowed_robot(path, q: np.ndarray, widen_deg: float = 5.0):
    """The UR10 file with every joint's limits at the range of q (N, 6) rad widened by
    ``widen_deg``: candidates drawn inside the limits then often lie inside q's coverage."""
    text = (IPA / "ur10.yaml").read_text()
    for j, name in enumerate(IPA_JOINTS):
        lo = np.degrees(q[:, j].min()) - widen_deg
        hi = np.degrees(q[:, j].max()) + widen_deg
        text, n = re.subn(rf"(name: {name},.*?limits: )\[-360.0, 360.0\]",
                          lambda m, lo=lo, hi=hi: f"{m.group(1)}[{lo:.3f}, {hi:.3f}]", text)
        assert n == 1
    path.write_text(text)
    return load_robot(path)


@pytest.fixture(scope="module")
def series_c(tmp_path_factory):
    """(folder, the data file, the UR10, C's joint readings rad)."""
    folder = tmp_path_factory.mktemp("cover")
    ipa_series_c(folder / "c.csv")
    robot = load_robot(IPA / "ur10.yaml")
    q = load_measurements(folder / "c.csv", robot, None, hole_required=False).q
    return folder, folder / "c.csv", robot, q


def test_series_c_reaches_what_its_readme_says(series_c):
    _, _, robot, q = series_c
    cover = coverage(robot, q)
    pan = cover["joint_ranges"][0]
    assert pan["joint"] == "shoulder_pan_joint" and cover["rows"] == ROWS
    assert -310 < pan["min"] < pan["max"] < -179
    assert cover["branches"]["elbow"]["negative"] == 0


def test_every_planned_configuration_lies_beyond_the_data(series_c):
    _, _, robot, q = series_c
    cover = coverage(robot, q)
    plan = plan_points(robot, 2, 10, criterion="D", candidates=100, seed=0,
                       random_plans=3, cover=cover)
    beyond, _ = outside(robot, cover, plan.q)
    assert beyond.all() and len(plan.q) == 20
    note = plan.to_dict()["cover"]
    assert note["restricted"] and note["data_rows"] == ROWS and note["candidates"] == 200
    assert 20 <= note["outside"] <= 200
    said = " ".join(note["not_reached"])
    assert "shoulder_pan_joint beyond the data's -302 to -180 deg" in said
    assert "elbow branch with elbow_joint negative" in said


def test_without_cover_the_plan_also_goes_where_the_data_are(series_c, tmp_path):
    """On the real UR10's limits (+-360 deg) nearly every uniform candidate is beyond C's
    coverage anyway; with limits narrowed to C's ranges the plan without --cover has
    configurations inside the coverage, the plan with it none."""
    _, _, _, q = series_c
    robot = narrowed_robot(tmp_path / "narrow.yaml", q)
    cover = coverage(robot, q)
    kw = dict(criterion="D", candidates=200, seed=0, random_plans=3)
    plain = plan_points(robot, 2, 10, **kw)
    covered = plan_points(robot, 2, 10, cover=cover, **kw)
    assert (~outside(robot, cover, plain.q)[0]).sum() >= 1
    assert outside(robot, cover, covered.q)[0].all()
    assert covered.cover["restricted"] and covered.cover["outside"] < 400
    assert plain.cover is None and plain.to_dict()["cover"] is None


def test_cli_says_what_the_data_do_not_reach(series_c):
    folder, data, _, _ = series_c
    done = run_cli("plan", IPA / "ur10.yaml", "--points", "5", "--setups", "1",
                   "--candidates", "40", "--random-plans", "2", "--cover", data,
                   "--out", folder / "p.csv", "--json", folder / "p.json")
    assert done.returncode == 0, done.stderr
    assert re.search(r"^\d+ of 40 candidates lie outside the coverage of --cover's 300 rows$",
                     done.stdout, re.M)
    assert "the data do not reach: " in done.stdout and "warning" not in done.stderr
    doc = json.loads((folder / "p.json").read_text())
    assert doc["cover"]["restricted"] is True and doc["cover"]["candidates"] == 40


def test_cli_falls_back_when_the_data_reach_everywhere(tmp_path):
    """Data spread over the whole joint space leave too few candidates beyond them: one
    warning line, and the plan from every candidate."""
    robot = load_robot(IPA / "ur10.yaml")
    q = random_configurations(robot, 3000, np.random.default_rng(1))
    frame = pd.DataFrame({"placement": "T1"}, index=range(len(q)))
    for j, joint in enumerate(IPA_JOINTS):
        frame[joint] = np.degrees(q[:, j])
    frame.to_csv(tmp_path / "wide.csv", index=False)
    done = run_cli("plan", IPA / "ur10.yaml", "--points", "5", "--setups", "1",
                   "--candidates", "40", "--random-plans", "2", "--cover",
                   tmp_path / "wide.csv", "--out", tmp_path / "p.csv", "--json",
                   tmp_path / "p.json")
    assert done.returncode == 0, done.stderr
    warned = [line for line in done.stderr.splitlines() if "warning" in line]
    assert len(warned) == 1
    assert re.fullmatch(r"optcal plan: warning: only \d of the candidates of a set-up lie "
                        r"outside the data's coverage, fewer than the 5 poses asked: "
                        r"planned from every candidate", warned[0])
    assert "(too few: planned from every candidate)" in done.stdout
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["cover"]["restricted"] is False and len(doc["configurations"]) == 5


def test_touches_are_planned_beyond_the_data(tmp_path):
    """A plan of touches with --cover of placement A's touches of an earlier plan: every
    touch of every hole (A's too) lies beyond those data; the CLI says so."""
    from optcal.files.plate import load_plate
    from planning.plan import make_plan

    robot, plate = load_robot(robot_path("ur5")), load_plate(PLATE_PATH)
    kw = dict(touches=3, candidates=30, seed=0, random_plans=2, operator_plans=2)
    first = make_plan(robot, plate, **kw)
    on_a = np.asarray(first.frame()["placement"]) == "A"
    cover = coverage(robot, first.q[on_a])
    assert not outside(robot, cover, first.q[on_a])[0].any()
    second = make_plan(robot, plate, cover=cover, **kw)
    assert outside(robot, cover, second.q)[0].all() and len(second.q) == len(first.q)
    note = second.to_dict()["cover"]
    assert note["restricted"] and note["holes_beyond"] == note["holes"] == 12
    assert note["data_rows"] == on_a.sum() and note["not_reached"]
    data = tmp_path / "a.csv"
    lines = first.csv_text().splitlines()
    data.write_text("\n".join([lines[0]] + [line for line in lines[1:]
                                             if line.startswith("A,")]) + "\n")
    done = run_cli("plan", robot_path("ur5"), PLATE_PATH, "--touches", "3", "--candidates",
                   "30", "--random-plans", "2", "--seed", "0", "--cover", data, "--out",
                   tmp_path / "t.csv")
    assert done.returncode == 0, done.stderr
    assert re.search(r"^\d+ of \d+ candidates lie outside the coverage of --cover's 18 rows; "
                     r"12 of 12 holes touched there", done.stdout, re.M), done.stdout
