"""``safeteleop study``: a human-subject study, from its schedule to its statistics.

``init`` writes the protocol and the Williams-ordered schedule, ``run`` flies a
participant's remaining trials (resumably; ``--input simulated`` puts a simulated
participant in their place), ``analyze`` gives the within-participant statistics and
``report.html``, ``power`` sizes a study with simulated participants
(:mod:`safeteleop.study.human`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from safeteleop.apps.cli import arguments

#: The inputs ``study run`` takes: a person on the study page (keys, a gamepad, a device
#: over ROS 1 or ROS 2), or a simulated participant without a page.
INPUTS = ("keyboard", "gamepad", "ros", "ros2", "simulated")


def _sizes(text: str) -> list[int]:
    """Parse ``6,12,24`` (argparse type)."""
    parse = arguments.whole(2, 10_000)
    try:
        return [parse(part) for part in text.split(",")]
    except argparse.ArgumentTypeError as error:
        raise argparse.ArgumentTypeError(f"expected sizes like 6,12,24: {error}") from None


def _option(kind: Any, default: Any, help_text: str) -> dict[str, Any]:
    return {"type": kind, "default": default, "help": f"{help_text} (default {default})"}


_JSON = {"action": "store_true", "help": "print JSON, not a table"}
#: Each step's help and flags (argparse options), as data.
STEPS: dict[str, tuple[str, dict[str, dict[str, Any]]]] = {
    "init": (
        "write protocol.toml and a Williams schedule.csv",
        {
            "--participants": _option(
                arguments.whole(1, 10_000), 12, "participants in the schedule"
            ),
            "--trials": _option(arguments.whole(1, 1000), 3, "measured trials per condition"),
            "--practice": _option(arguments.whole(0, 1000), 1, "practice trials per condition"),
            "--conditions": {
                "nargs": "+",
                "metavar": "LABEL",
                "help": "condition labels of the scenario (default: each of its laws once, "
                "as its file writes them)",
            },
            "--scenario": _option(str, "paper_wall", "a shipped scenario's name or a file"),
            "--seed": _option(
                arguments.whole(0, 2**63 - 1),
                0,
                "seeds the schedule and the simulated participants",
            ),
            "--force": {"action": "store_true", "help": "write over an existing study"},
        },
    ),
    "run": (
        "fly a participant's remaining trials, in order",
        {
            "--participant": {"required": True, "help": "an ID of schedule.csv"},
            "--input": {
                "choices": INPUTS,
                "default": "simulated",
                "help": "who flies: a person on the study page (keyboard, gamepad, a ROS or "
                "ROS 2 device) or a simulated participant without a page (default)",
            },
            "--plant": {
                "choices": ("point", "mujoco"),
                "default": "point",
                "help": "with a person: the double integrator or the MuJoCo quadrotor "
                "(default point, as the simulated participants fly)",
            },
            "--device": {
                "default": "generic",
                "help": "with --input ros or ros2: the device driver's preset (default generic)",
            },
            "--host": {"default": "127.0.0.1", "help": "interface of the page (default local)"},
            "--port": {
                "type": arguments.port,
                "default": 8080,
                "help": "port of the page (0: any free one; default 8080)",
            },
        },
    ),
    "analyze": ("statistics and report.html", {"--json": _JSON}),
    "power": (
        "power at given study sizes, from simulated participants (the study's protocol)",
        {
            "--participants": {
                "type": _sizes,
                "default": [6, 12, 24],
                "help": "study sizes, comma-separated (default 6,12,24)",
            },
            "--pool": {
                "type": arguments.whole(2, 10_000),
                "help": "simulated participants flown (default: the largest size)",
            },
            "--replicates": _option(arguments.whole(10, 100_000), 500, "studies drawn per size"),
            "--alpha": _option(
                arguments.bounded(0.0, strict=True, maximum=0.5), 0.05, "the test's level"
            ),
            "--json": _JSON,
        },
    ),
}


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``study`` and its subcommands."""
    parser = commands.add_parser(
        "study",
        description="Run the paper's user study with your participants: a Williams-"
        "ordered schedule, trials logged one MCAP each with append-only tables, "
        "NASA-TLX after each condition, Friedman and Wilcoxon statistics with Holm's "
        "correction, and the power of a study of a given size from simulated participants.",
    )
    steps = parser.add_subparsers(dest="step", required=True)
    for step, (help_text, flags) in STEPS.items():
        sub = steps.add_parser(step, help=help_text)
        sub.add_argument("dir", type=Path, help="the study's folder")
        for flag, options in flags.items():
            sub.add_argument(flag, **options)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop study``."""
    if args.step == "init":
        from safeteleop.study.human.protocol import init_study

        try:
            protocol = init_study(
                args.dir,
                participants=args.participants,
                trials=args.trials,
                practice=args.practice,
                conditions=args.conditions,
                scenario=args.scenario,
                seed=args.seed,
                force=args.force,
            )
        except FileExistsError as error:
            return arguments.refuse(error)
        print(
            f"wrote {args.dir / 'protocol.toml'} and {args.dir / 'schedule.csv'}: "
            f"{protocol.participants} participants × {len(protocol.conditions)} conditions"
        )
        return 0
    from safeteleop.study.human.runner import Study

    try:
        study = Study.open(args.dir)
    except FileNotFoundError as error:
        return arguments.refuse(error)
    if args.step == "run":
        try:
            study.sequence(args.participant)
        except ValueError as error:
            return arguments.refuse(error)
        if args.input != "simulated":
            return _run_live(study, args)
        return _run(study, args.participant)
    if args.step == "analyze":
        return _analyze(study, args.json)
    return _power(study, args)


def _run(study: Any, participant: str) -> int:
    from safeteleop.study.human.runner import remaining, run_participant

    left = remaining(study, participant)
    if not left:
        print(f"{participant} has finished: nothing to do")
        return 0
    total = len(left)

    def said(step: Any, row: dict[str, Any]) -> None:
        said.done += 1  # type: ignore[attr-defined]
        what = (
            "NASA-TLX"
            if step.questionnaire
            else (f"{'practice' if step.practice else 'trial'} {step.trial}")
        )
        extra = (
            f"raw TLX {row['raw_tlx']:.1f}"
            if step.questionnaire
            else f"clearance {row['min_clearance_m']:.2f} m, "
            + ("collided" if row["collided"] else "clear")
            + (
                f", done at {row['completion_s']:.2f} s"
                if row["completed"]
                else ", goal not reached"
            )
        )
        print(
            f"[{said.done}/{total}] {participant} {step.slot.position}:{step.slot.condition} "  # type: ignore[attr-defined]
            f"{what}: {extra}",
            flush=True,
        )

    said.done = 0  # type: ignore[attr-defined]
    written = run_participant(study, participant, on_step=said)
    print(f"{participant}: {written} rows written to {study.root}")
    return 0


def _run_live(study: Any, args: argparse.Namespace) -> int:
    """Serve the study page and run the participant's remaining steps through it."""
    from safeteleop.apps.live.study import LiveStudy
    from safeteleop.apps.ros.devices import DEVICES

    if args.device not in DEVICES:
        return arguments.refuse(
            ValueError(f"--device must be one of {sorted(DEVICES)}, got {args.device!r}")
        )
    live = LiveStudy(study, args.participant, args.input, args.plant, args.host, args.port)
    if not live.left:
        live.close()
        print(f"{args.participant} has finished: nothing to do")
        return 0
    try:
        if args.input == "ros":
            from safeteleop.apps.ros.ros1 import bridge as ros_bridge

            ros_bridge.feed_live_session(live.shared, DEVICES[args.device])  # type: ignore[arg-type]
        elif args.input == "ros2":
            from safeteleop.apps.ros.ros2 import bridge as ros2_bridge

            ros2_bridge.feed_live_session(live.shared, DEVICES[args.device])  # type: ignore[arg-type]
        print(
            f"safeteleop study: {args.participant}, {len(live.left)} steps left: open {live.url} "
            "(Ctrl-C to stop)",
            flush=True,
        )
        live.run()
        time.sleep(1.0)  # the page shows "finished" before it goes
    finally:
        live.close()
        print(f"{args.participant}: {live.written} rows written to {study.root}", flush=True)
    return 0


def _analyze(study: Any, as_json: bool) -> int:
    from safeteleop.study.human.analysis import METRICS, TLX, analyze, participant_means
    from safeteleop.study.human.report import report_html, table

    trials, responses = study.trials.rows(), study.responses.rows()
    if not trials:
        print(f"error: {study.root / 'trials.csv'} has no trials yet", file=sys.stderr)
        return 2
    conditions = study.protocol.conditions
    result = analyze(trials, responses, conditions, study.participants)
    means = {m: participant_means(trials, m, conditions) for m in METRICS}
    means[TLX] = participant_means(responses, TLX, conditions)
    page = report_html(result, means, study.slots, f"Study {study.root.name}")
    (study.root / "report.html").write_text(page)
    print(json.dumps(result, indent=2) if as_json else table(result))
    if not as_json:
        print(f"report: {study.root / 'report.html'}")
    return 0


def _power(study: Any, args: argparse.Namespace) -> int:
    from safeteleop.study.human.power import power_from_rows, power_table, simulated_pool

    size = args.pool or max(args.participants)
    print(f"flying {size} simulated participants …", file=sys.stderr, flush=True)
    trials, responses = simulated_pool(
        study.protocol,
        study.scenario,
        size,
        on_participant=lambda n: print(f"  {n}/{size}", file=sys.stderr, flush=True),
    )
    result = power_from_rows(
        trials,
        responses,
        study.protocol.conditions,
        args.participants,
        replicates=args.replicates,
        alpha=args.alpha,
        seed=study.protocol.seed,
    )
    print(json.dumps(result, indent=2) if args.json else power_table(result))
    return 0
