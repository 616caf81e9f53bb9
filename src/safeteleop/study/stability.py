r"""Where the loop loses stability: the measured critical small-gain number of a law.

The small-gain theorem says the person–device–UAV loop is stable when
``c_F γ_h / k < 1`` (a sufficient condition). :func:`critical_number` measures where it
actually stops being stable: one hand (the scenario's, by default the paper's), held
pushes against the obstacle, ``c_F`` spread so that the small-gain numbers cover an
interval, each operator probed with a push on the stylus once the force is saturated
(:func:`~safeteleop.loop.batch.probe.stability_probe`, 100 s after the push), and the
number at which the decaying responses' growth rate reaches zero
(:func:`boundary_from_rates`), with a bootstrap interval. :func:`hand_verdicts` (the
``safeteleop stability`` command) sets the probe's verdicts for one hand beside those of
the exact linear model (:mod:`safeteleop.study.linear`).

The saturated push is the regime the condition is about: the projection renders
``F = x2d/k`` against the push, the loop is the linear one the small-gain number
bounds. On the point plant the push reaches it only once the UAV is past the wall
(the person keeps authority; every run collides), so these runs are not encounters and
say nothing about collisions: they measure the loop's gain margin.

Run as ``python -m safeteleop.study.stability`` for the paper's hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.config.scenario import Scenario, load_scenario
from safeteleop.law.authority import Authority
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.registry import L2Law, Law
from safeteleop.loop.batch.probe import ProbeResult, stability_probe
from safeteleop.loop.operator import Nudge, OperatorModel
from safeteleop.loop.population import OperatorPopulation, sample_population
from safeteleop.study.linear import linear_boundary, radius_table
from safeteleop.validation import FloatArray

#: The probe's flight: held pushes, pushed at 14 s, then 100 s for the envelope fit (the
#: probe's verdict agrees with the linear model outside a 0.2–0.3 % band with 100 s).
DURATION_S = 114.0
NUDGE = Nudge(14.0, 0.3, (0.0, -0.5))
#: The multiples of a hand's linear boundary probed by default: two stable, two not.
AROUND = (0.9, 0.97, 1.03, 1.15)


@dataclass(frozen=True)
class CriticalNumber:
    """A measured critical small-gain number.

    Attributes
    ----------
    estimate : float
        Where the probed loops' decay rate reaches zero (:func:`boundary_from_rates`).
    low, high : float
        Its 95 % bootstrap interval (over the probed loops).
    first_lasting : float
        The smallest number whose response the probe called lasting (NaN: none).
    numbers : numpy.ndarray
        Each probed operator's small-gain number.
    probe : ProbeResult
        The probe.
    """

    estimate: float
    low: float
    high: float
    first_lasting: float
    numbers: FloatArray
    probe: ProbeResult


def one_hand(
    scenario: Scenario, numbers: FloatArray, k: float, seed: int = 7, duration: float = DURATION_S
) -> OperatorPopulation:
    """Held pushes by the scenario's hand, with ``c_F`` set for each small-gain number."""
    N = len(numbers)
    base = sample_population(
        N, seed, device=scenario.device, duration=duration, profile="held_push"
    )
    hand = scenario.operator
    population = dataclasses.replace(
        base,
        mass_kg=np.full(N, hand.mass_kg),
        damping_ns_per_m=np.full(N, hand.damping_ns_per_m),
        stiffness_n_per_m=np.full(N, hand.stiffness_n_per_m),
        reaction_gain_m_per_n=np.full(N, hand.reaction_gain_m_per_n),
        reaction_delay_s=np.full(N, hand.reaction_delay_s),
    )
    gamma = hand.l2_gain(scenario.device)
    return dataclasses.replace(population, force_scale=np.asarray(numbers) * k / gamma)


def probe_numbers(
    law: Law,
    scenario: Scenario,
    numbers: ArrayLike,
    *,
    push_n: float = -NUDGE.force_n[1],
    duration: float = DURATION_S,
    seed: int = 7,
    window_s: float = 2.0,
) -> ProbeResult:
    """Probe the scenario's hand at each small-gain number of ``numbers`` in a held push.

    Each number is one operator (its own plan of the push, from ``seed``) with ``c_F =
    number · k / γ_h``, pushed with a ``push_n`` N half-sine of 0.3 s away from the wall
    at 14 s (:data:`NUDGE`), judged by :func:`~safeteleop.loop.batch.probe.stability_probe`.
    """
    validation.positive("push_n", push_n)
    values = np.asarray(numbers, dtype=np.float64)
    return stability_probe(
        law,
        scenario.barriers,
        one_hand(scenario, values, law.k, seed, duration),
        scenario.device,
        duration,
        nudge=Nudge(NUDGE.start_s, NUDGE.duration_s, (0.0, -push_n)),
        dt=scenario.dt,
        K=scenario.K,
        start_position=scenario.start_position,
        window_s=window_s,
    )


def boundary_from_rates(
    numbers: FloatArray, rates: FloatArray, stable: np.ndarray, span: float = 0.05
) -> float:
    """Return the number where the decay rate reaches zero, fitted over decaying loops.

    Near the boundary ``σ = ln ρ / dt`` is nearly linear in the number; a straight line
    through ``(number, σ)`` of the loops judged stable with a finite ``σ`` and a number
    within ``span`` (relative) of the largest such one, extrapolated to ``σ = 0``. It uses
    only loops that decay, so no limit cycle enters it. NaN with fewer than two distinct
    numbers, or a line that does not rise.

    Parameters
    ----------
    numbers, rates : numpy.ndarray
        The probed loops' small-gain numbers and growth rates (1/s).
    stable : numpy.ndarray
        Which loops the probe judged stable.
    span : float
        The relative span below the largest stable number that the fit uses.

    Returns
    -------
    float
        The estimated boundary.
    """
    numbers, rates = np.asarray(numbers, dtype=float), np.asarray(rates, dtype=float)
    decaying = np.asarray(stable, dtype=bool) & np.isfinite(rates)
    if not decaying.any():
        return math.nan
    near = decaying & (numbers >= (1.0 - span) * numbers[decaying].max())
    if np.unique(numbers[near]).size < 2:
        return math.nan
    slope, intercept = np.polyfit(numbers[near], rates[near], 1)
    return float(-intercept / slope) if slope > 0 else math.nan


def critical_number(
    law: Law,
    scenario: Scenario | None = None,
    *,
    low: float = 0.85,
    high: float = 1.15,
    size: int = 241,
    seed: int = 7,
    resamples: int = 400,
    duration: float = DURATION_S,
    window_s: float = 2.0,
    push_n: float = -NUDGE.force_n[1],
) -> CriticalNumber:
    """Measure ``law``'s critical small-gain number on the scenario's hand.

    Parameters
    ----------
    law : Law
        A law with a guarantee (its ``k`` sets ``c_F`` for each number).
    scenario : Scenario, optional
        The hand, device and obstacle (default: the paper's).
    low, high : float
        The interval of small-gain numbers probed.
    size : int
        Operators probed, spread evenly over the interval (>= 20).
    seed : int
        Seed of their pushes' plans and of the bootstrap.
    resamples : int
        Bootstrap resamples of the interval.
    duration, window_s : float
        Flight time and the probe's window, s: the probe resolves growth rates of about
        ``0.25 / (duration − 14.3) / 2`` 1/s (the late half of the flight after the push).
    push_n : float
        The push, N.

    Returns
    -------
    CriticalNumber
        The estimate and its interval.
    """
    validation.number("low", low, 0.0, strict=True)
    validation.number("high", high, low, strict=True)
    if size < 20:
        raise ValueError(f"size must be >= 20 (a fit near the boundary), got {size}")
    scenario = scenario or load_scenario()
    numbers = np.linspace(low, high, size)
    probe = probe_numbers(
        law, scenario, numbers, push_n=push_n, duration=duration, seed=seed, window_s=window_s
    )
    stable = ~probe.diverging  # collided or not: past the wall the push is the same loop
    rates = probe.growth_rate
    estimate = boundary_from_rates(numbers, rates, stable)
    rng = np.random.default_rng(seed)
    boot = np.array(
        [
            boundary_from_rates(numbers[pick], rates[pick], stable[pick])
            for pick in (rng.integers(0, size, size) for _ in range(resamples))
        ]
    )
    lower, upper = (
        np.nanpercentile(boot, [2.5, 97.5]) if np.isfinite(boot).any() else (math.nan,) * 2
    )
    lasting = numbers[probe.diverging]
    first = float(lasting.min()) if lasting.size else math.nan
    return CriticalNumber(estimate, float(lower), float(upper), first, numbers, probe)


def linear_critical_number(
    scenario: Scenario | None = None,
    authority: Authority | str = Authority.OPERATOR,
) -> float:
    """Return the scenario's hand's :func:`~safeteleop.study.linear.linear_boundary`.

    The paper's hand: 1.0605 with the operator in authority, 1.0186 shared.
    """
    scenario = scenario or load_scenario()
    found = linear_boundary(scenario.operator, scenario.device, dt=scenario.dt, authority=authority)
    return found.number


def hand_verdicts(
    hand: OperatorModel,
    numbers: ArrayLike | None = None,
    *,
    authority: Authority | str = Authority.OPERATOR,
    k: float = 1.0,
    push_n: float = -NUDGE.force_n[1],
    duration: float = DURATION_S,
    plans: int = 1,
    margin: float = 0.1,
    energy_rate: EnergyRate | str = EnergyRate.SAMPLED,
    seed: int = 7,
) -> dict[str, Any]:
    """Probe one hand at small-gain numbers and set the verdicts beside the linear model's.

    The paper's wall, start, period and CBF gains, the Touch's device, an L2 law with
    ``E_max = 0`` (the linear model's), ``c_F = number · k / γ_h``; each number flown by
    ``plans`` operators (their own plans of the held push), ``"unstable"`` when any of
    their responses lasts. The safe ``c_F`` recommended is the small-gain theorem's (a
    sufficient condition, for every regime, not only the push) with a margin:
    ``(1 − margin) · min(1, boundary) · k / γ_h``.

    Parameters
    ----------
    hand : OperatorModel
        The hand (its delay at most :data:`~safeteleop.study.linear.MAX_DELAY_S`).
    numbers : array_like, optional
        Small-gain numbers ``c_F γ_h / k`` to probe (default: :data:`AROUND` × the linear
        boundary).
    authority : {"operator", "shared"}
        Who flies the UAV.
    k : float
        The law's gain parameter.
    push_n : float
        The push, N.
    duration : float
        Flight time, s (the push at 14 s).
    plans : int
        Operators per number.
    margin : float
        The share of the theorem's bound held back in the recommendation, in [0, 1).
    energy_rate : {"sampled", "paper"}
        The law's energy rate.
    seed : int
        Seed of the plans.

    Returns
    -------
    dict
        JSON-ready: the hand, ``gamma_h``, ``linear_boundary``, its frequency, the
        recommendation, and ``runs`` (one per number: ``number``, ``force_scale``,
        ``verdict``, ``growth_rate``, ``linear_radius``, ``linear_verdict``, ``agrees``,
        ``empirical_gain``, ``collided``).
    """
    validation.number("margin", margin, 0.0)
    if margin >= 1.0:
        raise ValueError(f"margin must be < 1, got {margin!r}")
    if not 1 <= plans <= 100:
        raise ValueError(f"plans must be from 1 to 100, got {plans!r}")
    scenario = dataclasses.replace(load_scenario(), operator=hand)
    device, dt = scenario.device, scenario.dt
    boundary = linear_boundary(hand, device, k=k, dt=dt, authority=authority)
    if numbers is None:
        if not math.isfinite(boundary.number):
            raise ValueError("hand: its linear loop never loses stability; give numbers")
        numbers = boundary.number * np.asarray(AROUND)
    values = np.atleast_1d(np.asarray(numbers, dtype=np.float64))
    if values.size == 0 or not (np.isfinite(values).all() and (values > 0.0).all()):
        raise ValueError(f"numbers must be finite and > 0, got {values.tolist()!r}")
    law = L2Law(
        k=k,
        E_max=0.0,
        energy_rate=EnergyRate.parse(energy_rate),
        authority=Authority.parse(authority),
    )
    probed = np.repeat(values, plans)
    probe = probe_numbers(law, scenario, probed, push_n=push_n, duration=duration, seed=seed)
    radii = radius_table(hand, device, values, k=k, dt=dt, authority=authority)
    runs = []
    for i, number in enumerate(values):
        mine = slice(i * plans, (i + 1) * plans)
        lasting = bool(probe.diverging[mine].any())
        model = bool(radii[i] >= 1.0)
        runs.append(
            {
                "number": float(number),
                "force_scale": float(number * k / boundary.gamma_h),
                "verdict": "unstable" if lasting else "stable",
                "growth_rate": float(np.max(probe.growth_rate[mine])),
                "linear_radius": float(radii[i]),
                "linear_verdict": "unstable" if model else "stable",
                "agrees": lasting == model,
                "empirical_gain": float(np.max(probe.empirical_gain[mine])),
                "collided": bool(probe.collided[mine].any()),
            }
        )
    safe = (1.0 - margin) * min(1.0, boundary.number)
    return {
        "hand": dataclasses.asdict(hand),
        "authority": Authority.parse(authority).value,
        "k": k,
        "energy_rate": law.energy_rate.value,
        "dt": dt,
        "push_n": push_n,
        "duration_s": duration,
        "gamma_h": boundary.gamma_h,
        "linear_boundary": boundary.number,
        "linear_frequency_hz": boundary.frequency_hz,
        "recommended_number": safe,
        "recommended_force_scale": safe * k / boundary.gamma_h,
        "margin": margin,
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> None:
    """Print the paper's hand's critical numbers for L2 laws (``--k``, both rates)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--k",
        type=float,
        nargs="+",
        default=[L2Law().k],
        help=f"gain parameters of the L2 laws (default {L2Law().k:g})",
    )
    parser.add_argument("--size", type=int, default=241, help="operators per law")
    parser.add_argument(
        "--authority",
        choices=[a.value for a in Authority],
        default=Authority.OPERATOR.value,
        help="who flies the UAV (default: the operator, as in the paper)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=DURATION_S,
        help=f"flight time, s (default {DURATION_S:g}; the push is at {NUDGE.start_s:g} s)",
    )
    parser.add_argument(
        "--window", type=float, default=2.0, help="the probe's window, s (default 2)"
    )
    parser.add_argument(
        "--hand",
        type=float,
        nargs=5,
        default=None,
        metavar=("M", "B", "K", "G_V", "TAU"),
        help="the hand (default: the paper's)",
    )
    args = parser.parse_args(argv)
    scenario = load_scenario()
    if args.hand is not None:
        scenario = dataclasses.replace(scenario, operator=OperatorModel(*args.hand))
    print(
        f"small-gain theorem: 1 (sufficient); linearised saturated loop (exact model): "
        f"{linear_critical_number(scenario, authority=args.authority):.4f}"
    )
    for k in args.k:
        for rate in (EnergyRate.SAMPLED, EnergyRate.PAPER):
            law = L2Law(k=k, E_max=0.0, energy_rate=rate, authority=args.authority)
            found = critical_number(
                law, scenario, size=args.size, duration=args.duration, window_s=args.window
            )
            inside = found.numbers < 0.95
            print(
                f"{law.label}: critical small-gain number {found.estimate:.4f} "
                f"(95 % {found.low:.4f}–{found.high:.4f}; first lasting "
                f"{found.first_lasting:.4f}); lasting responses below "
                f"0.95: {found.probe.diverging[inside].mean():.1%}, above 1.05: "
                f"{found.probe.diverging[found.numbers > 1.05].mean():.1%}"
            )


if __name__ == "__main__":
    main()
