"""The live page: the flight bar and its WebSocket, around a viser view of the session.

The page (``http://HOST:PORT/``) is a thin bar that turns keys (↑↓←→ / WASD) or a
gamepad's left stick into a stylus displacement over a WebSocket (and rumbles the
gamepad with ``|F|``), around a `viser <https://viser.studio>`_ view: the 3D scene
(UAV, obstacles, ``F`` as an arrow and ``F_ref`` as a ghost one), the first-person
image on the MuJoCo plant, the tank gauge, live plots, and controls for the method,
``k`` and ``E_max`` and a reset. It shows any :class:`SessionView`: a live session
(:class:`~safeteleop.apps.live.session.LiveSession`) or a replayed log
(:class:`~safeteleop.apps.replay.ReplaySession`).
"""

from __future__ import annotations

import http
import json
import logging
import math
import threading
import time
from collections import deque
from importlib import resources
from typing import Any, Protocol

import numpy as np

from safeteleop.config.laws import Condition, condition_for
from safeteleop.config.scenario import Scenario
from safeteleop.law.barriers import HalfSpace, Sphere, VerticalCylinder
from safeteleop.loop.device import DeviceProfile
from safeteleop.validation import FloatArray

logger = logging.getLogger(__name__)


#: Largest WebSocket message the page accepts, bytes (the page sends ~60).
MAX_MESSAGE_BYTES = 1024


#: The page's input sources (a message says which sent its displacement).
SOURCES = ("keyboard", "gamepad")


def read_message(raw: str | bytes, dim: int) -> tuple[str, Any]:
    """Read one message of the page: ``("arm", None)``, ``(source, d)`` or ``("", None)``.

    ``source`` is ``"keyboard"`` or ``"gamepad"`` (what the message says; keyboard if it
    says nothing else) and ``d`` the stylus displacement.

    A displacement is a list of ``dim`` numbers (m; the first ``dim`` of a longer list; a
    non-finite one is passed on, for the watchdog to name the fault); anything else — not
    JSON, too long, nested, a number where a list belongs, booleans — is ignored
    (``("", None)``), never an error of the server.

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
    d = data.get("d")
    if not isinstance(d, list) or len(d) < dim or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in d[:dim]):
        return "", None
    source = data.get("source")
    return (source if source in SOURCES else "keyboard"), np.array(d[:dim], dtype=float)


class SessionView(Protocol):
    """What the page shows and drives: a live session or a replayed log."""

    scenario: Scenario
    device: DeviceProfile
    dim: int
    condition: Condition
    plant_name: str
    source: str
    lock: threading.Lock
    stop_event: threading.Event
    history: deque[tuple[float, ...]]

    def status(self) -> dict[str, Any]:
        """Return the state to show, as plain data."""
        ...

    def request(self, condition: Condition | None = None, reset: bool = False,
                arm: bool = False) -> None:
        """Ask for a new law, a reset or a re-arm."""
        ...


class LivePage:
    """The browser side: the flight bar and WebSocket, and the viser view.

    Parameters
    ----------
    session : SessionView
        The loop it shows and feeds.
    host : str
        Interface to bind (``127.0.0.1`` by default).
    port : int
        Port of the flight page (0: any free one); viser takes another free port.
    """

    def __init__(self, session: SessionView, host: str = "127.0.0.1", port: int = 0) -> None:
        try:
            import viser
            from websockets.sync.server import serve
        except ImportError as error:
            raise ImportError("the live page needs viser: pip install 'safeteleop[live]'"
                              ) from error

        self.session = session
        self.viser = viser.ViserServer(host=host, port=_free_port(host), verbose=False)
        self.viser_url = f"http://{host}:{self.viser.get_port()}"
        reach = (session.device.workspace(session.dim) * 0.7).tolist()
        template = (resources.files("safeteleop.apps.live") / "web" / "flight.html").read_text()
        self.page = (template.replace("__VISER_URL__", self.viser_url)
                     .replace("__REACH__", json.dumps(reach)))
        self.server = serve(self._socket, host, port, process_request=self._http,
                            max_size=MAX_MESSAGE_BYTES,
                            compression=None)
        self.port = self.server.socket.getsockname()[1]
        self.url = f"http://{host}:{self.port}/"
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self._thread.start()
        self._build_view()
        self._ui = threading.Thread(target=self._update_view, daemon=True)
        self._ui.start()

    def _http(self, connection: Any, request: Any) -> Any:
        if request.headers.get("Upgrade", "").lower() == "websocket":
            return None
        path = request.path.split("?")[0]
        if path == "/":
            body, kind = self.page, "text/html; charset=utf-8"
        elif path == "/status":
            body, kind = json.dumps(self.session.status()), "application/json"
        else:
            return connection.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
        response = connection.respond(http.HTTPStatus.OK, body)
        response.headers["Content-Type"] = kind
        response.headers["Cache-Control"] = "no-store"
        return response

    def _socket(self, connection: Any) -> None:
        session = self.session
        sender = threading.Thread(target=self._feedback, args=(connection,), daemon=True)
        sender.start()
        for message in connection:
            kind, value = read_message(message, session.dim)
            if kind == "arm":
                session.request(arm=True)
            channel = getattr(session, "input", None)
            if kind in SOURCES and session.source in SOURCES and channel is not None:
                channel.update(value, kind)

    def _feedback(self, connection: Any) -> None:
        while True:
            status = self.session.status()
            try:
                connection.send(json.dumps({"force_n": status["force_n"],
                                            "fault": status["fault"],
                                            "armed": status["armed"], "arm": status["arm"],
                                            "input": status["input"]}))
            except Exception:  # the page went away; the watchdog takes over
                return
            time.sleep(0.05)

    def _build_view(self) -> None:
        scene, gui = self.viser.scene, self.viser.gui
        scenario = self.session.scenario
        scene.set_up_direction("+z")
        scene.add_grid("/floor", width=20.0, height=20.0, position=(0.0, 0.0, 0.0))
        start = _world(list(scenario.start_position), self.session)
        self.viser.initial_camera.position = tuple(start + np.array([-5.0, -3.0, 4.0]))
        self.viser.initial_camera.look_at = tuple(start + np.array([0.0, 2.5, 0.0]))
        for i, barrier in enumerate(scenario.barriers):
            _add_obstacle(scene, f"/obstacles/{i}", barrier, scenario.start_position)
        self.uav = scene.add_icosphere("/uav", radius=0.15, color=(40, 70, 200))
        self.force_arrow = scene.add_arrows("/force", points=np.zeros((1, 2, 3)),
                                            colors=(230, 40, 40), shaft_radius=0.03)
        self.reference_arrow = scene.add_arrows("/force_ref", points=np.zeros((1, 2, 3)),
                                                colors=(150, 150, 150), shaft_radius=0.015)
        self.status_text = gui.add_markdown("starting…")
        self.tank = gui.add_progress_bar(0.0)
        self.method = gui.add_dropdown("method", ("l2", "passivity", "raw"),
                                       initial_value=self.session.condition.law.method.value
                                       if self.session.condition.law.method.value in
                                       ("l2", "passivity", "raw") else "l2")
        self.k = gui.add_slider("k", min=0.2, max=3.0, step=0.1,
                                initial_value=self.session.condition.law.k)
        self.e_max = gui.add_slider("E_max", min=0.0, max=0.2, step=0.01,
                                    initial_value=self.session.condition.law.E_max)
        reset = gui.add_button("reset")
        for control in (self.method, self.k, self.e_max):
            control.on_update(lambda _: self.session.request(condition_for(
                str(self.method.value), k=float(self.k.value), E_max=float(self.e_max.value))))
        reset.on_click(lambda _: self.session.request(reset=True))
        self.plots = gui.add_uplot(
            data=(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)),
            series=({"label": "t (s)"}, {"label": "distance (m)", "stroke": "black"},
                    {"label": "|v| (m/s)", "stroke": "blue"},
                    {"label": "|F| (m/s²)", "stroke": "red"},
                    {"label": "|F_ref| (m/s²)", "stroke": "grey"}),
            scales={"x": {"time": False}}, aspect=1.6)
        self.fpv = (gui.add_image(np.zeros((120, 160, 3), dtype=np.uint8), label="first person")
                    if self.session.plant_name == "mujoco" else None)

    def _update_view(self) -> None:
        frame = 0
        while not self.session.stop_event.is_set():
            try:
                self._refresh(frame)
            except Exception:  # a view glitch must not stop the view (nor the loop)
                logger.exception("live view update failed")
            frame += 1
            time.sleep(0.05)

    def _refresh(self, frame: int) -> None:
        status = self.session.status()
        if "p" in status:
            p3 = _world(status["p"], self.session)
            self.uav.position = tuple(p3)
            for arrow, force in ((self.force_arrow, status["F"]),
                                 (self.reference_arrow, status["F_ref"])):
                tip = p3 + 0.5 * _world(force, self.session, altitude=0.0)
                arrow.points = np.array([[p3, tip]])
            capacity = self.session.condition.law.E_max
            self.tank.value = (100.0 * status["energy"] / capacity  # type: ignore[misc]
                               if capacity else 0.0)
            loop = status["loop"]
            self.status_text.content = (
                f"**{status['method']}** · input {status['input']} · "
                f"t = {status['t']:.1f} s  \n"
                f"distance {status['h_min']:.2f} m · |F| {np.linalg.norm(status['F']):.2f}"
                f" m/s² ({status['force_n']:.2f} N) · tank {status['energy']:.3f}  \n"
                f"loop period p50 {loop['p50_us']:.0f} µs, p99 {loop['p99_us']:.0f} µs, "
                f"max {loop['max_us']:.0f} µs, missed {loop['missed']}  \n"
                + (f"**⚠ {status['fault']}**" if status["fault"] else ""))
            with self.session.lock:
                history = np.array(self.session.history)
            if len(history) > 1:
                self.plots.data = tuple(history[:, i].copy() for i in range(5))
        plant = getattr(self.session, "plant", None)
        if self.fpv is not None and plant is not None and frame % 5 == 0:
            self.fpv.image = plant.render("fpv")

    def close(self) -> None:
        """Stop serving."""
        self.server.shutdown()
        self.viser.stop()


def _world(vector: list[float], session: SessionView, altitude: float = 1.5) -> FloatArray:
    out = np.zeros(3)
    out[: session.dim] = vector
    if session.dim == 2:
        out[2] = altitude
    return out


def _add_obstacle(scene: Any, name: str, barrier: Any, start: FloatArray) -> None:
    if isinstance(barrier, HalfSpace):
        n = np.zeros(3)
        n[: barrier.dim] = barrier.normal
        n_hat = n / np.linalg.norm(n)
        anchor = np.zeros(3)
        anchor[: barrier.dim] = start
        foot = anchor - (float(n @ anchor) + barrier.offset) / np.linalg.norm(n) * n_hat
        centre = foot - 0.1 * n_hat + np.array([0.0, 0.0, 1.5])
        yaw = math.atan2(n_hat[1], n_hat[0]) - math.pi / 2
        scene.add_box(name, dimensions=(12.0, 0.2, 3.0), color=(200, 90, 70),
                      position=tuple(centre), wxyz=(math.cos(yaw / 2), 0.0, 0.0,
                                                    math.sin(yaw / 2)), opacity=0.8)
    elif isinstance(barrier, Sphere):
        centre = np.zeros(3)
        centre[: barrier.dim] = barrier.center
        if barrier.dim == 2:
            centre[2] = 1.5
        scene.add_icosphere(name, radius=barrier.radius, color=(200, 90, 70),
                            position=tuple(centre))
    elif isinstance(barrier, VerticalCylinder):
        x, y = barrier.center_xy
        scene.add_cylinder(name, radius=barrier.radius, height=3.0, color=(200, 90, 70),
                           position=(float(x), float(y), 1.5))


def _free_port(host: str) -> int:
    import socket

    with socket.socket() as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])
