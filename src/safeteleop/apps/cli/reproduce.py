"""``safeteleop reproduce``: the paper's experiment, every condition, its tables and figures."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from safeteleop.apps.cli import arguments
from safeteleop.apps.signals import finish_logs, interrupt_in

if TYPE_CHECKING:
    from safeteleop.loop.channel import ChannelModel


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``reproduce`` to the subcommands."""
    from safeteleop.loop import PLANTS

    reproduce = commands.add_parser("reproduce")
    reproduce.add_argument(
        "--scenario", default=None, help="scenario TOML file (default: the paper's wall)"
    )
    arguments.add_output(
        reproduce,
        None,
        "output folder (default: out/reproduce, or out/reproduce-mujoco with --plant mujoco)",
    )
    arguments.add_duration(
        reproduce,
        3600.0,
        "fly only the first DURATION seconds of the scenario (at least one control period)",
    )
    reproduce.add_argument(
        "--plant",
        choices=PLANTS,
        default="point",
        help="double integrator (the paper's model) or MuJoCo quadrotor",
    )
    arguments.add_channel(
        reproduce,
        "network between station and UAV, e.g. delay=0.1,loss=0.05 (keys: "
        "delay jitter distribution loss burst duplicate reorder seed; default: the "
        "scenario's, ideal)",
    )
    reproduce.add_argument(
        "--video",
        action="store_true",
        help="with --plant mujoco: film the shadow flight's first-person "
        "view (video/shadow_fpv.mp4)",
    )
    arguments.add_authority(
        reproduce,
        "both",
        "who flies the UAV: the person (operator, the paper), the "
        "CBF-filtered command (shared autonomy), or both (default: the scenario's "
        "conditions under every authority it lists)",
    )


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop reproduce`` from its parsed arguments."""
    if args.video and args.plant != "mujoco":
        parser.error("--video needs --plant mujoco")
    out = args.out or Path(
        "out/reproduce" if args.plant == "point" else f"out/reproduce-{args.plant}"
    )
    return run_reproduce(
        args.scenario, out, args.duration, args.plant, args.video, args.channel, args.authority
    )


def run_reproduce(
    scenario_path: str | None,
    out: Path,
    duration: float | None,
    plant: str = "point",
    video: bool = False,
    channel: ChannelModel | None = None,
    authority: str = "both",
) -> int:
    """Run ``safeteleop reproduce``: every condition, both evaluations, with a progress bar."""
    from rich.table import Table

    from safeteleop.config.scenario import load_scenario
    from safeteleop.study.reproduce import reproduce

    console = arguments.console()
    scenario = load_scenario(scenario_path)
    if duration is not None:
        scenario = scenario.shortened(duration)
    if channel is not None:
        import dataclasses

        scenario = dataclasses.replace(scenario, channel=channel)
    if authority != "both":
        try:
            scenario = scenario.with_authority(authority)
        except ValueError as error:
            return arguments.refuse(error)
    units = len(scenario.conditions) + 2 * len(scenario.authorities) + 1
    with arguments.progress_bar(console) as bar:
        task = bar.add_task(f"reproducing {scenario.name}", total=units)
        try:
            metrics = reproduce(
                scenario,
                out,
                plant=plant,
                video=video,
                progress=lambda what: bar.update(task, advance=1, description=what),
            )
        except BaseException as error:
            stop = interrupt_in(error)  # also one raised inside a Numba dispatcher
            if stop is None:
                raise
            finish_logs()
            console.print(
                "[yellow]interrupted[/yellow]: the logs written so far are closed "
                f"and readable under {out / 'logs'}"
            )
            return 128 + getattr(stop, "signum", 2)
    for evaluation, title in (
        ("closed_loop", "closed loop: each method flown with its own force"),
        ("shadow", "shadow: every method on one flight"),
    ):
        table = Table(title=title, title_justify="left")
        for column in (
            "condition",
            "max|F| m/s²",
            "max N",
            "∫|F|²dt",
            "L2 bound",
            "margin",
            "min h m",
            "collided",
            "C1",
            "C2",
            "C3",
            "C4",
            "c_F·γ_h/k",
        ):
            table.add_column(column, justify="left" if column == "condition" else "right")
        for label, row in metrics[evaluation].items():
            marks = ["✓" if row[c]["pass"] else "✗" for c in ("C1", "C2", "C3", "C4")]
            small_gain = "—" if row["small_gain"] is None else f"{row['small_gain']:.2f}"
            table.add_row(
                label,
                f"{row['max_force']:.2f}",
                f"{row['max_device_force_n']:.2f}",
                f"{row['force_energy']:.3f}",
                f"{row['bound']:.3f}",
                f"{row['margin']:.3f}",
                f"{row['min_distance_m']:.2f}",
                "yes" if row["collided"] else "no",
                *marks,
                small_gain,
            )
        console.print(table)
    table = Table(
        title="C1–C4 of every law at its defaults (closed loop; reasons in metrics.json)",
        title_justify="left",
    )
    for column in ("law", "guarantee", "C1", "C2", "C3", "C4"):
        table.add_column(column, justify="left" if column == "law" else "center")
    for label, row in metrics["characteristics"].items():
        table.add_row(
            label,
            "yes" if row["guaranteed"] else "no",
            *("✓" if row[c]["pass"] else "✗" for c in ("C1", "C2", "C3", "C4")),
        )
    console.print(table)
    faults = {
        label: {k: v for k, v in row["faults"].items() if v}
        for label, row in metrics["closed_loop"].items()
    }
    if any(faults.values()) or metrics["scenario"]["channel"] != "ideal":
        console.print(
            f"channel {metrics['scenario']['channel']}; fault onsets (closed loop): "
            + "; ".join(f"{label}: {counts or 'none'}" for label, counts in faults.items()),
            highlight=False,
        )
    names = (
        "metrics.json",
        "states.png",
        "forces.png",
        "closed_loop.png",
        "forces_shared.png",
        "closed_loop_shared.png",
        "authority.png",
        "plant_comparison.png",
        "video/shadow_fpv.mp4",
        "video/shadow_fpv",
    )
    written = [str(out / name) for name in names if (out / name).exists()]
    console.print(
        f"operator γ_h = {metrics['operator']['gamma_h']:.3f} (m/s)/N; "
        f"{metrics['runtime_s']:.1f} s; wrote {', '.join(written)}, "
        f"{out / 'logs'}/",
        highlight=False,
    )
    return 0
