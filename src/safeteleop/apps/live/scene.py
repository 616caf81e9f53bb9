"""The live page's 3D view (viser): the scene, the UAV, its forces and the plots.

:class:`SceneView` serves the view on a port of its own and shows the session's snapshot
at every view frame (20 Hz): the obstacles as they are (not grown by the airframe), the
UAV with its attitude (MuJoCo), the forces ``F`` (red) and ``F_ref`` (grey) as arrows of
:data:`~safeteleop.io.foxglove.ARROW_M_PER_MS2`, the tank, the loop's timing, the plots of
distance, speed and force, and the first-person image of a MuJoCo flight.
"""

from __future__ import annotations

import math
import secrets
import threading
from collections import deque
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from safeteleop.io.foxglove import ARROW_M_PER_MS2
from safeteleop.law.cbf.barriers import HalfSpace, Sphere, VerticalCylinder
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from safeteleop.config.laws import Condition
    from safeteleop.config.scenario import Scenario
    from safeteleop.loop.device import DeviceProfile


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

    def request(
        self, condition: Condition | None = None, reset: bool = False, arm: bool = False
    ) -> None:
        """Ask for a new law, a reset or a re-arm."""
        ...


class SceneView:
    """The 3D view of a live session, served by viser.

    Parameters
    ----------
    session : SessionView
        The loop it shows.
    host : str
        Interface to bind.
    fpv : bool
        Show the first-person image of a MuJoCo session (rendered here, every fifth view
        frame: 4 Hz).
    token : str
        The session's token: the view is served at ``/TOKEN/`` only (the page's own).
    port : int
        Port of the view (0: a free one).
    """

    def __init__(
        self,
        session: SessionView,
        host: str = "127.0.0.1",
        fpv: bool = True,
        token: str | None = None,
        port: int = 0,
    ) -> None:

        self.session = session
        self.token = token or secrets.token_urlsafe(18)
        self.server = server = guarded_viser(host, self.token, port)
        # On this machine the view is named "localhost", the bar "127.0.0.1": two sites, so
        # the browser draws the 3D view in a renderer process of its own, and its frames
        # cannot hold up the bar's input timer (one site would share one main thread).
        view_host = "localhost" if host == "127.0.0.1" else host
        self.url = f"http://{view_host}:{server.get_port()}/{self.token}/"
        self._show_fpv = fpv
        scene, gui = server.scene, server.gui
        scenario = self.session.scenario
        scene.set_up_direction("+z")
        scene.add_grid("/floor", width=20.0, height=20.0, position=(0.0, 0.0, 0.0))
        start = _world(list(scenario.start_position), self.session)
        server.initial_camera.position = tuple(start + np.array([-5.0, -3.0, 4.0]))
        server.initial_camera.look_at = tuple(start + np.array([0.0, 2.5, 0.0]))
        for i, barrier in enumerate(scenario.geometry):  # the shapes, not grown
            _add_obstacle(scene, f"/obstacles/{i}", barrier, scenario.start_position)
        self.uav = _add_quadrotor(scene, "/uav", scenario.airframe_radius)
        # The chase camera: behind the UAV, on the side of the first obstacle it faces.
        away = np.zeros(3)
        away[: scenario.dim] = scenario.barriers[0].gradient(scenario.start_position)
        away[2] = 0.0
        away = (
            away / np.linalg.norm(away)
            if np.linalg.norm(away) > 1e-9
            else np.array([0.0, -1.0, 0.0])
        )
        self.chase_offset = CHASE_BEHIND_M * away + np.array([0.0, 0.0, CHASE_ABOVE_M])
        self.chase = gui.add_checkbox(
            "chase camera", True, hint="follow the UAV (off: a fixed camera you move)"
        )
        self.force_arrow = scene.add_arrows(
            "/force", points=np.zeros((1, 2, 3)), colors=(230, 40, 40), shaft_radius=0.05
        )
        self.reference_arrow = scene.add_arrows(
            "/force_ref", points=np.zeros((1, 2, 3)), colors=(150, 150, 150), shaft_radius=0.03
        )
        self.status_text = gui.add_markdown("starting…")
        self.tank_label = gui.add_markdown("**tank** E / E_max")
        self.tank = gui.add_progress_bar(0.0)
        # The first-person image above the plots: in the panel's first screen.
        self.fpv = (
            gui.add_image(np.zeros((120, 160, 3), dtype=np.uint8), label="first person")
            if self.session.plant_name == "mujoco" and self._show_fpv
            else None
        )
        # One plot per unit, each with its labelled axis: distance (m), speed (m/s), the
        # forces (m/s²); all from the same snapshots as the text above them.
        self.plots = [
            gui.add_uplot(
                data=tuple(np.zeros(2) for _ in range(len(series) + 1)),
                series=(
                    {"label": "t (s)"},
                    *({"label": label, "stroke": color} for label, color in series),
                ),
                scales={"x": {"time": False}, "y": {}},
                axes=({"label": "t (s)"}, {"label": unit}),
                aspect=3.0,
            )
            for unit, series in PLOTS
        ]

    def refresh(self, frame: int, status: dict[str, Any]) -> None:
        """Show ``status`` (the session's snapshot of view frame ``frame``)."""
        if "p" in status:
            p3 = _world(status["p"], self.session)
            self.uav.position = tuple(p3)
            if "qpos" in status:  # MuJoCo: the airframe's attitude (w, x, y, z)
                self.uav.wxyz = tuple(status["qpos"][3:7])
            if self.chase.value:
                for client in self.server.get_clients().values():
                    with client.atomic():
                        client.camera.look_at = tuple(p3)
                        client.camera.position = tuple(p3 + self.chase_offset)
            for arrow, force in (
                (self.force_arrow, status["F"]),
                (self.reference_arrow, status["F_ref"]),
            ):
                tip = p3 + ARROW_M_PER_MS2 * _world(force, self.session, altitude=0.0)
                arrow.points = np.array([[p3, tip]])
            capacity = status.get("E_max", 0.0)  # the law flying now (the bar may change it)
            self.tank.value = 100.0 * status["energy"] / capacity if capacity else 0.0
            self.tank_label.content = (
                f"**tank** E / E_max = {status['energy']:.3f} / {capacity:.3f}"
                if capacity
                else "**tank** none (E_max = 0)"
            )
            loop = status["loop"]
            timing = (
                "replayed from the log  \n"
                if status["input"] == "replay"
                else f"loop period p50 {loop['p50_us']:.0f} µs, p99 {loop['p99_us']:.0f} µs, "
                f"max {loop['max_us']:.0f} µs, missed {loop['missed']}  \n"
            )
            self.status_text.content = (
                f"**{status['method']}** · input {status['input']} · "
                f"t = {status['t']:.1f} s  \n"
                f"distance {status['h_min']:.2f} m · |F| {np.linalg.norm(status['F']):.2f}"
                f" m/s² ({status['force_n']:.2f} N)  \n"
                + timing
                + f"arrows: F red, F_ref grey, {ARROW_M_PER_MS2:g} m per m/s²  \n"
                + (f"**⚠ {status['fault']}**  \n" if status["fault"] else "")
                + (
                    "**!! COLLISION: the airframe is inside an obstacle**"
                    if status.get("colliding")
                    else f"{status['collisions']} collision(s), deepest {status['deepest_m']:.2f} m"
                    if status.get("collisions")
                    else ""
                )
            )
            with self.session.lock:
                history = np.array(self.session.history)
            if len(history) > 1:
                column = 1
                for plot, (_, series) in zip(self.plots, PLOTS, strict=True):
                    plot.data = (
                        history[:, 0].copy(),
                        *(history[:, column + i].copy() for i in range(len(series))),
                    )
                    column += len(series)
        plant = getattr(self.session, "plant", None)
        if self.fpv is not None and plant is not None and frame % 5 == 0:
            self.fpv.image = image = plant.render("fpv")
            rendered = getattr(self.session, "frame_rendered", None)
            if rendered is not None and "t" in status:  # the loop's log keeps it too
                rendered(status["t"], image)

    def close(self) -> None:
        """Stop serving the view."""
        self.server.stop()


def _world(vector: list[float], session: SessionView, altitude: float = 1.5) -> FloatArray:
    out = np.zeros(3)
    out[: session.dim] = vector
    if session.dim == 2:
        out[2] = altitude
    return out


#: The live plots: each one unit, its axis label and its series (the columns of the
#: session's history after t, in order).
PLOTS = (
    ("distance (m)", (("distance (m)", "black"),)),
    ("|v| (m/s)", (("|v| (m/s)", "blue"),)),
    ("|F|, |F_ref| (m/s²)", (("|F| (m/s²)", "red"), ("|F_ref| (m/s²)", "grey"))),
)

#: Where the chase camera rides: this far behind the UAV (away from the obstacle it
#: faces) and this far above it, m.
CHASE_BEHIND_M = 3.5
CHASE_ABOVE_M = 1.8


def _add_quadrotor(scene: Any, name: str, airframe_radius: float) -> Any:
    """Add an X quadrotor of the airframe's size (rotor tips at ``airframe_radius``).

    Four arms, four rotor discs (the MuJoCo model's, :data:`ROTOR_RADIUS_M`), a body and
    a red nose on its forward (+x body) arm pair. A plant without a size (the point)
    is drawn at the MuJoCo airframe's. Returns the frame that carries it.
    """
    from safeteleop.loop.quadrotor import ROTOR_RADIUS_M, QuadrotorParams

    radius = (
        airframe_radius
        if airframe_radius > ROTOR_RADIUS_M
        else (QuadrotorParams().airframe_radius_m)
    )
    arm = radius - ROTOR_RADIUS_M
    frame = scene.add_frame(name, show_axes=False)
    scene.add_box(f"{name}/body", dimensions=(0.10, 0.10, 0.05), color=(40, 70, 200))
    for i, angle in enumerate((math.pi / 4, -math.pi / 4)):
        scene.add_box(
            f"{name}/arm{i}",
            dimensions=(2 * arm, 0.025, 0.02),
            color=(60, 60, 70),
            wxyz=(math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)),
        )
    for i, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        at = arm / math.sqrt(2.0)
        scene.add_cylinder(
            f"{name}/rotor{i}",
            radius=ROTOR_RADIUS_M,
            height=0.01,
            color=(230, 80, 60) if sx > 0 else (90, 90, 100),
            opacity=0.7,
            position=(sx * at, sy * at, 0.03),
        )
    return frame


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
        scene.add_box(
            name,
            dimensions=(12.0, 0.2, 3.0),
            color=(200, 90, 70),
            position=tuple(centre),
            wxyz=(math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)),
            opacity=0.8,
        )
    elif isinstance(barrier, Sphere):
        centre = np.zeros(3)
        centre[: barrier.dim] = barrier.center
        if barrier.dim == 2:
            centre[2] = 1.5
        scene.add_icosphere(
            name, radius=barrier.radius, color=(200, 90, 70), position=tuple(centre)
        )
    elif isinstance(barrier, VerticalCylinder):
        x, y = barrier.center_xy
        scene.add_cylinder(
            name,
            radius=barrier.radius,
            height=3.0,
            color=(200, 90, 70),
            position=(float(x), float(y), 1.5),
        )


def free_port(host: str) -> int:
    """Return a port of ``host`` that is free now."""
    import socket

    with socket.socket() as probe:
        probe.bind((host, 0))
        return int(probe.getsockname()[1])


#: The names a loopback view answers to (any port: the view and the bar have their own).
LOOPBACK = frozenset({"localhost", "127.0.0.1", "[::1]"})


def view_refusal(path: str, headers: Any, host: str, token: str) -> str | None:
    """Return why a request to the 3D view may not pass (None: it may).

    The view shows the flight and has no controls, but viser checks nobody: a page of any
    site could open its socket, and a DNS-rebinding name could fetch it. So it is behind
    the page's door: every request must carry the session's token as its path
    (``/TOKEN/`` for the page, ``/TOKEN`` for the socket the page opens), name this
    machine in ``Host`` (exactly one) and, if it says where it comes from (``Origin``,
    which browsers always send on a socket), come from this machine too.
    """
    names = LOOPBACK | {host}
    hosts = headers.get_all("Host") if hasattr(headers, "get_all") else [headers.get("Host")]
    if len(hosts) != 1 or not hosts[0] or hosts[0].rsplit(":", 1)[0] not in names:
        return "forbidden: the 3D view answers to this machine's own address only\n"
    origins = headers.get_all("Origin") if hasattr(headers, "get_all") else []
    if len(origins) > 1:
        return "forbidden: one Origin header at most\n"
    if origins and origins[0].removeprefix("http://").rsplit(":", 1)[0] not in names:
        return "forbidden: the 3D view serves this machine's pages only\n"
    first = path.split("?", 1)[0].removeprefix("/").split("/", 1)[0]
    if not secrets.compare_digest(first.encode(), token.encode()):
        return "forbidden: open the 3D view from the URL safeteleop printed (it holds the token)\n"
    return None


def guarded_viser(host: str, token: str, port: int = 0) -> Any:
    """Start a viser server on ``host:port`` (0: a free port) behind :func:`view_refusal`.

    viser 1.1 has no hook for a gate: its server is ``websockets.asyncio.server.serve``,
    called (again for the next port, while one is taken) while the constructor waits for
    it to bind. For those calls the function is wrapped, under a lock so that two views
    made at once do not share one gate, so that every request (page, socket upgrade)
    passes the gate first; the token is then taken off the path, so viser serves
    ``/TOKEN/`` as its own ``/``. The view's URL carries the page's token: it is as much
    a credential as the page's.
    """
    import http

    import viser
    import websockets.asyncio.server as ws_server
    from websockets.http11 import Request

    original = ws_server.serve
    prefix = f"/{token}"

    def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        def gate(connection: Any, request: Any) -> Any:
            refusal = view_refusal(request.path, request.headers, host, token)
            if refusal is not None:
                return connection.respond(http.HTTPStatus.FORBIDDEN, refusal)
            inner = Request("/" + request.path[len(prefix) :].lstrip("/"), request.headers)
            return None if process_request is None else process_request(connection, inner)

        return original(*args, process_request=gate, **kwargs)

    with _VIEW_GATE:
        ws_server.serve = serve  # type: ignore[misc,assignment]  # viser's calls, to bind
        try:
            return viser.ViserServer(host=host, port=port or free_port(host), verbose=False)
        finally:
            ws_server.serve = original  # type: ignore[misc]


#: Held while a view binds behind its gate (the wrapped ``serve`` is process-wide).
_VIEW_GATE = threading.Lock()
