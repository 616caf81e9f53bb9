"""Only the operator's own page can fly: token, Host and Origin, a few clients, a rate limit."""

import json
import threading
import time
import urllib.error
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from safeteleop.apps.live import LivePage, LiveSession
from safeteleop.apps.live.page import PageGate
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario

GATE = PageGate.for_address("127.0.0.1", 8080, token="s3cret")


@pytest.mark.parametrize(("path", "headers", "websocket", "status"), [
    ("/s3cret/", {"Host": "127.0.0.1:8080"}, False, None),
    ("/s3cret/status", {"Host": "localhost:8080"}, False, None),
    ("/s3cret/ws", {"Host": "127.0.0.1:8080", "Origin": "http://127.0.0.1:8080"}, True, None),
    ("/s3cret/ws", {"Host": "127.0.0.1:8080"}, True, None),            # no browser, token ok
    ("/", {"Host": "127.0.0.1:8080"}, False, 403),                     # no token
    ("/status", {"Host": "127.0.0.1:8080"}, False, 403),
    ("/s3cre/status", {"Host": "127.0.0.1:8080"}, False, 403),         # a wrong token
    ("/s3cret/status", {"Host": "evil.example"}, False, 403),          # DNS rebinding
    ("/s3cret/status", {}, False, 403),
    ("/s3cret/ws", {"Host": "127.0.0.1:8080", "Origin": "http://evil.example"}, True, 403),
])
def test_the_gate(path, headers, websocket, status):
    refusal = GATE.refusal(path, headers, websocket)
    assert (refusal is None) if status is None else refusal[0] == status


def test_every_session_has_its_own_token():
    assert PageGate.for_address("127.0.0.1", 1).token != PageGate.for_address(
        "127.0.0.1", 1).token


@pytest.fixture(scope="module")
def page(tmp_path_factory):
    scenario = load_scenario()
    session = LiveSession(scenario, "point", condition_for("l2", k=1.0, E_max=0.05),
                          "keyboard", tmp_path_factory.mktemp("log") / "flight.mcap")
    view = LivePage(session, view=False)
    loop = threading.Thread(target=session.run, daemon=True)
    loop.start()
    time.sleep(0.5)  # a few control steps: the status has the state
    yield SimpleNamespace(session=session, view=view, base=f"127.0.0.1:{view.port}")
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


def test_the_page_and_its_status_need_the_token(page):
    assert get(page.view.url)[0] == 200
    status, body = get(page.view.url + "status")
    assert status == 200 and {"x2d", "fault", "armed", "force_n"} <= set(json.loads(body))
    assert get(f"http://{page.base}/")[0] == 403
    assert get(f"http://{page.base}/status")[0] == 403
    assert get(page.view.url + "status", {"Host": "evil.example"})[0] == 403


def test_a_foreign_page_cannot_open_the_socket(page):
    with pytest.raises(InvalidStatus, match="403"):
        connect(f"ws://{page.base}/ws", open_timeout=5)
    with pytest.raises(InvalidStatus, match="403"):
        connect(f"ws://{page.base}/{page.view.gate.token}/ws",
                additional_headers={"Origin": "http://evil.example"}, open_timeout=5)


def test_a_few_clients_at_most_and_the_next_is_told_why(page):
    url = f"ws://{page.base}/{page.view.gate.token}/ws"
    clients = [connect(url, open_timeout=5) for _ in range(page.view.gate.max_clients)]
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


def test_a_flood_of_messages_is_dropped_not_served(page):
    url = f"ws://{page.base}/{page.view.gate.token}/ws"
    with connect(url, open_timeout=5) as client:
        message = json.dumps({"d": [0.0, 0.03], "source": "keyboard"})
        started = time.monotonic()
        for _ in range(2000):
            client.send(message)
        time.sleep(0.5)
    assert time.monotonic() - started < 5
    assert page.view.dropped > 1000
    d, _ = page.session.input.latest()
    np.testing.assert_array_equal(d, [0.0, 0.03])
