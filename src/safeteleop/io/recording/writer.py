"""Writing logs: the recorder, and logs finished on every way out (signals included).

:class:`McapRecorder` is a context manager: leaving it for any reason,
``KeyboardInterrupt`` included, finishes the file (summary, index, footer), so an
interrupted run leaves a complete log of everything up to the interruption. The file is
written as ``NAME.part`` and renamed to ``NAME`` once finished, so a file under its final
name is always complete; a signal that lands while a record is written waits for the
record (:func:`defer_signal`), and :func:`finish_open_logs` finishes what a signal
separated from its ``with``.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import Writer

from safeteleop.io.foxglove import FoxgloveScene
from safeteleop.io.output import OutputFile
from safeteleop.io.recording.repair import repair
from safeteleop.io.recording.schemas import (
    CHUNK_BYTES,
    COLLISION_SCHEMA,
    CONTROL_FIELDS,
    CONTROL_SCHEMA,
    FAULT_SCHEMA,
    SERVO_SCHEMA,
    encode,
    strict_json,
)
from safeteleop.loop.faults import Fault
from safeteleop.loop.station import ControlStep

#: Recorders not yet finished: :func:`finish_open_logs` finishes them on the way out.
#: Held strongly: a recorder that a signal separated from its ``with`` has no other owner.
_OPEN: set[McapRecorder] = set()


def _nanoseconds(t: float) -> int:
    return round(t * 1e9)


class McapRecorder(OutputFile):
    """Write one run to an MCAP file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write (its folder is created).
    metadata : dict of str to str, optional
        Stored as the ``safeteleop`` metadata record (scenario, condition, ...).
    scene : FoxgloveScene, optional
        The obstacles and the airframe, for the Foxglove channels (none without it).
    """

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, str] | None = None,
        scene: FoxgloveScene | None = None,
    ) -> None:
        self.path = Path(path)
        #: Wall-clock origin of the log's times, ns since the Unix epoch.
        self.origin_ns = time.time_ns()
        self.scene = scene
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Written under a ".part" name and renamed when finished: a file at ``path`` is
        # always complete, whenever the run was interrupted.
        self.partial = self.path.with_name(self.path.name + ".part")
        self.closed = False
        self._torn = False
        self._lock = threading.RLock()  # re-entrant: an interrupt may close mid-write
        self._file: IO[bytes] | None = None
        try:
            self._file = self.partial.open("wb")
            # Small chunks: a run killed outright (SIGKILL) loses at most the last one.
            self._writer = Writer(self._file, chunk_size=CHUNK_BYTES)
            self._start(metadata)
            _OPEN.add(self)
        except BaseException:
            if self._file is not None:
                self._file.close()
            self.partial.unlink(missing_ok=True)
            self.closed = True
            raise

    def _start(self, metadata: dict[str, str] | None) -> None:
        self._writer.start(profile="", library="safeteleop")
        self._writer.add_metadata(
            "safeteleop",
            {
                **{k: str(v) for k, v in (metadata or {}).items()},
                "log_time_origin_ns": str(self.origin_ns),
            },
        )
        self._channels: dict[str, int] = {}
        for topic, schema in (
            ("/control", CONTROL_SCHEMA),
            ("/servo", SERVO_SCHEMA),
            ("/faults", FAULT_SCHEMA),
            ("/collisions", COLLISION_SCHEMA),
        ):
            schema_id = self._writer.register_schema(
                name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode()
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id
            )
        self._sequence = 0
        if self.scene is not None:
            self._channels.update(self.scene.register(self._writer))
            self._raw("/foxglove/scene", self.origin_ns, self.scene.obstacles(self.origin_ns))
        self._counts: dict[str, int] = {}
        #: Written as the ``safeteleop.summary`` metadata record when the file is finished.
        self.summary: dict[str, Any] = {}

    def write(self, topic: str, t: float, message: dict[str, Any]) -> None:
        """Write one message at simulation time ``t`` (s).

        Parameters
        ----------
        topic : str
            ``/control`` or ``/servo``.
        t : float
            Simulation time, s.
        message : dict
            JSON-serialisable payload.
        """
        self._raw(topic, self.origin_ns + _nanoseconds(t), encode(message))

    def _raw(self, topic: str, stamp: int, data: bytes) -> None:
        with self._lock:  # the loop's thread and (for images) the page's may write
            if self.closed:
                return
            # A record is written in many steps (a chunk flushed, its index kept): an
            # interrupt inside them would leave a file whose index points at nothing. Only
            # the main thread runs signal handlers, so only its own writes can be cut: the
            # handlers defer to the end of those (:func:`defer_signal`). A write on another
            # thread (the live loop's) is not held up by a signal, and must not hold up
            # one either: at 1 kHz a deferred signal would find the next write under way.
            main = threading.current_thread() is threading.main_thread()
            if main:
                with _WRITES:
                    _WRITES.depth += 1
            pending: list[int] = []
            try:
                self._writer.add_message(
                    channel_id=self._channels[topic],
                    log_time=stamp,
                    publish_time=stamp,
                    sequence=self._sequence,
                    data=data,
                )
                self._sequence += 1
            except BaseException:
                self._torn = True  # the writer's state is not to be trusted: see close()
                raise
            finally:
                if main:
                    with _WRITES:
                        _WRITES.depth -= 1
                        pending = _WRITES.pending[:1] if _WRITES.depth == 0 else []
                        if pending:
                            _WRITES.pending.clear()
            if pending:
                signal.raise_signal(pending[0])  # delivered now, between two records

    def image(self, t: float, jpeg: bytes) -> None:
        """Write a first-person frame (JPEG) at time ``t`` (s) on ``/foxglove/fpv``.

        Without a scene (no Foxglove channels) nothing is written. Safe to call from
        another thread than the one writing the steps.

        Parameters
        ----------
        t : float
            Simulation time of the frame, s.
        jpeg : bytes
            The encoded frame.
        """
        if self.scene is not None:
            stamp = self.origin_ns + _nanoseconds(t)
            self._raw("/foxglove/fpv", stamp, self.scene.image(stamp, jpeg))

    def control(self, step: ControlStep) -> None:
        """Write a control step on ``/control``.

        Parameters
        ----------
        step : ControlStep
            The step.
        """
        message: dict[str, Any] = {"t": step.t, "energy": step.energy}
        for name in CONTROL_FIELDS:
            message[name] = np.asarray(getattr(step, name), dtype=float).tolist()
        self.write("/control", step.t, message)
        if self.scene is not None:
            stamp = self.origin_ns + _nanoseconds(step.t)
            self._raw("/foxglove/tf", stamp, self.scene.transform(stamp, step.p))
            self._raw("/foxglove/scene", stamp, self.scene.uav(stamp, step.F, step.F_ref))

    def servo(self, t: float, d_m: np.ndarray, force_n: np.ndarray, contact: bool = False) -> None:
        """Write a servo tick on ``/servo``.

        Parameters
        ----------
        t : float
            Time, s.
        d_m : numpy.ndarray
            Stylus displacement, m.
        force_n : numpy.ndarray
            Device force, N.
        contact : bool
            Whether the UAV touches an obstacle (plants that sense contacts).
        """
        self.write(
            "/servo",
            t,
            {"t": t, "d_m": d_m.tolist(), "force_n": force_n.tolist(), "contact": contact},
        )

    def fault(self, t: float, fault: Fault, active: bool) -> None:
        """Write a fault onset (``active``) or clearance on ``/faults``.

        Parameters
        ----------
        t : float
            Time, s.
        fault : Fault
            Which.
        active : bool
            Began (True) or cleared.
        """
        name = fault.name.lower()
        if active:
            self._counts[name] = self._counts.get(name, 0) + 1
        self.write(
            "/faults",
            t,
            {
                "t": t,
                "fault": name,
                "reason": fault.value,
                "active": active,
                "counts": dict(self._counts),
            },
        )

    def collision(self, t: float, active: bool, depth_m: float, contact: bool) -> None:
        """Write a collision's onset (``active``) or end on ``/collisions``.

        Parameters
        ----------
        t : float
            Time, s.
        active : bool
            Began (True) or ended.
        depth_m : float
            How far inside (m): at the onset, then the deepest at the end.
        contact : bool
            Whether the plant sensed a contact.
        """
        self.write(
            "/collisions", t, {"t": t, "active": active, "depth_m": depth_m, "contact": contact}
        )

    def close(self) -> None:
        """Finish the file (summary, index, footer) and give it its name; safe to repeat."""
        # A signal while the index is written would cut it short: it is held until the
        # file has its name, then delivered as it would have been.
        with _signals_held(), self._lock:
            if not self.closed:
                self.closed = True
                _OPEN.discard(self)
                assert self._file is not None
                if self._torn:  # a write failed midway: keep what reached the file
                    self._file.close()
                    repair(self.partial, self.path)
                    self.partial.unlink(missing_ok=True)
                    return
                try:
                    summary = {"faults": self._counts, **self.summary}
                    self._writer.add_metadata(
                        "safeteleop.summary", {k: strict_json(v) for k, v in summary.items()}
                    )
                    self._writer.finish()
                finally:
                    self._file.close()
                self.partial.replace(self.path)


class _Writes:
    """How many log writes are under way, and the signals that arrived during them."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: list[int] = []
        self._lock = threading.Lock()

    def __enter__(self) -> None:
        self._lock.acquire()

    def __exit__(self, *_: object) -> None:
        self._lock.release()


_WRITES = _Writes()


def defer_signal(signum: int) -> bool:
    """For a signal handler: whether to let a log write end first.

    While the main thread is writing a record to a log, the signal is kept and sent again
    as soon as the write is done, so an interrupt (Ctrl-C, SIGTERM) never cuts a log inside
    a record (a write on another thread cannot be cut by it: it is not deferred for one).
    Reads without a lock (a handler runs between two bytecodes of the main thread, which
    may hold the lock).

    Parameters
    ----------
    signum : int
        The signal the handler got.

    Returns
    -------
    bool
        True: the signal will be delivered again after the write; the handler should
        return at once.
    """
    if _WRITES.depth > 0:
        _WRITES.pending.append(signum)
        return True
    return False


def finish_open_logs() -> int:
    """Finish every log still open (one a signal caught between two statements left).

    A program's last step on its way out after an interrupt: a ``with`` block finishes
    its log, but a signal can arrive before the block is entered or before its exit
    has begun. Returns how many logs were finished here.
    """
    left = list(_OPEN)
    for recorder in left:
        recorder.close()
    return len(left)


@contextmanager
def _signals_held(signums: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block; deliver the first one caught after it."""
    if threading.current_thread() is not threading.main_thread():
        yield  # Python runs signal handlers in the main thread only: nothing to hold
        return
    caught: list[int] = []
    previous = {}
    try:
        for signum in signums:
            previous[signum] = signal.signal(signum, lambda number, _: caught.append(number))
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if caught:
            handler = previous[caught[0]]
            if callable(handler):
                handler(caught[0], None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(caught[0])
