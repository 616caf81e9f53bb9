"""The ``safeteleop`` command line: its parser and the run of one subcommand.

It imports nothing heavy before it has taken over SIGINT and SIGTERM
(:func:`~safeteleop.apps.signals.install`), so a signal at any moment (NumPy still
loading included) ends the command cleanly: logs finished, exit status 130 (SIGINT) or
143 (SIGTERM), no traceback. Every bad value or file is one ``error:`` line and exit
status 2; a failure at run time (a scheduler that does not answer) is one ``error:`` line
and exit status 1. Each subcommand is one module of this package with an ``add`` (its
parser) and a ``run``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from safeteleop.apps import signals
from safeteleop.apps.cli import fly, replay, reproduce, ros, stability, study, sweep
from safeteleop.apps.cli.arguments import law_parser, refuse

#: Each subcommand's module and its line in ``safeteleop --help`` (``ros`` adds ``ros``
#: and ``ros2``, ``replay`` adds ``replay`` and ``log``).
COMMANDS: dict[str, tuple[Any, str]] = {
    "reproduce": (reproduce, "reproduce the paper's experiment: every condition, figures, checks"),
    "sweep": (sweep, "batch stability study over operators and laws"),
    "ros": (ros, "ROS 1 nodes: generator, uav, operator, or launch all"),
    "ros2": (
        ros,
        "ROS 2 nodes over DDS (Cyclone): generator, uav, operator, or launch all; ROS 2 "
        "arguments after --ros-args (-p name:=value, -r from:=to)",
    ),
    "fly": (fly, "fly live in the browser (keyboard, gamepad, ...)"),
    "replay": (replay, "re-play a flight log: page and figures"),
    "log": (replay, "flight logs: repair a log cut short or damaged"),
    "stability": (
        stability,
        "one hand's stability: the probe's verdicts beside the exact linear model",
    ),
    "study": (study, "a human-subject study: schedule, trials, NASA-TLX, statistics, power"),
}
#: The subcommands whose flags include the force law's (read from the laws' signatures).
LAW_COMMANDS = ("ros", "ros2", "fly")


class _Subcommands:
    """The subparsers as a module's ``add`` sees them: each gets its line of :data:`COMMANDS`."""

    def __init__(self, subparsers: Any) -> None:
        self.subparsers = subparsers

    def add_parser(self, name: str, **options: Any) -> argparse.ArgumentParser:
        parser: argparse.ArgumentParser = self.subparsers.add_parser(
            name, help=COMMANDS[name][1], **options
        )
        return parser


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Return the parser of every subcommand (with help and defaults on every flag).

    Parameters
    ----------
    command : str, optional
        Build only this subcommand's flags; the others are listed with their line of
        help alone, so that their modules' imports (a law's kernels, the ROS presets)
        wait until a command needs them. ``""``: list every subcommand, build none
        (``safeteleop --help``). None: build all.

    Returns
    -------
    argparse.ArgumentParser
        The parser.
    """
    from importlib.metadata import version

    parser = argparse.ArgumentParser(
        prog="safeteleop",
        description="Safe and stable haptic teleoperation of UAVs (CBF + finite L2 gain).",
    )
    parser.add_argument(
        "--version", action="version", version=f"safeteleop {version('safeteleop')}"
    )
    commands = parser.add_subparsers(dest="command", required=True)
    built = {module for name, (module, _) in COMMANDS.items() if command in (None, name)}
    needs_law = command is None or command in LAW_COMMANDS
    law = law_parser() if needs_law else argparse.ArgumentParser(add_help=False)
    added: set[Any] = set()
    for name, (module, help_text) in COMMANDS.items():
        if module in built:
            if module not in added:  # the module adds all of its names, in this order
                module.add(_Subcommands(commands), law)
                added.add(module)
        else:
            commands.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0, 2 for a bad value or file, 1 for a failure at run time, 128 plus
        the signal's number when stopped by SIGINT (130) or SIGTERM (143).

    """
    signals.install()
    try:
        arguments = list(sys.argv[1:] if argv is None else argv)
        named = next((a for a in arguments if not a.startswith("-")), "")
        parser = build_parser(named if named in COMMANDS else "")
        # ROS 2 arguments follow --ros-args; ROS 1 remappings (name:=value, added by
        # roslaunch) are rospy's, read from sys.argv.
        ros_args: list[str] = []
        if "--ros-args" in arguments:
            at = arguments.index("--ros-args")
            arguments, ros_args = arguments[:at], arguments[at + 1 :]
        try:
            args = parser.parse_args([a for a in arguments if ":=" not in a])
            args.ros_args = ros_args
        except SystemExit as done:  # --help, or a refused value (its line is printed)
            return done.code if isinstance(done.code, int) else 2
        code: int = COMMANDS[args.command][0].run(args, parser)
        return code
    except KeyboardInterrupt as stop:
        signals.finish_logs()
        print("interrupted", file=sys.stderr, flush=True)
        return 128 + getattr(stop, "signum", 2)
    except Exception as error:
        # A signal that arrived inside C code (a class being made while NumPy or Numba
        # load, a Numba dispatcher) surfaces as another error caused by the interrupt.
        interrupt = signals.interrupt_in(error)
        if interrupt is not None:
            signals.finish_logs()
            print("interrupted", file=sys.stderr, flush=True)
            return 128 + getattr(interrupt, "signum", 2)
        if isinstance(error, ValueError):  # a value or file that is not an experiment
            return refuse(error)
        if isinstance(error, OSError):  # the world at run time: a file system, a network
            print(f"error: {error}", file=sys.stderr)
            return 1
        if isinstance(error, ImportError):  # an optional piece missing: its one line says which
            print(f"error: {error}", file=sys.stderr)
            return 1
        raise


def entry() -> None:
    """Run :func:`main` as a program (the ``safeteleop`` script, ``python -m safeteleop``).

    A run stopped by a signal has finished its logs and closed its servers by the time
    :func:`main` returns; it then exits at once with 130 or 143. (Exiting through the
    interpreter's shutdown instead can turn a handled Ctrl-C into death by SIGINT: CPython
    remembers a ``KeyboardInterrupt`` that passed through a nested code run, such as a
    module that NumPy imports from C, even when the program caught it.) A signal that
    comes after :func:`main` has returned, while the interpreter shuts down, ends the
    program the same way: its work is done, nothing is left to finish.
    """
    try:
        try:
            code = main()
        except KeyboardInterrupt as stop:  # a signal in the instant before main's own handling
            code = 128 + getattr(stop, "signum", 2)
        import _signal  # signal's C module (as :func:`.signals.install` uses)

        for signum in (_signal.SIGINT, _signal.SIGTERM):
            _signal.signal(signum, signals.exit_now)
    except KeyboardInterrupt as stop:  # one in the instant after: main's work is done
        signals.exit_now(getattr(stop, "signum", 2), None)
    if signals.RECEIVED:  # a signal came, even one the program could only note: say so
        code = 128 + signals.RECEIVED[0]
    if code in (128 + 2, 128 + 15):
        signals.exit_now(code - 128, None)
    sys.exit(code)


if __name__ == "__main__":
    entry()
