"""The local labelling service: pages, clips and a small JSON API over a :class:`LabelStore`.

Built on the standard library's ``ThreadingHTTPServer``: the service is a handful of static
pages, three JSON endpoints and a token check, and a web framework would be a dependency for
every user of the library.
Everything the page needs (HTML, script, the domain picture, the clips) is served from
here, so nothing loads from remote storage. Every request must carry the session token.
"""

from __future__ import annotations

import hmac
import json
import secrets
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlencode, urlparse

from eps_torchrl.labelling.store import LabelError, LabelStore

MAX_BODY_BYTES = 4096  # an answer is ~60 bytes; anything much larger is refused unread
STATIC = {  # route -> (file in eps_torchrl/labelling/static, content type)
    "/": ("instructions.html", "text/html; charset=utf-8"),
    "/instructions": ("instructions.html", "text/html; charset=utf-8"),
    "/label": ("label.html", "text/html; charset=utf-8"),
    "/label.js": ("label.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}


def _static(name: str) -> bytes:
    return (resources.files("eps_torchrl.labelling") / "static" / name).read_bytes()


class LabellingServer:
    """Serves ``store`` on ``host:port`` (port 0: any free port) until :meth:`stop`.

    Args:
        store: the label database.
        background: PNG bytes drawn under path clips (the domain picture), or ``None``.
        host: the interface; the default keeps the service on this machine.
        port: the TCP port (0 picks a free one; see :attr:`url`).
        token: the session token every request must carry (default: a fresh random one).
    """

    def __init__(self, store: LabelStore, background: bytes | None = None, host: str = "127.0.0.1",
                 port: int = 8765, token: str | None = None) -> None:
        self.store, self.background = store, background
        self.token = token or secrets.token_urlsafe(16)
        handler = type("Handler", (_Handler,), {"service": self})
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The address to give labellers (it carries the token)."""
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/instructions?{urlencode({'token': self.token})}"

    def serve_forever(self) -> None:
        self.httpd.serve_forever(poll_interval=0.2)

    def start(self) -> LabellingServer:
        """Serves from a background thread (for recipes and tests); returns ``self``."""
        self._thread = threading.Thread(target=self.serve_forever, name="labelling", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)


class _Handler(BaseHTTPRequestHandler):
    service: LabellingServer
    server_version = "eps_torchrl-labelling/1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib's signature
        pass  # one line per request would drown a recipe's progress bar

    # ------------------------------------------------------------------ plumbing
    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, payload: dict[str, Any]) -> None:
        self._send(status, json.dumps(payload).encode(), "application/json")

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message})

    def _query(self) -> dict[str, str]:
        return {k: v[0] for k, v in parse_qs(urlparse(self.path).query).items()}

    def _authorised(self) -> bool:
        given = self.headers.get("X-Label-Token") or self._query().get("token", "")
        if hmac.compare_digest(given.encode(), self.service.token.encode()):
            return True
        self._error(HTTPStatus.FORBIDDEN, "missing or wrong session token; use the URL the service printed")
        return False

    # ------------------------------------------------------------------ routes
    def do_GET(self) -> None:  # noqa: N802 - stdlib's name
        route = urlparse(self.path).path
        if not self._authorised():
            return
        try:
            if route in STATIC:
                name, kind = STATIC[route]
                self._send(HTTPStatus.OK, _static(name), kind)
            elif route == "/domain.png":
                if self.service.background is None:
                    self._error(HTTPStatus.NOT_FOUND, "this service has no domain picture")
                else:
                    self._send(HTTPStatus.OK, self.service.background, "image/png")
            elif route == "/api/next":
                who = self._query().get("who", "")
                pair = self.service.store.next_pair(who)
                self._json(HTTPStatus.OK, {"pair": pair, "progress": self.service.store.progress(who)})
            elif route == "/api/progress":
                self._json(HTTPStatus.OK, self.service.store.progress(self._query().get("who")))
            else:
                self._error(HTTPStatus.NOT_FOUND, f"no page {route!r}")
        except LabelError as err:
            self._error(err.status, str(err))
        except Exception as err:  # noqa: BLE001 - a reply, not a dropped connection
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"the service failed: {type(err).__name__}")

    def do_POST(self) -> None:  # noqa: N802 - stdlib's name
        route = urlparse(self.path).path
        if not self._authorised():
            return
        if route != "/api/answer":
            self._error(HTTPStatus.NOT_FOUND, f"no endpoint {route!r}")
            return
        length = self.headers.get("Content-Length")
        if length is None or not length.isdigit():
            self._error(HTTPStatus.LENGTH_REQUIRED, "a Content-Length header is required")
            return
        if int(length) > MAX_BODY_BYTES:
            self.close_connection = True  # the body is left unread
            self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                        f"body of {length} bytes refused; allowed: up to {MAX_BODY_BYTES}")
            return
        try:
            body = json.loads(self.rfile.read(int(length)) or b"null")
        except (json.JSONDecodeError, UnicodeDecodeError):
            self._error(HTTPStatus.BAD_REQUEST, "the body is not JSON; send {pair_id, who, choice}")
            return
        if not isinstance(body, dict) or set(body) != {"pair_id", "who", "choice"}:
            keys = sorted(body) if isinstance(body, dict) else type(body).__name__
            self._error(HTTPStatus.BAD_REQUEST, f"body {keys} is not allowed; send exactly "
                                                "{pair_id, who, choice}")
            return
        try:
            answer = self.service.store.answer(body["pair_id"], body["who"], body["choice"])
        except LabelError as err:
            self._error(err.status, str(err))
            return
        except Exception as err:  # noqa: BLE001 - a reply, not a dropped connection
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"the service failed: {type(err).__name__}")
            return
        self._json(HTTPStatus.OK, {"answer_id": answer.id, "progress":
                                   self.service.store.progress(answer.annotator)})
