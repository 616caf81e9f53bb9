"""MCAP logs of a run: JSON messages with JSON schemas (Foxglove-compatible).

Channels:

- ``/control`` — every control step: ``t``, ``p``, ``v``, ``x2d``, ``u_ref``,
  ``u_cbf``, ``F_ref``, ``F`` (m/s²), ``energy`` (tank after the step), ``h`` (one
  per barrier), ``d_m`` (stylus, m), ``force_n`` (device force, N);
- ``/servo`` — every servo tick: ``t``, ``d_m``, ``force_n``, ``contact`` (the UAV
  touches an obstacle; always false for the double integrator, which has none);
- ``/collisions`` — every collision's onset and end: ``t``, ``active``, ``depth_m`` (how
  far the airframe is inside the grown barrier at the onset, its deepest at the end),
  ``contact`` (the plant sensed one);
- ``/faults`` — every fault onset and clearance: ``t``, ``fault`` (the
  :class:`~safeteleop.loop.faults.Fault` name), ``reason``, ``active``, and ``counts``
  (onsets of every kind so far).

A ``safeteleop.summary`` metadata record, written when the file is finished,
holds the run's fault counts and channel statistics (:attr:`McapRecorder.summary`).

Every message is strict JSON (RFC 8259): a number that is not finite (a NaN or an
infinity from a faulted step) is written as ``null`` and the message lists the fields
that held one in ``nonfinite``, so strict readers accept every log and nothing is hidden.

Log and publish times are on the wall clock: the Unix time (ns) at which the recorder was
opened plus the simulation time, so Foxglove shows the date of the run; every message
keeps the simulation time in ``t``, and the metadata record ``safeteleop`` holds the
origin (``log_time_origin_ns``). With a :class:`~safeteleop.io.foxglove.FoxgloveScene`
the log also carries Foxglove's well-known schemas (``/foxglove/scene``,
``/foxglove/tf``) for its 3-D panel. :class:`McapRecorder` is a context
manager: leaving it for any reason, ``KeyboardInterrupt`` included, finishes the
file (summary, index, footer), so an interrupted run leaves a complete log of
everything up to the interruption. The file is written as ``NAME.part`` and renamed
to ``NAME`` once finished, so a file under its final name is always complete.
"""

from __future__ import annotations

import json
import signal
import struct
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

from safeteleop.io.foxglove import FoxgloveScene
from safeteleop.loop.faults import Fault
from safeteleop.loop.station import ControlStep

#: Recorders not yet finished: :func:`finish_open_logs` finishes them on the way out.
#: Held strongly: a recorder that a signal separated from its ``with`` has no other owner.
_OPEN: set[McapRecorder] = set()

#: Chunk size of the logs: what a SIGKILL can lose at most (see :func:`repair`).
CHUNK_BYTES = 64 * 1024

_VECTOR = {"type": "array", "items": {"type": ["number", "null"]}}
#: Present only when some field held a NaN or an infinity, written as ``null``.
_NONFINITE = {
    "nonfinite": {
        "type": "array",
        "items": {"type": "string"},
        "description": "fields that held a non-finite number, written as null",
    }
}
CONTROL_FIELDS = ("p", "v", "x2d", "u_ref", "u_cbf", "F_ref", "F", "h", "d_m", "force_n")

CONTROL_SCHEMA: dict[str, Any] = {
    "title": "safeteleop.ControlStep",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "energy": {"type": ["number", "null"]},
        **{name: _VECTOR for name in CONTROL_FIELDS},
        **_NONFINITE,
    },
    "required": ["t", "energy", *CONTROL_FIELDS],
}
FAULT_SCHEMA: dict[str, Any] = {
    "title": "safeteleop.FaultEvent",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "fault": {"type": "string"},
        "reason": {"type": "string"},
        "active": {"type": "boolean"},
        "counts": {"type": "object", "additionalProperties": {"type": "integer"}},
        **_NONFINITE,
    },
    "required": ["t", "fault", "reason", "active", "counts"],
}
SERVO_SCHEMA: dict[str, Any] = {
    "title": "safeteleop.ServoTick",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "d_m": _VECTOR,
        "force_n": _VECTOR,
        "contact": {"type": "boolean"},
        **_NONFINITE,
    },
    "required": ["t", "d_m", "force_n", "contact"],
}


COLLISION_SCHEMA: dict[str, Any] = {
    "title": "safeteleop.Collision",
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "active": {"type": "boolean"},
        "depth_m": {"type": ["number", "null"]},
        "contact": {"type": "boolean"},
        **_NONFINITE,
    },
    "required": ["t", "active", "depth_m", "contact"],
}


def _nanoseconds(t: float) -> int:
    return round(t * 1e9)


def finite_or_null(value: Any) -> tuple[Any, bool]:
    """Return ``value`` with every non-finite float replaced by ``None``, and whether any was.

    Parameters
    ----------
    value : object
        Nested lists, dicts, floats and other JSON values.

    Returns
    -------
    tuple
        ``(cleaned copy, whether a NaN or an infinity was replaced)``.
    """
    if isinstance(value, float):
        return (value, False) if np.isfinite(value) else (None, True)
    if isinstance(value, list):
        cleaned = [finite_or_null(item) for item in value]
        return [item for item, _ in cleaned], any(flag for _, flag in cleaned)
    if isinstance(value, dict):
        pairs = {key: finite_or_null(item) for key, item in value.items()}
        return {key: item for key, (item, _) in pairs.items()}, any(
            flag for _, flag in pairs.values()
        )
    return value, False


def strict_json(value: Any, indent: int | None = None) -> str:
    """Return ``value`` as strict JSON text, every NaN or infinity written as ``null``.

    Parameters
    ----------
    value : object
        A JSON-serialisable value.
    indent : int, optional
        As for :func:`json.dumps`.

    Returns
    -------
    str
        JSON that strict readers (a browser's ``JSON.parse``, ``jq``) accept.
    """
    try:
        return json.dumps(value, indent=indent, allow_nan=False)
    except ValueError:
        return json.dumps(finite_or_null(value)[0], indent=indent, allow_nan=False)


def encode(message: dict[str, Any]) -> bytes:
    """Return ``message`` as strict JSON: non-finite numbers as ``null``, listed in ``nonfinite``.

    Parameters
    ----------
    message : dict
        A JSON-serialisable payload (floats may be NaN or infinite).

    Returns
    -------
    bytes
        UTF-8 JSON that any strict reader accepts.
    """
    try:
        return json.dumps(message, allow_nan=False).encode()
    except ValueError:  # a NaN or an infinity somewhere: rare, so only then walk the message
        cleaned: dict[str, Any] = {}
        flagged = []
        for key, value in message.items():
            cleaned[key], nonfinite = finite_or_null(value)
            if nonfinite:
                flagged.append(key)
        cleaned["nonfinite"] = flagged
        return json.dumps(cleaned, allow_nan=False).encode()


class McapRecorder:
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
            # interrupt inside them would leave a file whose index points at nothing. The
            # signal handlers defer to the end of the write (:func:`defer_signal`).
            with _WRITES:
                _WRITES.depth += 1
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

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()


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

    While any log is writing a record, the signal is kept and sent again as soon as the
    write is done, so an interrupt (Ctrl-C, SIGTERM) never cuts a log inside a record.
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


def read_log(path: str | Path) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str]]:
    """Read an MCAP log back: messages per topic (in log order) and the metadata.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    tuple
        ``({topic: [message, ...]}, metadata)``.
    """
    from mcap.exceptions import McapError

    messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
    metadata: dict[str, str] = {}
    with Path(path).open("rb") as stream:
        try:
            reader = make_reader(stream)
            for record in reader.iter_metadata():
                if record.name == "safeteleop":
                    metadata = dict(record.metadata)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                if channel.message_encoding == "json":  # not the Foxglove channels
                    messages[channel.topic].append(json.loads(message.data))
        except (
            McapError,
            EOFError,
            ValueError,
            RecursionError,
            struct.error,
            OSError,
        ) as error:  # OSError: a seek before the start of a tiny file
            # A file that is not MCAP, one cut short, or messages that are not JSON.
            reason = str(error) or type(error).__name__
            raise ValueError(
                f"{path}: not a complete MCAP log ({reason}); a log cut short "
                "is recovered with 'safeteleop log repair'"
            ) from None
    return dict(messages), metadata


def read_summary(path: str | Path) -> dict[str, Any]:
    """Return the ``safeteleop.summary`` record of the log at ``path`` (empty if none)."""
    with Path(path).open("rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == "safeteleop.summary":
                return {k: json.loads(v) for k, v in record.metadata.items()}
    return {}


def repair(damaged: str | Path, output: str | Path | None = None) -> tuple[Path, int]:
    """Recover every message of a log cut short (a ``.part`` left by a killed run).

    Reads the file record by record up to the first truncated one and writes a
    complete MCAP with the schemas, channels, metadata and messages it found.

    Parameters
    ----------
    damaged : str or pathlib.Path
        The incomplete file.
    output : str or pathlib.Path, optional
        Where to write (default: the name without ``.part``, or ``NAME.repaired.mcap``).

    Returns
    -------
    tuple
        ``(path written, number of messages recovered)``.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    source = Path(damaged)
    if output is None:
        name = source.name.removesuffix(".part")
        target = source.with_name(name if name != source.name else source.stem + ".repaired.mcap")
    else:
        target = Path(output)
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    metadata: list[Any] = []
    messages: list[Any] = []
    with source.open("rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        records = reader.records
        try:
            next(records)  # the header, after the magic
        except (McapError, EOFError, ValueError, struct.error):
            raise ValueError(f"{source}: not an MCAP log (no MCAP magic and header)") from None
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata.append(record)
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the cut: everything before it is kept
    with target.open("wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_BYTES)
        writer.start(profile="", library="safeteleop (repaired)")
        for record in metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        schema_ids = {
            old: writer.register_schema(s.name, s.encoding, s.data) for old, s in schemas.items()
        }
        channel_ids = {
            old: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for old, c in channels.items()
        }
        count = 0
        for message in messages:
            if message.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[message.channel_id],
                    message.log_time,
                    message.data,
                    message.publish_time,
                    message.sequence,
                )
                count += 1
        writer.finish()
    return target, count
