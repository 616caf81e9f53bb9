"""The sweep's report: summaries per group, Markdown tables, and the figures.

``report.md`` gives the bounded fraction of every force law against the small-gain
number, the responses to the stability probe's push against theory (when the sweep has a
``[probe]``), the share of runs passing each of the paper's characteristics C1–C4, the L2
inequality's violations per energy rate, every law on every scene and,
when the sweep crosses channel variants, the delay at which each law stops being
bounded (:func:`network_report`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from safeteleop.config.sweep import SweepConfig
from safeteleop.law.registry import law_type
from safeteleop.study.findings import (
    authority_report,
    characteristics_report,
    claims_report,
    probe_report,
)
from safeteleop.study.tables import markdown_table, summarise, where


def write_report(
    config: SweepConfig, columns: dict[str, np.ndarray], out: Path, runtime_s: float
) -> str:
    """Write ``report.md`` and its figures; return the Markdown.

    Parameters
    ----------
    config, columns, out : SweepConfig, dict of str to numpy.ndarray, pathlib.Path
        The sweep, its results (one row per run) and the output folder.
    runtime_s : float
        Wall time of the sweep, s.

    Returns
    -------
    str
        The report.
    """
    from safeteleop.study.figures import plot_stability

    base = (columns["scene"] == config.scenes[0].name) & (
        columns["channel"] == config.channels[0].describe()
    )
    figure = out / "stability.png"
    plot_stability(columns, base, figure)
    stability = []
    for row in summarise(columns, ("profile", "condition"), base):
        group = where(columns, base, profile=row["profile"], condition=row["condition"])
        projected = law_type(str(columns["method"][group][0])).projected
        number = columns["small_gain_number"]
        cells = {}
        for name, band in (
            ("bounded, c_F·γ_h/k < 0.9", number < 0.9),
            ("bounded, 0.9–1", (number >= 0.9) & (number < 1.0)),
            ("bounded, ≥ 1", number >= 1.0),
        ):
            inside = group & band
            cells[name] = (
                f"{columns['bounded'][inside].mean():.1%} of {int(inside.sum())}"
                if projected and inside.any()
                else "—"
            )
        stability.append({**row, **cells})
    l2 = base & (columns["method"] == "l2")
    rates = summarise(columns, ("energy_rate",), l2) if l2.any() else []
    baselines = summarise(columns, ("scene", "condition"))
    text = [
        f"# Sweep `{config.name}`",
        "",
        f"{len(columns['bounded']):,} closed loops ({config.size:,} operators × "
        f"{len(config.conditions)} force laws × {len(config.profiles)} intention profiles "
        f"× {len(config.dts)} control periods × {len(config.scenes)} scenes), "
        f"{config.duration:g} s each"
        + (f", in {runtime_s:.0f} s" if np.isfinite(runtime_s) else "")
        + ". Base scenario: "
        f"`{config.scenario.name}`.",
        "",
        "**Criterion.** A run is *bounded* unless its speed exceeds three times the "
        "device's largest command (or becomes non-finite) or, over the final 2 s where "
        "every intention holds a constant command, its velocity's RMS deviation exceeds "
        "0.1 m/s (sustained oscillation). *Violated*: the L2 inequality's margin is "
        "negative. The small-gain number is `c_F γ_h / k`.",
        "",
        "## Stability against the small-gain condition",
        "",
        f"![bounded fraction against the small-gain number]({figure.name})",
        "",
        markdown_table(
            stability,
            (
                "profile",
                "condition",
                "runs",
                "bounded",
                "bounded, c_F·γ_h/k < 0.9",
                "bounded, 0.9–1",
                "bounded, ≥ 1",
                "collided",
            ),
        ),
        "",
        "Near the limit (0.9–1) the small-gain theorem still bounds the loop's L2 gain, "
        "but an oscillation can decay too slowly to fade within the flight, so the "
        "finite-time criterion may flag it.",
        "",
    ]
    text += claims_report(columns, base)
    if "lasting" in columns:
        text += probe_report(config, columns, base, out)
    if "c1" in columns:
        text += characteristics_report(columns, base)
    if "authority" in columns and len(set(columns["authority"].tolist())) > 1:
        text += authority_report(columns)
    if rates:
        text += [
            "## The L2 inequality: paper rate against sampled rate",
            "",
            markdown_table(rates, ("energy_rate", "runs", "violated", "bounded")),
            "",
        ]
    text += [
        "## Every force law on every scene",
        "",
        markdown_table(
            baselines,
            (
                "scene",
                "condition",
                "runs",
                "bounded",
                "collided",
                "violated",
                "median_max_force",
                "median_rms_error",
            ),
        ),
        "",
    ]
    if len(config.channels) > 1:
        text += network_report(config, columns, out)
    report = "\n".join(text)
    (out / "report.md").write_text(report)
    return report


#: A group whose bounded fraction falls below this has stopped being bounded.
BOUNDED_LEVEL = 0.95
#: The network section counts operators with ``c_F γ_h`` below this (k = 1 small gain).
COVERED = 0.9


def critical_delays(columns: dict[str, np.ndarray], scene: np.ndarray) -> list[dict[str, Any]]:
    """Return, per force law and loss (and jitter), the delay at which the loop stops being bounded.

    That is the smallest swept delay whose bounded fraction is below
    :data:`BOUNDED_LEVEL` (None when every swept delay stays above it).

    Parameters
    ----------
    columns : dict of str to numpy.ndarray
        The results.
    scene : numpy.ndarray
        Row mask (the base scene).

    Returns
    -------
    list of dict
        ``condition``, ``loss``, ``jitter_s``, ``critical_delay_s``, ``max_delay_s``.
    """
    rows = []
    for condition, loss, jitter in sorted(
        {
            (columns["condition"][i], columns["loss"][i], columns["jitter_s"][i])
            for i in np.flatnonzero(scene)
        }
    ):
        group = where(columns, scene, condition=condition, loss=loss, jitter_s=jitter)
        delays = np.unique(columns["delay_s"][group])
        critical = None
        for delay in delays:
            inside = group & (columns["delay_s"] == delay)
            if columns["bounded"][inside].mean() < BOUNDED_LEVEL:
                critical = float(delay)
                break
        rows.append(
            {
                "condition": str(condition),
                "loss": float(loss),
                "jitter_s": float(jitter),
                "critical_delay_s": critical,
                "max_delay_s": float(delays.max()),
            }
        )
    return rows


def network_report(config: SweepConfig, columns: dict[str, np.ndarray], out: Path) -> list[str]:
    """Write ``network.png`` and return the report's section on delay and loss.

    Parameters
    ----------
    config, columns, out : SweepConfig, dict of str to numpy.ndarray, pathlib.Path
        The sweep, its results (one row per run) and the output folder.

    Returns
    -------
    list of str
        Markdown lines.
    """
    from safeteleop.study.figures import plot_network

    # Operators the small-gain theorem covers with k = 1 on an ideal link (the same ones
    # for every law): what remains unbounded is the network's doing.
    covered = columns["force_scale"] * columns["gamma_h"] < COVERED
    scene = (columns["scene"] == config.scenes[0].name) & covered
    plot_network(columns, scene, out / "network.png", BOUNDED_LEVEL)
    table = []
    for row in critical_delays(columns, scene):
        critical = row["critical_delay_s"]
        table.append(
            {
                **row,
                "critical_delay_s": (
                    f"{critical:g} s" if critical is not None else f"> {row['max_delay_s']:g} s"
                ),
            }
        )
    groups = summarise(columns, ("condition", "delay_s", "loss"), scene)
    for row in groups:
        group = where(
            columns, scene, condition=row["condition"], delay_s=row["delay_s"], loss=row["loss"]
        )
        row["median_margin"] = float(np.median(columns["margin"][group]))
        row["median_min_distance_m"] = float(np.median(columns["min_distance_m"][group]))
        row["diverged"] = float(columns["unbounded"][group].mean())
        row["stale_state_onsets"] = float(columns["stale_state"][group].mean())
        row["paused"] = float(columns["paused_fraction"][group].mean())
    policy = config.scenario.faults
    return [
        "## Delay and packet loss",
        "",
        f"Channel variants on the UAV state and command links (crossed): one-way delay "
        f"{sorted({c.delay_s for c in config.channels})} s × loss "
        f"{sorted({c.loss for c in config.channels})}"
        + (
            f" × jitter {sorted({c.jitter_s for c in config.channels})} s"
            if len({c.jitter_s for c in config.channels}) > 1
            else ""
        )
        + f". Watchdogs: UAV state stale "
        f"after {policy.stale_state_s:g} s, command after {policy.stale_command_s:g} s "
        f"(then command zero, force ramped off). A delay alone never trips them (a steady "
        f"stream is fresh); losses do. Only the "
        f"{int(scene.sum() / max(len(config.conditions) * len(config.channels), 1)):,} "
        f"operators with c_F·γ_h < {COVERED:g} (inside the small-gain condition for "
        f"k = 1 on an ideal link) are counted, the same ones for every law.",
        "",
        "![delay and loss against boundedness, distance and L2 margin](network.png)",
        "",
        f"**Delay at which each loop stops being bounded** (bounded fraction below "
        f"{BOUNDED_LEVEL:.0%}):",
        "",
        markdown_table(table, ("condition", "loss", "jitter_s", "critical_delay_s")),
        "",
        markdown_table(
            groups,
            (
                "condition",
                "delay_s",
                "loss",
                "runs",
                "bounded",
                "diverged",
                "collided",
                "violated",
                "median_margin",
                "median_min_distance_m",
                "stale_state_onsets",
                "paused",
            ),
        ),
        "",
        "*diverged*: speed above three times the largest command (or non-finite); "
        "*bounded* also asks for no sustained oscillation over the final 2 s, and on a "
        "lossy link the watchdog's stops (command zero while the state is stale) are "
        "velocity changes too, so part of the drop with loss is stop-and-go rather "
        "than instability — *diverged* is the blow-up alone. *violated*: the L2 "
        "inequality's margin is negative: with delay the law projects against a "
        "velocity the UAV had, not the one it has, so the paper's guarantee no longer "
        "holds by construction; this is what the table measures. *paused*: fraction of "
        "control steps in the safe state (or waiting for the first state).",
        "",
    ]
