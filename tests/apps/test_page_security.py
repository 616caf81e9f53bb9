"""Only the operator's own page can fly: token, Host and Origin, a few clients, a rate limit."""

import json
import threading
import time
import urllib.error
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from safeteleop.apps.live import LivePage, LiveSession, PageProcess
from safeteleop.apps.live.page import PageGate, read_message
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario
from tests.waiting import wait_for

GATE = PageGate.for_address("127.0.0.1", 8080, token="s3cret")


@pytest.mark.parametrize(
    ("path", "headers", "websocket", "status"),
    [
        ("/s3cret/", {"Host": "127.0.0.1:8080"}, False, None),
        ("/s3cret/status", {"Host": "localhost:8080"}, False, None),
        ("/s3cret/ws", {"Host": "127.0.0.1:8080", "Origin": "http://127.0.0.1:8080"}, True, None),
        ("/s3cret/ws", {"Host": "127.0.0.1:8080"}, True, None),  # no browser, token ok
        ("/", {"Host": "127.0.0.1:8080"}, False, 403),  # no token
        ("/status", {"Host": "127.0.0.1:8080"}, False, 403),
        ("/s3cre/status", {"Host": "127.0.0.1:8080"}, False, 403),  # a wrong token
        ("/s3cret/status", {"Host": "evil.example"}, False, 403),  # DNS rebinding
        ("/s3cret/status", {}, False, 403),
        ("/s3cret/ws", {"Host": "127.0.0.1:8080", "Origin": "http://evil.example"}, True, 403),
    ],
)
def test_the_gate(path, headers, websocket, status):
    refusal = GATE.refusal(path, headers, websocket)
    assert (refusal is None) if status is None else refusal[0] == status


def test_every_session_has_its_own_token():
    assert PageGate.for_address("127.0.0.1", 1).token != PageGate.for_address("127.0.0.1", 1).token


@pytest.fixture(scope="module", params=["own process", "in process"])
def page(tmp_path_factory, request):
    """The page as ``fly`` serves it (a process of its own) and as a library user may."""
    scenario = load_scenario()
    session = LiveSession(
        scenario,
        "point",
        condition_for("l2", k=1.0, E_max=0.05),
        "keyboard",
        tmp_path_factory.mktemp("log") / "flight.mcap",
    )
    if request.param == "own process":
        view = PageProcess(session, view=False)
        token, max_clients = view.token, PageGate.max_clients
    else:
        view = LivePage(session, view=False)
        token, max_clients = view.gate.token, view.gate.max_clients
    loop = threading.Thread(target=session.run, daemon=True)
    loop.start()
    time.sleep(0.5)  # a few control steps: the status has the state
    yield SimpleNamespace(
        session=session,
        view=view,
        base=f"127.0.0.1:{view.port}",
        url=view.url,
        token=token,
        max_clients=max_clients,
        own_process=request.param == "own process",
    )
    session.stop()
    loop.join(timeout=10)
    view.close()


def get(url, headers=None):
    request = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as error:
        return error.code, error.read()


@pytest.mark.slow
def test_the_page_and_its_status_need_the_token(page):
    assert get(page.url)[0] == 200
    status, body = get(page.url + "status")
    assert status == 200 and {"x2d", "fault", "armed", "force_n"} <= set(json.loads(body))
    assert get(f"http://{page.base}/")[0] == 403
    assert get(f"http://{page.base}/status")[0] == 403
    assert get(page.url + "status", {"Host": "evil.example"})[0] == 403


def test_a_foreign_page_cannot_open_the_socket(page):
    with pytest.raises(InvalidStatus, match="403"):
        connect(f"ws://{page.base}/ws", open_timeout=5)
    with pytest.raises(InvalidStatus, match="403"):
        connect(
            f"ws://{page.base}/{page.token}/ws",
            additional_headers={"Origin": "http://evil.example"},
            open_timeout=5,
        )


def test_a_few_clients_at_most_and_the_next_is_told_why(page):
    url = f"ws://{page.base}/{page.token}/ws"
    clients = [connect(url, open_timeout=5) for _ in range(page.max_clients)]
    try:
        for client in clients:
            assert "force_n" in json.loads(client.recv(timeout=5))
        extra = connect(url, open_timeout=5)
        with pytest.raises(ConnectionClosed) as closed:
            extra.recv(timeout=5)
        assert closed.value.rcvd.code == 1013 and "too many" in closed.value.rcvd.reason
    finally:
        for client in clients:
            client.close()


@pytest.mark.slow
def test_a_flood_of_messages_is_dropped_not_served(page):
    url = f"ws://{page.base}/{page.token}/ws"
    with connect(url, open_timeout=5) as client:
        message = json.dumps({"d": [0.0, 0.03], "source": "keyboard"})
        started = time.monotonic()
        for _ in range(2000):
            client.send(message)
        time.sleep(0.5)
    assert time.monotonic() - started < 5
    assert wait_for(lambda: page.view.dropped > 1000)
    d, _ = page.session.input.latest()
    np.testing.assert_array_equal(d, [0.0, 0.03])


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**400), 10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=5)
        | st.dictionaries(
            st.sampled_from(["d", "arm", "source", "x"]) | st.text(max_size=5), children, max_size=4
        )
    ),
    max_leaves=30,
)


@pytest.mark.slow
@given(value=json_values, dim=st.sampled_from([2, 3]))
def test_no_json_value_is_an_error_of_the_reader(value, dim):
    try:
        raw = json.dumps(value)
    except ValueError:
        return
    for message in (raw, json.dumps({"d": value}), json.dumps({"d": [value] * dim})):
        kind, d = read_message(message, dim)
        assert kind in ("", "arm", "keyboard", "gamepad")
        if d is not None:
            assert d.shape == (dim,) and d.dtype == float


@given(raw=st.binary(max_size=2000) | st.text(max_size=2000))
def test_no_bytes_are_an_error_of_the_reader(raw):
    kind, _ = read_message(raw, 2)
    assert kind in ("", "arm", "keyboard", "gamepad")


def malformed_messages():
    yield from (
        '{"d": 5}',
        '{"d": null}',
        '{"d": true}',
        '{"d": "x"}',
        '{"d": [1]}',
        '{"d": [true, false]}',
        '{"d": [1e999, 0]}',
        '{"d": [NaN, 0]}',
        '{"d": [' + "9" * 500 + ", 0]}",
        '{"d": [0, 1e6]}',
        '{"d": [0, -1e308]}',
        '{"arm": "yes"}',
        '{"arm": 1}',
        "[]",
        "null",
        "",
        "{",
        "\x00\xff",
        "[" * 100_000 + "]" * 100_000,
        '{"a":' * 50_000 + "1" + "}" * 50_000,
        '{"d": [0, 0], "source": {"x": 1}}',
        "x" * 5000,
        b"\xff\xfe\x00",
    )
    rng = np.random.default_rng(7)
    for _ in range(300):
        size = int(rng.integers(1, 200))
        yield bytes(rng.integers(0, 256, size=size, dtype=np.uint8))
        yield json.dumps(
            {
                "d": rng.normal(size=int(rng.integers(0, 4))).tolist(),
                "source": str(rng.choice(["keyboard", "gamepad", "evil"])),
            }
        )


@pytest.mark.slow
def test_malformed_messages_never_break_the_socket_or_the_loop(page, caplog):
    url = f"ws://{page.base}/{page.token}/ws"
    reach = page.session.scenario.device.max_command_speed(page.session.dim)
    sent = 0
    oversized = [m for m in malformed_messages() if len(m) > 1024]
    for message in oversized:  # a clear refusal at the protocol level: 1009, too big
        with connect(url, open_timeout=5) as greedy:
            greedy.send(message)
            with pytest.raises(ConnectionClosed) as closed:
                while True:
                    greedy.recv(timeout=5)
        assert closed.value.rcvd.code == 1009
    assert len(oversized) >= 3
    with connect(url, open_timeout=5, max_size=None) as client:
        for message in malformed_messages():
            if len(message) > 1024:
                continue
            client.send(message)
            sent += 1
            if sent % 50 == 0:
                time.sleep(0.3)  # under the rate limit: all are read
        client.send(json.dumps({"d": [0.0, 0.01], "source": "keyboard"}))
        time.sleep(0.5)
        assert "force_n" in json.loads(client.recv(timeout=5))  # still served
    assert sent > 600
    status, body = get(page.url + "status")
    assert status == 200
    state = json.loads(body)
    assert np.linalg.norm(state["x2d"]) <= reach * (1 + 1e-9)
    assert not [r for r in caplog.records if r.exc_info], "a message raised in the server"


@pytest.mark.parametrize(
    ("message", "kind"),
    [
        ('{"law": {"method": "passivity", "k": 2.0, "E_max": 0.1}}', "law"),
        ('{"law": {"method": "l2", "k": 0.2, "E_max": 0}}', "law"),
        ('{"law": {"method": "l2", "k": 30, "E_max": 0.1}}', ""),  # beyond the slider
        ('{"law": {"method": "l2", "k": 1, "E_max": -1}}', ""),
        ('{"law": {"method": "l2", "k": true, "E_max": 0.1}}', ""),
        ('{"law": {"method": "risk_field", "k": 1, "E_max": 0.1}}', ""),  # not offered
        ('{"law": {"method": "l2", "k": NaN, "E_max": 0.1}}', ""),
        ('{"law": "l2"}', ""),
        ('{"law": {"method": "l2", "k": 1, "E_max": 0.1, "authority": "shared"}}', "law"),
        ('{"law": {"method": "l2", "k": 1, "E_max": 0.1, "authority": "pilot"}}', ""),
        ('{"law": {"method": "l2", "k": 1, "E_max": 0.1, "authority": ["shared"]}}', ""),
        ('{"reset": true}', "reset"),
        ('{"reset": 1}', ""),
    ],
)
def test_law_and_reset_messages_are_read_within_the_bars_ranges(message, kind):
    got, value = read_message(message, 2)
    assert got == kind
    if kind == "law":
        law = json.loads(message)["law"]
        assert value.law.method.value == law["method"] and value.law.k == law["k"]
        assert value.law.authority.value == law.get("authority", "operator")


def test_the_law_changes_only_through_the_gated_socket(page):
    url = f"ws://{page.base}/{page.token}/ws"
    with connect(url, open_timeout=5) as client:
        client.send(json.dumps({"law": {"method": "passivity", "k": 2.0, "E_max": 0.0}}))
        assert wait_for(lambda: page.session.status()["method"].startswith("passivity"))
        client.send(json.dumps({"law": {"method": "l2", "k": 1.0, "E_max": 0.05}}))
        assert wait_for(lambda: page.session.status()["method"] == "L2 k=1 E_max=0.05")
    with pytest.raises(InvalidStatus, match="403"):  # another site cannot reach it
        connect(
            f"ws://{page.base}/{page.token}/ws",
            open_timeout=5,
            additional_headers={"Origin": "http://evil.example"},
        )


def test_clients_read_one_snapshot_not_the_session(page, monkeypatch):
    calls = []
    real = page.session.status
    monkeypatch.setattr(page.session, "status", lambda: calls.append(1) or real())
    url = f"ws://{page.base}/{page.token}/ws"
    clients = [connect(url, open_timeout=5) for _ in range(page.max_clients)]
    try:
        started = time.monotonic()
        for _ in range(20):  # 4 clients, each fed 20 times a second
            for client in clients:
                client.recv(timeout=5)
            get(page.url + "status")  # and /status asked 20 times
        elapsed = time.monotonic() - started
    finally:
        for client in clients:
            client.close()
    # The session is asked at the view rate (20 Hz) however many clients read.
    assert len(calls) <= 20 * elapsed + 3, (len(calls), elapsed)


@pytest.mark.parametrize("raw", ['{"d": [0, Infinity]}', '{"d": [0, "fast"]}'])
def test_infinity_from_the_page_is_the_safe_state_not_full_stick(page, raw):
    # Before: 1.4 m/s with no fault (infinity was clipped to a full deflection).
    url = f"ws://{page.base}/{page.token}/ws"
    with connect(url, open_timeout=5) as client:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            client.send(raw)
            time.sleep(0.05)
            status = json.loads(get(page.url + "status")[1])
            if "not finite" in status["fault"]:
                break
    assert "operator input not finite" in status["fault"], status
    assert not np.any(np.asarray(status["x2d"], dtype=float))  # zero command
    with connect(url, open_timeout=5) as client:  # fresh finite input; re-arm to fly again
        client.send(json.dumps({"d": [0.0, 0.0], "source": "keyboard"}))
        client.send(json.dumps({"arm": True}))


@pytest.mark.parametrize("twice", ["Host", "Origin"])
def test_a_header_the_gate_reads_given_twice_is_refused_not_an_error(page, twice):
    # Two Host headers once gave HTTP 500 (the gate asked for one value of two).
    import socket

    host, port = page.base.split(":")
    lines = [f"GET /{page.token}/status HTTP/1.1", f"Host: {page.base}"]
    lines += [f"Host: {page.base}"] if twice == "Host" else [f"Origin: http://{page.base}"] * 2
    with socket.create_connection((host, int(port)), timeout=5) as raw:
        raw.sendall(("\r\n".join([*lines, "Connection: close", "", ""])).encode())
        reply = b""
        while chunk := raw.recv(4096):
            reply += chunk
    assert reply.split(b"\r\n", 1)[0].split()[1] == b"403", reply[:200]


@pytest.fixture(scope="module")
def viewed(tmp_path_factory):
    """A page with its viser 3D view, as ``fly`` serves it."""
    session = LiveSession(
        load_scenario(), "point", condition_for("l2"), "keyboard",
        tmp_path_factory.mktemp("log") / "flight.mcap",
    )  # fmt: skip
    page = PageProcess(session, view=True, fpv=False)
    loop = threading.Thread(target=session.run, daemon=True)
    loop.start()
    yield page
    session.stop()
    loop.join(timeout=10)
    page.close()


def test_the_3d_view_needs_the_token_and_refuses_foreign_hosts_and_origins(viewed):
    # viser checks nobody: it answered 'Host: evil.example' and upgraded a socket from any
    # Origin without a token, so any page could watch the flight. Now the view is behind
    # the page's door: the page's token as its path, this machine's Host and Origin.
    token = viewed.url.rstrip("/").rsplit("/", 1)[1]
    assert viewed.viser_url.endswith(f"/{token}/")
    base = viewed.viser_url.removeprefix("http://").split("/", 1)[0]
    port = base.rsplit(":", 1)[1]
    assert get(viewed.viser_url)[0] == 200  # the view itself, from this machine
    assert b"<html" in get(viewed.viser_url)[1][:200].lower()
    assert get(f"http://{base}/")[0] == 403  # no token
    assert get(f"http://{base}/{token[:-1]}/")[0] == 403  # a wrong one
    assert get(f"http://{base}/index.html")[0] == 403
    assert get(viewed.viser_url, {"Host": "evil.example"})[0] == 403
    assert get(viewed.viser_url, {"Host": f"evil.example:{port}"})[0] == 403
    for path, origin in (
        ("/", viewed.viser_url),  # the view's own page, but no token
        (f"/{token}", "http://evil.example"),
        (f"/{token}", "http://evil.example:8080"),
    ):
        with pytest.raises(InvalidStatus, match="403"):
            connect(
                f"ws://{base}{path}",
                additional_headers={"Origin": origin},
                subprotocols=["viser-v1"],
                open_timeout=5,
            )
    # The view's own page (and the bar's) may open it, with the token: the socket the view's
    # page opens is its URL without the trailing slash.
    for origin in (viewed.viser_url, viewed.url.rsplit("/", 2)[0]):
        with connect(
            f"ws://{base}/{token}", additional_headers={"Origin": origin}, open_timeout=5
        ) as client:  # the handshake passed the gate (viser may close it after: no version)
            assert client.response.status_code == 101


def test_the_3d_view_takes_the_port_after_the_page(tmp_path):
    from safeteleop.apps.live.scene import free_port

    port = free_port("127.0.0.1")  # an ephemeral port: never the last one, 65535
    session = LiveSession(
        load_scenario(), "point", condition_for("l2"), "keyboard", tmp_path / "flight.mcap"
    )
    page = PageProcess(session, port=port, view=True, fpv=False)
    try:
        assert page.url.startswith(f"http://127.0.0.1:{port}/")
        # port + 1 unless something else holds it (viser then takes the next free one).
        view_port = int(page.viser_url.split(":")[2].split("/")[0])
        assert port < view_port <= port + 20, page.viser_url
        assert get(page.viser_url)[0] == 200
    finally:
        session.stop()
        page.close()
