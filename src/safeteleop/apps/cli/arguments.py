"""The command line's arguments: typed values, the force law's flags, refusals, the console.

Every numeric option is parsed by a type here (:func:`bounded`, :func:`whole`), so a value
no experiment can mean is refused at parse time, naming the option. The force law's flags
are built from the laws' own signatures (:func:`law_parser`): each parameter once, its
default the law's.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from safeteleop.loop.channel import ChannelModel


def bounded(
    minimum: float | None = None, strict: bool = False, maximum: float | None = None
) -> Callable[[str], float]:
    """Return an argparse type: a finite number within the bounds (all limits named)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        low = minimum is None or value > minimum if strict else minimum is None or value >= minimum
        if not math.isfinite(value) or not low or (maximum is not None and value > maximum):
            limits = [f"{'>' if strict else '>='} {minimum:g}"] if minimum is not None else []
            limits += [f"<= {maximum:g}"] if maximum is not None else []
            raise argparse.ArgumentTypeError(
                f"expected a finite number {' and '.join(limits)}, got {text!r}"
            )
        return value

    return parse


def whole(minimum: int, maximum: int) -> Callable[[str], int]:
    """Return an argparse type: a whole number in ``[minimum, maximum]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(
                f"expected a whole number from {minimum} to {maximum}, got {text!r}"
            )
        return value

    return parse


positive_int = whole(1, 10_000_000)


port = whole(0, 65535)


def folder(text: str) -> Path:
    """Return an output folder that exists or can be made: refuse files and dead ends."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text!r} cannot be made: {str(parent)!r} is not a folder"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {str(parent)!r} is not writable")
    # Permissions do not tell everything (root passes every check; /proc, a read-only
    # mount): the folder is made and a file written in it before any work starts.
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path, prefix=".safeteleop-probe-"):
            pass
    except OSError as error:
        raise argparse.ArgumentTypeError(
            f"{text!r} cannot be written: {error.strerror or error}"
        ) from None
    return path


def scheduler(text: str) -> str:
    """Return a Dask scheduler address ``PROTOCOL://HOST:PORT`` with a valid port."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(text if "://" in text else "tcp://" + text)
        port = parts.port
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a scheduler address {text!r}: {error}") from None
    if not parts.hostname or port is None or port == 0:
        raise argparse.ArgumentTypeError(
            f"expected a scheduler address PROTOCOL://HOST:PORT, got {text!r}"
        )
    return text


def channel_model(text: str) -> ChannelModel:
    """Return the network a ``--channel`` value describes (``delay=0.1,loss=0.05``)."""
    from safeteleop.loop.channel import ChannelModel

    try:
        return ChannelModel.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


#: ``--authority`` of reproduce and sweep: one authority, or both in turn.
AUTHORITY_CHOICES = {
    "operator": ("operator",),
    "shared": ("shared",),
    "both": ("operator", "shared"),
}


#: The force law a command flies unless ``--method`` names another.
DEFAULT_METHOD = "l2"


def law_parameters() -> dict[str, list[tuple[str, dataclasses.Field[Any]]]]:
    """Return every law parameter's name with the laws that have it and its field there.

    In the order the laws declare them, the default method's first.
    """
    from safeteleop.law.laws import METHODS, law_type

    order = [DEFAULT_METHOD, *(m for m in METHODS if m != DEFAULT_METHOD)]
    found: dict[str, list[tuple[str, dataclasses.Field[Any]]]] = {}
    for method in order:
        for spec in dataclasses.fields(law_type(method)):
            found.setdefault(spec.name, []).append((method, spec))
    return found


def _shown(value: Any) -> str:
    """Return a default as the help shows it (None: the law's rule; a choice: its value)."""
    if value is None:
        return "dt/(2k)"
    return (
        f"{getattr(value, 'value', value):g}"
        if isinstance(value, float)
        else str(getattr(value, "value", value))
    )


def law_parser() -> argparse.ArgumentParser:
    """Return the force law's flags: ``--method`` and one per parameter of every law.

    Each flag, its range, its help and its default are read from the laws' signatures
    (:mod:`safeteleop.law.laws`); a flag not given leaves the law's own default, so
    ``--method M`` alone flies ``M``'s defaults.
    """
    from safeteleop.law.laws import METHODS
    from safeteleop.law.limits import LARGEST

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument(
        "--method",
        default=DEFAULT_METHOD,
        choices=METHODS,
        help=f"force law (default: {DEFAULT_METHOD})",
    )
    for name, holders in law_parameters().items():
        spec = holders[0][1]
        defaults = {method: _shown(field.default) for method, field in holders}
        if len(set(defaults.values())) == 1:
            shown = next(iter(defaults.values()))
        else:
            shown = ", ".join(f"{method} {value}" for method, value in defaults.items())
        laws = (
            ""
            if len(holders) == len(METHODS)
            else " [" + ", ".join(method for method, _ in holders) + "]"
        )
        help_text = f"{spec.metadata.get('doc', name)}{laws} (default: {shown})"
        flag = "--" + name.replace("_", "-")
        choices = spec.metadata.get("choices")
        if choices is not None:
            parser.add_argument(
                flag,
                dest=name,
                choices=[c.value for c in choices],
                default=argparse.SUPPRESS,
                help=help_text,
            )
        else:
            parser.add_argument(
                flag,
                dest=name,
                default=argparse.SUPPRESS,
                help=help_text,
                type=bounded(
                    spec.metadata["minimum"], strict=spec.metadata["strict"], maximum=LARGEST
                ),
            )
    return parser


def law_values(args: argparse.Namespace) -> dict[str, Any]:
    """Return the law parameters given on the command line (the others keep the law's)."""
    return {name: getattr(args, name) for name in law_parameters() if hasattr(args, name)}


def law_flags(args: argparse.Namespace) -> list[str]:
    """Return ``--method`` and the law flags given, for a launcher to pass on to its nodes."""
    flags = ["--method", args.method]
    for name, value in law_values(args).items():
        flags += [
            "--" + name.replace("_", "-"),
            repr(value) if isinstance(value, float) else str(value),
        ]
    return flags


def refuse(error: Exception) -> int:
    """Say on stderr why a command cannot start; return its exit status, 2."""
    print(f"error: {error}", file=sys.stderr)
    return 2


def console() -> Console:
    """Return the console a long command reports on (150 columns when not a terminal)."""
    from rich.console import Console

    return Console(width=None if sys.stdout.isatty() else 150)


def progress_bar(on: Console, eta: bool = False) -> Progress:
    """Return a long command's progress bar: its step, the bar, done of total, time taken.

    Parameters
    ----------
    on : rich.console.Console
        Where the bar is drawn (:func:`console`).
    eta : bool
        Show the time left too.

    Returns
    -------
    rich.progress.Progress
        The bar, to enter as a context.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    time_left = ("eta", TimeRemainingColumn()) if eta else ()
    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        *time_left,
        console=on,
    )


def add_output(parser: argparse.ArgumentParser, default: Path | None, help_text: str) -> None:
    """Add ``--out``: a folder that exists or can be made (checked at parse time)."""
    # A string default is converted (checked, made) as a given value is: the default
    # folder too is known to be writable before any work starts.
    parser.add_argument(
        "--out", type=folder, default=None if default is None else str(default), help=help_text
    )


def add_duration(parser: argparse.ArgumentParser, maximum_s: float, help_text: str) -> None:
    """Add ``--duration``: a flight time in seconds, > 0 and at most ``maximum_s``."""
    parser.add_argument(
        "--duration",
        type=bounded(0.0, strict=True, maximum=maximum_s),
        default=None,
        help=help_text,
    )


def add_channel(parser: argparse.ArgumentParser, help_text: str) -> None:
    """Add ``--channel``: a network model, e.g. ``delay=0.1,loss=0.05``."""
    parser.add_argument("--channel", type=channel_model, default=None, help=help_text)


def add_server(parser: argparse.ArgumentParser, port_help: str) -> None:
    """Add ``--host`` (the interface to bind, 127.0.0.1 by default) and ``--port``."""
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (default local)")
    parser.add_argument("--port", type=port, default=8080, help=port_help)


def add_authority(parser: argparse.ArgumentParser, default: str | None, help_text: str) -> None:
    """Add ``--authority`` of the studies: one authority, or ``both`` in turn."""
    parser.add_argument(
        "--authority", choices=tuple(AUTHORITY_CHOICES), default=default, help=help_text
    )
