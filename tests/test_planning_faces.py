"""planning.faces: face touches' information, their candidates and the plan with faces."""

from __future__ import annotations

import io
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from optcal.exceptions import PlanningError
from optcal.files.plate import Face, load_plate, plate_to_yaml
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from optcal.model.transforms import cayley
from optcal.programs.touches import approach_configurations
from planning.faces import face_points, face_rows, faces_asked
from planning.plan import make_plan
from tests.conftest import PLATE_PATH, robot_path


def top_plate():
    """The bundled six-hole plate with its top face declared."""
    return replace(load_plate(PLATE_PATH), faces={"top": Face("top", (0, 0, 0), (0, 0, 1))})


@pytest.fixture(scope="module")
def plans():
    robot = load_robot(robot_path("industrial6r"))
    plate = top_plate()
    kw = dict(touches=5, candidates=40, seed=3, random_plans=3, operator_plans=3)
    return (make_plan(robot, plate, faces="none", **kw), make_plan(robot, plate, **kw))


def test_face_row_is_the_plane_residual_derivative():
    robot = load_robot(robot_path("industrial6r"))
    model = model_for(robot)
    p0 = robot.parameters()
    rng = np.random.default_rng(0)
    q = np.radians([[10.0, 40.0, 20.0, 5.0, 60.0, 30.0]])
    y = model.position(q, p0)[0]
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    d0 = float(n @ y)
    centroid = y + np.array([30.0, -20.0, 5.0])
    free = np.arange(len(p0))[:12]
    scales = np.linspace(0.5, 2.0, len(p0))
    Jn, Dn = face_rows(robot, q, n[None], y[None], centroid[None], free, scales, p0)

    def residual(p, v=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)):
        """n' . p(q) - d' of the plane moved by a rigid motion about the centroid."""
        R = cayley(np.asarray(v))
        n2 = R @ n
        point = R @ (y - centroid) + centroid + np.asarray(t)  # the contact moved with the plane
        assert np.isclose(n @ y, d0)
        return float(n2 @ model.position(q, p)[0] - n2 @ point)

    h = 1e-6
    for k, j in enumerate(free):
        e = np.zeros(len(p0))
        e[j] = h * scales[j]
        fd = (residual(p0 + e) - residual(p0 - e)) / (2 * h)
        assert fd == pytest.approx(Jn[0, k], abs=1e-5)
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        v = e[3:]  # to first order the Cayley vector is the rotation vector
        fd = (residual(p0, v, e[:3]) - residual(p0, -v, -e[:3])) / (2 * h)
        assert fd == pytest.approx(-Dn[0, k], abs=1e-6)  # the pose part is the target's


def test_face_points_span_the_holes_on_the_top_face():
    plate = top_plate()
    pts = face_points(plate, plate.faces["top"])
    assert pts.shape == (9, 2)
    assert pts[:, 0].min() == 0 and pts[:, 0].max() == 120
    assert pts[:, 1].min() == 0 and pts[:, 1].max() == 40


def test_faces_asked():
    plate = top_plate()
    assert faces_asked(plate, None) == ["top"] and faces_asked(plate, "none") == []
    assert faces_asked(plate, "top") == ["top"] and faces_asked(plate, "all") == ["top"]
    with pytest.raises(PlanningError, match="face 'wall' is not declared"):
        faces_asked(plate, "top,wall")
    with pytest.raises(PlanningError, match="declares no faces"):
        faces_asked(load_plate(PLATE_PATH), "all")


def test_plan_with_faces_never_predicts_worse_at_the_same_touch_count(plans):
    holes, mixed = plans
    f = mixed.faces
    assert f["touches"] == len(holes.selection) == 60
    assert len(mixed.selection) + len(mixed.face_selection) == 60
    assert f["face_touches"] == len(mixed.face_selection)
    # the hole plan it starts from is the plan without faces
    assert f["holes_only_mm"] == pytest.approx(holes.indices["pred_std_design_mm"], rel=1e-9)
    assert f["with_faces_mm"] <= f["holes_only_mm"] * (1 + 1e-12)
    assert holes.faces is None and "plane" not in holes.frame()
    # every hole keeps a touch
    assert len(np.unique(mixed.candidates.group[mixed.selection])) == 12


def test_plan_csv_and_document_with_faces(plans):
    _, mixed = plans
    frame = pd.read_csv(io.StringIO(mixed.csv_text()), dtype={"hole": str, "plane": str},
                        keep_default_na=False)
    assert list(frame.columns[:4]) == ["placement", "hole", "plane", "touch"]
    faces = frame[frame["plane"] != ""]
    assert len(faces) == len(mixed.face_selection) > 0
    assert (faces["hole"] == "").all() and (frame[frame["plane"] == ""]["hole"] != "").all()
    # each placement's face rows come after its hole rows
    for _, rows in frame.groupby("placement", sort=False):
        kinds = (rows["plane"] != "").to_numpy()
        assert not np.any(kinds[:-1] & ~kinds[1:])
    # the face touches rest on the face's sphere plane (nominal robot)
    robot, plate = mixed.robot, mixed.plate
    names = list(robot.joint_names)
    assert robot.angle_unit == "deg"
    q = np.radians(faces[names].to_numpy(float))
    pos = model_for(robot).position(q, robot.parameters())
    for k, (pl, fid) in enumerate(zip(faces["placement"], faces["plane"], strict=True)):
        n, d = plate.face_plane_world(fid, pl)
        assert abs(n @ pos[k] - d) < 0.01
        assert np.allclose(faces[["normal_x", "normal_y", "normal_z"]].to_numpy(float)[k], n)
    # every face touch is drivable as optcal program drives it: along the face's normal
    normals = faces[["normal_x", "normal_y", "normal_z"]].to_numpy(float)
    assert approach_configurations(robot, q, 20.0, normals).reachable.all()
    doc = json.loads(json.dumps(mixed.to_dict()))
    face_touches = [t for t in doc["touches"] if t.get("plane")]
    assert len(face_touches) == len(faces) and all(t["hole"] == "" for t in face_touches)
    assert doc["faces"]["with_faces_mm"] <= doc["faces"]["holes_only_mm"]
    assert "with holes and faces" in mixed.table()


def test_plan_report_with_faces(plans, tmp_path):
    from optcal.reports.plan import plan_report_pdf
    from tests.pdf_tools import page_texts

    _, mixed = plans
    path = tmp_path / "plan.pdf"
    path.write_bytes(plan_report_pdf(mixed.to_dict(), mixed.plate))
    text = " ".join(page_texts(path))
    f = mixed.faces
    assert f"{f['face_touches']} of the {f['touches']} touches rest the probe on a face" in text
    assert "mm with holes only" in text and "face top" in text
    assert "12 holes" in text  # the face rows are no holes


def test_plan_command_with_faces(tmp_path, capsys):
    from optcal.cli import main
    from optcal.reports.plan import faces_sentence

    plate = tmp_path / "plate.yaml"
    plate.write_text(plate_to_yaml(top_plate()))
    out, js = tmp_path / "plan.csv", tmp_path / "plan.json"
    code = main(["plan", str(robot_path("industrial6r")), str(plate), "--out", str(out),
                 "--json", str(js), "--touches", "2", "--candidates", "20",
                 "--random-plans", "2", "--faces", "top"])
    assert code == 0
    doc = json.loads(js.read_text())
    assert "plane" in out.read_text().splitlines()[0].split(",")
    assert "with holes and faces" in faces_sentence(doc)
    capsys.readouterr()
    code = main(["plan", str(robot_path("industrial6r")), str(plate), "--out",
                 str(tmp_path / "x.csv"), "--touches", "2", "--candidates", "20",
                 "--faces", "wall"])
    assert code == 2 and "face 'wall'" in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_simulate_touches_a_plans_faces_at_its_planned_joints(plans, tmp_path):
    from optcal.cli import main
    from optcal.files.measurements import load_measurements
    from optcal.model.kinematics import sphere_positions

    _, mixed = plans
    plan_file, plate_file = tmp_path / "plan.csv", tmp_path / "plate.yaml"
    mixed.write_csv(plan_file)
    plate_file.write_text(plate_to_yaml(mixed.plate))
    out, truth = tmp_path / "d.csv", tmp_path / "t.yaml"
    assert main(["simulate", str(robot_path("industrial6r")), str(plate_file), "--plan",
                 str(plan_file), "--out", str(out), "--truth", str(truth),
                 "--seat-noise", "0", "--joint-noise", "0"]) == 0
    robot = load_robot(robot_path("industrial6r"))
    meas = load_measurements(out, robot, mixed.plate)
    fc, fs = mixed.face_candidates, mixed.face_selection
    assert meas.is_plane.sum() == len(fs)  # the plan's face touches, no random ones
    assert meas.is_hole.sum() == len(mixed.selection)
    true_robot = load_robot(truth)
    rows = np.flatnonzero(meas.is_plane)
    centre = sphere_positions(true_robot, meas.q[rows])
    for k, r in enumerate(rows):
        n, d = mixed.plate.face_plane_world(meas.plane[r], meas.placement[r])
        assert float(n @ centre[k]) == pytest.approx(d, abs=1e-6)
    # near the planned joints (the true robot differs from the nominal by a little)
    gap = np.abs(meas.q[rows][:, None, :] - fc.q[fs][None, :, :]).max(axis=2).min(axis=1)
    assert gap.max() < 0.05  # rad
