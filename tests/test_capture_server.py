"""``optcal capture``'s HTTP server against a hostile or clumsy client: a real server in a
subprocess (loopback), raw sockets where http.client would be too polite."""

from __future__ import annotations

import json
import socket
import struct
import time

import pytest

from tests.capture_tools import CaptureServer, read_rows


def raw(server, data: bytes, timeout: float = 20.0) -> tuple[int, dict | bytes, str]:
    """Send ``data`` as it is and read the answer to the end: (status, JSON document or the
    body, the header block)."""
    with socket.create_connection((server.host, server.port), timeout=timeout) as sock:
        sock.sendall(data)
        chunks = []
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                break
            chunks.append(chunk)
    reply = b"".join(chunks)
    head, _, body = reply.partition(b"\r\n\r\n")
    head_text = head.decode("latin-1")
    status = int(head_text.split(" ", 2)[1])
    if "application/json" in head_text.lower() and body:  # a HEAD answer has none
        return status, json.loads(body), head_text
    return status, body, head_text


def post(server, body: bytes | None, path: str = "/api/touch", headers: dict | None = None,
         length: bool = True) -> bytes:
    """The bytes of a POST with the token (and ``Content-Length`` unless ``length`` is
    false)."""
    lines = [f"POST {path} HTTP/1.1", f"Host: {server.host}:{server.port}",
             f"X-Optcal-Token: {server.token}"]
    if length:
        lines.append(f"Content-Length: {len(body or b'')}")
    lines += [f"{k}: {v}" for k, v in (headers or {}).items()]
    return ("\r\n".join(lines) + "\r\n\r\n").encode() + (body or b"")


def one_line_error(doc) -> str:
    assert isinstance(doc, dict) and set(doc) == {"error"}, doc
    assert "\n" not in doc["error"] and doc["error"].strip()
    return doc["error"]


@pytest.fixture(scope="module")
def server(capture_files, tmp_path_factory):
    """One manual-source server for the module (the tests record nothing, or say so)."""
    out = tmp_path_factory.mktemp("capture_server") / "data.csv"
    with CaptureServer(capture_files, out, source="manual") as running:
        running.out = out
        yield running


def test_malformed_bodies_are_400_json_and_leave_no_traceback(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    key = '"placement": "A", "hole": "1", "touch": 1'
    bodies = {
        "5000-digit number": b'{"joints": [' + b"1" * 5000 + b"]}",
        "5000-deep array": b"[" * 5000 + b"]" * 5000,
        "deep array in the joints": ('{' + key + ', "joints": ' + "[" * 900 + "]" * 900
                                     + "}").encode(),
        "int too large for a float": ('{' + key + ', "joints": [' + "9" * 400
                                      + ', 0, 0, 0, 0, 0]}').encode(),
        "touch too large for a float": ('{"placement": "A", "hole": "1", "touch": '
                                        + "9" * 400 + "}").encode(),
        "touch written with a superscript": '{"placement": "A", "hole": "1", "touch": "²"}'
                                            .encode(),
        "a huge placement": json.dumps({"placement": "A" * 15000, "hole": "1", "touch": 1}
                                       ).encode(),
    }
    with CaptureServer(capture_files, out) as server:
        for what, body in bodies.items():
            status, doc, _ = raw(server, post(server, body))
            assert status == 400, (what, status, doc)
            assert len(one_line_error(doc)) < 500, what
        assert server.state()["done"] == 0 and not out.exists()
        code, _, err = server.stop()
    assert code == 0 and err == ""  # no traceback on the operator's terminal


def test_a_post_without_content_length_or_body_records_nothing(capture_files, tmp_path):
    out = tmp_path / "data.csv"
    body = json.dumps({"placement": "A", "hole": "1", "touch": 2}).encode()
    with CaptureServer(capture_files, out) as server:
        status, doc, _ = raw(server, post(server, body, length=False))
        assert status == 411, (status, doc)
        assert "Content-Length" in one_line_error(doc)
        status, doc, _ = raw(server, post(server, b""))
        assert status == 400 and "empty" in one_line_error(doc)
        status, doc, _ = raw(server, post(server, b"", headers={"Transfer-Encoding":
                                                                 "chunked"}))
        assert status == 411, (status, doc)
        assert server.state()["done"] == 0 and not out.exists()
        assert server.touch()[1]["done"] == 1  # an explicit {}: the simulator's next touch
        assert read_rows(out)[0][:3] == ["A", "1", "1"]


def test_other_origins_and_hosts_are_refused(server):
    good = {"Content-Type": "text/plain"}
    body = b"{}"
    for headers in ({"Origin": "http://evil.example"}, {"Origin": "null"},
                    {"Origin": f"http://localhost.evil.example:{server.port}"},
                    {"Sec-Fetch-Site": "cross-site"}):
        status, doc, _ = raw(server, post(server, body, headers=dict(good, **headers)))
        assert status == 403, (headers, status, doc)
        assert "origin" in one_line_error(doc).lower() or "site" in doc["error"]
    rebound = (f"GET /api/state?token={server.token} HTTP/1.1\r\nHost: evil.example:"
               f"{server.port}\r\n\r\n").encode()
    status, doc, _ = raw(server, rebound)
    assert status == 403 and "Host" in one_line_error(doc)
    for host in (f"{server.host}:{server.port}", f"localhost:{server.port}"):
        ok = (f"GET /api/state HTTP/1.1\r\nHost: {host}\r\nX-Optcal-Token: {server.token}"
              f"\r\nOrigin: http://{host}\r\nSec-Fetch-Site: same-origin\r\n\r\n").encode()
        status, doc, _ = raw(server, ok)
        assert status == 200 and doc["done"] == 0, (host, doc)
    assert not server.out.exists()


def test_every_other_method_is_405_after_the_token(server):
    for method in ("TRACE", "HEAD", "OPTIONS", "PUT", "DELETE", "PATCH", "PROPFIND", "FOO"):
        request = f"{method} /api/state HTTP/1.1\r\nHost: {server.host}:{server.port}\r\n"
        status, doc, _ = raw(server, (request + "\r\n").encode())
        assert status == 403, (method, status)
        if method != "HEAD":
            one_line_error(doc)
        status, doc, head = raw(server, (request + f"X-Optcal-Token: {server.token}\r\n\r\n"
                                         ).encode())
        assert status == 405, (method, status)
        assert "Allow: GET, POST" in head, head
        if method != "HEAD":
            assert "GET and POST" in one_line_error(doc)
    for method, path, allowed in (("GET", "/api/touch", "POST"), ("POST", "/api/state", "GET")):
        request = (f"{method} {path} HTTP/1.1\r\nHost: {server.host}:{server.port}\r\n"
                   f"X-Optcal-Token: {server.token}\r\nContent-Length: 2\r\n\r\n{{}}")
        status, doc, head = raw(server, request.encode())
        assert status == 405 and f"Allow: {allowed}" in head, (method, path, head)


def test_a_garbled_request_line_gets_a_json_400(server):
    status, doc, _ = raw(server, b"GET /api/state HTTP/1.1 extra\r\n\r\n")
    assert status == 400
    one_line_error(doc)


def test_slow_clients_are_dropped_and_connections_capped(capture_files, tmp_path):
    from optcal.capture import server as module

    CONNECTION_TIMEOUT_S = getattr(module, "CONNECTION_TIMEOUT_S", 10.0)
    MAX_CONNECTIONS = getattr(module, "MAX_CONNECTIONS", 32)
    with CaptureServer(capture_files, tmp_path / "data.csv") as server:
        # a client that sends a header byte every half second: dropped at the total timeout
        with socket.create_connection((server.host, server.port), timeout=5) as sock:
            sock.sendall(f"GET /api/state HTTP/1.1\r\nX-Optcal-Token: {server.token}\r\n"
                         .encode())
            start = time.monotonic()
            dropped = None
            while time.monotonic() - start < CONNECTION_TIMEOUT_S + 10:
                try:
                    sock.sendall(b"X")
                    time.sleep(0.5)
                except OSError:
                    dropped = time.monotonic() - start
                    break
            assert dropped is not None and dropped < CONNECTION_TIMEOUT_S + 3, dropped
        # idle connections up to the cap, then one more: refused at once with 503
        idle = [socket.create_connection((server.host, server.port), timeout=5)
                for _ in range(MAX_CONNECTIONS)]
        try:
            time.sleep(0.5)
            start = time.monotonic()
            status, doc, _ = raw(server, f"GET /api/state HTTP/1.1\r\nX-Optcal-Token: "
                                 f"{server.token}\r\n\r\n".encode(), timeout=5)
            assert status == 503 and time.monotonic() - start < 3
            one_line_error(doc)
            # a client that vanishes mid-body (a reset): no traceback either
            vanishing = idle.pop()
            vanishing.sendall(post(server, b'{"placement": "A"')[:-5])
            vanishing.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            vanishing.close()
            # the idle ones are dropped after the total timeout; then it serves again
            deadline = time.monotonic() + CONNECTION_TIMEOUT_S + 10
            while time.monotonic() < deadline:
                status, doc, _ = raw(server, f"GET /api/state HTTP/1.1\r\nX-Optcal-Token: "
                                     f"{server.token}\r\n\r\n".encode(), timeout=5)
                if status == 200:
                    break
                time.sleep(0.5)
            assert status == 200 and doc["done"] == 0
        finally:
            for sock in idle:
                sock.close()
        assert server.touch()[0] == 200
        code, _, err = server.stop()
    assert code == 0 and err == ""
