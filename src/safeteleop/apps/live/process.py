"""The page in a process of its own: no view, client or browser can hold the loop's GIL.

``safeteleop fly`` keeps the real-time loop (input, generator, device output, plant,
log) in its own process and serves the page (:class:`~safeteleop.apps.live.page.LivePage`:
the flight bar's WebSocket and the viser 3D view) from a second one, started here. The two
exchange small messages over two pipes:

- loop → page, at the view rate (20 Hz): the session's :meth:`status` and the plot rows
  recorded since the last one; the page serves every client from that snapshot and draws
  the first-person image from its own copy of the MuJoCo model, posed from the snapshot;
- page → loop: each displacement the bar sends (stamped when the loop's process receives
  it, so input staleness is judged on the loop's side, from the input stream alone), and
  the requests (a law, a reset, a re-arm) — as the bar's own JSON messages, read again by
  :func:`~safeteleop.apps.live.page.read_message` on the loop's side (the process that
  talks to browsers is never trusted with a pickle); the page process's own news (ready,
  counts, a client opened, a first-person JPEG) as JSON lists.

The page process runs at a lower priority (``nice`` + :data:`PAGE_NICENESS`), ignores
Ctrl-C (the loop's process finishes the log, then stops it) and ends by itself when the
loop's process goes away (its pipe closes).
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeteleop.apps.live.page import deliver, law_message, read_message
from safeteleop.apps.live.session import LOOP_PRIORITY, loop_priority
from safeteleop.config.laws import Condition, condition_for
from safeteleop.config.scenario import Scenario
from safeteleop.io.foxglove import jpeg
from safeteleop.loop.device import DeviceProfile
from safeteleop.validation import FloatArray

logger = logging.getLogger(__name__)

#: How often the loop's process sends the page its status, Hz (the view's own rate).
VIEW_RATE_HZ = 20.0
#: How long the page process may take to start (imports, viser), s.
START_TIMEOUT_S = 60.0
#: Largest message the page process may send the loop's (a first-person JPEG is ~20 kB).
MAX_NEWS_BYTES = 4 * 1024 * 1024
#: How much lower the page process runs than the loop's (``os.nice``).
PAGE_NICENESS = 10
#: The real-time priority of the loop process's page threads (below the loop's own).
HELPER_PRIORITY = LOOP_PRIORITY - 10


@dataclass(frozen=True)
class PageSpec:
    """What the page process needs to draw the session (all of it picklable data)."""

    scenario: Scenario
    device: DeviceProfile
    dim: int
    condition: Condition
    plant_name: str
    source: str
    host: str
    port: int
    view: bool
    fpv: bool
    status: dict[str, Any]


class PageProcess:
    """Serve the page of ``session`` from its own process (see the module docstring).

    Parameters
    ----------
    session : LiveSession
        The loop, in this process: its status is sent to the page, the page's input and
        requests are fed to it.
    host : str
        Interface the page binds (``127.0.0.1`` by default).
    port : int
        Port of the flight page (0: any free one).
    view : bool
        Serve the viser 3D view too.
    fpv : bool
        Render the first-person image (MuJoCo) on the page and into the log.

    Raises
    ------
    ImportError
        The page's packages (the ``live`` extra) are missing.
    OSError
        The port cannot be bound.
    RuntimeError
        The page process failed to start.
    """

    def __init__(
        self,
        session: Any,
        host: str = "127.0.0.1",
        port: int = 0,
        view: bool = True,
        fpv: bool = True,
    ) -> None:
        self.session = session
        for method in ("l2", "passivity", "raw"):  # the bar's laws, compiled before flying
            session.warm(condition_for(method))
        # A plain child (not multiprocessing's spawn, which would import the caller's
        # main module again) with a pipe each way; the spec is its first message.
        self._inbox, child_outbox = multiprocessing.Pipe(duplex=False)
        child_inbox, self._outbox = multiprocessing.Pipe(duplex=False)
        fds = (child_inbox.fileno(), child_outbox.fileno())
        self._process = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys; from safeteleop.apps.live.process import main; main(sys.argv[1:])",
                *map(str, fds),
            ],
            pass_fds=fds,
        )
        child_inbox.close()
        child_outbox.close()
        self._outbox.send(
            PageSpec(
                session.scenario,
                session.device,
                session.dim,
                session.condition,
                session.plant_name,
                session.source,
                host,
                port,
                view,
                fpv,
                session.status(),
            )
        )
        self._send_lock = threading.Lock()
        #: Set once a client of the page connected (a browser opened it).
        self.opened = threading.Event()
        self.refused = 0
        self.dropped = 0
        #: First-person frames received (and logged).
        self.frames = 0
        try:
            ready = self._first_message()
        except BaseException:  # refused, or interrupted (Ctrl-C) while it started
            self._process.kill()
            self._process.wait(timeout=5)
            raise
        self.url: str = ready["url"]
        self.viser_url: str = ready["viser_url"]
        self.port: int = ready["port"]
        self.token: str = ready["token"]
        self._closed = threading.Event()
        self._receiver = threading.Thread(target=self._receive, daemon=True, name="page-inputs")
        self._receiver.start()
        self._publisher = threading.Thread(target=self._publish, daemon=True, name="page-status")
        self._publisher.start()

    def _first_message(self) -> dict[str, Any]:
        """Wait for the page process to say it serves (or why it cannot)."""
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self._inbox.poll(0.1):
            if self._process.poll() is not None:
                raise RuntimeError(
                    f"the page process ended at start (exit code {self._process.returncode})"
                )
            if time.monotonic() > deadline:
                self._process.kill()
                raise RuntimeError(f"the page process did not start in {START_TIMEOUT_S:g} s")
        kind, value = json.loads(self._inbox.recv_bytes(MAX_NEWS_BYTES))
        if kind == "ready":
            return dict(value)
        self._process.wait(timeout=5)
        error_type, text = value
        raise {"ImportError": ImportError, "OSError": OSError}.get(error_type, RuntimeError)(text)

    def _receive(self) -> None:
        """Feed the page's messages to the session until the page process ends."""
        with loop_priority(HELPER_PRIORITY):
            self._feed()

    def _feed(self) -> None:
        session = self.session
        while True:
            try:
                raw = self._inbox.recv_bytes(MAX_NEWS_BYTES)
                data = json.loads(raw)
                if not isinstance(data, list):  # the bar's message, read as the page reads it
                    deliver(session, *read_message(raw, session.dim))
                    continue
                kind, value = data
                if kind == "image":  # the frame follows as bytes of its own
                    session.log_image(float(value), self._inbox.recv_bytes(MAX_NEWS_BYTES))
                    self.frames += 1
                elif kind == "opened":
                    self.opened.set()
                elif kind in ("counts", "closed"):
                    self.refused, self.dropped = (int(n) for n in value)
                    if kind == "closed":
                        return
            except (EOFError, OSError):
                return
            except (ValueError, TypeError):  # not news of the page process: ignored
                logger.warning("page process: a message that is not news ignored")

    def _publish(self) -> None:
        """Send the session's status and new plot rows at the view rate."""
        with loop_priority(HELPER_PRIORITY):
            self._send_status()

    def _send_status(self) -> None:
        session = self.session
        sent = 0
        period = 1.0 / VIEW_RATE_HZ
        while not self._closed.wait(period):
            status = session.status()
            with session.lock:
                rows = session.history_since(sent)
                sent = session.steps
            if not self._send(("status", (status, rows))):
                return

    def _send(self, message: tuple[str, Any]) -> bool:
        with self._send_lock:
            try:
                self._outbox.send(message)
            except (OSError, ValueError):  # the page process is gone
                return False
        return True

    def close(self) -> None:
        """Stop the page process (its last counts are read back) and wait for it."""
        self._closed.set()
        self._send(("stop", None))
        self._receiver.join(timeout=10)
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(timeout=5)
        self._outbox.close()
        self._inbox.close()


class RemoteSession:
    """The session as the page process sees it: the last status received, and pipes back.

    Implements :class:`~safeteleop.apps.live.scene.SessionView` for the page.
    """

    def __init__(self, spec: PageSpec, outbox: Any) -> None:
        self.scenario = spec.scenario
        self.device = spec.device
        self.dim = spec.dim
        self.condition = spec.condition
        self.plant_name = spec.plant_name
        self.source = spec.source
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.history: deque[tuple[float, ...]] = deque(maxlen=400)
        self._outbox = outbox
        self._send_lock = threading.Lock()
        self._status: dict[str, Any] = spec.status
        self._opened = False
        self.input = _RemoteInput(self)
        #: The first-person camera's own copy of the MuJoCo model (posed from the status).
        self.plant = _PosedModel(spec.scenario) if spec.plant_name == "mujoco" else None

    def send(self, *frames: Any) -> None:
        """Send one message to the loop's process, from any thread of the page.

        Each frame is JSON (a dict: the bar's message; a list: news) or raw bytes.
        """
        with self._send_lock:
            try:
                for frame in frames:
                    self._outbox.send_bytes(
                        frame if isinstance(frame, bytes) else json.dumps(frame).encode()
                    )
            except (OSError, ValueError):  # the loop's process is gone: nothing to fly
                self.stop_event.set()

    def receive(self, status: dict[str, Any], rows: list[tuple[float, ...]]) -> None:
        """Take a status and the new plot rows from the loop."""
        with self.lock:
            self._status = status
            self.history.extend(rows)
        if self.plant is not None and "qpos" in status:
            self.plant.qpos = status["qpos"]

    def status(self) -> dict[str, Any]:
        """Return the last status the loop sent."""
        with self.lock:
            return self._status

    def request(
        self, condition: Condition | None = None, reset: bool = False, arm: bool = False
    ) -> None:
        """Pass a request on to the loop, as the bar's message."""
        if condition is not None:
            self.send(law_message(condition))
        if reset:
            self.send({"reset": True})
        if arm:
            self.send({"arm": True})

    def frame_rendered(self, t: float, rgb: np.ndarray) -> None:
        """Send a first-person frame (JPEG) of time ``t`` to the loop's log."""
        self.send(["image", t], jpeg(rgb))

    def page_opened(self) -> None:
        """Tell the loop that a client connected (once)."""
        if not self._opened:
            self._opened = True
            self.send(["opened", None])


class _RemoteInput:
    """The loop's input channel as the page sees it: each displacement is sent on."""

    def __init__(self, session: RemoteSession) -> None:
        self._session = session

    def update(self, d: FloatArray, source: str) -> None:
        self._session.send({"d": d.tolist(), "source": source})


class _PosedModel:
    """A copy of the MuJoCo world that renders the UAV where the loop's status puts it."""

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self._plant: Any = None
        self.qpos: list[float] | None = None

    def render(self, camera: str = "fpv") -> np.ndarray:
        if self._plant is None:  # built here, on first use, never in the loop's process
            self._plant = self._scenario.plant("mujoco")
        if self.qpos is not None:
            self._plant.pose(self.qpos)
        return np.asarray(self._plant.render(camera))


def serve_page(inbox: Any, outbox: Any) -> None:
    """Serve the page of the spec sent first, until told to stop or orphaned (the page process).

    Parameters
    ----------
    inbox, outbox : multiprocessing.connection.Connection
        From and to the loop's process; the first message in is the :class:`PageSpec`.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle
    try:
        os.nice(PAGE_NICENESS)
    except OSError:
        pass
    from safeteleop.apps.live.page import LivePage

    try:
        spec = inbox.recv()
    except (EOFError, OSError):
        return
    session = RemoteSession(spec, outbox)
    try:
        page = LivePage(session, host=spec.host, port=spec.port, view=spec.view, fpv=spec.fpv)
    except (ImportError, OSError) as error:
        session.send(
            ["error", ["ImportError" if isinstance(error, ImportError) else "OSError", str(error)]]
        )
        return
    except Exception as error:  # reported to the loop's process, which says it
        session.send(["error", ["RuntimeError", f"{type(error).__name__}: {error}"]])
        return
    session.send(
        [
            "ready",
            {
                "url": page.url,
                "viser_url": page.viser_url,
                "port": page.port,
                "token": page.gate.token,
            },
        ]
    )
    counts = (0, 0)
    try:
        while True:
            kind, value = inbox.recv()
            if kind == "stop":
                break
            if kind == "status":
                session.receive(*value)
                if (page.refused, page.dropped) != counts:  # the loop's side shows them
                    counts = (page.refused, page.dropped)
                    session.send(["counts", counts])
    except (EOFError, OSError):  # the loop's process went away
        pass
    finally:
        session.stop_event.set()
        page.close()
        session.send(["closed", [page.refused, page.dropped]])


def main(fds: list[str]) -> None:
    """Entry of the page process: ``fds`` are its inbox's and outbox's descriptors."""
    from multiprocessing.connection import Connection

    serve_page(Connection(int(fds[0]), writable=False), Connection(int(fds[1]), readable=False))
