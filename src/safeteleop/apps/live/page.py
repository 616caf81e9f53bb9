"""The live page: the flight bar and its WebSocket, around a viser view of the session.

The page (``http://HOST:PORT/``) is a thin bar that turns keys (↑↓←→ / WASD) or a
gamepad's left stick into a stylus displacement over a WebSocket (and rumbles the
gamepad with ``|F|``), around a `viser <https://viser.studio>`_ view: the 3D scene
(UAV, obstacles, ``F`` as an arrow and ``F_ref`` as a ghost one), the first-person
image on the MuJoCo plant, the tank gauge and live plots. The controls that change the
flight (the method, ``k``, ``E_max``, a reset) are on the bar, so they go through the
page's gated WebSocket; the viser view has none (it only shows) and is behind the same
door: the page's token, ``Host`` and ``Origin``
(:func:`~safeteleop.apps.live.scene.guarded_viser`), so no other site's page can watch.
It shows any :class:`SessionView`: a live session
(:class:`~safeteleop.apps.live.session.LiveSession`) or a replayed log
(:class:`~safeteleop.apps.replay.ReplaySession`).
"""

from __future__ import annotations

import http
import json
import logging
import math
import secrets
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from safeteleop.apps.live.scene import SceneView, SessionView
from safeteleop.config.laws import AUTHORITIES, Condition, condition_for
from safeteleop.io.recording.schemas import strict_json

logger = logging.getLogger(__name__)


#: Largest WebSocket message the page accepts, bytes (the page sends ~60).
MAX_MESSAGE_BYTES = 1024


#: The page's input sources (a message says which sent its displacement).
SOURCES = ("keyboard", "gamepad")

#: The laws the bar offers, and the ranges of its k and E_max sliders.
PAGE_METHODS = ("l2", "passivity", "raw")
PAGE_K = (0.2, 3.0)
PAGE_E_MAX = (0.0, 0.2)


def read_message(raw: str | bytes, dim: int) -> tuple[str, Any]:
    """Read one message of the page: ``("arm", None)``, ``(source, d)`` or ``("", None)``.

    ``source`` is ``"keyboard"`` or ``"gamepad"`` (what the message says; keyboard if it
    says nothing else) and ``d`` the stylus displacement.

    A displacement is a list of ``dim`` numbers (m; the first ``dim`` of a longer list; a
    non-finite one — NaN, ±Infinity, or a string or null in a number's place, read as
    NaN — is passed on, for the watchdog to name the fault and keep the safe state);
    anything else — not JSON, too long, nested, a number where a list belongs, booleans —
    is ignored (``("", None)``), never an error of the server.

    Parameters
    ----------
    raw : str or bytes
        The message as received.
    dim : int
        Displacement dimension.

    Returns
    -------
    tuple
        Its kind and value.
    """
    if len(raw) > MAX_MESSAGE_BYTES:
        return "", None
    try:
        data = json.loads(raw)
    except (ValueError, RecursionError):
        return "", None
    if not isinstance(data, dict):
        return "", None
    if data.get("arm") is True:
        return "arm", None
    if data.get("reset") is True:
        return "reset", None
    if "law" in data:
        return _law_message(data["law"])
    d = data.get("d")
    if not isinstance(d, list) or len(d) < dim:
        return "", None
    entries = d[:dim]
    if any(isinstance(x, str) or x is None for x in entries) and not any(
        isinstance(x, bool | list | dict) for x in entries
    ):
        # A string or a null where a number belongs: not finite, so the safe state and a
        # named fault, as NaN and ±Infinity are (they pass on as they are).
        entries = [math.nan if isinstance(x, str) or x is None else x for x in entries]
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in entries):
        return "", None
    try:
        displacement = np.array(entries, dtype=float)
    except OverflowError:  # a JSON integer beyond any float (10**400): no displacement
        return "", None
    source = data.get("source")
    return (source if source in SOURCES else "keyboard"), displacement


def deliver(session: Any, kind: str, value: Any) -> None:
    """Hand one read message (:func:`read_message`) to ``session``: a request or input.

    Input reaches a session flown from the page (keyboard or gamepad) only.
    """
    if kind == "arm":
        session.request(arm=True)
    elif kind == "reset":
        session.request(reset=True)
    elif kind == "law":
        session.request(value)
    channel = getattr(session, "input", None)
    if kind in SOURCES and session.source in SOURCES and channel is not None:
        channel.update(value, kind)


def law_message(condition: Condition) -> dict[str, Any]:
    """Return the page's message that asks for ``condition`` (what the bar sends)."""
    law = condition.law
    return {
        "law": {
            "method": law.method.value,
            "k": float(getattr(law, "k", 1.0)),
            "E_max": float(getattr(law, "E_max", 0.0)),
            "authority": law.authority.value,
        }
    }


def _law_message(law: Any) -> tuple[str, Any]:
    """Read ``{"method", "k", "E_max", "authority"}`` within the bar's own ranges.

    ``authority`` may be left out (the person in authority, as the paper).
    """
    if not isinstance(law, dict) or law.get("method") not in PAGE_METHODS:
        return "", None
    authority = law.get("authority", "operator")
    if authority not in AUTHORITIES:
        return "", None
    values = []
    for key, (low, high) in (("k", PAGE_K), ("E_max", PAGE_E_MAX)):
        value = law.get(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not low <= value <= high
        ):
            return "", None
        values.append(float(value))
    return "law", condition_for(
        str(law["method"]), k=values[0], E_max=values[1], authority=str(authority)
    )


@dataclass(frozen=True)
class PageGate:
    """Who may reach the page: the session's secret, its own names, a few clients.

    As a notebook server does it: every HTTP and WebSocket request must carry the
    session's token as the first part of its path (``/TOKEN/``, ``/TOKEN/status``,
    ``/TOKEN/ws``), name the page's own host in its ``Host`` header (a DNS-rebinding
    page names another), and — for the WebSocket — come from the page's own origin (a
    browser always says where a script runs; a client that says nothing needs the token
    all the same).

    Parameters
    ----------
    token : str
        The session's secret.
    hosts : frozenset of str
        ``Host`` values of the page (loopback names and the bound address, with the port).
    max_clients : int
        Most WebSocket clients at once; one more is refused (close code 1013).
    max_rate_hz : float
        Most messages a client sends per second; the rest are dropped (the page sends 62).
    """

    token: str
    hosts: frozenset[str]
    max_clients: int = 4
    max_rate_hz: float = 200.0

    @classmethod
    def for_address(cls, host: str, port: int, token: str | None = None) -> PageGate:
        """Return the gate of a page bound to ``host:port`` (a new random token by default)."""
        names = {"127.0.0.1", "localhost", "[::1]", host}
        return cls(
            token or secrets.token_urlsafe(18), frozenset(f"{name}:{port}" for name in names)
        )

    def refusal(self, path: str, headers: Any, websocket: bool) -> tuple[int, str] | None:
        """Return ``(status, reason)`` for a request that may not pass, else None.

        A header the gate reads (``Host``, ``Origin``) given twice is refused: which of the
        two a proxy or a browser honours is not the gate's to guess.
        """
        if _one(headers, "Host") not in self.hosts:
            return 403, "forbidden: this page answers to its own address only\n"
        route = path.split("?")[0]
        prefix = f"/{self.token}/"
        if not secrets.compare_digest(route[: len(prefix)], prefix):
            return 403, "forbidden: open the URL safeteleop printed (it holds the token)\n"
        origins = _all(headers, "Origin")
        if len(origins) > 1:
            return 403, "forbidden: one Origin header at most\n"
        origin = origins[0] if origins else None
        if websocket and origin is not None and origin.removeprefix("http://") not in self.hosts:
            return 403, "forbidden: the flight socket serves its own page only\n"
        return None

    def route(self, path: str) -> str:
        """Return the route of an admitted request: ``""`` (the page), ``"status"`` or ``"ws"``."""
        return path.split("?")[0][len(self.token) + 2 :]


def _late_share(loop: Any) -> float | None:
    """Return the share of the loop's ticks that missed their deadline (None: no loop)."""
    if not isinstance(loop, dict) or not loop.get("ticks"):
        return None
    return float(loop["missed"]) / (float(loop["ticks"]) + float(loop.get("skipped", 0)))


def _all(headers: Any, name: str) -> list[str]:
    """Return every value of header ``name`` (a websockets ``Headers`` or a mapping)."""
    if hasattr(headers, "get_all"):
        return list(headers.get_all(name))
    value = headers.get(name)
    return [] if value is None else [value]


def _one(headers: Any, name: str) -> str | None:
    """Return the value of header ``name`` if it is given exactly once, else None."""
    values = _all(headers, name)
    return values[0] if len(values) == 1 else None


class GatedPage(ABC):
    """A page and its WebSocket behind a :class:`PageGate`, served from a thread.

    Subclasses say what a route serves (:meth:`body`), what a client's message does
    (:meth:`receive`) and what each client is sent at 20 Hz (:meth:`feedback`); this
    holds the rest: the gate on every request, at most ``max_clients`` at once (one more
    closed with 1013), and a one-second token bucket of ``max_rate_hz`` messages per
    client (the rest dropped and counted).
    """

    def _serve_at(self, host: str, port: int, token: str | None = None) -> None:
        """Bind ``host:port`` (0: any free port) and serve from a daemon thread."""
        from websockets.sync.server import serve

        self._clients = 0
        self._clients_lock = threading.Lock()
        self.refused = 0
        self.dropped = 0
        self.server = serve(
            self._socket,
            host,
            port,
            process_request=self._http,
            max_size=MAX_MESSAGE_BYTES,
            compression=None,
        )
        self.port = self.server.socket.getsockname()[1]
        self.gate = PageGate.for_address(host, self.port, token)
        self.url = f"http://{host}:{self.port}/{self.gate.token}/"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._thread.start()

    @abstractmethod
    def body(self, route: str) -> tuple[str, str] | None:
        """Return ``(body, content type)`` of an admitted route (None: not found)."""

    @abstractmethod
    def receive(self, message: str | bytes) -> None:
        """Act on one message of a client (within its rate)."""

    @abstractmethod
    def feedback(self) -> dict[str, Any]:
        """Return what every client is sent now (20 Hz)."""

    def client_opened(self) -> None:
        """Act on a client admitted to the socket (nothing by default)."""
        return

    def _http(self, connection: Any, request: Any) -> Any:
        websocket = request.headers.get("Upgrade", "").lower() == "websocket"
        refusal = self.gate.refusal(request.path, request.headers, websocket)
        if refusal is not None:
            self.refused += 1
            return connection.respond(http.HTTPStatus(refusal[0]), refusal[1])
        route = self.gate.route(request.path)
        if websocket and route == "ws":
            return None
        found = None if websocket else self.body(route)
        if found is None:
            return connection.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
        response = connection.respond(http.HTTPStatus.OK, found[0])
        response.headers["Content-Type"] = found[1]
        response.headers["Cache-Control"] = "no-store"
        return response

    def _socket(self, connection: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        with self._clients_lock:
            if self._clients >= self.gate.max_clients:
                self.refused += 1
                connection.close(1013, f"too many clients (at most {self.gate.max_clients})")
                return
            self._clients += 1
        self.client_opened()
        sender = threading.Thread(target=self._feedback, args=(connection,), daemon=True)
        sender.start()
        try:
            self._read(connection)
        except ConnectionClosed as closed:  # a refused frame (1009: too big) or a lost page
            logger.info("page connection closed: %s", closed)
        finally:
            with self._clients_lock:
                self._clients -= 1

    def _read(self, connection: Any) -> None:
        budget, last = self.gate.max_rate_hz, time.monotonic()
        for message in connection:
            now = time.monotonic()  # a token bucket of one second of messages
            budget = min(self.gate.max_rate_hz, budget + (now - last) * self.gate.max_rate_hz)
            last = now
            if budget < 1.0:
                self.dropped += 1
                continue
            budget -= 1.0
            self.receive(message)

    def _feedback(self, connection: Any) -> None:
        while True:
            try:
                connection.send(strict_json(self.feedback()))
            except Exception:  # the page went away; the watchdog takes over
                return
            time.sleep(0.05)


class LivePage(GatedPage):
    """The browser side: the flight bar and WebSocket, and the viser view.

    The loop never waits for a client: one thread takes a snapshot of the session's
    status at the view rate (20 Hz) and refreshes the 3D view from it; ``/status`` and
    every client's feedback read that snapshot. Who may connect is the
    :class:`PageGate`'s.

    Parameters
    ----------
    session : SessionView
        The loop it shows and feeds.
    host : str
        Interface to bind (``127.0.0.1`` by default).
    port : int
        Port of the flight page (0: any free one); the 3D view is served on the next one
        (``port + 1``; a free one when ``port`` is 0), behind the same token.
    view : bool
        Serve the viser 3D view too (off: the flight bar alone, e.g. for benchmarks).
    fpv : bool
        Show the first-person image of a MuJoCo session (rendered here, every fifth view
        update: 4 Hz).
    """

    def __init__(
        self,
        session: SessionView,
        host: str = "127.0.0.1",
        port: int = 0,
        view: bool = True,
        fpv: bool = True,
    ) -> None:
        try:
            import websockets.sync.server  # noqa: F401 - the page's (the 'live' extra)

            if view:
                import viser  # noqa: F401 - the 3D view's (the 'live' extra)
        except ImportError as error:
            raise ImportError(
                "the live page needs viser and websockets (the 'live' extra: make demo installs it)"
            ) from error

        self.session = session
        token = secrets.token_urlsafe(18)  # the page's and the view's
        self.view = (
            SceneView(session, host, fpv, token, port + 1 if 0 < port < 65535 else 0)
            if view
            else None
        )
        self.viser_url = self.view.url if self.view is not None else "about:blank"
        reach = (session.device.workspace(session.dim) * 0.7).tolist()
        template = (resources.files("safeteleop.apps.live") / "web" / "flight.html").read_text()
        law = session.condition.law
        initial = {
            "method": law.method.value if law.method.value in PAGE_METHODS else "l2",
            "k": float(getattr(law, "k", 1.0)),
            "E_max": float(getattr(law, "E_max", 0.0)),
            "authority": law.authority.value,
        }
        self.page = (
            template.replace("__VISER_URL__", self.viser_url)
            .replace("__REACH__", json.dumps(reach))
            .replace("__LAW__", json.dumps(initial))
        )
        self.snapshot: dict[str, Any] = session.status()
        self._serve_at(host, port, token)
        self._ui = threading.Thread(target=self._update_view, daemon=True)
        self._ui.start()

    def body(self, route: str) -> tuple[str, str] | None:
        """Return the flight bar (``""``) or the status (``"status"``)."""
        if route == "":
            return self.page, "text/html; charset=utf-8"
        if route == "status":
            return strict_json(self.snapshot), "application/json"
        return None

    def client_opened(self) -> None:
        """Tell the session a client is in (``--input operator`` waits for one)."""
        opened = getattr(self.session, "page_opened", None)
        if opened is not None:
            opened()

    def receive(self, message: str | bytes) -> None:
        """Hand the bar's message to the session (:func:`deliver`)."""
        deliver(self.session, *read_message(message, self.session.dim))

    def feedback(self) -> dict[str, Any]:
        """Return the bar's news: the force, faults, collisions, arming, input, late ticks."""
        status = self.snapshot
        return {
            "force_n": status["force_n"],
            "fault": status["fault"],
            "colliding": status.get("colliding", False),
            "collisions": status.get("collisions", 0),
            "deepest_m": status.get("deepest_m", 0.0),
            "armed": status.get("armed", True),
            "arm": status.get("arm", ""),
            "input": status["input"],
            "late": _late_share(status.get("loop")),
        }

    def _update_view(self) -> None:
        frame = 0
        while not self.session.stop_event.is_set():
            try:
                snapshot = self.session.status()  # the one status of this frame
                if self.view is not None:
                    snapshot["viewers"] = len(self.view.server.get_clients())
                    self.view.refresh(frame, snapshot)
                self.snapshot = snapshot
            except Exception:  # a view glitch must not stop the view (nor the loop)
                logger.exception("live view update failed")
            frame += 1
            time.sleep(0.05)

    def close(self) -> None:
        """Stop serving."""
        self.server.shutdown()
        if self.view is not None:
            self.view.close()
