"""The ``safeteleop`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def run_reproduce(scenario_path: str | None, out: Path, duration: float | None,
                  plant: str = "point", video: bool = False) -> int:
    """Run ``safeteleop reproduce``: every condition, both evaluations, with a progress bar."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn
    from rich.table import Table

    from safeteleop.reproduce import reproduce
    from safeteleop.scenario import ScenarioError, load_scenario

    console = Console(width=None if sys.stdout.isatty() else 150)
    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as error:
        console.print(f"[red]error:[/red] {error}", highlight=False)
        return 2
    if duration is not None:
        scenario = scenario.shortened(duration)
    units = len(scenario.conditions) + 3
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task(f"reproducing {scenario.name}", total=units)
        try:
            metrics = reproduce(scenario, out, plant=plant, video=video,
                                progress=lambda what: bar.update(task, advance=1,
                                                                 description=what))
        except KeyboardInterrupt:
            console.print("[yellow]interrupted[/yellow]: the logs written so far are closed "
                          f"and readable under {out / 'logs'}")
            return 130
    for evaluation, title in (("closed_loop", "closed loop: each method flown with its own "
                               "force"), ("shadow", "shadow: every method on one flight")):
        table = Table(title=title, title_justify="left")
        for column in ("condition", "max|F| m/s²", "max N", "∫|F|²dt", "L2 bound", "margin",
                       "min h m", "collided", "C1", "C2", "C3", "C4", "c_F·γ_h/k"):
            table.add_column(column, justify="left" if column == "condition" else "right")
        for label, row in metrics[evaluation].items():
            marks = ["✓" if row[c]["pass"] else "✗" for c in ("C1", "C2", "C3", "C4")]
            small_gain = "—" if row["small_gain"] is None else f"{row['small_gain']:.2f}"
            table.add_row(label, f"{row['max_force']:.2f}", f"{row['max_device_force_n']:.2f}",
                          f"{row['force_energy']:.3f}", f"{row['bound']:.3f}",
                          f"{row['margin']:.3f}", f"{row['min_distance_m']:.2f}",
                          "yes" if row["collided"] else "no", *marks, small_gain)
        console.print(table)
    console.print(f"operator γ_h = {metrics['operator']['gamma_h']:.3f} (m/s)/N; "
                  f"{metrics['runtime_s']:.1f} s; wrote {out / 'metrics.json'}, "
                  f"{out / 'states.png'}, {out / 'forces.png'}, {out / 'closed_loop.png'}, "
                  f"{out / 'logs'}/", highlight=False)
    return 0


def run_sweep_command(config_path: str | None, out: Path, scheduler: str | None, local: bool,
                      size: int | None) -> int:
    """Run ``safeteleop sweep``: tasks on all cores (or a Dask cluster), then the report."""
    import time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from safeteleop.scenario import ScenarioError
    from safeteleop.sweep import load_sweep, run_sweep, shortened, write_csv, write_report

    console = Console(width=None if sys.stdout.isatty() else 150)
    try:
        config = load_sweep(config_path)
    except ScenarioError as error:
        console.print(f"[red]error:[/red] {error}", highlight=False)
        return 2
    if size is not None:
        config = shortened(config, size)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task(f"sweep {config.name}", total=len(config.tasks()))
        columns = run_sweep(config, scheduler=scheduler, local=local,
                            progress=lambda done, total: bar.update(task, completed=done))
    runtime = time.perf_counter() - started
    write_csv(columns, out / "results.csv")
    report = write_report(config, columns, out, runtime)
    console.print(report, highlight=False, markup=False)
    console.print(f"wrote {out / 'report.md'}, {out / 'results.csv'}, {out / 'stability.png'}",
                  highlight=False)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.

    """
    parser = argparse.ArgumentParser(
        prog="safeteleop",
        description="Safe and stable haptic teleoperation of UAVs (CBF + finite L2 gain).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    reproduce = commands.add_parser(
        "reproduce", help="reproduce the paper's experiment: every condition, figures, checks")
    reproduce.add_argument("--scenario", default=None,
                           help="scenario TOML file (default: the paper's wall)")
    reproduce.add_argument("--out", type=Path, default=Path("out/reproduce"),
                           help="output folder (default: out/reproduce)")
    reproduce.add_argument("--duration", type=float, default=None,
                           help="fly only the first DURATION seconds of the scenario")
    reproduce.add_argument("--plant", choices=("point", "mujoco"), default="point",
                           help="double integrator (the paper's model) or MuJoCo quadrotor")
    reproduce.add_argument("--video", action="store_true",
                           help="with --plant mujoco: film the shadow flight's first-person "
                                "view (video/shadow_fpv.mp4)")
    sweep = commands.add_parser("sweep", help="batch stability study over operators and laws")
    sweep.add_argument("config", nargs="?", default=None,
                       help="sweep TOML file (default: the shipped stability study)")
    sweep.add_argument("--out", type=Path, default=Path("out/sweep"),
                       help="output folder (default: out/sweep)")
    sweep.add_argument("--scheduler", default=None,
                       help="address of a Dask scheduler (default: a local cluster, all cores)")
    sweep.add_argument("--local", action="store_true",
                       help="run the tasks in this process (no Dask)")
    sweep.add_argument("--size", type=int, default=None,
                       help="operators per group (overrides the file)")
    args = parser.parse_args(argv)
    if args.command == "sweep":
        return run_sweep_command(args.config, args.out, args.scheduler, args.local, args.size)
    if args.command == "reproduce":
        if args.video and args.plant != "mujoco":
            parser.error("--video needs --plant mujoco")
        return run_reproduce(args.scenario, args.out, args.duration, args.plant, args.video)
    return 2  # pragma: no cover - argparse rejects unknown commands


if __name__ == "__main__":
    sys.exit(main())
