"""The web UI's HTTP server (FastAPI + uvicorn): a page, a JSON API and server-sent events.

Routes (all behind the access token):

* ``GET /`` – the page (``static/index.html``). Opened as ``/?token=TOKEN`` (the
  address ffusion prints), it sets the token as an ``HttpOnly``, ``SameSite=Strict``
  cookie and redirects to ``/``, so the token does not travel in further URLs.
* ``GET /api/state`` – :class:`~ffframework.ui.session.SessionState` as JSON.
* ``GET /api/events`` – the same state as server-sent events, a few times a second.
* ``GET /api/image/{which}.png`` – newest frame, ``which`` = ``rgb`` | ``overlay``;
  ``?keyframe=ID`` for a keyframe.
* ``GET /api/segmentation`` – pixels per class of the current segmentation (``?keyframe=ID``).
* ``POST /api/clicks`` – ``{"keyframe": ID, "u": U, "v": V, "class": NAME}``.
* ``DELETE /api/clicks/last`` – undo the newest click.
* ``POST /api/text`` – ``{"text": "mug, chair", "threshold": T}``: query by phrases
  (optional threshold; empty text clears the query).
* ``POST /api/save`` / ``POST /api/export`` – save the map / export the labelled mesh.

Every request passes :class:`RequestGuard` first, in this order:

1. ``Host`` must name this server: the bound address, ``localhost``, a loopback
   address or a name of ``allowed_hosts`` (for a wildcard bind, ``0.0.0.0`` / ``::``,
   also any IP address and the machine's host name), else 400. This stops DNS
   rebinding, where a foreign web page's own name is made to point at this server.
2. The token, from ``Authorization: Bearer TOKEN``, ``?token=TOKEN`` or the cookie
   (in that order), else 401. There is always a token.
3. State-changing requests (anything but GET, HEAD, OPTIONS) whose ``Origin`` (or,
   without one, ``Referer``) is not this server's own origin are refused with 403
   (cross-site request forgery: a form on another page posting here). Requests
   authenticated by the cookie alone that a browser marks as coming from another
   site (``Sec-Fetch-Site``) are refused the same way.
4. The body may be at most ``max_body_bytes``: a larger ``Content-Length`` is refused
   at once, a chunked body as soon as it grows past the limit while it is read (413).

Every refusal and every bad request is a 4xx answer with ``{"detail": "..."}`` that
names the problem and changes nothing; malformed bodies (bad JSON, wrong types,
``NaN``) are 422.
"""

from __future__ import annotations

import asyncio
import dataclasses
import hmac
import ipaddress
import json
import math
import re
import secrets
import socket
import threading
import time
from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import cookie_parser

from ffframework.ui.session import LiveSession, SessionError, validate_click

STATIC_DIR = Path(__file__).parent / "static"
MAX_BODY_BYTES = 4096
#: Shortest access token accepted.
MIN_TOKEN_LENGTH = 16
#: Methods that change nothing; every other method gets the Origin check.
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

_TOKEN_CHARS = re.compile(r"[A-Za-z0-9._~-]+")
_HOST_NAME = re.compile(r"[a-z0-9]([a-z0-9_-]*[a-z0-9])?(\.[a-z0-9]([a-z0-9_-]*[a-z0-9])?)*")
_SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"content-security-policy", b"frame-ancestors 'none'"),
    (b"referrer-policy", b"no-referrer"),
]

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class ClickRequest(BaseModel):
    """Body of ``POST /api/clicks``."""

    model_config = ConfigDict(populate_by_name=True, extra="forbid", strict=True)

    keyframe: int
    u: float = Field(allow_inf_nan=False)
    v: float = Field(allow_inf_nan=False)
    cls: str = Field(alias="class", max_length=256)


class TextRequest(BaseModel):
    """Body of ``POST /api/text``."""

    model_config = ConfigDict(extra="forbid", strict=True)

    text: str = Field(max_length=1024)
    threshold: float | None = Field(default=None, allow_inf_nan=False)


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses."""
    if host.lower().rstrip(".") == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _is_wildcard(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.strip("[]")).is_unspecified
    except ValueError:
        return False


def generate_token() -> str:
    """A fresh random access token (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def check_token(token: Any, where: str = "the web UI access token") -> str:
    """``token`` when it is usable as an access token.

    Args:
        token: The token.
        where: Where it came from, for the message (``FFUSION_WEB_TOKEN``, a file, ...).

    Raises:
        ValueError: Not a string, empty (which would switch authentication off),
            shorter than :data:`MIN_TOKEN_LENGTH` or with characters outside
            ``A-Z a-z 0-9 . _ ~ -`` (it travels in URLs, headers and a cookie).
    """
    if not isinstance(token, str):
        raise ValueError(f"{where} must be a string, got {type(token).__name__}")
    if not token:
        raise ValueError(
            f"{where} is empty; the web UI always requires an access token "
            "(leave it unset to have one generated)"
        )
    if len(token) < MIN_TOKEN_LENGTH:
        raise ValueError(
            f"{where} is {len(token)} characters long; use at least {MIN_TOKEN_LENGTH} "
            "(or leave it unset to have one generated)"
        )
    if not _TOKEN_CHARS.fullmatch(token):
        raise ValueError(f"{where} may only contain the characters A-Z a-z 0-9 . _ ~ -")
    return token


def split_host(value: str | None) -> tuple[str, int | None] | None:
    """``(host, port)`` of a ``Host`` header (``name``, ``name:port``, ``[v6]:port``).

    The host is lower-cased and IPv6 brackets and a trailing dot removed. None when the
    value is missing or malformed.
    """
    if not value:
        return None
    value = value.strip().lower()
    port: int | None = None
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        host, rest = value[1:end], value[end + 1 :]
        if rest:
            if not rest.startswith(":"):
                return None
            port_text = rest[1:]
        else:
            port_text = None
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            return None
    else:
        host, sep, port_text = value.partition(":")
        if not sep:
            port_text = None
        host = host.rstrip(".")
        if not host:
            return None
    if port_text is not None:
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            return None
        port = int(port_text)
    return host, port


class HostPolicy:
    """Which ``Host`` names reach this server (the DNS-rebinding check).

    Args:
        bind_host: The address the server is bound to.
        allowed_hosts: Further names (or addresses) users reach it by.
    """

    def __init__(self, bind_host: str, allowed_hosts: Iterable[str] = ()) -> None:
        self.wildcard = _is_wildcard(bind_host)
        names = {"localhost", bind_host.strip("[]").lower().rstrip(".")}
        for name in allowed_hosts:
            parsed = split_host(str(name))
            if parsed is None or parsed[1] is not None:
                raise ValueError(
                    f"web.allowed_hosts: {name!r} is not a host name or address "
                    "(give names without port, e.g. robot.local)"
                )
            names.add(parsed[0])
        if self.wildcard:  # the machine's own name (no DNS lookup: it may hang offline)
            names.add(socket.gethostname().lower().rstrip("."))
        self.names = frozenset(n for n in names if n)

    def allows(self, host: str) -> bool:
        """True when ``host`` (lower-case, no port) names this server."""
        if host in self.names:
            return True
        try:
            address = ipaddress.ip_address(host)
        except ValueError:
            return False
        # An address in Host cannot be a rebinding attack (the browser's origin is that
        # address itself); loopback always reaches a loopback-bound server.
        return address.is_loopback or self.wildcard

    def describe(self) -> str:
        """The allowed names, for messages."""
        extra = ", any IP address" if self.wildcard else ", loopback addresses"
        return ", ".join(sorted(self.names)) + extra


def _json_response(
    status: int, detail: str, extra_headers: Iterable[tuple[str, str]] = ()
) -> tuple[int, list[tuple[bytes, bytes]], bytes]:
    """A refusal: ``(status, headers, body)``; the connection is closed after it."""
    body = json.dumps({"detail": detail}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        (b"connection", b"close"),  # the rest of a refused body is never read
    ]
    headers += [(k.encode(), v.encode()) for k, v in extra_headers]
    return status, headers, body


class RequestGuard:
    """ASGI middleware: Host, token, Origin and body-size checks before the app sees a request.

    Args:
        app: The wrapped ASGI app.
        token: The access token (always required).
        hosts: Which ``Host`` names are this server.
        max_body_bytes: Largest request body accepted.
    """

    def __init__(self, app: ASGIApp, token: str, hosts: HostPolicy, max_body_bytes: int) -> None:
        self.app = app
        self.token = token.encode()
        self.hosts = hosts
        self.max_body_bytes = int(max_body_bytes)

    @staticmethod
    def cookie_name(scope: Scope) -> str:
        """Name of the token cookie: one per port, so two servers on a host do not clash."""
        server = scope.get("server") or (None, None)
        return f"ffusion_token_{server[1] or 'default'}"

    def _matches(self, given: str) -> bool:
        return hmac.compare_digest(given.encode("utf-8", "replace"), self.token)

    def _authenticate(self, scope: Scope, headers: Headers) -> str | None:
        """``"header"``, ``"query"`` or ``"cookie"`` when the token came that way, else None."""
        auth = headers.get("authorization")
        if auth is not None:
            scheme, _, value = auth.partition(" ")
            return "header" if scheme.lower() == "bearer" and self._matches(value.strip()) else None
        query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        if "token" in query:
            return "query" if self._matches(query["token"][-1]) else None
        cookies = cookie_parser(headers.get("cookie", ""))
        given = cookies.get(self.cookie_name(scope))
        if given is not None and self._matches(given):
            return "cookie"
        return None

    @staticmethod
    def _same_origin(value: str, host: tuple[str, int | None]) -> bool:
        try:
            url = urlsplit(value)
            port = url.port
        except ValueError:
            return False
        if url.scheme != "http" or not url.hostname:
            return False
        theirs = (url.hostname.lower().rstrip("."), port or 80)
        return theirs == (host[0], host[1] or 80)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Check the request; answer a refusal directly or pass it on to the app."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_secured(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = dict(message)
                message["headers"] = [*message.get("headers", []), *_SECURITY_HEADERS]
            await send(message)

        refusal, replay = await self._check(scope, receive)
        if refusal is not None:
            status, headers, body = refusal
            await send_secured(
                {"type": "http.response.start", "status": status, "headers": headers}
            )
            await send_secured({"type": "http.response.body", "body": body})
            return

        queued = list(replay)

        async def receive_replayed() -> Message:
            if queued:
                return queued.pop(0)
            return await receive()

        await self.app(scope, receive_replayed, send_secured)

    async def _check(
        self, scope: Scope, receive: Receive
    ) -> tuple[tuple[int, list[tuple[bytes, bytes]], bytes] | None, list[Message]]:
        """``(refusal or None, the body messages read)``."""
        headers = Headers(scope=scope)
        host_header = headers.get("host")
        host = split_host(host_header)
        if host is None:
            return _json_response(400, f"missing or malformed Host header {host_header!r}"), []
        if not self.hosts.allows(host[0]):
            return _json_response(
                400,
                f"Host {host[0]!r} is not this server's address (allowed: "
                f"{self.hosts.describe()}); add the name to web.allowed_hosts to reach it by it",
            ), []
        how = self._authenticate(scope, headers)
        if how is None:
            return _json_response(
                401,
                "missing or wrong access token: open the address ffusion printed "
                "(it ends in ?token=...) or send 'Authorization: Bearer TOKEN'",
            ), []
        method = scope["method"].upper()
        if method not in SAFE_METHODS:
            for name in ("origin", "referer"):
                value = headers.get(name)
                if value is not None:
                    if not self._same_origin(value, host):
                        return _json_response(
                            403,
                            f"cross-site request refused: {name.capitalize()} {value!r} is not "
                            "this server's page",
                        ), []
                    break
        if how == "cookie" and headers.get("sec-fetch-site") in ("cross-site", "same-site"):
            return _json_response(
                403, "cross-site request refused: the page of another site sent it"
            ), []
        too_large = _json_response(413, f"request body larger than {self.max_body_bytes} bytes")
        length = headers.get("content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body_bytes):
            return too_large, []
        # Read the body here, at most max_body_bytes of it: a chunked body (no length)
        # is refused as soon as it grows past the limit, never read whole.
        messages: list[Message] = []
        size = 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.max_body_bytes:
                return too_large, []
            if not message.get("more_body", False):
                break
        if how == "query" and method == "GET" and scope.get("path") == "/":
            cookie = (
                f"{self.cookie_name(scope)}={self.token.decode()}; "
                "HttpOnly; SameSite=Strict; Path=/"
            )
            status, headers_out, body = _json_response(303, "see /")
            headers_out += [(b"location", b"/"), (b"set-cookie", cookie.encode())]
            headers_out.append((b"cache-control", b"no-store"))
            return (status, headers_out, body), []
        return None, messages


def _finite(value: Any) -> Any:
    """``value`` with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _validation_message(errors: Iterable[dict[str, Any]]) -> str:
    """One line naming what is wrong with a request (the input values left out: may be NaN)."""
    parts = []
    for err in errors:
        if err.get("type") == "json_invalid":
            reason = (err.get("ctx") or {}).get("error", "")
            parts.append(f"the body is not valid JSON ({reason})" if reason else "bad JSON")
            continue
        loc = [str(x) for x in err.get("loc", ()) if x not in ("body", "query", "path")]
        parts.append(f"{'.'.join(loc) or 'body'}: {err.get('msg', 'invalid')}")
    text = "; ".join(parts[:5]) or "malformed request"
    return f"invalid request: {text}"[:500]


def create_app(
    session: LiveSession,
    token: str,
    event_interval_s: float = 0.25,
    max_body_bytes: int = MAX_BODY_BYTES,
    closing: threading.Event | None = None,
    bind_host: str = "127.0.0.1",
    allowed_hosts: Iterable[str] = (),
) -> ASGIApp:
    """Build the ASGI app serving ``session``, wrapped in :class:`RequestGuard`.

    Args:
        session: The live system or saved map.
        token: Access token required on every request (see :func:`check_token`).
        event_interval_s: Period of the server-sent state events.
        max_body_bytes: Larger request bodies are refused with 413.
        closing: Set when the server shuts down; open event streams then end.
        bind_host: The address the server is bound to (for the ``Host`` check).
        allowed_hosts: Further host names the server may be reached by.

    Raises:
        ValueError: The token is missing or unusable, or an allowed host is malformed.
    """
    token = check_token(token)
    hosts = HostPolicy(bind_host, allowed_hosts)
    closing = closing or threading.Event()
    app = FastAPI(title="ffusion live labelling", docs_url=None, redoc_url=None, openapi_url=None)
    page = (STATIC_DIR / "index.html").read_text(encoding="utf-8")
    _add_error_handlers(app)
    _add_page_route(app, page)
    _add_state_routes(app, session, event_interval_s, closing)
    _add_view_routes(app, session)
    _add_labelling_routes(app, session)
    _add_output_routes(app, session)
    return RequestGuard(app, token, hosts, max_body_bytes)


def _add_error_handlers(app: FastAPI) -> None:
    """Every error becomes a JSON ``{"detail": one line}`` with its status code.

    Session errors keep their status, invalid requests are 422 with the fields named,
    HTTP errors keep theirs, and anything else is a 500 naming the exception.
    """

    @app.exception_handler(SessionError)
    async def session_error(_: Request, exc: SessionError):
        return JSONResponse({"detail": str(exc)}, status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_: Request, exc: RequestValidationError):
        return JSONResponse({"detail": _validation_message(exc.errors())}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException):
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return JSONResponse({"detail": detail}, status_code=exc.status_code, headers=exc.headers)

    @app.exception_handler(Exception)
    async def internal_error(_: Request, exc: Exception):
        return JSONResponse(
            {"detail": f"internal error: {type(exc).__name__}: {exc}"[:500]}, status_code=500
        )


def _add_page_route(app: FastAPI, page: str) -> None:
    """``GET /``: the labelling page (HTML text ``page``), never cached."""

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(page, headers={"Cache-Control": "no-store"})


def _add_state_routes(
    app: FastAPI, session: LiveSession, event_interval_s: float, closing: threading.Event
) -> None:
    """``GET /api/state`` (the session's state once) and ``GET /api/events`` (its changes).

    Args:
        app: The app to add the routes to.
        session: Whose state is served.
        event_interval_s: Period of the server-sent events (a keep-alive when unchanged).
        closing: Set when the server shuts down; open event streams then end.
    """

    @app.get("/api/state")
    async def state() -> JSONResponse:  # cheap: answered on the event loop, never queued
        return JSONResponse(_finite(dataclasses.asdict(session.state())))

    @app.get("/api/events")
    async def events(request: Request) -> StreamingResponse:
        async def stream():
            last = None
            while not closing.is_set() and not await request.is_disconnected():
                payload = json.dumps(_finite(dataclasses.asdict(session.state())))
                if payload != last:
                    yield f"data: {payload}\n\n"
                    last = payload
                else:
                    yield ": keep-alive\n\n"
                await asyncio.sleep(event_interval_s)

        return StreamingResponse(
            stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"}
        )


def _add_view_routes(app: FastAPI, session: LiveSession) -> None:
    """``GET /api/image/{rgb,overlay}.png`` and ``GET /api/segmentation`` of a keyframe."""

    @app.get("/api/image/{which}.png")
    def image(which: str, keyframe: int | None = Query(default=None)) -> Response:
        if which not in ("rgb", "overlay"):
            raise SessionError(f"unknown image {which!r}; use rgb or overlay", status=404)
        png = session.image_png(which, keyframe)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})

    @app.get("/api/segmentation")
    def segmentation(keyframe: int | None = Query(default=None)) -> dict[str, Any]:
        return {"keyframe": keyframe, "counts": session.segmentation_counts(keyframe)}


def _add_labelling_routes(app: FastAPI, session: LiveSession) -> None:
    """``POST /api/clicks``, ``POST /api/text`` and ``DELETE /api/clicks/last`` (undo)."""

    @app.post("/api/clicks")
    def add_click(req: ClickRequest) -> dict[str, Any]:
        name = validate_click(session, req.keyframe, req.u, req.v, req.cls)
        return session.add_click(req.keyframe, req.u, req.v, name)

    @app.post("/api/text")
    def text_query(req: TextRequest) -> dict[str, Any]:
        return session.set_text_query(req.text, req.threshold)

    @app.delete("/api/clicks/last")
    def undo() -> dict[str, Any]:
        return session.undo_click()


def _add_output_routes(app: FastAPI, session: LiveSession) -> None:
    """``POST /api/save`` (the map) and ``POST /api/export`` (the labelled mesh)."""

    @app.post("/api/save")
    def save() -> dict[str, str]:
        return {"path": session.save_map()}

    @app.post("/api/export")
    def export() -> dict[str, str]:
        return {"path": session.export_mesh()}


class WebUI:
    """Runs the server in a background thread next to the online loop.

    Args:
        session: What to serve.
        host: Bind address.
        port: TCP port (0 picks a free one; see :attr:`url`).
        token: Access token; generated when None (see :func:`check_token`).
        allowed_hosts: Further host names the server may be reached by (``Host`` check).
        max_body_bytes: Larger request bodies are refused with 413.

    Raises:
        ValueError: The token is unusable (e.g. empty) or an allowed host is malformed.
        OSError: The address cannot be bound.
    """

    def __init__(
        self,
        session: LiveSession,
        host: str = "127.0.0.1",
        port: int = 8765,
        token: str | None = None,
        allowed_hosts: Iterable[str] = (),
        max_body_bytes: int = MAX_BODY_BYTES,
    ) -> None:
        import uvicorn

        self.token = generate_token() if token is None else check_token(token)
        self.host = host
        self._closing = threading.Event()
        self.app = create_app(
            session,
            token=self.token,
            closing=self._closing,
            bind_host=host,
            allowed_hosts=allowed_hosts,
            max_body_bytes=max_body_bytes,
        )
        # Bind the socket here so a port of 0 resolves before serving starts.
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_STREAM)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._socket.bind((host.strip("[]"), port))
        except OSError:
            self._socket.close()
            raise
        self.port: int = self._socket.getsockname()[1]
        # Open event streams must not hold the process at exit: cancel them after 1 s.
        config = uvicorn.Config(
            self.app, log_level="warning", lifespan="off", timeout_graceful_shutdown=1
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run,
            kwargs={"sockets": [self._socket]},
            name="ffusion-web-ui",
            daemon=True,
        )

    def start(self, timeout_s: float = 10.0) -> WebUI:
        """Start serving; returns when the socket is bound."""
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"web UI could not start on {self.host}")
            time.sleep(0.02)
        return self

    @property
    def base_url(self) -> str:
        """The page's address without the token."""
        host = f"[{self.host.strip('[]')}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def url(self) -> str:
        """The page's address with the token: opening it logs the browser in."""
        return f"{self.base_url}?token={self.token}"

    def stop(self) -> None:
        """Stop serving and join the thread."""
        self._closing.set()  # event streams finish their current wait and end
        time.sleep(0.5)
        self._server.should_exit = True
        if self._thread.is_alive():
            self._thread.join(timeout=3)
        if self._thread.is_alive():
            self._server.force_exit = True
            self._thread.join(timeout=3)
        self._socket.close()
