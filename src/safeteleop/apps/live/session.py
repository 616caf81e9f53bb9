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

import contextlib
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.laws import Condition
from safeteleop.config.scenario import Scenario
from safeteleop.io.foxglove import FoxgloveScene
from safeteleop.io.recording.writer import McapRecorder
from safeteleop.law.cbf.barriers import barrier_values
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.operator import SimulatedOperator
from safeteleop.loop.plants import Plant
from safeteleop.loop.station import ClosedLoop, ControlStep, Station
from safeteleop.validation import FloatArray

logger = logging.getLogger(__name__)
INPUTS = ("keyboard", "gamepad", "operator", "ros", "ros2")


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


class LoopStats:
    """Period statistics of the real-time loop (µs), over its last ``window`` periods.

    The loop writes one float into a preallocated ring (:meth:`record`, O(1), nothing
    allocated); readers copy the ring (a memcpy) to summarise it, and :meth:`cached`
    summarises at most twice a second, so no reader holds the interpreter for long.
    """

    def __init__(self, window: int = 20000) -> None:
        self._ring = np.zeros(window)
        self._count = 0
        self.missed = 0
        #: Ticks not run because the loop fell behind (simulated time follows wall
        #: time without bursts; these are among :attr:`missed`).
        self.skipped = 0
        self.ticks = 0
        self._cache: tuple[float, dict[str, float]] = (-math.inf, {})

    def skip(self, ticks: int) -> None:
        """Count ``ticks`` the loop did not run (it fell behind; each is a missed deadline)."""
        self.skipped += ticks
        self.missed += ticks

    def record(self, period_us: float, late: bool) -> None:
        """Add one period (µs); ``late``: the tick missed its deadline."""
        self._ring[self._count % self._ring.shape[0]] = period_us
        self._count += 1
        self.missed += late

    @property
    def periods_us(self) -> np.ndarray:
        """The recorded periods (µs), oldest first, at most ``window`` of them."""
        count, size = self._count, self._ring.shape[0]
        values = self._ring.copy()
        return values[:count] if count <= size else np.roll(values, -(count % size))

    def summary(self) -> dict[str, float]:
        """Return p50, p99 and max period and the missed deadlines."""
        values = self.periods_us
        if values.size == 0:
            return {
                "p50_us": 0.0,
                "p99_us": 0.0,
                "max_us": 0.0,
                "missed": self.missed,
                "skipped": self.skipped,
                "ticks": self.ticks,
            }
        p50, p99 = np.percentile(values, (50, 99))
        return {
            "p50_us": float(p50),
            "p99_us": float(p99),
            "max_us": float(values.max()),
            "missed": self.missed,
            "skipped": self.skipped,
            "ticks": self.ticks,
        }

    def cached(self, max_age_s: float = 0.5) -> dict[str, float]:
        """Return :meth:`summary`, recomputed only when older than ``max_age_s``."""
        stamp, summary = self._cache
        now = time.monotonic()
        if now - stamp > max_age_s:
            summary = self.summary()
            self._cache = (now, summary)
        return {**summary, "missed": self.missed, "skipped": self.skipped, "ticks": self.ticks}


#: Real-time priority of the loop's thread (``SCHED_FIFO``, 1-99), where allowed.
LOOP_PRIORITY = 50
#: Else, its niceness (lower runs first; below 0 needs the same privilege).
LOOP_NICENESS = -10


@contextlib.contextmanager
def loop_priority(priority: int = LOOP_PRIORITY) -> Iterator[str]:
    """Run the calling thread at the loop's priority, as far as the system allows.

    A haptic servo loop shares the machine with a browser and its 3D view: at the
    ordinary priority a busy browser delays its wake-ups by milliseconds. This tries the
    real-time policy ``SCHED_FIFO`` (:data:`LOOP_PRIORITY`; root or ``CAP_SYS_NICE``, or
    an ``rtprio`` limit), then a negative niceness, else leaves the thread as it is; on
    exit the thread's own scheduling is restored.

    The other threads of the loop's process that take the interpreter's lock (the
    page's status and input threads) run so too, a little lower: a thread preempted by
    the browser while it holds that lock would stall the loop however high it runs.

    Parameters
    ----------
    priority : int
        The ``SCHED_FIFO`` priority (1-99).

    Yields
    ------
    str
        What the thread got, e.g. ``"SCHED_FIFO priority 50"`` (logged and summarised).
    """
    import os

    tid = threading.get_native_id()
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    niceness = os.getpriority(os.PRIO_PROCESS, tid)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        got = f"SCHED_FIFO priority {priority}"
    except OSError:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, LOOP_NICENESS)
            got = f"niceness {LOOP_NICENESS}"
        except OSError:
            got = "ordinary priority (no privilege for a real-time one)"
    try:
        yield got
    finally:
        os.sched_setscheduler(0, policy, param)
        os.setpriority(os.PRIO_PROCESS, tid, niceness)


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
        ``keyboard``, ``gamepad``, ``operator``, ``ros`` or ``ros2``.
    log_path : pathlib.Path
        MCAP log to write.
    channel : ChannelModel, optional
        A network on the UAV state and command links (default: the scenario's).
    metadata : dict, optional
        More entries of the log's metadata (a study's participant and trial), over the
        session's own.
    """

    def __init__(
        self,
        scenario: Scenario,
        plant: str,
        condition: Condition,
        source: str,
        log_path: Path,
        channel: ChannelModel | None = None,
        metadata: dict[str, str] | None = None,
    ) -> None:
        if source not in INPUTS:
            raise ValueError(f"input must be one of {list(INPUTS)}, got {source!r}")
        # The barriers grown by this plant's airframe (h >= 0: the whole airframe clear).
        scenario = scenario.for_plant(plant)
        self.scenario = scenario
        self.device = scenario.device
        self.dim = scenario.dim
        self.plant_name = plant
        self.plant: Plant = scenario.plant(plant)
        self.plant.reset(scenario.start_position, scenario.start_velocity)
        self.condition = condition
        self.generator = condition.law.create(
            scenario.barriers,
            scenario.dt,
            scenario.K,
            command_limit=self.device.max_command_speed(self.dim),
        )
        self.source = source
        self.input = InputChannel(self.dim)
        self.operator = (
            SimulatedOperator(scenario.operator, scenario.plan, self.device)
            if source == "operator"
            else None
        )
        self.channel = scenario.channel if channel is None else channel
        self.station = Station(
            self.generator, self.device, scenario.barriers, self.dim, scenario.faults, self.channel
        )
        self.handler = self.station.handler
        self.output = self.station.output
        # The loop of the simulation at the servo rate: device output, plant (and its
        # disturbance), simulated operator.
        self.loop = ClosedLoop(self.station, self.plant, self.operator, scenario.disturbance)
        self.log_path = log_path
        self.metadata = dict(metadata or {})
        self.stats = LoopStats()
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.fault = ""
        self.arm_message = ""
        self.latest: ControlStep | None = None
        self.pending: Condition | None = None
        self.reset_requested = False
        self.arm_requested = False
        self.history: deque[tuple[float, ...]] = deque(maxlen=400)
        #: Control steps so far (rows appended to :attr:`history`).
        self.steps = 0
        #: Every collision: ``[onset t, deepest depth (m), ended t or None]``; the airframe
        #: inside a (grown) barrier, or the plant's contact.
        self.collisions: list[list[Any]] = []
        self.t = 0.0
        #: The loop thread's scheduling (:func:`loop_priority`), once it runs.
        self.priority = ""
        #: The log being written (while :meth:`run` runs).
        self.recorder: McapRecorder | None = None
        #: Called with the rendered device force (N) after every servo tick (a device
        #: bridge's cue to send it; it must return at once).
        self.on_servo: Callable[[FloatArray], None] | None = None
        #: Called with the log's recorder when the flight ends, before the log is closed
        #: (what it adds to ``recorder.summary`` is written with it).
        self.on_finish: Callable[[McapRecorder], None] | None = None

    @property
    def faults(self) -> int:
        """Fault onsets so far, every kind together."""
        return sum(self.handler.counts.values())

    def request(
        self, condition: Condition | None = None, reset: bool = False, arm: bool = False
    ) -> None:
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
            self.warm(condition)
        with self.lock:
            if condition is not None:
                self.pending = condition
            self.reset_requested = self.reset_requested or reset
            self.arm_requested = self.arm_requested or arm

    def warm(self, condition: Condition) -> None:
        """Compile the kernels of ``condition`` (once per law; never in the 1 kHz loop)."""
        scenario = self.scenario
        condition.law.create(scenario.barriers, scenario.dt, scenario.K).step(
            scenario.start_position, scenario.start_velocity, np.zeros(self.dim)
        )

    def control_cost(self, repeats: int = 5) -> float:
        """Return the median time of one control step, s, measured before flying.

        The law's step and the barriers' values at the start (what every control step
        computes), after :meth:`warm`: the budget a scenario asks of the loop, whose
        servo tick it delays by as much.
        """
        scenario = self.scenario
        self.warm(self.condition)
        generator = self.condition.law.create(scenario.barriers, scenario.dt, scenario.K)
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            generator.step(scenario.start_position, scenario.start_velocity, np.zeros(self.dim))
            barrier_values(scenario.barriers, scenario.start_position)
            times.append(time.perf_counter() - started)
        return float(np.median(times))

    def _displacement(self) -> tuple[FloatArray, float]:
        """Return the stylus displacement now and when it arrived (loop time, s)."""
        if self.operator is not None:
            return self.operator.d.copy(), self.t
        d, age = self.input.latest()
        return d, self.t - age

    def _control(self, recorder: McapRecorder) -> None:
        """One control step (:class:`~safeteleop.loop.station.Station`), logged and shown."""
        arm = self._apply_requests()
        d, arrival = self._displacement()
        step = self.loop.control(self.t, d, arrival, arm=arm)
        if arm:
            self.arm_message = self.station.arm_message
            logger.info("live loop: %s", self.arm_message)
        if step.fault != self.fault:
            (
                logger.warning
                if step.fault and not step.fault.startswith("waiting")
                else logger.info
            )("live loop: %s", step.fault or "flying")
            self.fault = step.fault
        recorder.control(step)
        self._watch_collision(recorder, step)
        with self.lock:
            self.latest = step
            self.history.append(
                (
                    step.t,
                    float(step.h.min()),
                    float(np.linalg.norm(step.v)),
                    float(np.linalg.norm(step.F)),
                    float(np.linalg.norm(step.F_ref)),
                )
            )
            self.steps += 1

    def history_since(self, steps: int) -> list[tuple[float, ...]]:
        """Return the plot rows of the control steps after the first ``steps``.

        At most the rows :attr:`history` still keeps; the caller holds :attr:`lock`.
        """
        new = self.steps - steps
        return list(self.history)[-new:] if new > 0 else []

    @property
    def colliding(self) -> bool:
        """Whether a collision is going on now."""
        return bool(self.collisions) and self.collisions[-1][2] is None

    def _watch_collision(self, recorder: McapRecorder, step: ControlStep) -> None:
        """Log a collision's onset and end (the page, the log and the summary say it)."""
        depth = float(-np.min(step.h)) if step.h.size else 0.0
        contact = bool(getattr(self.plant, "in_contact", False))
        inside = depth > 0.0 or contact
        if inside and not self.colliding:
            self.collisions.append([step.t, max(depth, 0.0), None])
            recorder.collision(step.t, True, max(depth, 0.0), contact)
            logger.warning(
                "live loop: COLLISION at t = %.2f s, the airframe %.3f m inside an obstacle",
                step.t,
                max(depth, 0.0),
            )
        elif inside:
            self.collisions[-1][1] = max(self.collisions[-1][1], depth)
        elif self.colliding:
            self.collisions[-1][2] = step.t
            recorder.collision(step.t, False, self.collisions[-1][1], contact)
            logger.info(
                "live loop: collision over at t = %.2f s (deepest %.3f m)",
                step.t,
                self.collisions[-1][1],
            )

    def collision_summary(self) -> str:
        """Return one line on the collisions of the run (``none`` without one)."""
        if not self.collisions:
            return "none"
        onset, deepest, _ = max(self.collisions, key=lambda c: c[1])
        return f"{len(self.collisions)} (deepest {deepest:.3f} m inside, at t = {onset:.2f} s)"

    def run(self, duration: float | None = None) -> None:
        """Run the loop until :meth:`stop` (or for ``duration`` seconds).

        Parameters
        ----------
        duration : float, optional
            Stop after this long, s.
        """
        servo = self.device.servo_period
        ticks_per_control = self.device.ticks_per(self.scenario.dt)
        self.warm(self.condition)
        # The plant's first step allocates and compiles (MuJoCo: ~10 ms): done before the
        # first deadline, then the plant is put back at the start.
        self.plant.step(np.zeros(self.dim), servo)
        self.plant.reset(self.scenario.start_position, self.scenario.start_velocity)
        metadata = {
            "scenario": self.scenario.name,
            "scenario_source": str(self.scenario.source),
            "condition": self.condition.label,
            "E_max": str(getattr(self.condition.law, "E_max", 0.0)),
            "evaluation": "live",
            "plant": self.plant_name,
            "input": self.source,
            "dt": str(self.scenario.dt),
            "channel": self.channel.describe(),
            **self.metadata,
        }
        scene = FoxgloveScene(self.scenario.geometry, self.scenario.airframe_radius)
        with (
            loop_priority() as priority,
            McapRecorder(self.log_path, metadata, scene=scene) as recorder,
        ):
            self.recorder = recorder
            self.priority = priority
            logger.info("live loop: %s", priority)
            self.handler.on_event = recorder.fault
            try:
                deadline = previous = time.perf_counter()
                tick = 0
                while not self.stop_event.is_set():
                    now = time.perf_counter()
                    if tick > 0:
                        self.stats.record((now - previous) * 1e6, now - deadline > servo)
                    previous = now
                    if tick % ticks_per_control == 0:
                        self._control(recorder)
                    rendered = self.loop.servo(self.t)
                    if self.on_servo is not None:
                        self.on_servo(rendered)
                    d, _ = self._displacement()
                    recorder.servo(
                        self.t + servo, d, rendered, bool(getattr(self.plant, "in_contact", False))
                    )
                    tick += 1
                    self.stats.ticks = tick
                    self.t = tick * servo
                    if duration is not None and self.t >= duration:
                        break
                    deadline += servo
                    behind = time.perf_counter() - deadline
                    if behind > servo:  # fell behind: skip the lost ticks, never burst
                        skipped = int(behind // servo)
                        deadline += skipped * servo
                        self.stats.skip(skipped)
                    remaining = deadline - time.perf_counter()
                    if remaining > 0.0004:
                        time.sleep(remaining - 0.0003)
                    while time.perf_counter() < deadline:
                        pass
            finally:
                recorder.summary.update(
                    loop={**self.stats.summary(), "priority": self.priority},
                    channel=self.station.network_stats(),
                    collisions=[
                        {"t": onset, "deepest_m": deepest, "ended_t": ended}
                        for onset, deepest, ended in self.collisions
                    ],
                )
                if self.on_finish is not None:
                    self.on_finish(recorder)

    def _apply_requests(self) -> bool:
        with self.lock:
            pending, reset, arm = self.pending, self.reset_requested, self.arm_requested
            self.pending, self.reset_requested, self.arm_requested = None, False, False
        if pending is not None:
            self.condition = pending
            self.generator = pending.law.create(
                self.scenario.barriers,
                self.scenario.dt,
                self.scenario.K,
                command_limit=self.device.max_command_speed(self.dim),
            )
            self.station.generator = self.generator
        if reset:
            self.plant.reset(self.scenario.start_position, self.scenario.start_velocity)
            self.generator.reset()
            self.station.guard.reset()  # the stylus may come back anywhere
            if self.operator is not None:
                self.operator.reset()
        return arm

    def log_image(self, t: float, jpeg: bytes) -> None:
        """Log a first-person frame (JPEG) of loop time ``t`` (s), from any thread.

        The page's process renders the frames (never the loop); a frame that arrives
        before or after the flight is dropped.
        """
        recorder = self.recorder
        if recorder is not None:
            recorder.image(t, jpeg)

    def stop(self) -> None:
        """Ask the loop to finish (the log is then closed)."""
        self.stop_event.set()

    def status(self) -> dict[str, Any]:
        """Return the latest state as plain data (for the page and for tests)."""
        with self.lock:
            step = self.latest
        base: dict[str, Any] = {
            "t": self.t,
            "fault": self.fault,
            "faults": self.faults,
            "fault_counts": self.handler.summary(),
            "armed": self.handler.armed,
            "arm": self.arm_message,
            "method": self.condition.label,
            "input": self.source,
            "channel": self.channel.describe(),
            "loop": self.stats.cached(),
            "force_n": float(np.linalg.norm(self.output.force_n)),
            "force_gain": self.output.gain,
            "continuous_rms_n": math.sqrt(self.output.mean_square_n2),
            "colliding": self.colliding,
            "collisions": len(self.collisions),
            "deepest_m": max((c[1] for c in self.collisions), default=0.0),
            "E_max": float(getattr(self.condition.law, "E_max", 0.0)),
        }
        data = getattr(self.plant, "data", None)
        if data is not None:  # the MuJoCo pose, for the page's own first-person camera
            base["qpos"] = data.qpos.tolist()
        if step is not None:
            base.update(
                p=step.p.tolist(),
                v=step.v.tolist(),
                x2d=step.x2d.tolist(),
                F=step.F.tolist(),
                F_ref=step.F_ref.tolist(),
                energy=step.energy,
                h_min=float(step.h.min()),
            )
        return base
