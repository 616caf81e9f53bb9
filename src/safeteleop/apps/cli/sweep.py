"""``safeteleop sweep``: a batch study over operators and laws, here or on Dask, and its report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from safeteleop.apps.cli import arguments

if TYPE_CHECKING:
    from safeteleop.loop.channel import ChannelModel


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``sweep`` to the subcommands."""
    sweep = commands.add_parser("sweep")
    sweep.add_argument(
        "config",
        nargs="?",
        default=None,
        help="sweep TOML file (default: the shipped stability study)",
    )
    arguments.add_output(sweep, Path("out/sweep"), "output folder (default: out/sweep)")
    sweep.add_argument(
        "--scheduler",
        type=arguments.scheduler,
        default=None,
        help="address of a Dask scheduler (default: a local cluster, all cores)",
    )
    sweep.add_argument(
        "--local",
        action="store_true",
        help="run the tasks in this process (no Dask; the default unless a "
        "local cluster pays: at least 4 cores and 50,000 closed loops)",
    )
    sweep.add_argument(
        "--cluster",
        action="store_true",
        help="run the tasks on a local Dask cluster, one worker per core",
    )
    sweep.add_argument(
        "--size",
        type=arguments.positive_int,
        default=None,
        help="operators per group (overrides the file)",
    )
    arguments.add_channel(
        sweep,
        "one network for every loop, e.g. delay=0.1,loss=0.05 (overrides the file's [channel])",
    )
    sweep.add_argument(
        "--report-only",
        action="store_true",
        help="fly nothing: write report.md and the figures again from the "
        "results.csv a run of this sweep left in --out",
    )
    arguments.add_authority(
        sweep,
        None,
        "fly every law under this authority, or both (overrides the file's authority values)",
    )


#: How often a running sweep writes its finished tasks' rows, s (the first task's at once,
#: and all of them when it is stopped).
SAVE_EVERY_S = 5.0


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop sweep`` from its parsed arguments."""
    if args.local and (args.cluster or args.scheduler):
        parser.error("--local runs in this process: not with --cluster or --scheduler")
    return run_sweep_command(
        args.config,
        args.out,
        args.scheduler,
        args.local,
        args.size,
        args.channel,
        args.cluster,
        args.authority,
        args.report_only,
    )


def run_sweep_command(
    config_path: str | None,
    out: Path,
    scheduler: str | None,
    local: bool,
    size: int | None,
    channel: ChannelModel | None = None,
    cluster: bool = False,
    authority: str | None = None,
    report_only: bool = False,
) -> int:
    """Run ``safeteleop sweep``: in this process or on Dask (as it pays), then the report.

    With ``report_only`` no loop is flown: the report is written again from the
    ``results.csv`` (and ``run.json``) a run of the same sweep left in ``out``.
    """
    import json
    import time

    from safeteleop.config.sweep import load_sweep, shortened, under_authorities
    from safeteleop.study.report import write_report
    from safeteleop.study.sweep import (
        finished_columns,
        read_csv,
        run_sweep,
        where_to_run,
        write_csv,
    )

    console = arguments.console()
    config = load_sweep(config_path)
    if size is not None:
        config = shortened(config, size)
    if channel is not None:
        import dataclasses

        config = dataclasses.replace(config, channels=(channel,))
    if authority is not None:
        config = under_authorities(config, arguments.AUTHORITY_CHOICES[authority])
    out.mkdir(parents=True, exist_ok=True)
    if report_only:
        if not (out / "results.csv").is_file():
            return arguments.refuse(
                ValueError(
                    f"{out / 'results.csv'}: no results to report (run the "
                    "sweep first, without --report-only)"
                )
            )
        run = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else {}
        write_report(
            config, read_csv(out / "results.csv"), out, float(run.get("runtime_s", float("nan")))
        )
        partial = (
            f" (a sweep cut short: {run['tasks_done']} of {run['tasks']} tasks)"
            if run.get("complete") is False
            else ""
        )
        console.print(
            f"wrote {out / 'report.md'} from {out / 'results.csv'}{partial}", highlight=False
        )
        return 0
    mode, reason = where_to_run(config, scheduler, local, cluster)
    console.print(f"sweep {config.name}: {reason}", highlight=False)
    for stale in ("results.csv", "run.json"):  # an earlier run's: this one replaces them
        (out / stale).unlink(missing_ok=True)
    started = time.perf_counter()
    total = len(config.tasks())
    finished: dict[int, dict] = {}
    saved = {"at": -SAVE_EVERY_S}  # the first finished task is written at once

    def keep(complete: bool) -> None:
        """Write the finished tasks' rows (atomically) and say how far the sweep got."""
        if not finished:
            return
        partial = out / "results.csv.part"
        write_csv(finished_columns(finished), partial)
        partial.replace(out / "results.csv")
        state = {
            "sweep": config.name,
            "runtime_s": time.perf_counter() - started,
            "tasks_done": len(finished),
            "tasks": total,
            "complete": complete,
        }
        (out / "run.json").write_text(json.dumps(state))
        saved["at"] = time.perf_counter()

    def task_done(index: int, columns: dict) -> None:
        finished[index] = columns
        if time.perf_counter() - saved["at"] >= SAVE_EVERY_S:
            keep(complete=False)

    with arguments.progress_bar(console, eta=True) as bar:
        task = bar.add_task(f"sweep {config.name}", total=total)
        try:
            columns = run_sweep(
                config,
                scheduler=scheduler,
                local=mode == "local",
                progress=lambda done, total: bar.update(task, completed=done),
                status=lambda line: bar.console.print(line, highlight=False),
                on_task=task_done,
            )
        except KeyboardInterrupt:
            keep(complete=False)
            if finished:
                bar.console.print(
                    f"interrupted: the {len(finished)} of {total} finished tasks are in "
                    f"{out / 'results.csv'} (--report-only reports them)",
                    highlight=False,
                )
            raise
    runtime = time.perf_counter() - started
    keep(complete=True)
    report = write_report(config, columns, out, runtime)
    summary = report.split("\n## ")[0].strip()  # title and criterion; the rest: the file
    console.print(summary, highlight=False, markup=False)
    extra = ", " + str(out / "network.png") if (out / "network.png").exists() else ""
    console.print(
        f"wrote {out / 'report.md'}, {out / 'results.csv'}, {out / 'stability.png'}{extra}",
        highlight=False,
    )
    return 0
