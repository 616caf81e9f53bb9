"""``safeteleop log repair``: a log cut short (SIGKILL, power loss) made readable."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from safeteleop.apps.cli.arguments import refuse


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``log`` to the subcommands."""
    log_parser = commands.add_parser("log", help="flight logs: repair a log cut short")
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
    """Run ``safeteleop log repair FILE``: recover what a killed run flushed."""
    if not args.file.is_file():
        return refuse(ValueError(f"{args.file}: not a log file (missing, or a folder)"))
    from safeteleop.io.recording.reader import repair

    path, count = repair(args.file, args.output)
    print(f"recovered {count} messages into {path}")
    return 0
