"""Re-play a flight log: the paper's figures from it, and the flight again in the page.

``safeteleop replay LOG`` reads an MCAP log written by ``fly`` or ``reproduce``,
draws ``states.png`` and ``forces.png`` (the paper's Fig. 4a/4b) from its
``/control`` messages, and — unless ``--figures-only`` — serves the live page and
plays the recorded states into it at real time (``--speed`` to change).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from safeteleop import validation
from safeteleop.config.laws import Condition
from safeteleop.config.scenario import PAPER_WALL, Scenario, load_scenario
from safeteleop.io.recording.reader import read_log
from safeteleop.law.registry import L2Law
from safeteleop.loop.simulation import SimulationResult
from safeteleop.study.figures import plot_forces, plot_states


def log_result(
    messages: dict[str, list[dict[str, Any]]], dt: float, dim: int | None = None
) -> SimulationResult:
    """Return a log's ``/control`` messages as a :class:`SimulationResult`.

    Parameters
    ----------
    messages : dict
        From :func:`safeteleop.io.recording.reader.read_log`.
    dt : float
        Control period, s.
    dim : int, optional
        The scenario's position dimension, checked against the logged positions.

    Returns
    -------
    SimulationResult
        Control-rate arrays (the servo-rate ones repeat them).
    """
    control = messages.get("/control", [])
    if not control:
        raise ValueError("the log has no /control messages")

    def column(name: str, width: int | None = None) -> np.ndarray:
        try:
            values = np.array([m[name] for m in control], dtype=float)
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(
                f"the log's /control messages are not control steps (field "
                f"{name!r}: {type(error).__name__} {error})"
            ) from None
        expected = 1 if width is None else 2
        if values.ndim != expected or (width not in (None, 0) and values.shape[1] != width):
            shape = "steps" if width is None else f"steps, {width or 'barriers'}"
            raise ValueError(
                f"the log's /control field {name!r} has shape {values.shape}, expected ({shape})"
            )
        return values

    m = 0 if dim is None else dim  # 0: any width
    t = column("t")
    p = column("p", m)
    d_m, force_n = column("d_m", 0), column("force_n", 0)  # the device's own axes
    return SimulationResult(
        dt=dt,
        t=t,
        p=p,
        v=column("v", m),
        x2d=column("x2d", m),
        u_ref=column("u_ref", m),
        u_cbf=column("u_cbf", m),
        F_ref=column("F_ref", m),
        F=column("F", m),
        energy=column("energy"),
        h=column("h", 0),
        d_m=d_m,
        force_n=force_n,
        servo_t=t,
        servo_p=p,
        servo_d_m=d_m,
        servo_force_n=force_n,
    )


class ReplaySession:
    """Plays a recorded flight into the live page (a :class:`~safeteleop.apps.live.SessionView`).

    Parameters
    ----------
    run : SimulationResult
        The recorded flight.
    scenario : Scenario
        Its scenario (obstacles, device).
    condition : Condition
        Its force law, for the labels.
    speed : float
        Playback speed, × real time.
    E_max : float
        The tank's capacity in the flight (its gauge's full scale; 0: no tank).
    """

    def __init__(
        self,
        run: SimulationResult,
        scenario: Scenario,
        condition: Condition,
        speed: float,
        E_max: float = 0.0,
    ) -> None:
        self.run = run
        self.E_max = E_max
        # The collisions so far at each step (h < 0 of the grown barriers): count, depth.
        inside = run.h.min(axis=1) < 0.0 if run.h.size else np.zeros(run.t.size, bool)
        self._collisions = np.cumsum(inside & ~np.concatenate(([False], inside[:-1])))
        self._deepest = (
            np.maximum.accumulate(np.maximum(-run.h.min(axis=1), 0.0))
            if run.h.size
            else np.zeros(run.t.size)
        )
        self.scenario = scenario
        self.device = scenario.device
        self.dim = scenario.dim
        self.condition = condition
        self.plant_name = "replay"
        self.source = "replay"
        self.lock = threading.Lock()
        self.stop_event = threading.Event()
        self.history: deque[tuple[float, ...]] = deque(maxlen=400)
        self.index = 0
        self.speed = speed
        self.input = None

    def request(
        self, condition: Condition | None = None, reset: bool = False, arm: bool = False
    ) -> None:
        """Restart the replay on reset (a replay's force law cannot change, nor be armed)."""
        if reset:
            with self.lock:
                self.index = 0
                self.history.clear()

    def play(self) -> None:
        """Walk through the log at ``speed`` × real time, then stop."""
        run = self.run
        start = time.monotonic()
        while not self.stop_event.is_set():
            with self.lock:
                i = self.index
            if i >= run.t.size:
                break
            wait = start + run.t[i] / self.speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            with self.lock:
                self.history.append(
                    (
                        run.t[i],
                        float(run.h[i].min()),
                        float(np.linalg.norm(run.v[i])),
                        float(np.linalg.norm(run.F[i])),
                        float(np.linalg.norm(run.F_ref[i])),
                    )
                )
                self.index = i + 1
        self.stop_event.set()

    def status(self) -> dict[str, Any]:
        """Return the replayed state, as :meth:`LiveSession.status` does."""
        with self.lock:
            i = max(0, self.index - 1)
        run = self.run
        return {
            "t": float(run.t[i]),
            "fault": "",
            "faults": 0,
            "method": self.condition.label,
            "input": "replay",
            "p": run.p[i].tolist(),
            "v": run.v[i].tolist(),
            "x2d": run.x2d[i].tolist(),
            "F": run.F[i].tolist(),
            "F_ref": run.F_ref[i].tolist(),
            "energy": float(run.energy[i]),
            "force_n": float(np.linalg.norm(run.force_n[i])),
            "h_min": float(run.h[i].min()),
            "E_max": self.E_max,
            "armed": True,
            "arm": "",
            "colliding": bool(run.h[i].min() < 0.0),
            "collisions": int(self._collisions[i]),
            "deepest_m": float(self._deepest[i]),
            "loop": {"p50_us": 0.0, "p99_us": 0.0, "max_us": 0.0, "missed": 0, "ticks": i},
        }


def replay(
    log: Path,
    out: Path | None = None,
    page: bool = True,
    host: str = "127.0.0.1",
    port: int = 8080,
    speed: float = 1.0,
    scenario: str | Path | None = None,
) -> int:
    """Write the figures of ``log`` and, with ``page``, play it into the live page.

    Parameters
    ----------
    log : pathlib.Path
        An MCAP log.
    out : pathlib.Path, optional
        Folder for the figures (default: next to the log).
    page : bool
        Serve the page and play the flight into it.
    host, port : str, int
        Where to serve it.
    speed : float
        Playback speed.
    scenario : str or pathlib.Path, optional
        The scenario the log was flown in (its obstacles). Default: the shipped scenario
        the log names, else the paper's wall. A path written inside a log is never opened.

    Returns
    -------
    int
        Exit status.
    """
    messages, metadata = read_log(log)
    if scenario is None:
        named = metadata.get("scenario")
        if named != PAPER_WALL:
            print(
                f"replay: the log was flown in scenario {named!r}, which is not shipped; "
                "drawing the paper's wall (--scenario FILE to give its own)",
                flush=True,
            )
        flown = load_scenario()
    else:
        flown = load_scenario(scenario)
    try:
        dt = validation.positive("the log's dt", float(metadata.get("dt", flown.dt)))
    except ValueError:
        raise ValueError(
            f"{log}: the log's dt {metadata.get('dt')!r} is not a positive number of seconds"
        ) from None
    run = log_result(messages, dt, flown.dim)
    folder = out or log.with_suffix("")
    folder.mkdir(parents=True, exist_ok=True)
    label = metadata.get("condition", "flight")
    plot_states(run, flown.barriers, folder / "states.png", f"{log.name}: {label}")
    plot_forces({label: run}, flown.barriers, folder / "forces.png", f"{log.name}: F_ref and F")
    print(f"wrote {folder / 'states.png'} and {folder / 'forces.png'}", flush=True)
    if not page:
        return 0
    from safeteleop.apps.live import LivePage

    session = ReplaySession(run, flown, Condition(label, L2Law()), speed, E_max=_capacity(metadata))
    view = LivePage(session, host=host, port=port)
    print(f"safeteleop replay: open {view.url}; Ctrl-C to stop", flush=True)
    try:
        session.play()
        print("replay finished", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        session.stop_event.set()
        view.close()
    return 0


def _capacity(metadata: dict[str, str]) -> float:
    """Return the flight's tank capacity: its ``E_max`` record, else the label's, else 0."""
    import re

    found = re.search(r"E_max=([0-9.eE+-]+)", metadata.get("condition", ""))
    for text in (metadata.get("E_max"), found.group(1) if found else None):
        try:
            value = float(text)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            continue
        if math.isfinite(value) and value >= 0.0:
            return value
    return 0.0
