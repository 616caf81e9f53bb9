"""Period jitter of the live real-time loop (1 kHz): the plants, and clients of the page.

Run with ``make bench``. Each case flies the paper's wall in real time with the
simulated operator for ``--seconds``: the point and MuJoCo plants with no page, then the
point plant with the flight page served (without its 3D view) and 0, 1, 10 and 50
WebSocket clients connected and reading its feedback — the page admits a few
(``PageGate.max_clients``) and refuses the rest. Reports the loop period's p50/p99/max
and the missed deadlines (a tick later than one period). Writes
``benchmarks/results/live.json`` and ``.md``.
"""

from __future__ import annotations

import multiprocessing
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from reporting import arguments, markdown, write
from safeteleop.apps.live import LivePage, LiveSession
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario


def reader(url: str, stop: threading.Event) -> None:
    """A client of the page that reads its feedback until ``stop`` (or until refused)."""
    try:
        with connect(url, open_timeout=10) as client:
            while not stop.is_set():
                client.recv(timeout=1)
    except (ConnectionClosed, InvalidStatus, TimeoutError, OSError):
        return


def clients_process(url: str, count: int, stop: Any) -> None:
    """``count`` clients in their own process (as browsers are): they cost the loop only
    what serving them costs."""
    done = threading.Event()
    threads = [threading.Thread(target=reader, args=(url, done), daemon=True)
               for _ in range(count)]
    for thread in threads:
        thread.start()
    stop.wait()
    done.set()
    for thread in threads:
        thread.join(timeout=5)


def fly(scenario, plant: str, log: Path, seconds: float, clients: int | None) -> dict:
    """Run one session; with ``clients`` (not None) serve the page and connect that many."""
    condition = condition_for("l2", k=1.0, E_max=0.05)
    session = LiveSession(scenario, plant, condition, "operator", log)
    if clients is None:
        session.run(duration=seconds)
        return session.stats.summary()
    page = LivePage(session, view=False)
    url = f"ws://127.0.0.1:{page.port}/{page.gate.token}/ws"
    context = multiprocessing.get_context("spawn")
    stop = context.Event()
    others = context.Process(target=clients_process, args=(url, clients, stop), daemon=True)
    others.start()
    time.sleep(2.0)  # the clients connect (and the extra ones are refused) first
    try:
        session.run(duration=seconds)
    finally:
        stop.set()
        others.join(timeout=20)
        page.close()
    return {**session.stats.summary(), "refused": page.refused}


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    scenario = load_scenario()
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "flight.mcap"
        for plant in ("point", "mujoco"):
            fly(scenario, plant, log, 1.0, None)  # warm-up (JIT, first frames)
            results[plant] = fly(scenario, plant, log, args.seconds, None)
        for clients in (0, 1, 10, 50):
            results[f"point, page, {clients} clients"] = fly(scenario, "point", log,
                                                             args.seconds, clients)
    write(args.out, "live", results, markdown(
        f"Live loop at 1 kHz, {args.seconds:g} s, simulated operator:",
        ("case", "period p50 (µs)", "p99 (µs)", "max (µs)", "missed deadlines",
         "clients refused"),
        (f"| {case} | {row['p50_us']:.0f} | {row['p99_us']:.0f} | {row['max_us']:.0f} | "
         f"{row['missed']} of {row['ticks']} ({row['missed'] / max(row['ticks'], 1):.1%}) | "
         f"{row.get('refused', '—')} |" for case, row in results.items())))


if __name__ == "__main__":
    main()
