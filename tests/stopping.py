"""Stopping a command at a random moment, as a user or a supervisor does, and what it left.

Each stop starts ``safeteleop ARGV`` with a mark of its own in the environment (every
process it starts inherits it: roslaunch's nodes, the ROS 2 nodes, the page's process),
sends it SIGINT or SIGTERM a random time after it was started (from 0.05 s: the
interpreter may still be starting) and, once it has exited, looks for any process that
still carries the mark (an orphan), a traceback in what it printed, a ``.part`` left
behind and, for every log it announced, whether that log reads back.
"""

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

#: The environment variable that marks one stop's processes.
MARK = "SAFETELEOP_STOP_MARK"


@dataclass
class Stop:
    """What one stop gave."""

    argv: list[str]
    signum: int
    after_s: float
    code: int
    output: str
    orphans: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)
    parts: list[str] = field(default_factory=list)
    announced: int = 0
    handled: bool = True

    @property
    def traceback(self) -> bool:
        """Whether it printed a traceback of its own.

        A SIGINT that lands before the command's handlers are in place (``handled`` is
        False: the interpreter was still starting, 0.04 s on a quiet machine) meets
        Python's own default handler, which ends the start with a bare
        ``KeyboardInterrupt`` traceback and −2; that one is the interpreter's.
        """
        if "Traceback" not in self.output:
            return False
        return self.handled or not self.output.rstrip().endswith("KeyboardInterrupt")

    @property
    def clean(self) -> bool:
        """Whether the stop left nothing wrong: its status, no traceback, orphan or bad log."""
        codes = (128 + self.signum,) if self.handled else (128 + self.signum, -self.signum)
        return (
            self.code in codes
            and not self.traceback
            and not self.orphans
            and not self.unreadable
            and not self.parts
        )

    def summary(self) -> str:
        """Return one line on the stop (for an assertion's message)."""
        name = signal.Signals(self.signum).name
        return (
            f"{' '.join(self.argv[:2])} {name} at {self.after_s:.2f} s: exit {self.code}, "
            f"orphans {self.orphans}, unreadable {self.unreadable}, parts {self.parts}, "
            f"handlers in place {self.handled}, traceback {self.traceback}\n"
            f"{self.output[-3000:]}"
        )


def handlers_installed(pid, signums=(signal.SIGINT, signal.SIGTERM)):
    """Whether process ``pid`` catches every one of ``signums`` (Linux: its ``SigCgt``)."""
    try:
        with open(f"/proc/{pid}/status") as status:
            caught = next(int(line.split()[1], 16) for line in status if line.startswith("SigCgt"))
    except (OSError, StopIteration):  # not started yet, or gone
        return False
    return all(caught & (1 << (signum - 1)) for signum in signums)


def _marked(mark):
    """Yield ``(pid, command line)`` of the live processes whose environment holds ``mark``."""
    needle = f"{MARK}={mark}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if needle in (entry / "environ").read_bytes().split(b"\0"):
                command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                yield int(entry.name), command
        except OSError:  # gone meanwhile, a zombie, or not ours to read
            continue


def marked(mark: str) -> list[str]:
    """Return the command lines of the live processes whose environment holds ``mark``."""
    return [command for _, command in _marked(mark)]


def stop_once(argv, env, after_s, signum, cwd, out=None, timeout_s=120.0):
    """Start ``safeteleop ARGV``, signal it ``after_s`` after starting it, check what is left.

    ``out`` is the folder whose logs it may announce (``recording to PATH``); each one it
    announced must read back, and no ``.part`` may be left there.
    """
    mark = uuid.uuid4().hex
    process = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", *argv],
        env=dict(env, **{MARK: mark}),
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # a stray process is found by its mark, not its group
    )
    deadline = time.monotonic() + after_s
    handled = False
    while (left := deadline - time.monotonic()) > 0:
        handled = handled or handlers_installed(process.pid)
        time.sleep(min(left, 0.002 if not handled else 0.05))
    handled = handled or handlers_installed(process.pid)
    process.send_signal(signum)  # the command alone, as `kill` or a supervisor sends it
    try:
        output, _ = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        output += f"\n[did not end within {timeout_s} s of the signal]"
    stop = Stop(
        list(argv),
        signum,
        after_s,
        process.returncode,
        output,
        orphans=marked(mark),
        handled=handled,
    )
    _kill_marked(mark)  # an orphan found is reported, and not left for the next stop
    if out is not None:
        from safeteleop.io.recording import read_log

        stop.parts = [str(p) for p in Path(out).rglob("*.part")]
        for path in re.findall(r"recording to (\S+\.mcap)", output):
            stop.announced += 1
            try:
                read_log(Path(cwd, path))
            except Exception as error:  # any failure to read is the finding
                stop.unreadable.append(f"{path}: {error}")
    return stop


def _kill_marked(mark: str) -> None:
    for pid, _ in _marked(mark):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            continue
