"""``safeteleop fly``: the real-time loop, its page and its log, until Ctrl-C."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from safeteleop.apps.cli import arguments


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``fly`` to the subcommands."""
    from safeteleop.apps.ros.devices import DEVICES
    from safeteleop.loop import PLANTS

    fly = commands.add_parser("fly", parents=[law])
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
    arguments.add_server(
        fly, "page port, 0 to 65535 (0: any free one; default 8080; the 3D view takes the next one)"
    )
    arguments.add_output(
        fly, Path("out/flights"), "folder of the flight logs (default: out/flights)"
    )
    arguments.add_duration(fly, 86_400.0, "stop after this many seconds (at most a day)")
    arguments.add_channel(fly, "network between station and UAV, e.g. delay=0.1,loss=0.05")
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


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop fly`` from its parsed arguments."""
    return run_fly(args)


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
    condition = condition_for(args.method, **arguments.law_values(args))
    condition.law.create(scenario.barriers, scenario.dt, scenario.K)  # checked before opening
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / time_stamped("flight", ".mcap")
    stopped_by: list[int] = []

    def stop_flying(signum: int, _frame: object) -> None:
        stopped_by.append(signum)
        session.stop()

    session = LiveSession(scenario, args.plant, condition, args.input, log, channel=args.channel)
    refusal = budget_check(session)
    if refusal is not None:
        return arguments.refuse(ValueError(refusal))
    page: PageProcess | None = None
    loop: threading.Thread | None = None
    finished = threading.Event()
    signal.signal(signal.SIGTERM, stop_flying)
    try:  # from here on the log may exist: every way out finishes it
        if args.input == "ros":
            from safeteleop.apps.ros.devices import DEVICES
            from safeteleop.apps.ros.ros1 import bridge as ros_bridge

            ros_bridge.feed_live_session(session, DEVICES[args.device])
        if args.input == "ros2":
            from safeteleop.apps.ros.devices import DEVICES
            from safeteleop.apps.ros.ros2 import bridge as ros2_bridge

            ros2_bridge.feed_live_session(
                session, DEVICES[args.device], ros_args=getattr(args, "ros_args", [])
            )
        if not args.no_page:
            page = PageProcess(session, host=args.host, port=args.port, fpv=not args.no_fpv)
            print(
                f"safeteleop fly: open {page.url} (3D view {page.viser_url}); Ctrl-C to stop",
                flush=True,
            )
        else:
            print("safeteleop fly: no page; Ctrl-C to stop", flush=True)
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
            announced = False
            while not finished.wait(timeout=0.2):
                if not announced and session.recorder is not None:  # the log exists now
                    print(f"safeteleop fly: recording to {log}", flush=True)
                    announced = True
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
    if loop is None or not log.exists():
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


def budget_check(session: Any) -> str | None:
    """Measure a control step of the session's scenario; refuse or warn before flying.

    Every control step runs between two servo ticks: one longer than the control period
    cannot keep the loop's rate (refused, with the reason); one longer than a servo tick
    delays that many ticks every period (a warning with the share that will be missed).
    Before, 10⁴ barriers flew with 69 % of the 1 kHz ticks missed and no word of it.
    """
    scenario = session.scenario
    cost = session.control_cost()
    servo, dt = scenario.device.servo_period, scenario.dt
    count = len(scenario.barriers)
    if cost > dt:
        return (
            f"scenario: one control step takes {cost * 1e3:.1f} ms ({count} barriers), longer "
            f"than its period dt = {dt * 1e3:g} ms: the loop cannot keep its rate (fewer or "
            "merged obstacles, or a longer dt)"
        )
    if cost > servo:
        print(
            f"safeteleop fly: warning: one control step takes {cost * 1e3:.1f} ms "
            f"({count} barriers), {cost / servo:.0f} servo ticks: about {cost / dt:.0%} of "
            f"the {1 / servo:g} Hz ticks will be late (fewer obstacles or a longer dt "
            "keep them)",
            flush=True,
        )
    return None


def time_stamped(stem: str, suffix: str) -> str:
    """Return ``stem-YYYYmmdd-HHMMSS<suffix>``."""
    import time

    return f"{stem}-{time.strftime('%Y%m%d-%H%M%S')}{suffix}"
