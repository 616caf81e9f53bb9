"""``safeteleop replay LOG`` and ``safeteleop log repair``: the record of a flight.

``replay`` draws the paper's figures from a flight log and serves its page; ``log repair``
makes a log cut short (SIGKILL, a power loss) or damaged readable, and says what it kept.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from safeteleop.apps.cli import arguments


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``replay`` and ``log`` to the subcommands."""
    replay_parser = commands.add_parser("replay")
    replay_parser.add_argument("log", type=Path, help="an MCAP flight log")
    arguments.add_output(replay_parser, None, "folder for the figures (default: next to the log)")
    replay_parser.add_argument(
        "--figures-only", action="store_true", help="write the figures, serve no page"
    )
    arguments.add_server(
        replay_parser, "page port, 0 to 65535 (default 8080; the 3D view takes the next one)"
    )
    replay_parser.add_argument(
        "--speed",
        type=arguments.bounded(0.0, strict=True, maximum=1000.0),
        default=1.0,
        help="playback speed, x real time (default 1)",
    )
    replay_parser.add_argument(
        "--scenario",
        default=None,
        help="the scenario the log was flown in (default: the shipped "
        "one it names, else the paper's wall)",
    )
    log_parser = commands.add_parser("log")
    log_parser.add_argument("action", choices=("repair",))
    log_parser.add_argument("file", type=Path, help="the damaged log (e.g. NAME.mcap.part)")
    log_parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="where to write (default: the name without .part)",
    )


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop replay LOG`` or ``safeteleop log repair FILE``."""
    if args.command == "log":
        return repair(args)
    from safeteleop.apps.replay import replay

    if not args.log.is_file():
        return arguments.refuse(ValueError(f"{args.log}: not a log file (missing, or a folder)"))
    return replay(
        args.log,
        args.out,
        page=not args.figures_only,
        host=args.host,
        port=args.port,
        speed=args.speed,
        scenario=args.scenario,
    )


def repair(args: argparse.Namespace) -> int:
    """Run ``safeteleop log repair FILE``: recover what a killed run flushed."""
    if not args.file.is_file():
        return arguments.refuse(ValueError(f"{args.file}: not a log file (missing, or a folder)"))
    from safeteleop.io.recording.repair import repair as recover

    try:
        report = recover(args.file, args.output)
    except (ValueError, OSError) as error:
        return arguments.refuse(error)
    print(report.describe())
    return 0
