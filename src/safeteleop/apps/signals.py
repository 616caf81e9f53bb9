"""Signals: every command stops cleanly on SIGINT and SIGTERM, at any moment.

:func:`install` takes over SIGINT and SIGTERM before anything heavy is imported, so a
signal at any moment (NumPy still loading included) ends the command cleanly: logs
finished, exit status 130 (SIGINT) or 143 (SIGTERM), no traceback. A signal that lands
while a log writes a record waits for the record; one whose exception was swallowed
(a garbage collector's callback) is delivered again.
"""

from __future__ import annotations

import os
import sys


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every log is finished on the way out."""

    signum = 15


#: The signals that stop a command.
STOPS = {2, 15}  # SIGINT, SIGTERM (the numbers: no enum import before the handlers)

#: Every SIGINT and SIGTERM :func:`main` was sent, in order (its exit status says so).
RECEIVED: list[int] = []


def _terminate(signum: int, _frame: object) -> None:
    if _writing_a_log(signum):
        return
    RECEIVED.append(signum)
    raise Terminated()


def _interrupt(signum: int, _frame: object) -> None:
    if _writing_a_log(signum):
        return
    RECEIVED.append(signum)
    raise KeyboardInterrupt()


def _writing_a_log(signum: int) -> bool:
    """Whether a log is writing a record: the signal comes again when it is written."""
    recording = sys.modules.get("safeteleop.io.recording.writer")
    # A module still being imported (the signal came during its import) writes nothing yet.
    defer = getattr(recording, "defer_signal", None)
    return defer is not None and bool(defer(signum))


def redeliver(unraisable: object) -> None:
    """``sys.unraisablehook``: send again a signal whose exception was swallowed.

    A signal's handler runs wherever the interpreter is, a garbage collector's callback
    or a ``__del__`` included, where an exception cannot propagate: CPython prints
    "Exception ignored" and the command would go on. The signal is delivered again from
    another thread, so that it lands in the main program a moment later.
    """
    import _thread

    error = getattr(unraisable, "exc_value", None)
    if isinstance(error, KeyboardInterrupt):
        # The low-level thread, which does not wait to be started (a wait here could be
        # cut by the signal itself), sends it after this hook and its callback are left.
        _thread.start_new_thread(_interrupt_main_soon, (getattr(error, "signum", 2),))
        return
    sys.__unraisablehook__(unraisable)  # type: ignore[arg-type]


def interrupt_in(error: BaseException) -> KeyboardInterrupt | None:
    """Return the ``KeyboardInterrupt`` (or :class:`Terminated`) behind ``error``, if any."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def finish_logs() -> None:
    """Finish any log an interrupt left open (none unless the recorder was loaded)."""
    recording = sys.modules.get("safeteleop.io.recording.writer")
    if recording is not None:
        recording.finish_open_logs()


def _interrupt_main_soon(signum: int) -> None:
    import _thread
    import signal
    import time

    time.sleep(0.01)
    _thread.interrupt_main(signal.Signals(signum))


def exit_now(signum: int, _frame: object) -> None:
    """Flush what was said and exit with ``128 + signum``, skipping the shutdown.

    It is the handler of a second signal too (one sent again by :func:`redeliver` while
    this runs), so it imports nothing: logging is flushed only if the program loaded it.
    """
    logging = sys.modules.get("logging")
    if logging is not None and hasattr(logging, "shutdown"):
        logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(128 + signum)


def install() -> None:
    """Take over SIGTERM, SIGINT (unless it is ignored) and the unraisable hook."""
    # The C module under ``signal``: the same functions, without the enum (and its
    # import, a third of the time before these handlers are in place).
    import _signal

    _signal.signal(_signal.SIGTERM, _terminate)  # before anything heavy is imported
    if _signal.getsignal(_signal.SIGINT) is _signal.default_int_handler:  # not if ignored
        _signal.signal(_signal.SIGINT, _interrupt)
    sys.unraisablehook = redeliver
    # A launcher starts its nodes with both signals blocked (``apps.ros.launch``'s
    # defer_stops): one sent while the interpreter was still starting waits, pending,
    # and lands here.
    _signal.pthread_sigmask(_signal.SIG_UNBLOCK, STOPS)
