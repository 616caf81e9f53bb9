"""The ``safeteleop`` command line.

It imports nothing heavy before it has taken over SIGINT and SIGTERM, so a signal at any
moment (NumPy still loading included) ends the command cleanly: logs finished, exit
status 130 (SIGINT) or 143 (SIGTERM), no traceback. Every bad value or file is one
``error:`` line and exit status 2; a failure at run time (a scheduler that does not
answer) is one ``error:`` line and exit status 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from safeteleop.config.laws import Condition
    from safeteleop.config.scenario import Scenario
    from safeteleop.loop.channel import ChannelModel


def _bounded(
    minimum: float | None = None, strict: bool = False, maximum: float | None = None
) -> Callable[[str], float]:
    """Return an argparse type: a finite number within the bounds (all limits named)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        low = minimum is None or value > minimum if strict else minimum is None or value >= minimum
        if not math.isfinite(value) or not low or (maximum is not None and value > maximum):
            limits = [f"{'>' if strict else '>='} {minimum:g}"] if minimum is not None else []
            limits += [f"<= {maximum:g}"] if maximum is not None else []
            raise argparse.ArgumentTypeError(
                f"expected a finite number {' and '.join(limits)}, got {text!r}"
            )
        return value

    return parse


_positive_float = _bounded(0.0, strict=True)


def _whole(minimum: int, maximum: int) -> Callable[[str], int]:
    """Return an argparse type: a whole number in ``[minimum, maximum]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(
                f"expected a whole number from {minimum} to {maximum}, got {text!r}"
            )
        return value

    return parse


_positive_int = _whole(1, 10_000_000)
_port = _whole(0, 65535)


def _folder(text: str) -> Path:
    """Return an output folder that exists or can be made: refuse files and dead ends."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file, not a folder")
    parent = path
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text!r} cannot be made: {str(parent)!r} is not a folder"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text!r}: {str(parent)!r} is not writable")
    return path


def _scheduler(text: str) -> str:
    """Return a Dask scheduler address ``PROTOCOL://HOST:PORT`` with a valid port."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(text if "://" in text else "tcp://" + text)
        port = parts.port
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a scheduler address {text!r}: {error}") from None
    if not parts.hostname or port is None or port == 0:
        raise argparse.ArgumentTypeError(
            f"expected a scheduler address PROTOCOL://HOST:PORT, got {text!r}"
        )
    return text


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every log is finished on the way out."""

    signum = 15


#: Every SIGINT and SIGTERM :func:`main` was sent, in order (its exit status says so).
_RECEIVED: list[int] = []


def _terminate(signum: int, _frame: object) -> None:
    if _writing_a_log(signum):
        return
    _RECEIVED.append(signum)
    raise Terminated()


def _interrupt(signum: int, _frame: object) -> None:
    if _writing_a_log(signum):
        return
    _RECEIVED.append(signum)
    raise KeyboardInterrupt()


def _writing_a_log(signum: int) -> bool:
    """Whether a log is writing a record: the signal comes again when it is written."""
    recording = sys.modules.get("safeteleop.io.recording")
    return recording is not None and bool(recording.defer_signal(signum))


def _redeliver(unraisable: object) -> None:
    """``sys.unraisablehook``: send again a signal whose exception was swallowed.

    A signal's handler runs wherever the interpreter is, a garbage collector's callback
    or a ``__del__`` included, where an exception cannot propagate: CPython prints
    "Exception ignored" and the command would go on. The signal is delivered again from
    another thread, so that it lands in the main program a moment later.
    """
    import _thread

    error = getattr(unraisable, "exc_value", None)
    if isinstance(error, KeyboardInterrupt):
        # The low-level thread, which does not wait to be started (a wait here could be
        # cut by the signal itself), sends it after this hook and its callback are left.
        _thread.start_new_thread(_interrupt_main_soon, (getattr(error, "signum", 2),))
        return
    sys.__unraisablehook__(unraisable)  # type: ignore[arg-type]


def _channel(text: str) -> ChannelModel:
    from safeteleop.loop.channel import ChannelModel

    try:
        return ChannelModel.parse(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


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
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn
    from rich.table import Table

    from safeteleop.config.scenario import load_scenario
    from safeteleop.study.reproduce import reproduce

    console = Console(width=None if sys.stdout.isatty() else 150)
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
            return _refuse(error)
    units = len(scenario.conditions) + 2 * len(scenario.authorities) + 1
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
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
            stop = _interrupt_in(error)  # also one raised inside a Numba dispatcher
            if stop is None:
                raise
            _finish_logs()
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

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from safeteleop.config.sweep import load_sweep, shortened, under_authorities
    from safeteleop.study.report import write_report
    from safeteleop.study.sweep import read_csv, run_sweep, where_to_run, write_csv

    console = Console(width=None if sys.stdout.isatty() else 150)
    config = load_sweep(config_path)
    if size is not None:
        config = shortened(config, size)
    if channel is not None:
        import dataclasses

        config = dataclasses.replace(config, channels=(channel,))
    if authority is not None:
        config = under_authorities(config, AUTHORITY_CHOICES[authority])
    out.mkdir(parents=True, exist_ok=True)
    if report_only:
        if not (out / "results.csv").is_file():
            return _refuse(
                ValueError(
                    f"{out / 'results.csv'}: no results to report (run the "
                    "sweep first, without --report-only)"
                )
            )
        run = json.loads((out / "run.json").read_text()) if (out / "run.json").is_file() else {}
        write_report(
            config, read_csv(out / "results.csv"), out, float(run.get("runtime_s", float("nan")))
        )
        console.print(f"wrote {out / 'report.md'} from {out / 'results.csv'}", highlight=False)
        return 0
    mode, reason = where_to_run(config, scheduler, local, cluster)
    console.print(f"sweep {config.name}: {reason}", highlight=False)
    started = time.perf_counter()
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        "eta",
        TimeRemainingColumn(),
        console=console,
    ) as bar:
        task = bar.add_task(f"sweep {config.name}", total=len(config.tasks()))
        columns = run_sweep(
            config,
            scheduler=scheduler,
            local=mode == "local",
            progress=lambda done, total: bar.update(task, completed=done),
            status=lambda line: bar.console.print(line, highlight=False),
        )
    runtime = time.perf_counter() - started
    write_csv(columns, out / "results.csv")
    (out / "run.json").write_text(json.dumps({"sweep": config.name, "runtime_s": runtime}))
    report = write_report(config, columns, out, runtime)
    summary = report.split("\n## ")[0].strip()  # title and criterion; the rest: the file
    console.print(summary, highlight=False, markup=False)
    extra = ", " + str(out / "network.png") if (out / "network.png").exists() else ""
    console.print(
        f"wrote {out / 'report.md'}, {out / 'results.csv'}, {out / 'stability.png'}{extra}",
        highlight=False,
    )
    return 0


def run_ros(args: argparse.Namespace) -> int:
    """Run ``safeteleop ros NODE``: one ROS 1 node, or ``launch`` for all three."""
    from safeteleop.apps import ros_bridge

    try:
        ros_bridge.import_rospy()
    except ImportError:
        print(
            "error: ROS 1 is not installed (apt-get install ros-core python3-rospy "
            "python3-geometry-msgs python3-nav-msgs python3-tf2-ros)",
            file=sys.stderr,
        )
        return 2
    if args.node == "launch":
        return ros_bridge.launch(args.scenario, law_flags(args), args.device, args.uav)
    try:
        scenario, condition, options = _bridge_node(args)
    except ValueError as error:
        return _refuse(error)
    ros_bridge.run_node(
        args.node, scenario, condition if args.node == "generator" else None, **options
    )
    return 0


def run_ros2(args: argparse.Namespace) -> int:
    """Run ``safeteleop ros2 NODE``: one ROS 2 node over DDS, or ``launch`` for all three."""
    try:
        import cyclonedds.domain  # noqa: F401 - the [ros2] extra

        from safeteleop.apps import ros2_bridge
    except ImportError:
        print(
            "error: ROS 2 needs Cyclone DDS's Python bindings: pip install 'safeteleop[ros2]'",
            file=sys.stderr,
        )
        return 2
    ros_args = getattr(args, "ros_args", [])
    try:
        ros2_bridge.parse_ros_args(ros_args)
        ros2_bridge.domain_id()
    except ValueError as error:
        return _refuse(error)
    if args.node == "launch":
        return ros2_bridge.launch(args.scenario, law_flags(args), args.device, args.uav, ros_args)
    try:
        scenario, condition, options = _bridge_node(args)
    except ValueError as error:
        return _refuse(error)
    return ros2_bridge.run_node(
        args.node,
        scenario,
        condition if args.node == "generator" else None,
        ros_args=ros_args,
        **options,
    )


def _bridge_node(args: argparse.Namespace) -> tuple[Scenario, Condition, dict[str, object]]:
    """Return the scenario, the checked force law and the node options of ``ros``/``ros2``.

    Raises
    ------
    ValueError
        For an axis map or a law that cannot be made (before any middleware starts).
    """
    from safeteleop.apps.bridge import AxisMap
    from safeteleop.apps.ros_devices import DEVICES
    from safeteleop.apps.ros_uavs import UAVS
    from safeteleop.config.laws import condition_for
    from safeteleop.config.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    device = DEVICES[args.device]
    axis_map = AxisMap(tuple((args.axis_map or ",".join(device.axis_map)).split(",")))
    condition = condition_for(args.method, **law_values(args))
    condition.law.create(scenario.barriers, scenario.dt, scenario.K)  # checked first
    options: dict[str, object] = {"axis_map": axis_map, "device": device, "uav": UAVS[args.uav]}
    if args.node == "operator":
        options["rate_hz"] = args.rate
    if args.node == "uav":
        options = {"rate_hz": args.rate, "uav": UAVS[args.uav]}
    return scenario, condition, options


#: How long ``fly --input operator`` waits for its page before flying unseen, s.
PAGE_WAIT_S = 60.0


def run_fly(args: argparse.Namespace) -> int:
    """Run ``safeteleop fly``: the real-time session and its page, until Ctrl-C.

    The loop runs in this process; the page is served from a process of its own
    (:class:`~safeteleop.apps.live.process.PageProcess`), so no view can disturb it.
    """
    import signal
    import threading
    import time

    from safeteleop.apps.live import LiveSession, PageProcess
    from safeteleop.config.laws import condition_for
    from safeteleop.config.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    condition = condition_for(args.method, **law_values(args))
    condition.law.create(scenario.barriers, scenario.dt, scenario.K)  # checked before opening
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / time_stamped("flight", ".mcap")
    stopped_by: list[int] = []

    def stop_flying(signum: int, _frame: object) -> None:
        stopped_by.append(signum)
        session.stop()

    session = LiveSession(scenario, args.plant, condition, args.input, log, channel=args.channel)
    page: PageProcess | None = None
    loop: threading.Thread | None = None
    finished = threading.Event()
    signal.signal(signal.SIGTERM, stop_flying)
    try:  # from here on the log may exist: every way out finishes it
        if args.input == "ros":
            from safeteleop.apps import ros_bridge
            from safeteleop.apps.ros_devices import DEVICES

            ros_bridge.feed_live_session(session, DEVICES[args.device])
        if args.input == "ros2":
            from safeteleop.apps import ros2_bridge
            from safeteleop.apps.ros_devices import DEVICES

            ros2_bridge.feed_live_session(
                session, DEVICES[args.device], ros_args=getattr(args, "ros_args", [])
            )
        if not args.no_page:
            page = PageProcess(session, host=args.host, port=args.port, fpv=not args.no_fpv)
            print(
                f"safeteleop fly: open {page.url} (3D view {page.viser_url}); "
                f"recording to {log}; Ctrl-C to stop",
                flush=True,
            )
        else:
            print(f"safeteleop fly: no page; recording to {log}; Ctrl-C to stop", flush=True)
        if page is not None and args.input == "operator":  # the plan starts when seen
            print(
                f"safeteleop fly: the simulated operator starts when the page is open "
                f"(at most {PAGE_WAIT_S:g} s from now; --no-page: at once)",
                flush=True,
            )
            waited = time.monotonic() + PAGE_WAIT_S
            while not page.opened.wait(timeout=0.2) and not session.stop_event.is_set():
                if time.monotonic() > waited:
                    print("safeteleop fly: no page opened: flying unseen", flush=True)
                    break

        def fly_until_stopped() -> None:
            try:
                session.run(duration=args.duration)
            finally:
                finished.set()

        if not session.stop_event.is_set():
            loop = threading.Thread(target=fly_until_stopped, daemon=True, name="loop")
            loop.start()
            # Wait on an Event, not Thread.join: an interrupted join can report a live
            # thread as finished, and the process would exit with the log unfinished.
            while not finished.wait(timeout=0.2):
                pass
    except KeyboardInterrupt as stop:
        stopped_by.append(getattr(stop, "signum", 2))
        print("stopping: finishing the log", flush=True)
    finally:
        signal.signal(signal.SIGTERM, stop_flying)  # a second signal must not cut the log
        session.stop()
        if loop is not None:
            finished.wait(timeout=30)
        if page is not None:
            page.close()
    if loop is None:
        print("stopped before flying: no log written", flush=True)
    else:
        stats = session.stats.summary()
        counts = ", ".join(f"{k} {v}" for k, v in session.handler.summary().items() if v)
        print(
            f"loop period p50 {stats['p50_us']:.0f} µs, p99 {stats['p99_us']:.0f} µs, "
            f"max {stats['max_us']:.0f} µs, {stats['missed']} missed of "
            f"{stats['ticks'] + stats['skipped']} ({stats['skipped']} skipped); fault "
            f"onsets {session.faults} ({counts or 'none'}); collisions "
            f"{session.collision_summary()}; log {log}",
            flush=True,
        )
    return 128 + stopped_by[0] if stopped_by else 0


def time_stamped(stem: str, suffix: str) -> str:
    """Return ``stem-YYYYmmdd-HHMMSS<suffix>``."""
    import time

    return f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}{suffix}"


def run_replay(args: argparse.Namespace) -> int:
    """Run ``safeteleop replay LOG``: the paper's figures from a log, and the page."""
    from safeteleop.apps.replay import replay

    if not args.log.is_file():
        return _refuse(ValueError(f"{args.log}: not a log file (missing, or a folder)"))
    return replay(
        args.log,
        args.out,
        page=not args.figures_only,
        host=args.host,
        port=args.port,
        speed=args.speed,
        scenario=args.scenario,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0, 2 for a bad value or file, 1 for a failure at run time, 128 plus
        the signal's number when stopped by SIGINT (130) or SIGTERM (143).

    """
    import signal

    signal.signal(signal.SIGTERM, _terminate)  # before anything heavy is imported
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not if ignored
        signal.signal(signal.SIGINT, _interrupt)
    sys.unraisablehook = _redeliver
    try:
        parser = _parser()
        arguments = list(sys.argv[1:] if argv is None else argv)
        # ROS 2 arguments follow --ros-args; ROS 1 remappings (name:=value, added by
        # roslaunch) are rospy's, read from sys.argv.
        ros_args: list[str] = []
        if "--ros-args" in arguments:
            at = arguments.index("--ros-args")
            arguments, ros_args = arguments[:at], arguments[at + 1 :]
        try:
            args = parser.parse_args([a for a in arguments if ":=" not in a])
            args.ros_args = ros_args
        except SystemExit as done:  # --help, or a refused value (its line is printed)
            return done.code if isinstance(done.code, int) else 2
        return _run(parser, args)
    except KeyboardInterrupt as stop:
        _finish_logs()
        print("interrupted", file=sys.stderr, flush=True)
        return 128 + getattr(stop, "signum", 2)
    except Exception as error:
        # A signal that arrived inside C code (a class being made while NumPy or Numba
        # load, a Numba dispatcher) surfaces as another error caused by the interrupt.
        interrupt = _interrupt_in(error)
        if interrupt is not None:
            _finish_logs()
            print("interrupted", file=sys.stderr, flush=True)
            return 128 + getattr(interrupt, "signum", 2)
        if isinstance(error, ValueError):  # a value or file that is not an experiment
            return _refuse(error)
        if isinstance(error, OSError):  # the world at run time: a file system, a network
            print(f"error: {error}", file=sys.stderr)
            return 1
        if isinstance(error, ImportError):  # an optional piece missing: its one line says which
            print(f"error: {error}", file=sys.stderr)
            return 1
        raise


#: The force law a command flies unless ``--method`` names another.
DEFAULT_METHOD = "l2"


def law_parameters() -> dict[str, list[tuple[str, dataclasses.Field[Any]]]]:
    """Return every law parameter's name with the laws that have it and its field there.

    In the order the laws declare them, the default method's first.
    """
    from safeteleop.law.laws import LAWS, METHODS

    order = [DEFAULT_METHOD, *(m for m in METHODS if m != DEFAULT_METHOD)]
    found: dict[str, list[tuple[str, dataclasses.Field[Any]]]] = {}
    for method in order:
        for spec in dataclasses.fields(LAWS[_method(method)]):
            found.setdefault(spec.name, []).append((method, spec))
    return found


def _method(name: str) -> Any:
    from safeteleop.law.laws import Method

    return Method(name)


def _shown(value: Any) -> str:
    """Return a default as the help shows it (None: the law's rule; a choice: its value)."""
    if value is None:
        return "dt/(2k)"
    return (
        f"{getattr(value, 'value', value):g}"
        if isinstance(value, float)
        else str(getattr(value, "value", value))
    )


def _law_parser() -> argparse.ArgumentParser:
    """Return the force law's flags: ``--method`` and one per parameter of every law.

    Each flag, its range, its help and its default are read from the laws' signatures
    (:mod:`safeteleop.law.laws`); a flag not given leaves the law's own default, so
    ``--method M`` alone flies ``M``'s defaults.
    """
    from safeteleop.law.laws import METHODS
    from safeteleop.law.limits import LARGEST

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument(
        "--method",
        default=DEFAULT_METHOD,
        choices=METHODS,
        help=f"force law (default: {DEFAULT_METHOD})",
    )
    for name, holders in law_parameters().items():
        spec = holders[0][1]
        defaults = {method: _shown(field.default) for method, field in holders}
        if len(set(defaults.values())) == 1:
            shown = next(iter(defaults.values()))
        else:
            shown = ", ".join(f"{method} {value}" for method, value in defaults.items())
        laws = (
            ""
            if len(holders) == len(METHODS)
            else " [" + ", ".join(method for method, _ in holders) + "]"
        )
        help_text = f"{spec.metadata.get('doc', name)}{laws} (default: {shown})"
        flag = "--" + name.replace("_", "-")
        choices = spec.metadata.get("choices")
        if choices is not None:
            parser.add_argument(
                flag,
                dest=name,
                choices=[c.value for c in choices],
                default=argparse.SUPPRESS,
                help=help_text,
            )
        else:
            parser.add_argument(
                flag,
                dest=name,
                default=argparse.SUPPRESS,
                help=help_text,
                type=_bounded(
                    spec.metadata["minimum"], strict=spec.metadata["strict"], maximum=LARGEST
                ),
            )
    return parser


def law_values(args: argparse.Namespace) -> dict[str, Any]:
    """Return the law parameters given on the command line (the others keep the law's)."""
    return {name: getattr(args, name) for name in law_parameters() if hasattr(args, name)}


def law_flags(args: argparse.Namespace) -> list[str]:
    """Return ``--method`` and the law flags given, for a launcher to pass on to its nodes."""
    flags = ["--method", args.method]
    for name, value in law_values(args).items():
        flags += [
            "--" + name.replace("_", "-"),
            repr(value) if isinstance(value, float) else str(value),
        ]
    return flags


#: ``--authority`` of reproduce and sweep: one authority, or both in turn.
AUTHORITY_CHOICES = {
    "operator": ("operator",),
    "shared": ("shared",),
    "both": ("operator", "shared"),
}


def _bridge_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``ros`` and ``ros2`` (the same nodes, presets and flags)."""
    from safeteleop.apps.ros_devices import DEVICES
    from safeteleop.apps.ros_uavs import UAVS

    parser.add_argument("node", choices=("generator", "uav", "operator", "launch"))
    parser.add_argument("--scenario", default="paper_wall", help="scenario name or TOML file")
    parser.add_argument(
        "--device",
        choices=tuple(DEVICES),
        default="generic",
        help="haptic device driver: its topics, force type, units and axes "
        "(default: generic PoseStamped/WrenchStamped)",
    )
    parser.add_argument(
        "--uav",
        choices=tuple(UAVS),
        default="generic",
        help="UAV stack: its setpoint topic, type, frame and rate, and its "
        "state topics (default: generic Twist/Odometry; mavros: PX4 "
        "through MAVROS; hector: hector_quadrotor)",
    )
    parser.add_argument(
        "--axis-map",
        default=None,
        help="device axis of each world axis, e.g. +x,-z,+y (default: the device preset's)",
    )
    parser.add_argument(
        "--rate",
        type=_bounded(0.0, strict=True, maximum=10_000.0),
        default=200.0,
        help="loop rate of the uav and operator nodes, Hz (default: 200)",
    )


def _parser() -> argparse.ArgumentParser:
    """Return the parser of every subcommand (with help and defaults on every flag)."""
    from safeteleop.apps.ros_devices import DEVICES
    from safeteleop.loop.plants import PLANTS

    parser = argparse.ArgumentParser(
        prog="safeteleop",
        description="Safe and stable haptic teleoperation of UAVs (CBF + finite L2 gain).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    reproduce = commands.add_parser(
        "reproduce", help="reproduce the paper's experiment: every condition, figures, checks"
    )
    reproduce.add_argument(
        "--scenario", default=None, help="scenario TOML file (default: the paper's wall)"
    )
    reproduce.add_argument(
        "--out",
        type=_folder,
        default=None,
        help="output folder (default: out/reproduce, or out/reproduce-mujoco with --plant mujoco)",
    )
    reproduce.add_argument(
        "--duration",
        type=_bounded(0.0, strict=True, maximum=3600.0),
        default=None,
        help="fly only the first DURATION seconds of the scenario (at least one control period)",
    )
    reproduce.add_argument(
        "--plant",
        choices=PLANTS,
        default="point",
        help="double integrator (the paper's model) or MuJoCo quadrotor",
    )
    reproduce.add_argument(
        "--channel",
        type=_channel,
        default=None,
        help="network between station and UAV, e.g. delay=0.1,loss=0.05 "
        "(keys: delay jitter distribution loss burst duplicate "
        "reorder seed; default: the scenario's, ideal)",
    )
    reproduce.add_argument(
        "--video",
        action="store_true",
        help="with --plant mujoco: film the shadow flight's first-person "
        "view (video/shadow_fpv.mp4)",
    )
    reproduce.add_argument(
        "--authority",
        choices=tuple(AUTHORITY_CHOICES),
        default="both",
        help="who flies the UAV: the person (operator, the paper), the "
        "CBF-filtered command (shared autonomy), or both (default: "
        "the scenario's conditions under every authority it lists)",
    )
    sweep = commands.add_parser("sweep", help="batch stability study over operators and laws")
    sweep.add_argument(
        "config",
        nargs="?",
        default=None,
        help="sweep TOML file (default: the shipped stability study)",
    )
    sweep.add_argument(
        "--out", type=_folder, default=Path("out/sweep"), help="output folder (default: out/sweep)"
    )
    sweep.add_argument(
        "--scheduler",
        type=_scheduler,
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
        "--size", type=_positive_int, default=None, help="operators per group (overrides the file)"
    )
    sweep.add_argument(
        "--channel",
        type=_channel,
        default=None,
        help="one network for every loop, e.g. delay=0.1,loss=0.05 "
        "(overrides the file's [channel])",
    )
    sweep.add_argument(
        "--report-only",
        action="store_true",
        help="fly nothing: write report.md and the figures again from the "
        "results.csv a run of this sweep left in --out",
    )
    sweep.add_argument(
        "--authority",
        choices=tuple(AUTHORITY_CHOICES),
        default=None,
        help="fly every law under this authority, or both (overrides the file's authority values)",
    )
    law = _law_parser()  # the force law, shared by ros, ros2 and fly
    for name, help_text in (
        ("ros", "ROS 1 nodes: generator, uav, operator, or launch all"),
        (
            "ros2",
            "ROS 2 nodes over DDS (Cyclone): generator, uav, "
            "operator, or launch all; ROS 2 arguments after "
            "--ros-args (-p name:=value, -r from:=to)",
        ),
    ):
        _bridge_arguments(commands.add_parser(name, parents=[law], help=help_text))
    fly = commands.add_parser(
        "fly", parents=[law], help="fly live in the browser (keyboard, gamepad, ...)"
    )
    fly.add_argument("--scenario", default=None, help="scenario TOML (default: the wall)")
    fly.add_argument(
        "--plant",
        choices=PLANTS,
        default="point",
        help="double integrator or MuJoCo quadrotor (default: point)",
    )
    fly.add_argument(
        "--input",
        choices=("keyboard", "gamepad", "operator", "ros", "ros2"),
        default="keyboard",
        help="who flies (default: keyboard)",
    )
    fly.add_argument(
        "--device",
        choices=tuple(DEVICES),
        default="generic",
        help="with --input ros or ros2: the device driver's preset (default: generic)",
    )
    fly.add_argument("--host", default="127.0.0.1", help="interface to bind (default local)")
    fly.add_argument(
        "--port",
        type=_port,
        default=8080,
        help="page port, 0 to 65535 (0: any free one; default 8080)",
    )
    fly.add_argument(
        "--out",
        type=_folder,
        default=Path("out/flights"),
        help="folder of the flight logs (default: out/flights)",
    )
    fly.add_argument(
        "--duration",
        type=_bounded(0.0, strict=True, maximum=86_400.0),
        default=None,
        help="stop after this many seconds (at most a day)",
    )
    fly.add_argument(
        "--channel",
        type=_channel,
        default=None,
        help="network between station and UAV, e.g. delay=0.1,loss=0.05",
    )
    fly.add_argument(
        "--no-page",
        action="store_true",
        help="serve no page (with --input operator: fly at once, unseen)",
    )
    fly.add_argument(
        "--no-fpv",
        action="store_true",
        help="no first-person image on the page or in the log (MuJoCo)",
    )
    replay_parser = commands.add_parser("replay", help="re-play a flight log: page and figures")
    replay_parser.add_argument("log", type=Path, help="an MCAP flight log")
    replay_parser.add_argument(
        "--out",
        type=_folder,
        default=None,
        help="folder for the figures (default: next to the log)",
    )
    replay_parser.add_argument(
        "--figures-only", action="store_true", help="write the figures, serve no page"
    )
    replay_parser.add_argument(
        "--host", default="127.0.0.1", help="interface to bind (default local)"
    )
    replay_parser.add_argument(
        "--port", type=_port, default=8080, help="page port, 0 to 65535 (default 8080)"
    )
    replay_parser.add_argument(
        "--speed",
        type=_bounded(0.0, strict=True, maximum=1000.0),
        default=1.0,
        help="playback speed, x real time (default 1)",
    )
    replay_parser.add_argument(
        "--scenario",
        default=None,
        help="the scenario the log was flown in (default: the shipped "
        "one it names, else the paper's wall)",
    )
    log_parser = commands.add_parser("log", help="flight logs: repair a log cut short")
    log_parser.add_argument("action", choices=("repair",))
    log_parser.add_argument("file", type=Path, help="the damaged log (e.g. NAME.mcap.part)")
    log_parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="where to write (default: the name without .part)",
    )
    return parser


def _interrupt_in(error: BaseException) -> KeyboardInterrupt | None:
    """Return the ``KeyboardInterrupt`` (or :class:`Terminated`) behind ``error``, if any."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, KeyboardInterrupt):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


def _finish_logs() -> None:
    """Finish any log an interrupt left open (none unless the recorder was loaded)."""
    recording = sys.modules.get("safeteleop.io.recording")
    if recording is not None:
        recording.finish_open_logs()


def _refuse(error: Exception) -> int:
    """Say on stderr why a command cannot start; return its exit status, 2."""
    print(f"error: {error}", file=sys.stderr)
    return 2


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """Run the parsed command."""
    if args.command == "ros":
        return run_ros(args)
    if args.command == "ros2":
        return run_ros2(args)
    if args.command == "fly":
        return run_fly(args)
    if args.command == "replay":
        return run_replay(args)
    if args.command == "log":
        if not args.file.is_file():
            return _refuse(ValueError(f"{args.file}: not a log file (missing, or a folder)"))
        from safeteleop.io.recording import repair

        path, count = repair(args.file, args.output)
        print(f"recovered {count} messages into {path}")
        return 0
    if args.command == "sweep":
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
    if args.command == "reproduce":
        if args.video and args.plant != "mujoco":
            parser.error("--video needs --plant mujoco")
        out = args.out or Path(
            "out/reproduce" if args.plant == "point" else f"out/reproduce-{args.plant}"
        )
        return run_reproduce(
            args.scenario, out, args.duration, args.plant, args.video, args.channel, args.authority
        )
    return 2  # pragma: no cover - argparse rejects unknown commands


def entry() -> None:
    """Run :func:`main` as a program (the ``safeteleop`` script, ``python -m safeteleop``).

    A run stopped by a signal has finished its logs and closed its servers by the time
    :func:`main` returns; it then exits at once with 130 or 143. (Exiting through the
    interpreter's shutdown instead can turn a handled Ctrl-C into death by SIGINT: CPython
    remembers a ``KeyboardInterrupt`` that passed through a nested code run, such as a
    module that NumPy imports from C, even when the program caught it.) A signal that
    comes after :func:`main` has returned, while the interpreter shuts down, ends the
    program the same way: its work is done, nothing is left to finish.
    """
    import signal

    code = main()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _exit_now)
    if _RECEIVED:  # a signal came, even one the program could only note: say so
        code = 128 + _RECEIVED[0]
    if code in (128 + 2, 128 + 15):
        _exit_now(code - 128, None)
    sys.exit(code)


def _interrupt_main_soon(signum: int) -> None:
    import _thread
    import signal
    import time

    time.sleep(0.01)
    _thread.interrupt_main(signal.Signals(signum))


def _exit_now(signum: int, _frame: object) -> None:
    """Flush what was said and exit with ``128 + signum``, skipping the shutdown."""
    import logging

    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(128 + signum)


if __name__ == "__main__":
    entry()
