"""The web UI's server, tested with real HTTP requests against uvicorn on 127.0.0.1.

One server (port 0) serves an in-memory session for the whole module; each test
starts from an empty session. Attacks are sent as a browser (or a hostile page)
would send them: forged ``Host`` headers, cross-site form posts, chunked bodies
that never end, ``NaN`` in JSON.
"""

from __future__ import annotations

import io
import math
import socket
import threading
import time
from types import SimpleNamespace

import httpx
import numpy as np
import pytest
from PIL import Image

from ffframework.ui.server import (
    MIN_TOKEN_LENGTH,
    HostPolicy,
    WebUI,
    check_token,
    create_app,
    is_loopback,
    split_host,
)
from ffframework.ui.session import LiveSession, SessionError, SessionState

TOKEN = "test-token-0123456789abcdef"
LIMIT = 4096
TIMEOUT = 30.0  # generous: the machine may be loaded


class MemorySession(LiveSession):
    """A small in-memory session: two keyframes of 40x30, clicks in a list."""

    def __init__(self):
        self.lock = threading.Lock()
        self.reset()

    def reset(self):
        self.clicks: list[dict] = []
        self.classes: list[str] = []
        self.saved = 0
        self.exported = 0
        self.rates = (2.0, 1.0)

    def state(self):
        with self.lock:
            return SessionState(
                frame=3,
                frames_total=10,
                tracking_hz=self.rates[0],
                mapping_hz=self.rates[1],
                classes=list(self.classes),
                colours=[[255, 0, 0]] * len(self.classes),
                keyframes=[0, 2],
                clicks=list(self.clicks),
            )

    def image_size(self, keyframe):
        if keyframe not in (0, 2):
            raise SessionError(f"unknown keyframe {keyframe}", status=404)
        return 40, 30

    def image_png(self, which, keyframe=None):
        if keyframe is not None:
            self.image_size(keyframe)
        buf = io.BytesIO()
        Image.fromarray(np.zeros((30, 40, 3), np.uint8)).save(buf, format="PNG")
        return buf.getvalue()

    def add_click(self, keyframe, u, v, cls):
        with self.lock:
            click = {"frame": keyframe, "u": u, "v": v, "class": cls}
            self.clicks.append(click)
            if cls not in self.classes:
                self.classes.append(cls)
            return click

    def undo_click(self):
        with self.lock:
            if not self.clicks:
                raise SessionError("no click to undo", status=409)
            return self.clicks.pop()

    def segmentation_counts(self, keyframe=None):
        if keyframe is not None:
            self.image_size(keyframe)
        return {c: 10 for c in self.classes}

    def save_map(self):
        self.saved += 1
        return "/tmp/map.pt"

    def export_mesh(self):
        self.exported += 1
        return "/tmp/mesh.ply"


_SESSION = MemorySession()


@pytest.fixture(scope="module")
def ui():
    server = WebUI(_SESSION, host="127.0.0.1", port=0, token=TOKEN, allowed_hosts=["robot.local"])
    server.start()
    yield server
    server.stop()


@pytest.fixture
def session(ui):
    _SESSION.reset()
    return _SESSION


@pytest.fixture
def client(ui, session):
    with httpx.Client(
        base_url=ui.base_url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=TIMEOUT
    ) as c:
        yield c


@pytest.fixture
def anon(ui, session):
    """A client without credentials (a browser that has not logged in, or another page)."""
    with httpx.Client(base_url=ui.base_url, timeout=TIMEOUT) as c:
        yield c


def _detail(r: httpx.Response) -> str:
    """The JSON message of a refusal (every 4xx has one)."""
    assert r.headers["content-type"].startswith("application/json"), r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and detail, r.text
    return detail


def _raw(port: int, data: bytes, more: list[bytes] = (), timeout: float = TIMEOUT) -> bytes:
    """Send raw bytes, then read what the server answers (until it closes or stops)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(data)
        for chunk in more:
            try:
                s.sendall(chunk)
            except OSError:  # the server closed the connection: it has answered
                break
        out = b""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                part = s.recv(65536)
            except (TimeoutError, ConnectionResetError):
                break
            if not part:
                break
            out += part
            if b"\r\n\r\n" in out:
                head, _, body = out.partition(b"\r\n\r\n")
                length = [h for h in head.lower().split(b"\r\n") if h.startswith(b"content-length")]
                if length and len(body) >= int(length[0].split(b":")[1]):
                    break
        return out


# ---------------------------------------------------------------------------- the API


def test_page_state_images(client):
    assert "ffusion live labelling" in client.get("/").text
    assert client.get("/api/state").json()["keyframes"] == [0, 2]
    r = client.get("/api/image/rgb.png", params={"keyframe": 2})
    assert r.status_code == 200 and r.content[:4] == b"\x89PNG"
    assert client.get("/api/image/overlay.png").status_code == 200
    assert "rgb or overlay" in _detail(client.get("/api/image/other.png"))
    assert client.get("/api/image/rgb.png", params={"keyframe": 7}).status_code == 404
    assert r.headers["x-frame-options"] == "DENY"  # no framing by other pages


def test_click_undo_save_export(client, session):
    r = client.post("/api/clicks", json={"keyframe": 2, "u": 10.5, "v": 3, "class": " mug "})
    assert r.status_code == 200 and r.json()["class"] == "mug"
    assert client.get("/api/state").json()["classes"] == ["mug"]
    assert client.get("/api/segmentation", params={"keyframe": 0}).json()["counts"] == {"mug": 10}
    assert client.get("/api/segmentation", params={"keyframe": 9}).status_code == 404
    assert client.delete("/api/clicks/last").json()["class"] == "mug"
    assert "no click" in _detail(client.delete("/api/clicks/last"))
    assert client.post("/api/save").json() == {"path": "/tmp/map.pt"}
    assert client.post("/api/export").json() == {"path": "/tmp/mesh.ply"}


def test_any_unicode_class_name_is_accepted(client, session):
    for name in ("Stuhl-ä", "椅子", "tasse à café"):
        r = client.post("/api/clicks", json={"keyframe": 0, "u": 1, "v": 1, "class": name})
        assert r.status_code == 200 and r.json()["class"] == name
    assert client.get("/api/state").json()["classes"] == ["Stuhl-ä", "椅子", "tasse à café"]


def _click(**kw):
    return {"keyframe": 2, "u": 1, "v": 1, "class": "a", **kw}


@pytest.mark.parametrize(
    ("body", "status", "detail"),
    [
        (_click(u=40), 400, "outside"),
        (_click(u=-0.1), 400, "outside"),
        (_click(v=30.0), 400, "outside"),
        (_click(keyframe=5), 404, "unknown keyframe"),
        (_click(**{"class": "   "}), 400, "empty"),
        (_click(**{"class": "line\nbreak"}), 400, "control character U+000A"),
        (_click(**{"class": "nul\x00"}), 400, "control character U+0000"),
        (_click(**{"class": "tab\tname"}), 400, "control character U+0009"),
        (_click(**{"class": "rtl\u202eabc"}), 400, "U+202E"),
        (_click(**{"class": "x" * 65}), 400, "at most 64"),
        (_click(**{"class": "x" * 300}), 422, "class"),
        (_click(**{"class": 7}), 422, "class"),
        ({"keyframe": 2, "u": 1, "v": 1}, 422, "class"),
        (_click(u="nan"), 422, "u"),
        (_click(u="1"), 422, "u"),
        (_click(keyframe=True), 422, "keyframe"),
        (_click(keyframe=2.5), 422, "keyframe"),
        (_click(keyframe="2"), 422, "keyframe"),
        (_click(extra=1), 422, "extra"),
        ([1, 2], 422, "body"),
        ("a string", 422, "body"),
    ],
)
def test_bad_clicks_change_nothing(client, session, body, status, detail):
    r = client.post("/api/clicks", json=body)
    assert r.status_code == status, r.text
    assert detail in _detail(r)
    assert session.clicks == [] and session.classes == []


@pytest.mark.parametrize(
    ("raw", "content_type"),
    [
        (b'{"keyframe": 2, "u": NaN, "v": 1, "class": "a"}', "application/json"),
        (b'{"keyframe": 2, "u": Infinity, "v": 1, "class": "a"}', "application/json"),
        (b'{"keyframe": 2, "u": -Infinity, "v": 1, "class": "a"}', "application/json"),
        (b'{"keyframe": 2, "u": 1e999, "v": 1, "class": "a"}', "application/json"),
        (b'{"keyframe": 2, "u": 1, "v": 1, "class": "a"', "application/json"),  # cut off
        (b"\xff\xfe\x00garbage", "application/json"),
        (b"", "application/json"),
        (b"keyframe=2&u=1&v=1&class=a", "application/x-www-form-urlencoded"),
        (b'{"keyframe": 2, "u": 1, "v": 1, "class": "a"}', "text/plain"),
    ],
)
def test_malformed_bodies_are_4xx_with_a_message(client, session, raw, content_type):
    r = client.post("/api/clicks", content=raw, headers={"Content-Type": content_type})
    assert 400 <= r.status_code < 500, r.text
    _detail(r)
    assert session.clicks == []


@pytest.mark.parametrize(
    "query", ["keyframe=abc", "keyframe=1e400", "keyframe=", "keyframe=2.5", "keyframe=nan"]
)
def test_malformed_queries_are_4xx_with_a_message(client, query):
    for path in ("/api/image/rgb.png", "/api/segmentation"):
        r = client.get(f"{path}?{query}")
        assert 400 <= r.status_code < 500, r.text
        _detail(r)


def test_unknown_routes_and_methods_answer_json(client):
    assert client.get("/api/nothing").status_code == 404 and _detail(client.get("/api/nothing"))
    r = client.put("/api/clicks", json={})
    assert r.status_code == 405 and _detail(r)


def test_non_finite_rates_are_json_null(client, session):
    session.rates = (math.nan, math.inf)
    st = client.get("/api/state").json()
    assert st["tracking_hz"] is None and st["mapping_hz"] is None
    with client.stream("GET", "/api/events") as r:
        first = next(r.iter_lines())
    assert first.startswith("data: ") and "NaN" not in first and "Infinity" not in first


# ---------------------------------------------------------------------------- the token


def test_token_is_required_on_every_route(anon, session):
    for method, path in [
        ("GET", "/"),
        ("GET", "/api/state"),
        ("GET", "/api/events"),
        ("GET", "/api/image/rgb.png"),
        ("GET", "/api/segmentation"),
        ("POST", "/api/clicks"),
        ("DELETE", "/api/clicks/last"),
        ("POST", "/api/save"),
        ("POST", "/api/export"),
    ]:
        r = anon.request(method, path, json=_click() if method == "POST" else None)
        assert r.status_code == 401, (method, path, r.text)
        assert "access token" in _detail(r)
    assert session.clicks == [] and session.saved == 0 and session.exported == 0


@pytest.mark.parametrize(
    "kwargs",
    [
        {"params": {"token": "wrong"}},
        {"params": {"token": ""}},
        {"headers": {"Authorization": "Bearer wrong"}},
        {"headers": {"Authorization": f"Basic {TOKEN}"}},
        {"headers": {"Authorization": f"Bearer {TOKEN[:-1]}"}},
        {"headers": {"Cookie": "ffusion_token_1=" + TOKEN}},  # another server's cookie
    ],
)
def test_wrong_tokens_are_refused(anon, kwargs):
    assert anon.get("/api/state", **kwargs).status_code == 401


def test_bearer_header_and_query_token(anon):
    assert anon.get("/api/state", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
    assert anon.get("/api/state", params={"token": TOKEN}).status_code == 200


def test_opening_the_printed_address_sets_a_strict_httponly_cookie(ui, anon, session):
    r = anon.get(ui.url)  # not followed: see the redirect itself
    assert r.status_code == 303 and r.headers["location"] == "/"
    cookie = r.headers["set-cookie"]
    assert cookie.startswith(f"ffusion_token_{ui.port}={TOKEN};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and "Path=/" in cookie
    # from now on the cookie alone is enough: no URL carries the token
    assert anon.cookies.get(f"ffusion_token_{ui.port}") == TOKEN
    page = anon.get("/")
    assert page.status_code == 200 and "?token" not in str(page.url)
    assert "ffusion live labelling" in page.text
    assert anon.get("/api/state").status_code == 200
    assert anon.get("/api/image/rgb.png", params={"keyframe": 0}).content[:4] == b"\x89PNG"
    with anon.stream("GET", "/api/events") as ev:
        assert ev.status_code == 200 and next(ev.iter_lines()).startswith("data: ")
    origin = ui.base_url.rstrip("/")
    r = anon.post("/api/clicks", json=_click(), headers={"Origin": origin})
    assert r.status_code == 200 and [c["class"] for c in session.clicks] == ["a"]
    assert "location.search" not in page.text  # the page puts no token into its URLs


def test_token_checks():
    assert check_token("a" * MIN_TOKEN_LENGTH) == "a" * MIN_TOKEN_LENGTH
    with pytest.raises(ValueError, match="empty; the web UI always requires an access token"):
        check_token("")
    with pytest.raises(ValueError, match="at least 16"):
        check_token("s3cret")
    with pytest.raises(ValueError, match="may only contain"):
        check_token("has spaces and ; semicolons")
    with pytest.raises(ValueError, match="empty"):
        create_app(_SESSION, token="")
    with pytest.raises(ValueError, match="must be a string"):
        create_app(_SESSION, token=None)


def test_a_token_is_generated_also_on_loopback():
    ui = WebUI(_SESSION, host="127.0.0.1", port=0)
    try:
        assert len(ui.token) >= MIN_TOKEN_LENGTH
        assert ui.url == f"http://127.0.0.1:{ui.port}/?token={ui.token}"
        with pytest.raises(ValueError, match="empty"):
            WebUI(_SESSION, host="127.0.0.1", port=0, token="")
    finally:
        ui._socket.close()


# ---------------------------------------------------------------------------- Host, Origin


@pytest.mark.parametrize(
    "host", ["evil.example", "evil.example:{port}", "127.0.0.1.evil.example:{port}", "", "[::1"]
)
def test_forged_host_header_is_refused(client, host, ui):
    """DNS rebinding: a page of evil.example made to resolve to 127.0.0.1."""
    r = client.get("/api/state", headers={"Host": host.format(port=ui.port)})
    assert r.status_code == 400
    assert "Host" in _detail(r)
    assert "keyframes" not in r.text
    r = client.get("/api/image/rgb.png", headers={"Host": host.format(port=ui.port)})
    assert r.status_code == 400 and r.content[:4] != b"\x89PNG"


def test_forged_host_header_on_the_wire(ui):
    """The same with a raw request: nothing of the session comes back."""
    req = (
        f"GET /api/state?token={TOKEN} HTTP/1.1\r\nHost: attacker.example:{ui.port}\r\n"
        "Connection: close\r\n\r\n"
    ).encode()
    out = _raw(ui.port, req)
    assert out.startswith(b"HTTP/1.1 400"), out
    assert b"keyframes" not in out


@pytest.mark.parametrize("host", ["localhost:{port}", "127.0.0.1:{port}", "robot.local:{port}"])
def test_own_names_are_accepted(client, host, ui):
    assert client.get("/api/state", headers={"Host": host.format(port=ui.port)}).status_code == 200


def test_cross_site_form_post_is_refused(ui, anon, session):
    """A form on another page posting to /api/save, with the browser's cookie."""
    anon.get(ui.url)  # the user has the page open: the browser holds the cookie
    assert anon.cookies.get(f"ffusion_token_{ui.port}") == TOKEN
    for path in ("/api/save", "/api/export", "/api/clicks"):
        r = anon.post(
            path,
            content=b"keyframe=2&u=1&v=1&class=a",
            headers={
                "Content-Type": "application/x-www-form-urlencoded",
                "Origin": "http://evil.example",
                "Sec-Fetch-Site": "cross-site",
            },
        )
        assert r.status_code == 403, r.text
        assert "cross-site request refused" in _detail(r)
    assert session.saved == 0 and session.exported == 0 and session.clicks == []


@pytest.mark.parametrize(
    "headers",
    [
        {"Origin": "http://evil.example"},
        {"Origin": "null"},  # sandboxed frames, file:// pages
        {"Origin": "http://127.0.0.1:1"},  # another server on this machine
        {"Origin": "http://localhost:{port}.evil.example"},
        {"Origin": "https://127.0.0.1:{port}"},
        {"Referer": "http://evil.example/page.html"},  # no Origin: the Referer decides
    ],
)
def test_foreign_origin_is_refused_even_with_the_token(client, session, headers, ui):
    headers = {k: v.format(port=ui.port) for k, v in headers.items()}
    for method, path in [("POST", "/api/save"), ("DELETE", "/api/clicks/last")]:
        r = client.request(method, path, headers=headers)
        assert r.status_code == 403, (method, r.text)
        _detail(r)
    r = client.post("/api/clicks", json=_click(), headers=headers)
    assert r.status_code == 403 and session.clicks == [] and session.saved == 0


@pytest.mark.parametrize("origin", ["http://127.0.0.1:{port}", "http://localhost:{port}"])
def test_same_origin_posts_are_accepted(client, session, origin, ui):
    origin = origin.format(port=ui.port)
    host = origin.split("//")[1]
    r = client.post("/api/save", headers={"Origin": origin, "Host": host})
    assert r.status_code == 200 and session.saved == 1
    r = client.post("/api/save", headers={"Referer": origin + "/", "Host": host})
    assert r.status_code == 200 and session.saved == 2


def test_cookie_from_another_site_is_not_enough(ui, anon):
    """A page on another port of this host (same site) embeds an image: refused."""
    anon.get(ui.url)
    r = anon.get("/api/image/rgb.png", headers={"Sec-Fetch-Site": "same-site"})
    assert r.status_code == 403 and r.content[:4] != b"\x89PNG"
    assert anon.get("/api/state", headers={"Sec-Fetch-Site": "same-origin"}).status_code == 200


def test_host_policy():
    assert split_host("LocalHost.:80") == ("localhost", 80)
    assert split_host("[::1]:8765") == ("::1", 8765)
    assert split_host("a:b") is None and split_host("[::1]x") is None and split_host(None) is None
    loop = HostPolicy("127.0.0.1")
    assert loop.allows("127.0.0.1") and loop.allows("localhost") and loop.allows("::1")
    assert not loop.allows("192.168.1.4") and not loop.allows("evil.example")
    lan = HostPolicy("0.0.0.0", ["robot.local"])
    assert lan.allows("192.168.1.4") and lan.allows("robot.local") and not lan.allows("evil.com")
    with pytest.raises(ValueError, match="allowed_hosts"):
        HostPolicy("127.0.0.1", ["robot.local:80"])


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.4")


# ---------------------------------------------------------------------------- body size


def test_oversized_body_refused(client, session):
    r = client.post("/api/clicks", json=_click(**{"class": "x" * (LIMIT + 10)}))
    assert r.status_code == 413 and "larger than 4096 bytes" in _detail(r)
    assert session.clicks == []


def test_huge_content_length_is_refused_before_the_body_arrives(ui, session):
    head = (
        f"POST /api/clicks HTTP/1.1\r\nHost: 127.0.0.1:{ui.port}\r\n"
        f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
        "Content-Length: 150000000\r\n\r\n"
    ).encode()
    out = _raw(ui.port, head)  # no body is sent at all: the answer must come anyway
    assert out.startswith(b"HTTP/1.1 413"), out
    assert session.clicks == []


def test_chunked_body_is_refused_while_it_is_read(ui, session):
    """A chunked upload that never ends: refused once it passes the limit."""
    head = (
        f"POST /api/clicks HTTP/1.1\r\nHost: 127.0.0.1:{ui.port}\r\n"
        f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
        "Transfer-Encoding: chunked\r\n\r\n"
    ).encode()
    chunk = b"400\r\n" + b" " * 1024 + b"\r\n"  # 1 KiB chunks, no final 0-chunk ever
    started = time.monotonic()
    out = _raw(ui.port, head, [chunk] * 5)  # 5 KiB, then the client waits for the answer
    assert out.startswith(b"HTTP/1.1 413"), out
    assert b"larger than 4096 bytes" in out
    assert time.monotonic() - started < TIMEOUT
    assert session.clicks == []


def test_small_chunked_body_is_accepted(ui, session):
    body = b'{"keyframe": 0, "u": 2, "v": 2, "class": "mug"}'
    req = (
        f"POST /api/clicks HTTP/1.1\r\nHost: 127.0.0.1:{ui.port}\r\n"
        f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
        "Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n"
    ).encode()
    req += f"{len(body[:10]):x}\r\n".encode() + body[:10] + b"\r\n"
    req += f"{len(body[10:]):x}\r\n".encode() + body[10:] + b"\r\n0\r\n\r\n"
    out = _raw(ui.port, req)
    assert out.startswith(b"HTTP/1.1 200"), out
    assert session.clicks == [{"frame": 0, "u": 2.0, "v": 2.0, "class": "mug"}]


# ---------------------------------------------------------------------------- live session


class _FakeState:
    def __init__(self):
        self.class_names: list[str] = []
        self.clicks: list = []
        self.keyframes = {0: SimpleNamespace(hw=(30, 40))}
        self.map_version = 0


class _FakeSystem:
    """What SystemSession needs of an OnlineSystem: a scene with max_classes 2."""

    def __init__(self):
        self.hooks: list = []
        self.scene = SimpleNamespace(max_classes=2)
        self.state = _FakeState()

    def add_keyframe_click(self, keyframe, u, v, cls):
        if cls not in self.state.class_names:
            self.state.class_names.append(cls)
        rec = SimpleNamespace(frame=keyframe, u=u, v=v, cls=cls)
        self.state.clicks.append(rec)
        return rec


def test_live_run_refuses_a_class_over_the_limit_with_409():
    from ffframework.ui.system_session import SystemSession

    system = _FakeSystem()
    live = SystemSession(system, max_clicks=4)
    ui = WebUI(live, port=0, token=TOKEN).start()
    try:
        with httpx.Client(
            base_url=ui.base_url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=TIMEOUT
        ) as c:
            for name in ("mug", "bowl"):
                assert c.post("/api/clicks", json=_click(keyframe=0, **{"class": name})).is_success
            r = c.post("/api/clicks", json=_click(keyframe=0, **{"class": "cup"}))
            assert r.status_code == 409
            assert "semantic head is full (2 classes, scene.max_classes)" in _detail(r)
            assert "mug, bowl" in _detail(r)
            assert system.state.class_names == ["mug", "bowl"]  # nothing changed, run goes on
            assert c.post("/api/clicks", json=_click(keyframe=0, **{"class": "mug"})).is_success
            assert c.post("/api/clicks", json=_click(keyframe=0, **{"class": "mug"})).is_success
            r = c.post("/api/clicks", json=_click(keyframe=0, **{"class": "mug"}))
            assert r.status_code == 429 and "4 clicks" in _detail(r)
            assert len(system.state.clicks) == 4
    finally:
        ui.stop()


def test_text_queries_need_a_saved_clip_map(client):
    r = client.post("/api/text", json={"text": "mug"})
    assert r.status_code == 400 and "saved map fused with frontend=clip" in r.json()["detail"]
    assert client.post("/api/text", json={"text": "mug", "extra": 1}).status_code == 422
    assert client.post("/api/text", json={"text": 3}).status_code == 422
