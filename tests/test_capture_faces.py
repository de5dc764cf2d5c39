"""optcal capture on plans with face touches: "rest the probe on face" steps, their live
check against the plane of the face's earlier touches, the plane column of DATA.csv."""

from __future__ import annotations

import csv
import functools
from dataclasses import replace

import numpy as np
import pytest

from optcal.capture.checks import FlagKind, Reading, check_readings, face_flags
from optcal.capture.plan import face_slot, load_capture_plan
from optcal.files.plate import Face, load_plate, plate_to_yaml
from optcal.model.kinematics import model_for
from optcal.model.robot import load_robot
from planning.plan import make_plan
from tests.capture_tools import ROBOT_PATH, CaptureFiles, CaptureServer
from tests.conftest import PLATE_PATH

FACE_TOUCHES = 5  # per placement


def top_plate():
    return replace(load_plate(PLATE_PATH), faces={"top": Face("top", (0, 0, 0), (0, 0, 1))})


@functools.lru_cache(maxsize=1)
def face_plan_text() -> str:
    """The planner's plan (2 touches per hole) with ``FACE_TOUCHES`` face touches per
    placement at distinct contacts (the first three not on one line), written by the
    planner's plan file writer."""
    res = make_plan(load_robot(ROBOT_PATH), top_plate(), touches=2, candidates=20, seed=3,
                    random_plans=1, operator_plans=1)
    fc = res.face_candidates
    chosen = []
    for pl in res.plate.placements:
        rows = np.flatnonzero(fc.placement == pl)
        _, first = np.unique(fc.contact[rows].round(6), axis=0, return_index=True)
        assert len(first) == 9  # the 3 x 3 grid: corners first, then the middle
        chosen += list(rows[np.sort(first)][[0, 8, 2, 6, 4][:FACE_TOUCHES]])
    return replace(res, face_selection=np.array(chosen)).csv_text()


@pytest.fixture
def face_files(tmp_path, capture_files):
    plan, plate = tmp_path / "plan.csv", tmp_path / "plate.yaml"
    plan.write_text(face_plan_text())
    plate.write_text(plate_to_yaml(top_plate()))
    return CaptureFiles(plan=plan, truth=capture_files.truth, plate=plate)


def test_the_plan_as_capture_reads_it(face_files):
    robot = load_robot(ROBOT_PATH)
    plan = load_capture_plan(face_files.plan, robot, top_plate())
    faces = [t for t in plan.touches if t.plane]
    assert len(faces) == 2 * FACE_TOUCHES and len(plan) >= 12 + 2 * FACE_TOUCHES
    t = faces[0]
    assert t.hole == "" and t.plane == "top" and t.touch == 1
    assert t.key == ("A", face_slot("top"), 1) and plan.find(t.key) is t
    assert t.label() == "placement A, face top, touch 1"
    assert t.step() == "rest the probe on face top"
    assert 0 <= t.tilt_deg <= 40.0 + 1e-6  # from the face's inward normal
    assert [f.touch for f in faces[:FACE_TOUCHES]] == list(range(1, FACE_TOUCHES + 1))


def readings_on_a_plane(offsets):
    """Face touches of a tilted plane (nominal sphere centres), touch k lifted off it by
    ``offsets[k]`` mm: joint values solved for those centres."""
    from optcal.model.ik import solve_ik

    robot = load_robot(ROBOT_PATH)
    model, p = model_for(robot), robot.parameters()
    n = np.array([0.1, -0.2, 1.0])
    n /= np.linalg.norm(n)
    u = np.cross(n, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    grid = [(-40, -20), (40, -20), (0, 30), (-30, 10), (30, 25), (10, -5)]
    centres = np.array([[450.0, 0.0, 300.0] + a * u + b * v + dz * n
                        for (a, b), dz in zip(grid, offsets, strict=True)])
    q0 = np.tile(np.radians([0.0, 30.0, 20.0, 0.0, 60.0, 0.0]), (len(centres), 1))
    lo, hi = robot.joint_limits()
    sol = solve_ik(model, p, centres, q0, lo, hi, revolute=robot.revolute_mask)
    assert sol.position_error.max() < 1e-6
    slot = face_slot("top")
    return robot, [Reading("A", slot, k + 1, k, sol.q[k]) for k in range(len(centres))]


def test_a_touch_off_the_plane_of_the_earlier_ones_is_flagged():
    robot, readings = readings_on_a_plane([0.0, 0.1, -0.1, 0.0, 8.0, 0.05])
    flags = face_flags(robot, readings)
    assert list(flags) == [readings[4].key]
    flag = flags[readings[4].key]
    assert flag.kind is FlagKind.OFF_FACE and flag.distance_mm == pytest.approx(8.0, abs=0.3)
    assert "face top" in flag.reason and "did not rest on the face" in flag.reason
    d = flag.to_dict()
    assert d["hole"] == "" and d["plane"] == "top" and d["kind"] == "off_face"
    # the flagged touch is left out of the plane the later ones are judged by
    assert readings[5].key not in flags
    # on a calibrated model the limit is tighter
    robot, readings = readings_on_a_plane([0.0, 0.1, -0.1, 0.0, 1.0, 0.05])
    assert face_flags(robot, readings) == {}
    assert list(face_flags(robot, readings, 0.5)) == [readings[4].key]
    # the first three define the plane: none of them is judged
    robot, readings = readings_on_a_plane([9.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    flags = face_flags(robot, readings)
    assert readings[0].key not in flags
    # with hole touches in the same report (none here): the face check alone
    assert list(check_readings(robot, None, readings[:3]).flags) == []


def face_rows(path):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return rows, [r for r in rows if r["plane"]]


def test_face_steps_with_the_simulator(face_files, tmp_path):
    out = tmp_path / "data.csv"
    rows, _ = face_rows(face_files.plan)
    holes_a = sum(r["placement"] == "A" and not r["plane"] for r in rows)
    with CaptureServer(face_files, out, "--sim-misseat", "A:@top:4=1") as server:
        for _ in range(holes_a):
            assert server.touch()[0] == 200
        nxt = server.state()["next"]
        assert nxt["placement"] == "A" and nxt["hole"] == "" and nxt["plane"] == "top"
        assert nxt["touch"] == 1 and nxt["step"] == "rest the probe on face top"
        for k in range(1, 4):
            status, answer = server.touch()
            assert status == 200 and answer["accepted"], answer
            assert answer["touch"] == {"placement": "A", "hole": "", "plane": "top",
                                       "touch": k}
        status, answer = server.touch()  # A, face top, touch 4: 1 mm off the face
        assert status == 200 and not answer["accepted"]
        assert "off the plane the earlier touches of face top define" in answer["flag"]
        flags = server.state()["flags"]
        # judged on the quick fit of the hole touches (the nominal is mm off)
        assert [(f["plane"], f["touch"], f["kind"], f["stage"]) for f in flags] == [
            ("top", 4, "off_face", "fit")]
        assert flags[0]["distance_mm"] == pytest.approx(1.0, abs=0.2)
        rows, faces = face_rows(out)
        assert list(rows[0])[:4] == ["placement", "hole", "plane", "touch"]
        assert len(faces) == 4 and all(r["hole"] == "" for r in faces)
        assert all(r["hole"] and not r["plane"] for r in rows if r not in faces)
        # touched again, named by its face
        status, answer = server.touch({"placement": "A", "plane": "top", "touch": 4})
        assert status == 200 and answer["accepted"], answer
        assert server.state()["flags"] == []
        status, doc = server.touch({"placement": "A", "hole": "1", "plane": "top",
                                    "touch": 4})
        assert status == 400 and "not both" in doc["error"]
        status, doc = server.touch({"placement": "A", "plane": "side", "touch": 1})
        assert status == 400 and "face side" in doc["error"]
    # resumed at the next face touch
    with CaptureServer(face_files, out) as server:
        state = server.state()
        assert state["done"] == holes_a + 4 and state["next"]["plane"] == "top"
        assert state["next"]["touch"] == 5


def test_the_page_asks_to_rest_the_probe_on_the_face(face_files, tmp_path):
    from playwright import sync_api

    from tests.test_capture_page import (
        ARGS,
        CHROMIUM,
        DESKTOP,
        focused_id,
        open_page,
        wait_text,
    )

    out = tmp_path / "data.csv"
    rows, _ = face_rows(face_files.plan)
    holes_a = sum(r["placement"] == "A" and not r["plane"] for r in rows)
    with CaptureServer(face_files, out, "--sim-misseat", "A:@top:4=1") as server, \
            sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for _ in range(holes_a):
            assert server.touch()[0] == 200
        page, errors = open_page(browser, server, DESKTOP)
        where = page.locator("#where").inner_text()
        assert "Face top" in where and "Rest the probe on face top" in where
        assert "Touch 1 of 5" in where
        assert focused_id(page) == "record-source"
        page.keyboard.press("Enter")
        wait_text(page, "#message", "^Recorded placement A, face top, touch 1.$")
        for _ in range(3):
            assert server.touch()[0] == 200  # touches 2 and 3, then 4: 1 mm off the face
        page.reload()
        page.wait_for_selector("#flag-list button")
        assert page.locator(".flag-title").inner_text() == "Placement A, face top, touch 4"
        assert "face top" in page.locator("#grid").inner_text()
        page.locator("#flag-list button").focus()
        page.keyboard.press("Enter")
        assert page.locator("#touch-title").inner_text() == "Touch again (flagged)"
        assert "Rest the probe on face top of placement A again" in \
            page.locator("#message").inner_text()
        assert "Face top" in page.locator("#where").inner_text()
        page.keyboard.press("Enter")
        wait_text(page, "#message", "^Recorded placement A, face top, touch 4.$")
        sync_api.expect(page.locator("#no-flags")).to_be_visible()
        assert errors == []
        browser.close()
