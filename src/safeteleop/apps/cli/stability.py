"""``safeteleop stability``: one hand's stability verdicts, probed and from the exact model."""

from __future__ import annotations

import argparse
import json
from typing import Any

from safeteleop.apps.cli import arguments

#: ``--hand``'s fields, in order.
HAND_FIELDS = (
    "mass_kg",
    "damping_ns_per_m",
    "stiffness_n_per_m",
    "reaction_gain_m_per_n",
    "reaction_delay_s",
)


def hand(text: str) -> Any:
    """Parse ``M,B,K,G_v,TAU`` into an operator model (argparse type; every field checked)."""
    from safeteleop.loop.operator import OperatorModel
    from safeteleop.study.linear import MAX_DELAY_S

    parts = text.split(",")
    if len(parts) != len(HAND_FIELDS):
        raise argparse.ArgumentTypeError(
            f"expected five numbers M,B,K,G_v,TAU ({', '.join(HAND_FIELDS)}), got {text!r}"
        )
    try:
        values = [float(part) for part in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None
    try:
        model = OperatorModel(*values)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    if model.reaction_delay_s > MAX_DELAY_S:
        raise argparse.ArgumentTypeError(
            f"reaction_delay_s must be <= {MAX_DELAY_S:g} s (a voluntary reaction is "
            f"0.1–0.5 s), got {model.reaction_delay_s:g}"
        )
    return model


def add(commands: Any, law: argparse.ArgumentParser) -> None:
    """Add ``stability`` to the subcommands."""
    from safeteleop.study.stability import DURATION_S, NUDGE

    parser = commands.add_parser(
        "stability",
        description="Probe one hand in the paper's held push at small-gain numbers "
        "c_F·γ_h/k (c_F chosen from each; the Touch's device, an L2 law with E_max 0), "
        "set each verdict beside the exact linear model's, and recommend the largest "
        "safe c_F with a margin.",
    )
    parser.add_argument(
        "--hand",
        type=hand,
        default=None,
        help="the hand: M,B,K,G_v,TAU (kg, N·s/m, N/m, m/N, s; default: the paper's)",
    )
    parser.add_argument(
        "--authority",
        choices=("operator", "shared"),
        default="operator",
        help="who flies the UAV (default: the operator)",
    )
    parser.add_argument(
        "--k",
        type=arguments.bounded(0.0, strict=True, maximum=1e3),
        default=1.0,
        help="the L2 law's gain parameter (default 1)",
    )
    parser.add_argument(
        "--numbers",
        type=arguments.bounded(0.0, strict=True, maximum=20.0),
        nargs="+",
        default=None,
        help="small-gain numbers to probe (default: 0.9, 0.97, 1.03 and 1.15 × the hand's "
        "linear boundary)",
    )
    parser.add_argument(
        "--push-n",
        type=arguments.bounded(0.0, strict=True, maximum=3.3),
        default=-NUDGE.force_n[1],
        help=f"the push on the stylus, N (default {-NUDGE.force_n[1]:g})",
    )
    parser.add_argument(
        "--duration",
        type=arguments.bounded(NUDGE.start_s + NUDGE.duration_s + 8.0, maximum=3600.0),
        default=DURATION_S,
        help=f"flight time, s (default {DURATION_S:g}: 100 s after the push at "
        f"{NUDGE.start_s:g} s)",
    )
    parser.add_argument(
        "--plans",
        type=arguments.whole(1, 100),
        default=1,
        help="operators per number, each with its own plan (default 1)",
    )
    parser.add_argument(
        "--margin",
        type=arguments.bounded(0.0, maximum=0.99),
        default=0.1,
        help="share of the small-gain bound held back in the recommendation (default 0.1)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON, not a table")


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Run ``safeteleop stability``."""
    from safeteleop.loop.operator import OperatorModel
    from safeteleop.study.stability import hand_verdicts

    report = hand_verdicts(
        args.hand or OperatorModel(),
        args.numbers,
        authority=args.authority,
        k=args.k,
        push_n=args.push_n,
        duration=args.duration,
        plans=args.plans,
        margin=args.margin,
    )
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(table(report))
    return 0


def table(report: dict[str, Any]) -> str:
    """Return the human reading of :func:`~safeteleop.study.stability.hand_verdicts`."""
    h = report["hand"]
    lines = [
        f"hand M={h['mass_kg']:g} kg B={h['damping_ns_per_m']:g} N·s/m "
        f"K={h['stiffness_n_per_m']:g} N/m G_v={h['reaction_gain_m_per_n']:g} m/N "
        f"τ={h['reaction_delay_s']:g} s; {report['authority']} authority, k={report['k']:g}, "
        f"γ_h={report['gamma_h']:.4g} (m/s)/N",
        f"linear boundary (exact model): {report['linear_boundary']:.4f} "
        f"(oscillating at {report['linear_frequency_hz']:.2f} Hz); small-gain theorem: 1",
        "",
        f"{'number':>8} {'c_F':>8} {'probe':>9} {'σ (1/s)':>9} {'ρ (model)':>10} "
        f"{'model':>9}  agree",
    ]
    for run in report["runs"]:
        lines.append(
            f"{run['number']:8.4f} {run['force_scale']:8.4f} {run['verdict']:>9} "
            f"{run['growth_rate']:9.4f} {run['linear_radius']:10.6f} "
            f"{run['linear_verdict']:>9}  {'yes' if run['agrees'] else 'NO'}"
        )
    lines += [
        "",
        f"recommended largest safe c_F: {report['recommended_force_scale']:.4f} N per m/s² "
        f"(small-gain number {report['recommended_number']:.3f}: the theorem's 1 less a "
        f"{report['margin']:.0%} margin)",
    ]
    return "\n".join(lines)
