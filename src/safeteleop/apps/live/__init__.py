"""Fly it live: a real-time loop, a browser page, keyboard/gamepad input, recording.

``safeteleop fly`` runs the one loop of :mod:`safeteleop.loop.simulation` in real time:

- a 1 kHz thread reads the input (keyboard or gamepad from the page, the simulated
  operator, or a haptic device over ROS), steps the generator every ``dt`` with the
  force held between steps, and advances the plant; it measures its own period jitter
  and missed deadlines;
- the page (``http://127.0.0.1:PORT/``, bound to ``--host``) is a thin bar that turns
  keys (↑↓←→ / WASD) or a gamepad's left stick into a stylus displacement over a
  WebSocket (and rumbles the gamepad with ``|F|``), around a `viser
  <https://viser.studio>`_ view: the 3D scene (UAV, obstacles, ``F`` as an arrow and
  ``F_ref`` as a ghost one), the first-person image on the MuJoCo plant, the tank
  gauge, live plots, and controls for the method, ``k`` and ``E_max`` and a reset;
- every session writes an MCAP log (the schemas of ``reproduce``), finished on Ctrl-C.

**Safety** is :mod:`safeteleop.loop.faults`' (the scenario's ``[faults]`` timeouts):
input older than 0.5 s (page closed, gamepad unplugged) or non-finite, or a UAV
state older than 0.1 s, → commanded velocity zero and the force ramped to zero by
the device output (:class:`~safeteleop.loop.device.ForceOutput`, which also limits the
force rate and ramps the output on at the start); the page and the log say why.
After an input fault the operator re-arms (Space, or the page's *arm* link) with
the stylus at rest. ``--channel`` puts a network between the station and the UAV.
"""

from __future__ import annotations

import http
import json
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.laws import Condition, condition_for
from safeteleop.config.scenario import Scenario
from safeteleop.io.recording import McapRecorder
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import Plant
from safeteleop.loop.simulation import ControlStep, Station
from safeteleop.validation import FloatArray

logger = logging.getLogger(__name__)
INPUTS = ("keyboard", "gamepad", "operator", "ros")


class InputChannel:
    """The latest stylus displacement (world axes, m) and when it arrived; thread-safe."""

    def __init__(self, dim: int) -> None:
        self._lock = threading.Lock()
        self._d = np.zeros(dim)
        self._time = -math.inf
        self.source = "none"

    def update(self, d: FloatArray, source: str) -> None:
        """Store a new displacement.

        Parameters
        ----------
        d : numpy.ndarray
            Displacement, m.
        source : str
            Where it came from.
        """
        if d.shape != self._d.shape:
            return  # malformed input is ignored; the watchdog handles silence
        # Non-finite values are kept: the fault handler turns them into the safe state.
        with self._lock:
            self._d = d.copy()
            self._time = time.monotonic()
            self.source = source

    def latest(self) -> tuple[FloatArray, float]:
        """Return the displacement and its age, s."""
        with self._lock:
            return self._d.copy(), time.monotonic() - self._time


@dataclass
class LoopStats:
    """Period statistics of the real-time loop (µs)."""

    periods_us: deque[float] = field(default_factory=lambda: deque(maxlen=20000))
    missed: int = 0
    ticks: int = 0

    def summary(self) -> dict[str, float]:
        """Return p50, p99 and max period and the missed deadlines."""
        if not self.periods_us:
            return {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "missed": self.missed,
                    "ticks": self.ticks}
        values = np.array(self.periods_us)
        return {"p50_us": float(np.percentile(values, 50)),
                "p99_us": float(np.percentile(values, 99)), "max_us": float(values.max()),
                "missed": self.missed, "ticks": self.ticks}


class LiveSession:
    """The real-time loop (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        Obstacles, start, dt, K, device, watchdogs and (for ``operator`` input) the
        operator.
    plant : str
        ``point`` or ``mujoco``.
    condition : Condition
        The initial force law.
    source : str
        ``keyboard``, ``gamepad``, ``operator`` or ``ros``.
    log_path : pathlib.Path
        MCAP log to write.
    channel : ChannelModel, optional
        A network on the UAV state and command links (default: the scenario's).
    """

    def __init__(self, scenario: Scenario, plant: str, condition: Condition, source: str,
                 log_path: Path, channel: ChannelModel | None = None) -> None:
        if source not in INPUTS:
            raise ValueError(f"input must be one of {list(INPUTS)}, got {source!r}")
        self.scenario = scenario
        self.device = scenario.device
        self.dim = scenario.dim
        self.plant_name = plant
        self.plant: Plant = scenario.plant(plant)
        self.plant.reset(scenario.start_position, scenario.start_velocity)
        self.condition = condition
        self.generator = condition.law.create(scenario.barriers, scenario.dt, scenario.K)
        self.source = source
        self.input = InputChannel(self.dim)
        self.operator = (SimulatedOperator(scenario.operator, scenario.plan, self.device)
                         if source == "operator" else None)
        self.channel = scenario.channel if channel is None else channel
        self.station = Station(self.generator, self.device, scenario.barriers, self.dim,
                               scenario.faults, self.channel)
        self.handler = self.station.handler
        self.output = self.station.output
        self.log_path = log_path
        self.stats = LoopStats()
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.fault = ""
        self.arm_message = ""
        self.latest: ControlStep | None = None
        self.pending: Condition | None = None
        self.reset_requested = False
        self.arm_requested = False
        self.history: deque[tuple[float, float, float, float, float]] = deque(maxlen=400)
        self.t = 0.0

    @property
    def faults(self) -> int:
        """Fault onsets so far, every kind together."""
        return sum(self.handler.counts.values())

    def request(self, condition: Condition | None = None, reset: bool = False,
                arm: bool = False) -> None:
        """Ask the loop to switch force law, reset and/or re-arm at its next control step.

        Parameters
        ----------
        condition : Condition, optional
            The new law.
        reset : bool
            Put the UAV back at the start and empty the tank.
        arm : bool
            Re-arm the operator input after a fault (refused unless the input is fresh
            and the stylus at rest).
        """
        if condition is not None:  # compile its kernels here, not in the 1 kHz loop
            self._warm(condition)
        with self.lock:
            if condition is not None:
                self.pending = condition
            self.reset_requested = self.reset_requested or reset
            self.arm_requested = self.arm_requested or arm

    def _warm(self, condition: Condition) -> None:
        scenario = self.scenario
        condition.law.create(scenario.barriers, scenario.dt, scenario.K).step(
            scenario.start_position, scenario.start_velocity, np.zeros(self.dim))

    def _displacement(self) -> tuple[FloatArray, float]:
        """Return the stylus displacement now and when it arrived (loop time, s)."""
        if self.operator is not None:
            return self.operator.d.copy(), self.t
        d, age = self.input.latest()
        return d, self.t - age

    def _control(self, recorder: McapRecorder) -> FloatArray:
        """One control step (:class:`~safeteleop.loop.simulation.Station`); returns ``u_ref``."""
        arm = self._apply_requests()
        d, arrival = self._displacement()
        step = self.station.control(self.t, self.plant.position.copy(),
                                    self.plant.velocity.copy(), d, arrival, arm=arm)
        if arm:
            self.arm_message = self.station.arm_message
            logger.info("live loop: %s", self.arm_message)
        if step.fault != self.fault:
            (logger.warning if step.fault and not step.fault.startswith("waiting")
             else logger.info)("live loop: %s", step.fault or "flying")
            self.fault = step.fault
        recorder.control(step)
        with self.lock:
            self.latest = step
            self.history.append((step.t, float(step.h.min()), float(np.linalg.norm(step.v)),
                                 float(np.linalg.norm(step.F)),
                                 float(np.linalg.norm(step.F_ref))))
        return step.u_ref

    def run(self, duration: float | None = None) -> None:
        """Run the loop until :meth:`stop` (or for ``duration`` seconds).

        Parameters
        ----------
        duration : float, optional
            Stop after this long, s.
        """
        servo = self.device.servo_period
        ticks_per_control = round(self.scenario.dt / servo)
        u_ref = np.zeros(self.dim)
        self._warm(self.condition)
        metadata = {"scenario": self.scenario.name,
                    "scenario_source": str(self.scenario.source),
                    "condition": self.condition.label,
                    "evaluation": "live", "plant": self.plant_name, "input": self.source,
                    "dt": str(self.scenario.dt), "channel": self.channel.describe()}
        with McapRecorder(self.log_path, metadata) as recorder:
            self.handler.on_event = recorder.fault
            try:
                start = time.perf_counter()
                deadline = start
                previous = start
                tick = 0
                while not self.stop_event.is_set():
                    now = time.perf_counter()
                    if tick > 0:
                        self.stats.periods_us.append((now - previous) * 1e6)
                        if now - deadline > servo:
                            self.stats.missed += 1
                    previous = now
                    if tick % ticks_per_control == 0:
                        u_ref = self._control(recorder)
                    rendered = self.output.tick()
                    if self.operator is not None:
                        self.operator.step(rendered)
                    d, _ = self._displacement()
                    self.plant.step(u_ref, servo)
                    recorder.servo(self.t + servo, d, rendered,
                                   bool(getattr(self.plant, "in_contact", False)))
                    tick += 1
                    self.stats.ticks = tick
                    self.t = tick * servo
                    if duration is not None and self.t >= duration:
                        break
                    deadline = start + tick * servo
                    remaining = deadline - time.perf_counter()
                    if remaining > 0.0004:
                        time.sleep(remaining - 0.0003)
                    while time.perf_counter() < deadline:
                        pass
            finally:
                recorder.summary.update(loop=self.stats.summary(),
                                        channel=self.station.network_stats())

    def _apply_requests(self) -> bool:
        with self.lock:
            pending, reset, arm = self.pending, self.reset_requested, self.arm_requested
            self.pending, self.reset_requested, self.arm_requested = None, False, False
        if pending is not None:
            self.condition = pending
            self.generator = pending.law.create(self.scenario.barriers, self.scenario.dt,
                                            self.scenario.K)
            self.station.generator = self.generator
        if reset:
            self.plant.reset(self.scenario.start_position, self.scenario.start_velocity)
            self.generator.reset()
            if self.operator is not None:
                self.operator.reset()
        return arm

    def stop(self) -> None:
        """Ask the loop to finish (the log is then closed)."""
        self.stop_event.set()

    def status(self) -> dict[str, Any]:
        """Return the latest state as plain data (for the page and for tests)."""
        with self.lock:
            step = self.latest
        base: dict[str, Any] = {"t": self.t, "fault": self.fault, "faults": self.faults,
                                "fault_counts": self.handler.summary(),
                                "armed": self.handler.armed, "arm": self.arm_message,
                                "method": self.condition.label, "input": self.source,
                                "channel": self.channel.describe(),
                                "loop": self.stats.summary(),
                                "force_n": float(np.linalg.norm(self.output.force_n)),
                                "force_gain": self.output.gain,
                                "continuous_rms_n": math.sqrt(self.output.mean_square_n2)}
        if step is not None:
            base.update(p=step.p.tolist(), v=step.v.tolist(), x2d=step.x2d.tolist(),
                        F=step.F.tolist(), F_ref=step.F_ref.tolist(), energy=step.energy,
                        h_min=float(step.h.min()))
        return base


class LivePage:
    """The browser side: the flight bar and WebSocket, and the viser view.

    Parameters
    ----------
    session : LiveSession
        The loop it shows and feeds.
    host : str
        Interface to bind (``127.0.0.1`` by default).
    port : int
        Port of the flight page (0: any free one); viser takes another free port.
    """

    def __init__(self, session: LiveSession, host: str = "127.0.0.1", port: int = 0) -> None:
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
            try:
                data = json.loads(message)
                if data.get("arm") is True:
                    session.request(arm=True)
                    continue
                d = np.asarray(data["d"], dtype=float)[: session.dim]
            except (ValueError, KeyError, TypeError, AttributeError):
                continue
            if session.source in ("keyboard", "gamepad"):
                session.input.update(d, str(data.get("source", session.source)))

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
        if True:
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
            if self.fpv is not None and frame % 5 == 0:
                plant = self.session.plant
                self.fpv.image = plant.render("fpv")  # type: ignore[attr-defined]

    def close(self) -> None:
        """Stop serving."""
        self.server.shutdown()
        self.viser.stop()


def _world(vector: list[float], session: LiveSession, altitude: float = 1.5) -> FloatArray:
    out = np.zeros(3)
    out[: session.dim] = vector
    if session.dim == 2:
        out[2] = altitude
    return out


def _add_obstacle(scene: Any, name: str, barrier: Any, start: FloatArray) -> None:
    from safeteleop.law.barriers import HalfSpace, Sphere, VerticalCylinder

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
