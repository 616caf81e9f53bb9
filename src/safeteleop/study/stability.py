r"""Where the loop loses stability: the measured critical small-gain number of a law.

The small-gain theorem says the person–device–UAV loop is stable when
``c_F γ_h / k < 1`` (a sufficient condition). :func:`critical_number` measures where it
actually stops being stable: one hand (the scenario's, by default the paper's), held
pushes against the obstacle, ``c_F`` spread so that the small-gain numbers cover an
interval, each operator probed with a push on the stylus once the force is saturated
(:func:`~safeteleop.loop.batch.probe.stability_probe`), and the number at which half the
responses last, with a bootstrap interval.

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
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.config.scenario import Scenario, load_scenario
from safeteleop.law.authority import Authority
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.registry import L2Law, Law
from safeteleop.loop.batch.probe import ProbeResult, stability_probe
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import GAIN_GRID, Nudge, expm_batch, peak_gains
from safeteleop.loop.population import OperatorPopulation, sample_population
from safeteleop.validation import FloatArray

#: The probe's flight: held pushes of 24 s, pushed at 14 s (the force saturated by then).
DURATION_S = 24.0
NUDGE = Nudge(14.0, 0.3, (0.0, -0.5))


@dataclass(frozen=True)
class CriticalNumber:
    """A measured critical small-gain number.

    Attributes
    ----------
    estimate : float
        The small-gain number at which half the probed loops' responses last.
    low, high : float
        Its 95 % bootstrap interval.
    numbers : numpy.ndarray
        Each probed operator's small-gain number.
    probe : ProbeResult
        The probe.
    """

    estimate: float
    low: float
    high: float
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


def half_crossing(numbers: FloatArray, lasting: np.ndarray, width: int) -> float:
    """Return the smallest number where the running share of lasting responses is 1/2."""
    order = np.argsort(numbers)
    share = np.convolve(lasting[order].astype(float), np.ones(width) / width, mode="same")
    above = np.flatnonzero(share >= 0.5)
    return float(numbers[order][above[0]]) if above.size else float("nan")


def crossing_interval(
    numbers: FloatArray, lasting: np.ndarray, rng: np.random.Generator, resamples: int
) -> tuple[float, float, float]:
    """Return :func:`half_crossing` and its 95 % bootstrap interval (NaN where none)."""
    size = numbers.shape[0]
    width = max(5, size // 20) | 1  # a running share of 5 % of the runs, odd
    estimate = half_crossing(numbers, lasting, width)
    boot = np.array(
        [
            half_crossing(numbers[pick], lasting[pick], width)
            for pick in (rng.integers(0, size, size) for _ in range(resamples))
        ]
    )
    if not np.isfinite(boot).any():
        return estimate, float("nan"), float("nan")
    low, high = np.nanpercentile(boot, [2.5, 97.5])
    return estimate, float(low), float(high)


def critical_number(
    law: Law,
    scenario: Scenario | None = None,
    *,
    low: float = 0.85,
    high: float = 1.15,
    size: int = 2000,
    seed: int = 7,
    resamples: int = 400,
    duration: float = DURATION_S,
    window_s: float = 1.0,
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
        Operators probed, spread evenly over the interval.
    seed : int
        Seed of their pushes' plans.
    resamples : int
        Bootstrap resamples of the interval.
    duration, window_s : float
        Flight time and the probe's window, s: a longer flight tells a slow decay near
        the boundary from a response that persists (a short one places the boundary a
        little early).

    Returns
    -------
    CriticalNumber
        The estimate and its interval.
    """
    validation.number("low", low, 0.0, strict=True)
    validation.number("high", high, low, strict=True)
    if size < 100:
        raise ValueError(f"size must be >= 100 (a running share of 5 % of them), got {size}")
    scenario = scenario or load_scenario()
    numbers = np.linspace(low, high, size)
    probe = stability_probe(
        law,
        scenario.barriers,
        one_hand(scenario, numbers, law.k, seed, duration),
        scenario.device,
        duration,
        nudge=NUDGE,
        dt=scenario.dt,
        K=scenario.K,
        start_position=scenario.start_position,
        window_s=window_s,
    )
    estimate, lower, upper = crossing_interval(
        numbers, probe.diverging, np.random.default_rng(seed), resamples
    )
    return CriticalNumber(estimate, lower, upper, numbers, probe)


def linear_boundaries(
    mass_kg: ArrayLike,
    damping_ns_per_m: ArrayLike,
    stiffness_n_per_m: ArrayLike,
    reaction_gain_m_per_n: ArrayLike,
    reaction_delay_s: ArrayLike,
    device: DeviceProfile,
    dt: float,
    points: int = 1001,
    authority: Authority | str = Authority.OPERATOR,
) -> FloatArray:
    """Return each hand's critical small-gain number of the linearised saturated loop.

    In the saturated push the L2 projection renders ``F = −r F_ref/‖F_ref‖`` with
    ``r = √((‖x2d‖² + ‖v‖²)/2)/k`` (both rates, ``E_max = 0``, ``k_v = dt/(2k)``); about a
    steady push, with the deadbeat plant's ``v_i = x2d_{i−1}``, its change is
    ``ΔF_i = −(Δx2d_i + Δx2d_{i−1})/(2k)``, held over the period. The hand turns the
    device force ``c_F F`` into a displacement through ``M d̈ + B ḋ + K_h d = f + K_h G_v
    f(t − τ)`` (its ZOH discretisation at the control period, ``τ`` rounded to whole
    periods), and ``x2d = G d``. The loop ``1 + c_F P(z) = 0`` with ``P = G (1 + z⁻¹)
    H(z) (1 + K_h G_v z^{−τ/dt}) / (2k)`` (``H`` strictly proper: a force held over period
    ``i`` moves ``x2d_{i+1}``) loses stability at the smallest ``c_F`` where ``c_F P``
    reaches −1 on the unit circle (a discrete Nyquist test, the crossings of the real
    axis interpolated between ``points`` frequencies); returned as ``c_F γ_h / k``, which
    does not depend on ``k`` (inf: it never does).

    With shared autonomy (``authority="shared"``) the push is held at the obstacle: the
    CBF keeps the UAV there (``v = v⁺ = 0`` along the push), the ball's radius is
    ``‖x2d‖/k`` and ``ΔF_i = −Δx2d_i/k``: ``P`` loses the factor ``(1 + z⁻¹)/2``
    (docs/theory/shared_autonomy.md, §6).
    """
    mass, damping, stiffness, gain, delay = (
        np.atleast_1d(np.asarray(x, dtype=np.float64))
        for x in (
            mass_kg,
            damping_ns_per_m,
            stiffness_n_per_m,
            reaction_gain_m_per_n,
            reaction_delay_s,
        )
    )
    N = mass.shape[0]
    # The exact ZOH over dt: exp([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, 1]].
    augmented = np.zeros((N, 3, 3))
    augmented[:, 0, 1] = 1.0
    augmented[:, 1, 0] = -stiffness / mass
    augmented[:, 1, 1] = -damping / mass
    augmented[:, 1, 2] = 1.0 / mass
    exact = expm_batch(augmented * dt)
    a, b, c, d = (exact[:, i, j][:, None] for i, j in ((0, 0), (0, 1), (1, 0), (1, 1)))
    b0, b1 = exact[:, 0, 2][:, None], exact[:, 1, 2][:, None]
    theta = np.linspace(1e-6, np.pi, points)
    z = np.exp(1j * theta)[None, :]
    # First row of (zI − A_d)⁻¹ B_d for the 2×2 A_d: the displacement's response.
    H = ((z - d) * b0 + b * b1) / ((z - a) * (z - d) - b * c)
    lag = np.rint(delay / dt)
    reaction = 1.0 + (stiffness * gain)[:, None] * np.exp(-1j * np.outer(lag, theta))
    # The rendered force's change per change of x2d (times −1/k): the mean of this
    # period's and the last one's with the person in authority, this period's when shared.
    averaging = (
        (1.0 + 1.0 / z) / 2.0
        if Authority.parse(authority) is Authority.OPERATOR
        else np.ones_like(z)
    )
    P = device.velocity_gain * averaging * H * reaction  # times c_F / k
    before, after = P[:, :-1], P[:, 1:]
    # Where the imaginary part changes sign: the real part there, interpolated.
    share = before.imag / np.where(before.imag == after.imag, 1.0, before.imag - after.imag)
    real = before.real + (after.real - before.real) * share
    crossing = (np.sign(before.imag) != np.sign(after.imag)) & (real < 0.0)
    scale = np.where(crossing, -1.0 / np.where(crossing, real, -1.0), np.inf)
    peaks = np.empty(N)
    peak_gains(mass, damping, stiffness, gain, delay, GAIN_GRID, peaks)
    return np.asarray(scale.min(axis=1) * device.velocity_gain * peaks, dtype=np.float64)


def linear_critical_number(
    scenario: Scenario | None = None,
    points: int = 20_001,
    authority: Authority | str = Authority.OPERATOR,
) -> float:
    """Return :func:`linear_boundaries` of the scenario's hand (the paper's: 1.060)."""
    scenario = scenario or load_scenario()
    hand = scenario.operator
    return float(
        linear_boundaries(
            hand.mass_kg,
            hand.damping_ns_per_m,
            hand.stiffness_n_per_m,
            hand.reaction_gain_m_per_n,
            hand.reaction_delay_s,
            scenario.device,
            scenario.dt,
            points,
            authority,
        )[0]
    )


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
    parser.add_argument("--size", type=int, default=2000, help="operators per law")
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
        "--window", type=float, default=1.0, help="the probe's window, s (default 1)"
    )
    args = parser.parse_args(argv)
    print(
        f"small-gain theorem: 1 (sufficient); linearised saturated loop (Nyquist): "
        f"{linear_critical_number(authority=args.authority):.3f}"
    )
    for k in args.k:
        for rate in (EnergyRate.SAMPLED, EnergyRate.PAPER):
            law = L2Law(k=k, E_max=0.0, energy_rate=rate, authority=args.authority)
            found = critical_number(
                law, size=args.size, duration=args.duration, window_s=args.window
            )
            inside = found.numbers < 0.95
            print(
                f"{law.label}: critical small-gain number {found.estimate:.3f} "
                f"(95 % {found.low:.3f}–{found.high:.3f}); lasting responses below "
                f"0.95: {found.probe.diverging[inside].mean():.1%}, above 1.05: "
                f"{found.probe.diverging[found.numbers > 1.05].mean():.1%}"
            )


if __name__ == "__main__":
    main()
