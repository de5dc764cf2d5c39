"""The capture server: the standard library's ThreadingHTTPServer, a JSON API and the page.

Security: it listens on loopback unless told otherwise; every request, whatever its method,
must carry the run's random token (query ``token=`` or header ``X-Optcal-Token``) or gets
403; then a request from another site (an ``Origin`` or ``Sec-Fetch-Site`` that is not this
server's, or a ``Host`` that is not its address) gets 403 too, and a method other than GET
and POST 405. The page names no file (the server serves a fixed set of files: the page's
own, and the report once written). A POST needs ``Content-Length`` (411) and at most
``MAX_BODY`` bytes (413); a body that is not a small JSON object gets 400 with a one-line
JSON error. A connection may last ``CONNECTION_TIMEOUT_S`` in all and at most
``MAX_CONNECTIONS`` are served at once (503 beyond). Answers are never cached and the page
may load nothing from elsewhere; nothing but what was recorded reaches the terminal.

Routes: ``GET /`` (the page), ``GET /static/app.js`` and ``/static/style.css``,
``GET /api/state``, ``POST /api/touch``, ``POST /api/finish``, ``GET /report.pdf``.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import secrets
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from urllib.parse import parse_qs, urlsplit

from optcal.capture.session import CaptureSession, RequestError
from optcal.capture.sources import SourceError
from optcal.exceptions import OptcalError

MAX_BODY = 16 * 1024  # bytes; a touch is under 300
MAX_DEPTH = 3  # nesting of a body's JSON: an object of lists of numbers is 2
MAX_MESSAGE = 400  # characters of an error message
MAX_CONNECTIONS = 32  # served at once; a browser opens 6
CONNECTION_TIMEOUT_S = 10.0  # a whole connection: the request, the work and the answer
IO_TIMEOUT_S = 5.0  # one read or write of a connection
SERVED_METHODS = ("GET", "POST")
TOKEN_PLACEHOLDER = "__OPTCAL_TOKEN__"
STATIC = {"/static/app.js": ("app.js", "text/javascript; charset=utf-8"),
          "/static/style.css": ("style.css", "text/css; charset=utf-8")}
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Content-Security-Policy": "default-src 'none'; script-src 'self'; style-src 'self'; "
                               "img-src 'self' data:; connect-src 'self'; "
                               "frame-ancestors 'none'; base-uri 'none'; form-action 'none'",
}


def new_token() -> str:
    """A random token for one run (URL-safe, 32 bytes of entropy)."""
    return secrets.token_urlsafe(32)


def static_text(name: str) -> str:
    """A file of the page (package data ``optcal/capture/static``)."""
    return (resources.files("optcal.capture") / "static" / name).read_text(encoding="utf-8")


class CaptureServer(ThreadingHTTPServer):
    """A ThreadingHTTPServer bound to one session and one token, which serves at most
    ``MAX_CONNECTIONS`` connections at once and cuts each after ``CONNECTION_TIMEOUT_S``."""

    daemon_threads = True
    allow_reuse_address = True
    request_queue_size = MAX_CONNECTIONS

    def __init__(self, address: tuple[str, int], session: CaptureSession, token: str):
        self.session = session
        self.token = token
        self.page = static_text("index.html").replace(TOKEN_PLACEHOLDER, token)
        self.files = {path: (static_text(name).encode("utf-8"), kind)
                      for path, (name, kind) in STATIC.items()}
        self._deadlines: dict[socket.socket, float] = {}  # open connections, monotonic s
        self._deadlines_lock = threading.Lock()
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        super().__init__(address, CaptureHandler)

    def url(self) -> str:
        host, port = self.server_address[:2]
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{port}/?token={self.token}"

    # ----------------------------------------------------------------- connections
    def process_request(self, request, client_address):
        with self._deadlines_lock:
            busy = len(self._deadlines) >= MAX_CONNECTIONS
            if not busy:
                self._deadlines[request] = time.monotonic() + CONNECTION_TIMEOUT_S
        if busy:
            _refuse_busy(request)
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def shutdown_request(self, request):
        with self._deadlines_lock:
            self._deadlines.pop(request, None)
        super().shutdown_request(request)

    def service_actions(self):
        """Between requests (every poll interval): cut the connections past their deadline
        (their thread then ends on the closed socket)."""
        now = time.monotonic()
        with self._deadlines_lock:
            late = [sock for sock, deadline in self._deadlines.items() if deadline < now]
        for sock in late:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def handle_error(self, request, client_address):
        """A client that went away is no news; anything else is one line on stderr."""
        exc = sys.exc_info()[1]
        if isinstance(exc, OSError):
            return
        sys.stderr.write(f"optcal capture: a request failed: {type(exc).__name__}: "
                         f"{_one_line(exc)}\n")

    # ----------------------------------------------------------------- who may ask
    def served_hosts(self, local_address: str) -> set[str]:
        """The host names a request may give (``Host``, ``Origin``): the address it came in
        on, the one listened on, and ``localhost`` on loopback; lower case, IPv6 bracketed."""
        names = {_unmapped(local_address), self.server_address[0]} - {"0.0.0.0", "::"}
        if any(_is_loopback(name) for name in names):
            names.add("localhost")
        return {f"[{name}]" if ":" in name else name for name in names}


def _refuse_busy(request) -> None:
    """503 to a connection over the cap, without waiting for it (nor reading its token)."""
    body = json.dumps({"error": f"busy: {MAX_CONNECTIONS} connections are open; try again "
                                "in a few seconds"}).encode()
    head = (f"HTTP/1.0 503 Service Unavailable\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(body)}\r\nRetry-After: {int(CONNECTION_TIMEOUT_S)}\r\n"
            "Connection: close\r\n\r\n").encode()
    try:
        request.setblocking(False)
        try:
            request.recv(65536)  # what arrived already (closing on unread data resets)
        except BlockingIOError:
            pass
        request.send(head + body)
    except OSError:
        pass


def _unmapped(address: str) -> str:
    """An IPv4 address as itself when a dual-stack socket gives it as ``::ffff:a.b.c.d``."""
    try:
        mapped = getattr(ipaddress.ip_address(address), "ipv4_mapped", None)
    except ValueError:
        return address
    return str(mapped) if mapped is not None else address


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class CaptureHandler(BaseHTTPRequestHandler):
    """One request: token first, then where it comes from, then the method and the route."""

    server: CaptureServer
    server_version = "optcal-capture"
    sys_version = ""
    timeout = IO_TIMEOUT_S  # one read or write; the server cuts the whole connection
    default_request_version = "HTTP/1.0"  # a garbled request line's error has a status line

    def log_message(self, format, *args):  # noqa: A002 (BaseHTTPRequestHandler's API)
        pass  # quiet: the terminal shows what was recorded, not every request

    def __getattr__(self, name: str):
        """Every method not served (TRACE, PROPFIND, ...): the token, then 405."""
        if name.startswith("do_"):
            return self._not_allowed
        raise AttributeError(name)

    def send_error(self, code, message=None, explain=None):
        """The standard library's errors (a garbled request line, ...) as one-line JSON."""
        self.close_connection = True
        status = HTTPStatus(code)
        self._error(status, message or status.phrase)

    # ----------------------------------------------------------------- dispatch
    def do_GET(self):  # noqa: N802 (BaseHTTPRequestHandler's API)
        path = self._authorised()
        if path is None:
            return
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, self.server.page.encode("utf-8"), "text/html; "
                       "charset=utf-8")
        elif path in self.server.files:
            body, kind = self.server.files[path]
            self._send(HTTPStatus.OK, body, kind)
        elif path == "/api/state":
            try:
                state = self.server.session.state()
            except Exception as exc:  # one line, and the server lives
                self._error(HTTPStatus.INTERNAL_SERVER_ERROR,
                            f"internal error: {type(exc).__name__}: {_one_line(exc)}")
            else:
                self._json(HTTPStatus.OK, state)
        elif path == "/report.pdf":
            self._report()
        elif path in ("/api/touch", "/api/finish"):
            self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{path} takes POST", {"Allow": "POST"})
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no such page: {path}")

    def do_POST(self):  # noqa: N802
        path = self._authorised()
        if path is None:
            return
        if path not in ("/api/touch", "/api/finish"):
            if path in ("/", "/index.html", "/api/state", "/report.pdf", *self.server.files):
                self._error(HTTPStatus.METHOD_NOT_ALLOWED, f"{path} takes GET",
                            {"Allow": "GET"})
            else:
                self._error(HTTPStatus.NOT_FOUND, f"no POST to {path}")
            return
        raw = self._body()
        if raw is None:
            return
        session = self.server.session
        try:
            if path == "/api/touch":
                answer = session.record(parse_body(raw, required=True))
            else:
                parse_body(raw, required=False)
                answer = session.finish()
        except RequestError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
        except SourceError as exc:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, str(exc))
        except (OptcalError, OSError) as exc:
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, _one_line(exc))
        except Exception as exc:  # an internal failure: still one line, and the server lives
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR,
                        f"internal error: {type(exc).__name__}: {_one_line(exc)}")
        else:
            self._json(HTTPStatus.OK, answer)

    # ----------------------------------------------------------------- pieces
    def _authorised(self) -> str | None:
        """The request's path when it carries the token and comes from this server's page
        (or no page); otherwise 403 and None."""
        parts = urlsplit(self.path)
        given = self.headers.get("X-Optcal-Token")
        if given is None:
            given = (parse_qs(parts.query).get("token") or [""])[0]
        if not hmac.compare_digest(given.encode("utf-8", "replace"),
                                   self.server.token.encode("utf-8")):
            self._error(HTTPStatus.FORBIDDEN, "a valid token is required (open the URL that "
                        "optcal capture printed)")
            return None
        refused = self._foreign()
        if refused is not None:
            self._error(HTTPStatus.FORBIDDEN, refused)
            return None
        return parts.path

    def _foreign(self) -> str | None:
        """Why the request comes from elsewhere than this server's page, or None: a Host
        that is not this server's address (DNS rebinding), an Origin of another site, a
        browser's Sec-Fetch-Site saying cross-site."""
        local_host, port = self.connection.getsockname()[:2]
        allowed = {f"{name}:{port}" for name in self.server.served_hosts(local_host)}
        host = self.headers.get("Host")
        if host is not None and host.strip().lower() not in allowed:
            return (f"Host {host.strip()!r} is not this server's address (open the URL that "
                    "optcal capture printed)")
        origin = self.headers.get("Origin")
        if origin is not None and origin.strip().lower() not in {f"http://{a}"
                                                                   for a in allowed}:
            return f"requests from another origin ({origin.strip()!r}) are refused"
        site = self.headers.get("Sec-Fetch-Site")
        if site is not None and site.strip().lower() not in ("same-origin", "none"):
            return f"{site.strip()} requests are refused (Sec-Fetch-Site)"
        return None

    def _not_allowed(self):
        if self._authorised() is not None:
            self._error(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and POST are served",
                        {"Allow": ", ".join(SERVED_METHODS)})

    def _body(self) -> bytes | None:
        """The raw body, or None after answering 400/411/413 (or when the client went
        away)."""
        if self.headers.get("Transfer-Encoding") is not None:
            self.close_connection = True
            self._error(HTTPStatus.LENGTH_REQUIRED, "give Content-Length: bodies sent in "
                        "chunks (Transfer-Encoding) are not accepted")
            return None
        lengths = self.headers.get_all("Content-Length") or []
        if not lengths:
            self.close_connection = True
            self._error(HTTPStatus.LENGTH_REQUIRED, "a POST needs Content-Length")
            return None
        text = lengths[0].strip()
        if len(set(v.strip() for v in lengths)) > 1 or not (text.isascii() and text.isdigit()):
            self.close_connection = True
            self._error(HTTPStatus.BAD_REQUEST, "bad Content-Length")
            return None
        length = int(text)
        if length > MAX_BODY:
            self.close_connection = True  # the body is not read
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                        f"the body is {length} bytes; at most {MAX_BODY} are accepted")
            return None
        raw = self.rfile.read(length) if length else b""
        if len(raw) < length:  # the client went away or the connection was cut
            self.close_connection = True
            return None
        return raw

    def _report(self):
        path = self.server.session.report_file()
        if path is None:
            self._error(HTTPStatus.NOT_FOUND, "no report yet: it is written when the "
                        "capture is finished")
            return
        self._send(HTTPStatus.OK, path.read_bytes(), "application/pdf",
                   {"Content-Disposition": f'inline; filename="{path.name}"'})

    def _json(self, status: HTTPStatus, doc, extra: dict[str, str] | None = None) -> None:
        body = json.dumps(_finite(doc), allow_nan=False).encode("utf-8")
        self._send(status, body, "application/json", extra)

    def _error(self, status: HTTPStatus, message: str,
               extra: dict[str, str] | None = None) -> None:
        text = _one_line(message)
        if len(text) > MAX_MESSAGE:
            text = text[:MAX_MESSAGE - 3] + "..."
        self._json(status, {"error": text}, extra)

    def _send(self, status: HTTPStatus, body: bytes, kind: str,
              extra: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        for name, value in {**SECURITY_HEADERS, **(extra or {})}.items():
            self.send_header(name, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)


def parse_body(raw: bytes, required: bool):
    """The JSON document of a request body (``{}`` for an empty one unless ``required``);
    RequestError (one line) for anything else than UTF-8 JSON nested at most
    ``MAX_DEPTH`` deep."""
    if not raw.strip():
        if required:
            raise RequestError("the body is empty: send a JSON object ({} reads the next "
                               "touch from the source)")
        return {}
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise RequestError("malformed JSON: the body is not UTF-8") from None
    if _nesting(text) > MAX_DEPTH:
        raise RequestError(f"malformed JSON: nested more than {MAX_DEPTH} deep")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:  # also a number of over 4300 digits
        raise RequestError(f"malformed JSON ({_one_line(exc)})") from None


def _nesting(text: str) -> int:
    """How deep the brackets of a JSON text go (outside strings), without parsing it."""
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth -= 1
    return deepest


def _finite(doc):
    """The document with non-finite numbers as null (JSON has no NaN)."""
    if isinstance(doc, dict):
        return {k: _finite(v) for k, v in doc.items()}
    if isinstance(doc, (list, tuple)):
        return [_finite(v) for v in doc]
    if isinstance(doc, float) and not math.isfinite(doc):
        return None
    return doc


def _one_line(exc) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def make_server(session: CaptureSession, host: str = "127.0.0.1", port: int = 8765,
                token: str | None = None) -> CaptureServer:
    """A server for ``session`` on ``host:port`` (port 0: a free one), not yet serving."""
    return CaptureServer((host, port), session, token or new_token())
