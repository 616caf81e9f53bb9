"""Figures of a reproduction: the paper's Fig. 4a (states) and Fig. 4b (forces).

Signals are plotted along the axis the first obstacle acts on (y for the
paper's wall), as the paper does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only; no display is needed or assumed

import matplotlib.pyplot as plt
import numpy as np

from safeteleop.law.cbf.barriers import Barrier
from safeteleop.loop.simulation import SimulationResult

AXIS_NAMES = "xyz"

#: How :func:`plot_forces` draws ``F_ref``, the rendered ``F`` and a sampled twin's ``F``.
_REFERENCE_STYLE = {"color": "grey", "linestyle": "--", "linewidth": 1.2, "label": "F_ref (CBF)"}
_RENDERED_STYLE = {"color": "tab:red", "linewidth": 1.5, "label": "F (rendered)"}
_SAMPLED_STYLE = {
    "color": "tab:green",
    "linestyle": ":",
    "linewidth": 1.5,
    "label": "F, energy_rate=sampled",
}


def obstacle_axis(barriers: Sequence[Barrier], p0: np.ndarray) -> int:
    """Return the world axis along which the first barrier's gradient is largest at ``p0``.

    Parameters
    ----------
    barriers : sequence of Barrier
        The obstacles.
    p0 : numpy.ndarray
        Start position.

    Returns
    -------
    int
        Axis index.
    """
    return int(np.argmax(np.abs(barriers[0].gradient(p0))))


def _obstacle_level(barriers: Sequence[Barrier], axis: int, p0: np.ndarray) -> float | None:
    """Coordinate along ``axis`` where the first barrier is zero (straight ahead of p0)."""
    p = p0.astype(float).copy()
    h0 = float(barriers[0].value(p))
    slope = float(barriers[0].gradient(p)[axis])
    return float(p[axis] - h0 / slope) if slope != 0 else None


def _ahead(
    barriers: Sequence[Barrier],
    flight: SimulationResult,
) -> tuple[int, str, float | None]:
    """Return the obstacle axis at the flight's start, its name and the wall's level on it."""
    p0 = flight.p[0]
    axis = obstacle_axis(barriers, p0)
    return axis, AXIS_NAMES[axis], _obstacle_level(barriers, axis, p0)


def _save(fig: Any, path: Path, title: str | None = None, dpi: int = 120) -> None:
    """Title, write and close a figure."""
    if title is not None:
        fig.suptitle(title)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _flights_figure(
    runs: Mapping[str, SimulationResult], barriers: Sequence[Barrier], rows: int, height: float
) -> tuple[int, str, float | None, Any, Any]:
    """Return the obstacle axis of the first flight, its name, the wall's level, and panels.

    The figure has ``rows`` panels one above the other, ``height`` inches in all, sharing
    the time axis; ``panels`` is always an array.
    """
    axis, name, level = _ahead(barriers, next(iter(runs.values())))
    fig, panels = plt.subplots(rows, 1, figsize=(10, height), sharex=True, constrained_layout=True)
    return axis, name, level, fig, np.atleast_1d(panels)


def _position_panel(panel: Any, name: str, level: float | None) -> None:
    """Draw the wall (where there is one) on a panel of positions along axis ``name``."""
    if level is not None:
        panel.axhline(level, color="black", linewidth=2, label="wall")
    panel.set_ylabel(f"position {name} (m)")


def _plot_x2d(panel: Any, run: SimulationResult, axis: int, label: str, **style: Any) -> None:
    """Draw the person's command ``x2d`` along ``axis``, dotted, held over each period."""
    panel.plot(run.t, run.x2d[:, axis], drawstyle="steps-post", linestyle=":", label=label, **style)


def _finish(fig: Any, panels: Any, path: Path, title: str, fontsize: int) -> None:
    """Label the shared time axis, grid every panel and give it a legend; write the figure."""
    panels[-1].set_xlabel("time (s)")
    for panel in panels:
        panel.grid(alpha=0.3)
        panel.legend(fontsize=fontsize, loc="upper left", ncols=2)
    _save(fig, path, title)


def plot_states(
    flight: SimulationResult, barriers: Sequence[Barrier], path: Path, title: str
) -> None:
    """Write the UAV states along the obstacle axis (paper Fig. 4a).

    Parameters
    ----------
    flight : SimulationResult
        The flight.
    barriers, path, title : sequence of Barrier, pathlib.Path, str
        The obstacles, the PNG to write and its title.
    """
    axis, name, level = _ahead(barriers, flight)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.2), sharex=True, constrained_layout=True)
    top.plot(
        flight.servo_t, flight.servo_p[:, axis], color="tab:blue", label=f"UAV position {name}"
    )
    if level is not None:
        top.axhline(level, color="black", linewidth=2, label=f"wall ({name} = {level:g} m)")
    top.set_ylabel(f"position {name} (m)")
    top.legend(loc="lower right")
    top.grid(alpha=0.3)
    bottom.plot(
        flight.t,
        flight.x2d[:, axis],
        drawstyle="steps-post",
        color="tab:orange",
        label=f"commanded velocity x2d_{name}",
    )
    bottom.plot(
        flight.t,
        flight.v[:, axis],
        drawstyle="steps-post",
        color="tab:blue",
        label=f"UAV velocity v_{name}",
    )
    bottom.axhline(0.0, color="grey", linewidth=0.8)
    bottom.set_ylabel(f"velocity {name} (m/s)")
    bottom.set_xlabel("time (s)")
    bottom.legend(loc="lower right")
    bottom.grid(alpha=0.3)
    _save(fig, path, title)


def plot_forces(
    runs: Mapping[str, SimulationResult], barriers: Sequence[Barrier], path: Path, title: str
) -> None:
    """Write ``F_ref`` and ``F`` of each condition along the obstacle axis (paper Fig. 4b).

    A condition labelled ``"<base> sampled"`` is drawn dotted in the panel of ``<base>``.

    Parameters
    ----------
    runs : mapping of str to SimulationResult
        Evaluations by condition label, in display order.
    barriers, path, title : sequence of Barrier, pathlib.Path, str
        The obstacles, the PNG to write and its title.
    """
    bases = [label for label in runs if not label.endswith(" sampled")]
    axis, name, _, fig, panels = _flights_figure(runs, barriers, len(bases), 1.9 * len(bases) + 1.0)
    for panel, label in zip(panels, bases, strict=True):
        run = runs[label]
        sampled = runs.get(label + " sampled")
        traces = [(run.t, run.F_ref, _REFERENCE_STYLE), (run.t, run.F, _RENDERED_STYLE)]
        if sampled is not None:
            traces.append((sampled.t, sampled.F, _SAMPLED_STYLE))
        for t, force, style in traces:
            panel.plot(t, force[:, axis], drawstyle="steps-post", **style)
        panel.set_title(label, fontsize=10, loc="left")
        panel.set_ylabel(f"F_{name} (m/s²)")
        values = np.concatenate([run.F[:, axis], run.F_ref[:, axis], [0.0]])
        low, high = float(values.min()), float(values.max())
        pad = 0.1 * max(high - low, 1e-3)
        panel.set_ylim(low - pad, high + pad)
        panel.grid(alpha=0.3)
        panel.legend(loc="lower left", fontsize=8, ncols=3)
    panels[-1].set_xlabel("time (s)")
    _save(fig, path, title)


def plot_closed_loop(
    runs: Mapping[str, SimulationResult], barriers: Sequence[Barrier], path: Path, title: str
) -> None:
    """Write each condition's own flight (position along the obstacle axis, and ‖F‖).

    Parameters
    ----------
    runs : mapping of str to SimulationResult
        Closed-loop flights by condition label.
    barriers, path, title : sequence of Barrier, pathlib.Path, str
        The obstacles, the PNG to write and its title.
    """
    axis, name, level, fig, (top, bottom) = _flights_figure(runs, barriers, 2, 6.5)
    for label, run in runs.items():
        style = ":" if label.endswith(" sampled") else "-"
        top.plot(run.servo_t, run.servo_p[:, axis], linestyle=style, label=label)
        bottom.plot(
            run.t,
            np.linalg.norm(run.F, axis=1),
            drawstyle="steps-post",
            linestyle=style,
            label=label,
        )
    _position_panel(top, name, level)
    low, high = top.get_ylim()
    top.set_ylim(low, high + 0.45 * (high - low))  # room for the legend above the flights
    top.legend(fontsize=7, ncols=4, loc="upper left")
    top.grid(alpha=0.3)
    bottom.set_ylabel("|F| (m/s²)")
    bottom.set_yscale("symlog", linthresh=0.1)
    bottom.set_ylim(bottom=0.0)
    bottom.set_xlabel("time (s)")
    bottom.grid(alpha=0.3)
    _save(fig, path, title)


def plot_authority(
    runs: Mapping[str, SimulationResult], barriers: Sequence[Barrier], path: Path, title: str
) -> None:
    """Write one law flown under each authority: position, force and the CBF's override.

    Panels along the obstacle axis: the position (with the wall), the person's command
    ``x2d`` and the command the UAV flew, the rendered force ``F``, and the override
    ``‖u_uav − u_ref‖`` — zero with the person in authority, the CBF's correction with
    shared autonomy.

    Parameters
    ----------
    runs : mapping of str to SimulationResult
        Closed-loop flights by label (one per authority).
    barriers, path, title : sequence of Barrier, pathlib.Path, str
        The obstacles, the PNG to write and its title.
    """
    axis, name, level, fig, panels = _flights_figure(runs, barriers, 4, 9.0)
    for (label, run), colour in zip(
        runs.items(), ("tab:blue", "tab:orange", "tab:green"), strict=False
    ):
        command = run.command if run.command.size else run.x2d
        panels[0].plot(run.servo_t, run.servo_p[:, axis], color=colour, label=label)
        _plot_x2d(panels[1], run, axis, f"{label}: the person's x2d_{name}", color=colour)
        panels[1].plot(
            run.t, command[:, axis], drawstyle="steps-post", color=colour, label=f"{label}: flown"
        )
        panels[2].plot(run.t, run.F[:, axis], drawstyle="steps-post", color=colour, label=label)
        override = np.linalg.norm(command - run.x2d, axis=1) / run.dt
        panels[3].plot(run.t, override, drawstyle="steps-post", color=colour, label=label)
    _position_panel(panels[0], name, level)
    panels[1].set_ylabel(f"command {name} (m/s)")
    panels[2].set_ylabel(f"F_{name} (m/s²)")
    panels[3].set_ylabel("|u_uav − u_ref| (m/s²)")
    panels[3].set_yscale("symlog", linthresh=0.1)
    panels[3].set_ylim(bottom=0.0)
    _finish(fig, panels, path, title, fontsize=7)


def plot_plants(
    runs: Mapping[str, SimulationResult], barriers: Sequence[Barrier], path: Path, title: str
) -> None:
    """Write one condition flown on several plants: position, velocity and ‖F‖.

    Parameters
    ----------
    runs : mapping of str to SimulationResult
        Flights by plant name.
    barriers, path, title : sequence of Barrier, pathlib.Path, str
        The obstacles, the PNG to write and its title.
    """
    axis, name, level, fig, panels = _flights_figure(runs, barriers, 3, 7.5)
    for label, run in runs.items():
        panels[0].plot(run.servo_t, run.servo_p[:, axis], label=label)
        panels[1].plot(run.t, run.v[:, axis], drawstyle="steps-post", label=f"{label}: v_{name}")
        _plot_x2d(panels[1], run, axis, f"{label}: x2d_{name}")
        panels[2].plot(run.t, np.linalg.norm(run.F, axis=1), drawstyle="steps-post", label=label)
    _position_panel(panels[0], name, level)
    panels[1].set_ylabel(f"velocity {name} (m/s)")
    panels[2].set_ylabel("|F| (m/s²)")
    _finish(fig, panels, path, title, fontsize=8)


def _binned_share(number: np.ndarray, flag: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Return the share of ``flag`` in each bin of ``number`` (NaN with under 5 runs)."""
    share = np.full(edges.size - 1, np.nan)
    for i in range(edges.size - 1):
        inside = (number >= edges[i]) & (number < edges[i + 1])
        if inside.sum() >= 5:
            share[i] = flag[inside].mean()
    return share


def plot_probe(columns: Mapping[str, np.ndarray], rows: np.ndarray, path: Path) -> None:
    """Write the share of lasting responses to the push, against theory, per profile and law.

    Left: against the small-gain number ``c_F γ_h / k`` (the theorem guarantees below 1);
    right: against that number over each run's linear boundary (its hand's Nyquist
    number under the run's authority, :func:`~safeteleop.study.stability.linear_boundaries`),
    where 1 is the linearised loop's own limit. One colour per law (the sampled-rate L2
    laws and passivity), solid with the person in authority, dashed with shared autonomy.

    Parameters
    ----------
    columns, rows, path : mapping of str to numpy.ndarray, numpy.ndarray, pathlib.Path
        The sweep's results with the probe's columns, the mask of the rows to use (the
        base scene) and the PNG to write.
    """
    from safeteleop.law.registry import law_type

    profiles = sorted(set(columns["profile"][rows].tolist()))
    methods = [m for m in set(columns["method"][rows].tolist()) if law_type(m).projected]
    shown = (
        rows
        & np.isin(columns["method"], methods)
        & ((columns["energy_rate"] == "sampled") | (columns["method"] != "l2"))
    )
    authority = columns.get("authority", np.full(len(columns["method"]), "operator"))
    laws = list(
        dict.fromkeys(
            label[: -len(" shared")] if label.endswith(" shared") else label
            for label in columns["condition"][shown].tolist()
        )
    )
    colours = {law: f"C{i}" for i, law in enumerate(laws)}
    edges = np.array([0.0, 0.25, 0.5, 0.75, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 2.5, 3.0])
    centres = (edges[:-1] + edges[1:]) / 2
    fig, panels = plt.subplots(
        len(profiles),
        2,
        figsize=(12.5, 3.9 * len(profiles)),
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    for row, profile in zip(panels, profiles, strict=True):
        for law in laws:
            for who, style in (("operator", "-"), ("shared", "--")):
                label = law if who == "operator" else f"{law} shared"
                group = (
                    shown
                    & (columns["profile"] == profile)
                    & (columns["condition"] == label)
                    & (authority == who)
                )
                if not group.any():
                    continue
                number = columns["small_gain_number"][group]
                lasting = columns["lasting"][group]
                for panel, x in zip(
                    row, (number, number / columns["linear_boundary"][group]), strict=True
                ):
                    panel.plot(
                        centres,
                        _binned_share(x, lasting, edges),
                        marker="o",
                        markersize=3,
                        linestyle=style,
                        color=colours[law],
                        label=label,
                    )
        for panel, label in zip(
            row,
            ("small-gain number c_F·γ_h/k", "small-gain number / the hand's linear boundary"),
            strict=True,
        ):
            panel.axvline(1.0, color="black", linewidth=1)
            panel.set_xlim(0.0, 3.0)
            panel.set_xlabel(label)
            panel.set_title(f"profile: {profile}")
            panel.set_ylim(-0.02, 1.02)
            panel.grid(alpha=0.3)
        row[0].set_ylabel("share of responses lasting")
    handles, labels = panels[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside right center")
    fig.suptitle(
        "Responses to a push on the stylus: where the loop stops being stable "
        "(dashed: shared autonomy)"
    )
    _save(fig, path, dpi=120)


def plot_stability(columns: Mapping[str, np.ndarray], rows: np.ndarray, path: Path) -> None:
    """Write the bounded fraction against the small-gain number, per profile and law.

    Parameters
    ----------
    columns, rows, path : mapping of str to numpy.ndarray, numpy.ndarray, pathlib.Path
        The sweep's results (one row per run), the mask of the rows to use (the base
        scene) and the PNG to write.
    """
    profiles = sorted(set(columns["profile"][rows].tolist()))
    # The paper's rate and the person in authority (shared autonomy: the probe's figure).
    # No force at all is trivially bounded (the loop is open): not drawn, so that every
    # law drawn keeps a colour of its own.
    conditions = [
        c
        for c in dict.fromkeys(columns["condition"][rows].tolist())
        if not c.endswith((" sampled", " shared")) and c != "no force"
    ]
    edges = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, np.inf])
    centres = np.array([0.125, 0.375, 0.625, 0.875, 1.125, 1.375, 1.75, 2.5, 3.25])
    fig, panels = plt.subplots(
        1,
        len(profiles),
        figsize=(6.0 * len(profiles) + 2.5, 4.6),
        sharey=True,
        layout="constrained",
    )
    panels = np.atleast_1d(panels)
    for panel, profile in zip(panels, profiles, strict=True):
        for condition in conditions:
            group = rows & (columns["profile"] == profile) & (columns["condition"] == condition)
            fraction = _binned_share(
                columns["small_gain_number"][group], columns["bounded"][group], edges
            )
            style = "-" if condition.startswith(("L2", "raw")) else "--"
            panel.plot(centres, fraction, marker="o", linestyle=style, label=condition)
        panel.axvline(1.0, color="black", linewidth=1)
        panel.text(1.02, 0.02, "small-gain limit", rotation=90, fontsize=8)
        panel.set_title(f"profile: {profile}")
        panel.set_xlabel("small-gain number c_F·γ_h/k (k = 1 for laws without k)")
        panel.set_ylim(-0.02, 1.02)
        panel.grid(alpha=0.3)
    panels[0].set_ylabel("fraction of runs bounded")
    handles, labels = panels[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside right center")
    fig.suptitle("Stability of the person–device–UAV loop over random operators")
    _save(fig, path, dpi=120)


def plot_network(
    columns: Mapping[str, np.ndarray], rows: np.ndarray, path: Path, level: float
) -> None:
    """Write boundedness, smallest distance and L2 margin against channel delay, per law.

    One row of panels per intention profile; one colour per force law, one line style
    per loss rate.

    Parameters
    ----------
    columns, rows, path : mapping of str to numpy.ndarray, numpy.ndarray, pathlib.Path
        The sweep's results (one row per run), the mask of the rows to use (the base
        scene) and the PNG to write.
    level : float
        Bounded fraction below which a loop counts as no longer bounded (drawn).
    """
    conditions = list(dict.fromkeys(columns["condition"][rows].tolist()))
    losses = sorted(set(columns["loss"][rows].tolist()))
    profiles = sorted(set(columns["profile"][rows].tolist()))
    styles = ["-", "--", ":", "-."]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, grid = plt.subplots(
        len(profiles), 3, figsize=(17.0, 4.2 * len(profiles)), layout="constrained", squeeze=False
    )
    for panels, profile in zip(grid, profiles, strict=True):
        for c, condition in enumerate(conditions):
            for s, loss in enumerate(losses):
                group = (
                    rows
                    & (columns["condition"] == condition)
                    & (columns["loss"] == loss)
                    & (columns["profile"] == profile)
                )
                delays = np.unique(columns["delay_s"][group])
                if delays.size == 0:
                    continue
                bounded, distance, low, high, margin = [], [], [], [], []
                for delay in delays:
                    inside = group & (columns["delay_s"] == delay)
                    bounded.append(columns["bounded"][inside].mean())
                    values = columns["min_distance_m"][inside]
                    distance.append(np.median(values))
                    low.append(np.percentile(values, 25))
                    high.append(np.percentile(values, 75))
                    margin.append(np.median(columns["margin"][inside]))
                style = dict(
                    color=colours[c % len(colours)],
                    linestyle=styles[s % len(styles)],
                    marker="o",
                    markersize=3,
                )
                panels[0].plot(delays, bounded, label=f"{condition}, loss {loss:g}", **style)
                panels[1].plot(delays, distance, **style)
                if s == 0:
                    panels[1].fill_between(delays, low, high, color=style["color"], alpha=0.12)
                panels[2].plot(delays, margin, **style)
        panels[0].axhline(level, color="black", linewidth=0.8)
        panels[0].set_ylabel("fraction of runs bounded")
        panels[0].set_ylim(-0.02, 1.02)
        panels[0].set_title(f"profile: {profile}", loc="left", fontsize=10)
        panels[1].axhline(0.0, color="black", linewidth=0.8)
        panels[1].set_ylabel("smallest distance, m (median, IQR)")
        panels[2].axhline(0.0, color="black", linewidth=0.8)
        panels[2].set_yscale("symlog", linthresh=1.0)
        panels[2].set_ylabel("L2 margin (median; < 0: violated)")
        for panel in panels:
            panel.set_xlabel("one-way delay on state and command links, s")
            panel.grid(alpha=0.3)
    handles, labels = grid[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="outside right center")
    fig.suptitle(
        "Network delay and loss against the person–device–UAV loop "
        "(operators inside the small-gain condition)"
    )
    _save(fig, path, dpi=110)
