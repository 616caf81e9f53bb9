"""What every benchmark shares: its command line, its Markdown table and its result files."""

from __future__ import annotations

import argparse
import json
import subprocess
import tarfile
from collections.abc import Iterable, Sequence
from io import BytesIO
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
REPO = Path(__file__).resolve().parents[1]


def arguments(description: str | None) -> argparse.ArgumentParser:
    """A parser with ``--out`` (the results folder, default ``benchmarks/results``)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--out", type=Path, default=RESULTS)
    return parser


def markdown(title: str, header: Sequence[str], rows: Iterable[str]) -> str:
    """A titled Markdown table: the first column left-aligned, the others right."""
    lines = [title, "", "| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    return "\n".join([*lines, *rows]) + "\n"


def write(out: Path, name: str, results: dict, table: str) -> None:
    """Write ``NAME.json`` and ``NAME.md`` into ``out`` and print the table."""
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / f"{name}.md").write_text(table)
    print(table)


def exported(revision: str, into: Path) -> Path:
    """Export ``revision``'s ``src`` into ``into`` with ``git archive``; its ``src`` folder."""
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", revision, "src"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(archive)) as tar:
        tar.extractall(into, filter="data")
    return into / "src"
