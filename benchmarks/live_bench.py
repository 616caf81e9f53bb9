"""Period jitter of the live real-time loop (1 kHz): the plants, a browser, clients.

Run with ``make bench``. Each case flies the paper's wall in real time with the
simulated operator for ``--seconds``:

- the point and MuJoCo plants with no page;
- the page open in a real headless Chromium (its 3D view and, on MuJoCo, the
  first-person image), served as ``fly`` serves it — from a process of its own
  (:class:`~safeteleop.apps.live.process.PageProcess`) — and, for comparison, from the
  loop's own process (:class:`~safeteleop.apps.live.page.LivePage`, the arrangement
  before);
- the flight bar alone (no 3D view) with 0, 1, 10 and 50 WebSocket clients connected
  and reading its feedback (the page admits a few, ``PageGate.max_clients``, and
  refuses the rest), ``--repeats`` times, interleaved, compared with 0 clients.

Reports the loop period's p50/p99/max, the missed deadlines (a tick more than one
period late, or skipped when the loop fell behind) and the loop thread's scheduling
(``SCHED_FIFO`` where the user may, see :func:`~safeteleop.apps.live.session.loop_priority`).
Writes ``benchmarks/results/live.json`` and ``.md``.
"""

from __future__ import annotations

import multiprocessing
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from reporting import arguments, markdown, write
from safeteleop.apps.live import LivePage, LiveSession, PageProcess
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario

# The repository's root, for the test suite's plain helpers (``tests/browsers.py``).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def reader(url: str, stop: threading.Event, settled: threading.Semaphore) -> None:
    """A client of the page that reads its feedback until ``stop`` (or until refused).

    ``settled`` is released once the client is served (its first message) or refused.
    """
    try:
        with connect(url, open_timeout=10) as client:
            client.recv(timeout=10)
            settled.release()
            while not stop.is_set():
                client.recv(timeout=1)
    except (ConnectionClosed, InvalidStatus, TimeoutError, OSError):
        settled.release()  # refused (or lost): settled too (a second release is harmless)


def clients_process(url: str, count: int, ready: Any, stop: Any) -> None:
    """``count`` clients in their own process (as browsers are): they cost the loop only
    what serving them costs. ``ready`` is set once every client is served or refused."""
    done = threading.Event()
    settled = threading.Semaphore(0)
    threads = [
        threading.Thread(target=reader, args=(url, done, settled), daemon=True)
        for _ in range(count)
    ]
    for thread in threads:
        thread.start()
    for _ in range(count):
        settled.acquire(timeout=30)
    ready.set()
    stop.wait()
    done.set()
    for thread in threads:
        thread.join(timeout=5)


def chromium(url: str, folder: Path) -> Any:
    """Open ``url`` in the browser tests' headless Chromium (``tests/browsers.py``)."""
    from tests.browsers import headless_chromium

    driver = headless_chromium(folder)
    driver.get(url)
    return driver


def fly(
    scenario,
    plant: str,
    log: Path,
    seconds: float,
    clients: int | None = None,
    browser: str | None = None,
    fpv: bool = True,
) -> dict:
    """Run one session.

    With ``clients`` (not None) serve the flight bar from the page's process and connect
    that many; with ``browser`` (``"own process"`` or ``"in process"``) serve the whole
    page (3D view too) from there and open it in Chromium; ``fpv``: with the MuJoCo
    first-person image (own process: its frames per second are counted).
    """
    condition = condition_for("l2", k=1.0, E_max=0.05)
    session = LiveSession(scenario, plant, condition, "operator", log)
    if clients is None and browser is None:
        session.run(duration=seconds)
        return {**session.stats.summary(), "priority": session.priority}
    if browser is not None:
        page = (
            PageProcess(session, fpv=fpv)
            if browser == "own process"
            else LivePage(session, fpv=fpv)
        )
        driver = chromium(page.url, log.parent)
        time.sleep(5.0)  # the page loaded, its 3D view drawing
        frames = getattr(page, "frames", 0)
        try:
            session.run(duration=seconds)
        finally:
            driver.quit()
            page.close()
            time.sleep(3.0)  # the browser's processes gone before the next case
        row = {**session.stats.summary(), "priority": session.priority}
        if fpv and plant == "mujoco" and browser == "own process":
            row["fpv_hz"] = (page.frames - frames) / seconds
        return row
    page = PageProcess(session, view=False)
    url = f"ws://127.0.0.1:{page.port}/{page.token}/ws"
    context = multiprocessing.get_context("spawn")
    ready, stop = context.Event(), context.Event()
    others = context.Process(target=clients_process, args=(url, clients, ready, stop), daemon=True)
    others.start()
    ready.wait(timeout=60)  # every client served or refused before the loop starts
    time.sleep(1.0)  # and the refused ones' server threads gone
    try:
        session.run(duration=seconds)
    finally:
        stop.set()
        others.join(timeout=20)
        page.close()
    return {**session.stats.summary(), "refused": page.refused, "priority": session.priority}


def main() -> None:
    parser = arguments(__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="runs of each page case, interleaved (the machine is noisy)",
    )
    args = parser.parse_args()
    scenario = load_scenario()
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "flight.mcap"
        for plant in ("point", "mujoco"):
            fly(scenario, plant, log, 1.0)  # warm-up (JIT, first frames)
            results[plant] = fly(scenario, plant, log, args.seconds)
        # After the client cases (a browser leaves load), and the pages served in this
        # process last: their servers' threads outlive close() and load the cases after.
        chromium_cases = {
            "point, page in Chromium, served own process": ("point", "own process", True),
            "mujoco, page in Chromium, served own process": ("mujoco", "own process", True),
            "mujoco, page in Chromium, served own process, no FPV": (
                "mujoco",
                "own process",
                False,
            ),
            "point, page in Chromium, served in process": ("point", "in process", True),
            "mujoco, page in Chromium, served in process": ("mujoco", "in process", True),
        }
        runs: dict[int, list[dict]] = {count: [] for count in CLIENTS}
        for _ in range(args.repeats):  # interleaved: drift hits every case alike
            for count in CLIENTS:
                runs[count].append(fly(scenario, "point", log, args.seconds, count))
        base = pooled(runs[0])
        for count in CLIENTS:
            row = pooled(runs[count])
            row["p99_ratio"] = row["p99_us"] / base["p99_us"]
            row["missed_ratio"] = (row["missed_median"] + 1) / (base["missed_median"] + 1)
            results[f"point, page, {count} clients"] = row
        for case, (plant, where, fpv) in chromium_cases.items():
            results[case] = fly(scenario, plant, log, args.seconds, browser=where, fpv=fpv)
    frames = [
        f"{case}: first-person frames at {row['fpv_hz']:.1f} Hz (the page's rate: "
        "every fifth view update)"
        for case, row in results.items()
        if "fpv_hz" in row
    ]
    write(
        args.out,
        "live",
        results,
        markdown(
            f"Live loop at 1 kHz, simulated operator; plants and Chromium cases {args.seconds:g} s "
            f"each, client cases {args.repeats} × {args.seconds:g} s interleaved (p99 and the "
            "missed deadlines of the median run, and all runs' missed deadlines together; "
            "ratios against 0 clients, missed as (n+1)/(n0+1) of the median runs); the loop "
            f"thread ran at {results['point']['priority']}:",
            (
                "case",
                "period p50 (µs)",
                "p99 (µs)",
                "max (µs)",
                "missed, median run",
                "missed, all runs",
                "clients refused",
                "p99 / 0 clients",
                "missed / 0 clients",
            ),
            (
                f"| {case} | {row['p50_us']:.0f} | {row['p99_us']:.0f} | {row['max_us']:.0f} | "
                f"{row.get('missed_median', row['missed']):.0f} | "
                f"{row['missed']} of {row['ticks']} ({row['missed'] / max(row['ticks'], 1):.2%}) | "
                f"{row.get('refused', '—')} | {ratio(row, 'p99_ratio')} | "
                f"{ratio(row, 'missed_ratio')} |"
                for case, row in results.items()
            ),
        )
        + "".join(f"\n{line}\n" for line in frames),
    )


def ratio(row: dict, key: str) -> str:
    """The ratio ``key`` of a page case, or a dash for the plants (no page, no baseline)."""
    return f"{row[key]:.2f}" if key in row else "—"


CLIENTS = (0, 1, 10, 50)


def pooled(runs: list[dict]) -> dict:
    """One row from repeated runs: median p50/p99, the worst max, summed counts."""
    import statistics

    return {
        "p50_us": statistics.median(r["p50_us"] for r in runs),
        "p99_us": statistics.median(r["p99_us"] for r in runs),
        "max_us": max(r["max_us"] for r in runs),
        "missed": sum(r["missed"] for r in runs),
        "ticks": sum(r["ticks"] for r in runs),
        "missed_median": statistics.median(r["missed"] for r in runs),
        "refused": runs[-1].get("refused", 0),
        "runs": runs,
    }


if __name__ == "__main__":
    main()
