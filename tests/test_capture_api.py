"""``optcal capture``'s API end to end: a real server in a subprocess, the simulator source."""

from __future__ import annotations

import http.client
import json
import re
import signal
import socket
import threading
import time

import numpy as np
import pytest

from optcal.alignment import evaluate_models
from optcal.capture.server import MAX_BODY
from optcal.files.measurements import load_measurements
from optcal.files.plate import load_plate
from optcal.model.robot import load_robot
from tests.capture_tools import CaptureServer, read_rows, run_capture

URL_LINE = re.compile(r"^open http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]{40,})$")


def planned_rows(files) -> list[list[str]]:
    return read_rows(files.plan)


def one_line_error(doc) -> str:
    assert isinstance(doc, dict) and set(doc) == {"error"}, doc
    assert "\n" not in doc["error"] and doc["error"].strip()
    return doc["error"]


def test_first_line_port_zero_and_token_required(capture_files, tmp_path):
    with CaptureServer(capture_files, tmp_path / "data.csv") as server:
        match = URL_LINE.match(server.first_line)
        assert match, server.first_line
        assert int(match.group(1)) == server.port > 0  # --port 0: the real port is printed
        for method, path in (("GET", "/"), ("GET", "/api/state"), ("GET", "/static/app.js"),
                             ("GET", "/report.pdf"), ("GET", "/nothing"),
                             ("POST", "/api/touch"), ("POST", "/api/finish")):
            for token in (None, "not-the-token", server.token[:-1]):
                status, doc = server.request(method, path, b"{}" if method == "POST" else None,
                                             token=token)
                assert status == 403, (method, path, token, status)
                one_line_error(doc)
        status, page = server.request("GET", "/", token="query")
        assert status == 200 and b"optcal capture" in page
        assert server.token.encode() in page  # the page's own assets carry it
        status, script = server.request("GET", "/static/app.js", token="query")
        assert status == 200 and b"X-Optcal-Token" in script
        assert server.state()["done"] == 0
        assert not (tmp_path / "data.csv").exists()  # 403s recorded nothing
        code, out, err = server.stop()
        assert code == 0 and "stopped; 0 of 60 touches recorded" in out


def test_sim_run_records_every_touch_and_calibrates(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    with CaptureServer(capture_files, out) as server:
        state = server.state()
        assert state["total"] == 60 and state["done"] == 0 and state["flags"] == []
        plan = planned_rows(capture_files)
        first = state["next"]
        assert [first["placement"], first["hole"], first["touch"]] == \
            [plan[0][0], plan[0][1], int(plan[0][2])]
        assert np.allclose(first["joints"], [float(v) for v in plan[0][3:9]], atol=1e-12)
        answers = []
        start = time.perf_counter()
        for k in range(60):
            status, answer = server.touch()
            assert status == 200, answer
            assert answer["accepted"] is True and answer["flag"] is None, answer
            assert answer["done"] == k + 1
            answers.append(answer)
        elapsed = time.perf_counter() - start
        assert elapsed < 30.0  # the benchmark holds the 10 s target; this is a sanity bound
        state = server.state()
        assert state["done"] == 60 and state["next"] is None and state["flags"] == []
        rows = read_rows(out)
        assert len(rows) == 60
        for row, plan_row, answer in zip(rows, plan, answers, strict=True):
            assert row[:3] == plan_row[:3]  # the plan's order and keys
            assert [float(v) for v in row[3:]] == answer["joints"]  # exactly what was read
        calibration = server.wait_calibration()  # starts by itself: all recorded, no flag
        assert calibration["status"] == "done", calibration
        assert calibration["rms_after_mm"] < 0.05 < calibration["rms_before_mm"]
        status, pdf = server.request("GET", "/report.pdf")
        assert status == 200 and pdf[:5] == b"%PDF-"
        assert server.request("GET", "/report.pdf", token=None)[0] == 403
    robot, plate = load_robot(capture_files.robot), load_plate(capture_files.plate)
    calibrated = load_robot(tmp_path / "data_calibrated.yaml")
    truth = load_robot(capture_files.truth)
    result = json.loads((tmp_path / "data_result.json").read_text())
    assert result["data"]["touches"] == 60
    figures = evaluate_models(robot, truth, calibrated, plate, rng=np.random.default_rng(0),
                              count=60).to_dict()["plate"]
    assert figures["model"]["rms_mm"] < 0.05
    assert figures["nominal"]["rms_mm"] > 10 * figures["model"]["rms_mm"]
    assert load_measurements(out, robot, plate).q.shape == (60, 6)


def test_malformed_posts_are_400_and_record_nothing(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    with CaptureServer(capture_files, out) as server:
        for _ in range(3):
            assert server.touch()[1]["accepted"]
        before = out.read_bytes()
        good = {"placement": "A", "hole": "1", "touch": 4,
                "joints": [float(v) for v in planned_rows(capture_files)[3][3:9]]}
        bad_bodies = {
            "not JSON": b"{placement: A",
            "not an object": b"[1, 2, 3]",
            "wrong number of joints": json.dumps(dict(good, joints=good["joints"][:5])).encode(),
            "NaN joint": json.dumps(dict(good, joints=[float("nan")] + good["joints"][1:])
                                    ).encode(),
            "infinite joint": b'{"placement": "A", "hole": "1", "touch": 4, "joints": '
                              b'[Infinity, 1, 2, 3, 4, 5]}',
            "text joint": json.dumps(dict(good, joints=["1"] + good["joints"][1:])).encode(),
            "unknown touch": json.dumps(dict(good, touch=6)).encode(),
            "unknown hole": json.dumps(dict(good, hole="9")).encode(),
            "unknown placement": json.dumps(dict(good, placement="Z")).encode(),
            "partial key": json.dumps({"placement": "A", "joints": good["joints"]}).encode(),
            "unknown key": json.dumps({"joint": good["joints"]}).encode(),
            "both joints and text": json.dumps(dict(good, text="1;2;3;4;5;6")).encode(),
            "bad text": json.dumps({"placement": "A", "hole": "1", "touch": 4,
                                    "text": "1,5,2,5,3,5,4,5,5,5,6,5"}).encode(),
            "bad touch number": json.dumps(dict(good, touch=1.5)).encode(),
            "not UTF-8": b'{"placement": "\xff"}',
        }
        for what, body in bad_bodies.items():
            status, doc = server.request("POST", "/api/touch", body)
            assert status == 400, (what, status, doc)
            message = one_line_error(doc)
            assert server.state()["done"] == 3, what
            assert out.read_bytes() == before, what
            if what == "wrong number of joints":
                assert "expected 6 joint values" in message and "got 5" in message
            if what == "unknown touch":
                assert "no planned touch placement A, hole 1, touch 6" in message
            if what == "bad text":
                assert "12 field(s)" in message and "';'" in message, message
        status, doc = server.request("GET", "/api/touch")
        assert status == 405
        status, answer = server.touch(good)  # the same touch well formed: recorded
        assert status == 200 and answer["done"] == 4
        assert read_rows(out)[3][3:] == [repr(v) for v in good["joints"]]


def test_oversize_bodies_get_413(capture_files, tmp_path):
    with CaptureServer(capture_files, tmp_path / "data.csv") as server:
        body = json.dumps({"text": "1;" * (MAX_BODY // 2 + 10)}).encode()
        assert len(body) > MAX_BODY
        status, doc = server.request("POST", "/api/touch", body)
        assert status == 413
        one_line_error(doc)
        # a client that announces a huge body and sends little of it: answered at once
        with socket.create_connection((server.host, server.port), timeout=20) as sock:
            sock.sendall(f"POST /api/touch HTTP/1.1\r\nHost: {server.host}:{server.port}\r\n"
                         f"X-Optcal-Token: "
                         f"{server.token}\r\nContent-Length: 50000000\r\n\r\n".encode()
                         + b"{" * 1000)
            reply = sock.recv(4096).decode("latin-1")
        assert reply.startswith("HTTP/1.0 413") or reply.startswith("HTTP/1.1 413"), reply
        assert server.state()["done"] == 0


def test_sigkill_loses_no_recorded_touch_and_resume(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    server = CaptureServer(capture_files, out)
    answers = [server.touch()[1] for _ in range(23)]
    assert [a["done"] for a in answers] == list(range(1, 24))
    server.kill()
    rows = read_rows(out)
    assert len(rows) == 23
    assert [[float(v) for v in row[3:]] for row in rows] == [a["joints"] for a in answers]
    with CaptureServer(capture_files, out) as again:
        state = again.state()
        plan = planned_rows(capture_files)
        assert state["done"] == 23
        assert [state["next"]["placement"], state["next"]["hole"], state["next"]["touch"]] \
            == [plan[23][0], plan[23][1], int(plan[23][2])]
        assert again.touch()[1]["done"] == 24
        assert read_rows(out)[:23] == rows  # byte for byte the same rows

        # killed while touches are being posted: every answered touch is in DATA.csv
        got = []

        def post_many():
            for _ in range(30):
                try:
                    status, answer = again.touch()
                except (OSError, http.client.HTTPException):
                    return  # killed while answering
                if status == 200:
                    got.append(answer)

        worker = threading.Thread(target=post_many)
        worker.start()
        time.sleep(float(np.random.default_rng(7).uniform(0.5, 1.5)))
        again.kill()
        worker.join(60)
    rows = read_rows(out)
    recorded = {tuple(row[:3]): [float(v) for v in row[3:]] for row in rows}
    assert len(rows) >= 24 + len(got)
    for answer in got:
        key = (answer["touch"]["placement"], answer["touch"]["hole"],
               str(answer["touch"]["touch"]))
        assert recorded[key] == answer["joints"]
    assert load_measurements(out, load_robot(capture_files.robot)).q.shape == (len(rows), 6)


def test_refuses_data_of_another_plan(capture_files, tmp_path):
    plan = planned_rows(capture_files)
    header = "placement,hole,touch,j1,j2,j3,j4,j5,j6\n"
    foreign = tmp_path / "foreign.csv"
    foreign.write_text(header + "A,1,9," + ",".join(plan[0][3:9]) + "\n")
    result = run_capture(capture_files, foreign)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and "does not belong to this plan" in result.stderr
    assert "placement A, hole 1, touch 9" in result.stderr
    shifted = tmp_path / "shifted.csv"  # the plan's keys, another plan's joints
    lines = [",".join(row[:3] + [str(float(row[3]) + 45.0)] + row[4:9]) for row in plan[:8]]
    shifted.write_text(header + "\n".join(lines) + "\n")
    result = run_capture(capture_files, shifted)
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "does not belong to this plan: 8 of its 8 touches are more than 100 mm" \
        in result.stderr
    assert foreign.read_text().count("\n") == 2  # left as it was


def test_misseated_touch_is_flagged_and_retouched(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    # A:2:3 is the 8th touch, before the quick fit: found later; B:3:2 (42nd) at once
    with CaptureServer(capture_files, out, "--sim-misseat", "A:2:3=1.0",
                       "--sim-misseat", "B:3:2=0,0,1") as server:
        answers = [server.touch()[1] for _ in range(60)]
        keys = [(a["touch"]["placement"], a["touch"]["hole"], a["touch"]["touch"])
                for a in answers]
        late, at_once = answers[keys.index(("A", "2", 3))], answers[keys.index(("B", "3", 2))]
        assert late["accepted"] is True  # nothing to judge it against yet
        assert at_once["accepted"] is False and "not seated" in at_once["flag"]
        state = server.state()
        flagged = [(f["placement"], f["hole"], f["touch"]) for f in state["flags"]]
        assert flagged == [("A", "2", 3), ("B", "3", 2)], state["flags"]
        for flag in state["flags"]:
            assert flag["kind"] == "bad_seat" and 0.7 < flag["distance_mm"] < 1.3
            assert flag["stage"] == "fit" and "not seated" in flag["reason"]
        assert sum(not a["accepted"] for a in answers) == 1
        assert state["calibration"]["status"] == "not_started"  # waits for the re-touches
        for placement, hole, touch in flagged:
            status, answer = server.touch({"placement": placement, "hole": hole,
                                           "touch": touch})
            assert status == 200 and answer["accepted"] and answer["done"] == 60
        state = server.state()
        assert state["flags"] == []
        assert server.wait_calibration()["status"] == "done"
        # a reading recorded under the wrong hole: flagged, and the reason names the hole
        hole3 = next(t for t in state["touches"] if (t["placement"], t["hole"], t["touch"])
                     == ("A", "3", 1))
        status, answer = server.touch({"placement": "A", "hole": "2", "touch": 3,
                                       "joints": hole3["reading"]})
        assert status == 200 and not answer["accepted"]
        assert "hole 3" in answer["flag"] and "wrong hole" in answer["flag"]
        assert server.state()["flags"][0]["better_hole"] == "3"
        assert server.state()["calibration"]["outdated"] is True


def test_manual_source_readings_typed_with_decimal_commas(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    with CaptureServer(capture_files, out, source="manual") as server:
        status, doc = server.touch()
        assert status == 400 and "manual source" in one_line_error(doc)
        planned = server.state()["next"]
        values = [round(v, 4) for v in planned["joints"]]
        text = ";".join(f"{v:.4f}".replace(".", ",") for v in values)
        status, answer = server.touch({"placement": planned["placement"],
                                       "hole": planned["hole"], "touch": planned["touch"],
                                       "text": text})
        assert status == 200 and answer["joints"] == values, answer
        assert [float(v) for v in read_rows(out)[0][3:]] == values
        status, doc = server.touch({"placement": "A", "hole": "1", "touch": 2,
                                    "text": "1,5, 2,5"})
        assert status == 400 and "expected 6 joint values" in one_line_error(doc)


def test_bad_command_lines_are_one_line_errors(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    cases = {
        "needs --plate": (["--source", f"sim:{capture_files.truth}"], "needs --plate"),
        "unknown source": (["--source", "camera"], "expected manual"),
        "misseat not planned": (["--plate", str(capture_files.plate), "--source",
                                 f"sim:{capture_files.truth}", "--sim-misseat", "A:1:9=1"],
                                "not in the plan"),
        "ur-rtde": (["--source", "ur-rtde:127.0.0.1"], "ur-rtde"),
    }
    for what, (extra, expected) in cases.items():
        result = run_capture(capture_files, out, *extra)
        assert result.returncode == 2, (what, result.stderr)
        assert result.stderr.count("\n") == 1 and expected in result.stderr, (what,
                                                                              result.stderr)
        assert result.stdout == "" and not out.exists(), what


@pytest.mark.parametrize("how", ["sigterm", "ctrl-c", "timeout"])
def test_server_stops_cleanly(capture_files, tmp_path, how):
    extra = ("--timeout", "6") if how == "timeout" else ()
    server = CaptureServer(capture_files, tmp_path / "data.csv", *extra)
    with server:
        assert server.touch()[1]["done"] == 1
        if how == "timeout":
            server.proc.wait(60)
        elif how == "ctrl-c":
            server.proc.send_signal(signal.SIGINT)
            server.proc.wait(60)
        code, rest, err = server.stop()
    assert code == 0 and err == ""
    assert rest.splitlines()[-1].endswith("stopped; 1 of 60 touches recorded in "
                                          f"{tmp_path / 'data.csv'}")


def test_resume_keeps_a_reading_far_off_its_plan_and_flags_it(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    first = {"placement": "A", "hole": "1", "touch": 1}
    with CaptureServer(capture_files, out) as server:  # a typed reading of nothing planned
        status, answer = server.touch(dict(first, joints=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
        assert status == 200 and answer["accepted"] is False, answer
        assert "from every planned touch of placement A" in answer["flag"], answer["flag"]
        server.kill()
    for done in (1, 2):  # resumed with it alone, then with a good touch after it
        with CaptureServer(capture_files, out) as again:
            state = again.state()
            assert state["done"] == done
            assert [(f["placement"], f["hole"], f["touch"], f["kind"])
                    for f in state["flags"]] == [("A", "1", 1, "off_plan")]
            if done == 1:
                assert again.touch()[1]["done"] == 2
                again.kill()
            else:
                status, answer = again.touch(first)  # touched again, from the simulator
                assert status == 200 and answer["accepted"] and answer["done"] == 2
                assert again.state()["flags"] == []
    assert len(read_rows(out)) == 2


def test_joint_values_outside_the_limits_are_refused(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    with CaptureServer(capture_files, out, source="manual") as server:
        planned = server.state()["next"]
        key = {k: planned[k] for k in ("placement", "hole", "touch")}
        joints = planned["joints"]
        cases = (({"joints": [1e300] + joints[1:]}, "j1", "[-165, 165] deg"),
                 ({"joints": joints[:2] + [80.0] + joints[3:]}, "j3", "[-110, 70] deg"),
                 ({"text": ";".join(["-1e300"] + [str(v) for v in joints[1:]])}, "j1",
                  "[-165, 165] deg"))
        for given, name, limits in cases:
            status, doc = server.touch(dict(key, **given))
            assert status == 400, (given, doc)
            message = one_line_error(doc)
            assert message.startswith(f"{name}: ") and limits in message, message
        assert server.state()["done"] == 0 and not out.exists()
        status, answer = server.touch(dict(key, joints=joints))
        assert status == 200 and answer["done"] == 1


def test_data_is_flushed_to_disk_before_the_rename(capture_files, tmp_path, monkeypatch):
    import os

    from optcal.capture.plan import load_capture_plan
    from optcal.capture.session import CaptureSession, Outputs

    robot, plate = load_robot(capture_files.robot), load_plate(capture_files.plate)
    plan = load_capture_plan(capture_files.plan, robot, plate)
    session = CaptureSession(robot, plan, plate, Outputs.beside(tmp_path / "data.csv"))
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (calls.append(("replace", str(b))),
                                                     real_replace(a, b))[1])
    touch = plan.touches[0]
    session.record({"placement": touch.placement, "hole": touch.hole, "touch": touch.touch,
                    "joints": list(touch.q_file)})
    # the file's data before its rename, then the folder's entry after it
    assert calls == ["fsync", ("replace", str(tmp_path / "data.csv")), "fsync"]
