"""Period jitter of the live real-time loop (1 kHz), point and MuJoCo plants.

Run with ``make bench``. Each plant flies the paper's wall in real time with the
simulated operator for ``--seconds`` (no browser; the page's threads are what
``fly`` adds on top). Reports the loop period's p50/p99/max and the missed deadlines
(a tick later than one period). Writes ``benchmarks/results/live.json`` and ``.md``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from reporting import arguments, markdown, write
from safeteleop.apps.live import LiveSession
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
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
    write(args.out, "live", results, markdown(
        f"Live loop at 1 kHz, {args.seconds:g} s, simulated operator:",
        ("plant", "period p50 (µs)", "p99 (µs)", "max (µs)", "missed deadlines"),
        (f"| {plant} | {row['p50_us']:.0f} | {row['p99_us']:.0f} | {row['max_us']:.0f} | "
         f"{row['missed']} of {row['ticks']} ({row['missed'] / max(row['ticks'], 1):.1%}) |"
         for plant, row in results.items())))


if __name__ == "__main__":
    main()
