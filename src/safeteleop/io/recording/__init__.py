"""MCAP logs of a run: JSON messages with JSON schemas (Foxglove-compatible).

The recorder is :mod:`.writer`'s, reading :mod:`.reader`'s, repair :mod:`.repair`'s, the
schemas and the strict-JSON encoding :mod:`.schemas`'; their public names are here.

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

from safeteleop.io.recording.reader import read_log, read_summary
from safeteleop.io.recording.repair import RepairReport, repair
from safeteleop.io.recording.schemas import CONTROL_FIELDS, CONTROL_SCHEMA, encode, strict_json
from safeteleop.io.recording.writer import McapRecorder, defer_signal, finish_open_logs

__all__ = [
    "CONTROL_FIELDS",
    "CONTROL_SCHEMA",
    "McapRecorder",
    "RepairReport",
    "defer_signal",
    "encode",
    "finish_open_logs",
    "read_log",
    "read_summary",
    "repair",
    "strict_json",
]
