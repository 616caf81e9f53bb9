"""Period jitter of the live real-time loop (1 kHz), point and MuJoCo plants.

Run with ``make bench``. Each plant flies the paper's wall in real time with the
simulated operator for ``--seconds`` (no browser; the page's threads are what
``fly`` adds on top). Reports the loop period's p50/p99/max and the missed deadlines
(a tick later than one period). Writes ``benchmarks/results/live.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from safeteleop.apps.live import LiveSession
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario

RESULTS = Path(__file__).parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    scenario = load_scenario()
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        condition = condition_for("l2", k=1.0, E_max=0.05)
        for plant in ("point", "mujoco"):
            session = LiveSession(scenario, plant, condition, "operator",
                                  Path(folder) / f"{plant}.mcap")
            session.run(duration=1.0)  # warm-up (JIT, first frames)
            session = LiveSession(scenario, plant, condition, "operator",
                                  Path(folder) / f"{plant}.mcap")
            session.run(duration=args.seconds)
            results[plant] = session.stats.summary()
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "live.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = [f"Live loop at 1 kHz, {args.seconds:g} s, simulated operator:", "",
             "| plant | period p50 (µs) | p99 (µs) | max (µs) | missed deadlines |",
             "|---|---:|---:|---:|---:|"]
    for plant, row in results.items():
        lines.append(f"| {plant} | {row['p50_us']:.0f} | {row['p99_us']:.0f} | "
                     f"{row['max_us']:.0f} | {row['missed']} of {row['ticks']} "
                     f"({row['missed'] / max(row['ticks'], 1):.1%}) |")
    table = "\n".join(lines) + "\n"
    (args.out / "live.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
