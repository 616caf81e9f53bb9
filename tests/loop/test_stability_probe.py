"""The stability probe: a finite-energy push on the stylus, paired flights, the response.

A loop stable about its trajectory lets the response to a push die out; the probe must
say so below the small-gain condition ``c_F γ_h / k < 1`` and see the response last
above it, on the saturated regime where the condition is nearly tight (the held push).
"""

import numpy as np
import pytest

from safeteleop.config.scenario import load_scenario
from safeteleop.law.registry import L2Law
from safeteleop.loop.batch.probe import envelope_rate, stability_probe
from safeteleop.loop.operator import IntentionPlan, Nudge, SimulatedOperator
from safeteleop.loop.population import sample_population
from safeteleop.study.findings import half_crossing
from safeteleop.study.stability import (
    DURATION_S,
    boundary_from_rates,
    critical_number,
    linear_critical_number,
    one_hand,
)
from tests.flights import fly_one, fly_population

SCENARIO = load_scenario()


def test_a_nudge_is_a_half_sine_of_the_energy_it_states():
    nudge = Nudge(0.5, 0.2, (0.3, -0.4))
    assert nudge.energy == pytest.approx(0.25 * 0.2 / 2)
    period = 0.001
    samples = nudge.ticks(period)
    np.testing.assert_array_equal(samples[-1], 0.0)  # then nothing
    np.testing.assert_array_equal(samples[:500], 0.0)  # nothing before it starts
    assert np.sum(samples**2) * period == pytest.approx(nudge.energy, rel=1e-3)
    peak = samples[600]  # its middle: the peak force
    np.testing.assert_allclose(peak, [0.3, -0.4], atol=1e-12)
    with pytest.raises(ValueError, match="duration_s"):
        Nudge(0.0, 0.0, (1.0, 0.0))


def test_the_batch_feels_a_nudge_as_the_single_loop_does():
    law = L2Law(k=1.4, E_max=0.1, energy_rate="sampled")
    population = sample_population(3, 11, device=SCENARIO.device, duration=8.0, profile="held_push")
    nudge = Nudge(2.0, 0.3, (0.2, -0.8))
    pushed = [True, False, True]
    batch = fly_population(
        SCENARIO, law, population, 8.0, record=[0, 1, 2], nudge=nudge, pushed=pushed
    )
    quiet = fly_population(SCENARIO, law, population, 8.0, record=[0, 1, 2])
    for i, felt in enumerate(pushed):
        run = fly_one(SCENARIO, law, population, i, 8.0, nudge=nudge if felt else None)
        for name in ("p", "v", "x2d", "F"):
            np.testing.assert_array_equal(batch.trajectories[name][:, i], getattr(run, name))
        moved = not np.array_equal(batch.trajectories["x2d"][:, i], quiet.trajectories["x2d"][:, i])
        assert moved == felt  # the push changed the flights that felt it, only those


@pytest.mark.parametrize(("k", "energy_rate"), [(1.0, "sampled"), (1.6, "paper")])
def test_the_probe_sees_the_small_gain_boundary_of_the_saturated_push(k, energy_rate):
    # Pushed once the force is saturated (F = x2d/k against the push): the linear loop
    # whose Nyquist boundary is ~1.06, just above the small-gain theorem's 1.
    numbers = np.repeat([0.6, 0.8, 1.3, 1.5], 5)
    law = L2Law(k=k, E_max=0.0, energy_rate=energy_rate)
    probe = stability_probe(
        law,
        SCENARIO.barriers,
        one_hand(SCENARIO, numbers, k, seed=3),
        SCENARIO.device,
        DURATION_S,
        nudge=Nudge(14.0, 0.3, (0.0, -0.5)),
        dt=SCENARIO.dt,
        K=SCENARIO.K,
        start_position=SCENARIO.start_position,
    )
    np.testing.assert_allclose(probe.small_gain, numbers, rtol=1e-9)
    inside, outside = numbers < 1.0, numbers > 1.0
    assert not probe.diverging[inside].any()
    assert probe.diverging[outside].all()
    assert (probe.growth_rate[inside] < -0.03).all()  # decaying, well inside the band
    np.testing.assert_allclose(probe.decay, np.exp(probe.growth_rate * 2.0))
    # The response's energy converges inside (the last horizon adds almost nothing): a
    # finite empirical gain from the push to the command.
    assert np.all(np.isfinite(probe.empirical_gain) & (probe.empirical_gain > 0.0))
    added = probe.response_energy[:, -1] - probe.response_energy[:, -2]
    assert np.all(added[inside] <= 1e-3 * probe.response_energy[inside, -1])
    assert probe.horizons_s[0] == pytest.approx(14.3)
    assert probe.nudge_energy == pytest.approx(0.25 * 0.3 / 2)


def test_a_probe_needs_room_after_the_push():
    population = sample_population(2, 0, device=SCENARIO.device, duration=5.0)
    with pytest.raises(ValueError, match="four windows"):
        stability_probe(
            L2Law(),
            SCENARIO.barriers,
            population,
            SCENARIO.device,
            5.0,
            nudge=Nudge(3.5, 0.3, (0.0, -0.5)),
            dt=SCENARIO.dt,
            start_position=SCENARIO.start_position,
        )


def test_half_crossing_finds_a_step_and_nothing_where_nothing_lasts():
    numbers = np.linspace(0.5, 1.5, 201)
    assert half_crossing(numbers, numbers > 1.1, 21) == pytest.approx(1.1, abs=0.01)
    shuffled = np.random.default_rng(0).permutation(201)  # order does not matter
    assert half_crossing(numbers[shuffled], (numbers > 1.1)[shuffled], 21) == pytest.approx(
        1.1, abs=0.01
    )
    assert np.isnan(half_crossing(numbers, np.zeros(201, dtype=bool), 21))


def measured_near(boundary, law, **grid):
    """``critical_number`` of ``law`` on the paper's wall, checked against the linear loop's
    ``boundary``: the estimate within 0.2 % of it, and no loop diverging 0.5 % below it."""
    found = critical_number(law, SCENARIO, **grid)
    assert found.estimate == pytest.approx(boundary, rel=2e-3)
    assert not found.probe.diverging[found.numbers < 0.995 * boundary].any()
    return found


def test_the_measured_critical_number_is_the_linear_loops_within_its_resolution():
    # Sufficient: 1 (the small-gain theorem). The saturated loop's own boundary is a
    # little above it (1.0605); 100 s after the push the decay rates of the stable loops
    # extrapolate to it, and the first lasting loop lies within the verdict's band.
    boundary = linear_critical_number(SCENARIO)
    law = L2Law(k=0.8, E_max=0.0, energy_rate="sampled")
    found = measured_near(boundary, law, low=0.95, high=1.1, size=31, resamples=100)
    assert found.low <= found.estimate <= found.high
    assert found.high - found.low < 0.01
    assert boundary * 0.995 <= found.first_lasting <= boundary * 1.006
    assert found.probe.diverging[found.numbers > 1.001 * boundary].all()
    with pytest.raises(ValueError, match="size"):
        critical_number(L2Law(), SCENARIO, size=10)


def test_the_envelope_rate_is_the_late_windows_slope_and_ignores_round_off():
    centres = np.arange(10) + 0.5
    rms = np.stack(
        [
            np.exp(-0.3 * centres),  # dies out at 0.3/s
            np.ones(10),  # a limit cycle
            np.exp(0.05 * centres),  # grows
            np.r_[np.exp(-0.3 * centres[:8]), 1e-13, 0.0],  # reaches round-off
            np.r_[1.0, 5.0, np.exp(-0.1 * centres[2:])],  # an early transient, then decay
            np.r_[1.0, 1e-14 * np.ones(9)],  # died out at once
        ]
    )
    rate = envelope_rate(rms**2, centres)
    np.testing.assert_allclose(rate[:3], [-0.3, 0.0, 0.05], atol=1e-12)
    assert rate[3] == pytest.approx(-0.3)  # the windows above round-off only
    assert rate[4] == pytest.approx(-0.1)  # the late half only
    assert rate[5] == -np.inf
    late_round_off = np.r_[np.exp(-0.3 * centres[:6]), 1e-12, 1e-13, 0.0, 0.0]
    assert envelope_rate(late_round_off[None] ** 2, centres)[0] == -np.inf  # one window left
    assert np.isnan(envelope_rate(np.r_[1.0, np.nan, 1.0, 1.0][None], centres[:4]))[0]
    # late=1 fits every window: the transient then bends the line.
    assert envelope_rate(rms[4:5] ** 2, centres, late=1.0)[0] < -0.15


def test_the_boundary_from_rates_extrapolates_the_decaying_loops_to_zero():
    numbers = np.linspace(0.9, 1.2, 61)
    rates = 2.5 * (numbers / 1.07 - 1.0)  # σ = s_h ε
    stable = numbers < 1.066  # the verdict's band: loops just below called lasting
    observed = np.where(stable, rates, 0.0)  # lasting loops sit on a cycle: σ ≈ 0
    assert boundary_from_rates(numbers, observed, stable) == pytest.approx(1.07, rel=1e-9)
    assert np.isnan(boundary_from_rates(numbers, observed, np.zeros(61, dtype=bool)))
    one = numbers == numbers[3]
    assert np.isnan(boundary_from_rates(numbers, observed, one))
    assert np.isnan(boundary_from_rates(numbers, -observed, stable))  # a falling line


def test_the_linear_boundary_matches_the_servo_rate_hands_pulse_response():
    # Independently: the simulated operator's own 1 kHz hand, pushed for one control
    # period, read at the control instants; the same Nyquist test on its response.
    hand, device, dt = SCENARIO.operator, SCENARIO.device, SCENARIO.dt
    steps = 400
    operator = SimulatedOperator(
        hand,
        IntentionPlan(np.array([0.0, steps * dt + 1.0]), np.zeros((2, 2)), "smoothstep"),
        device,
    )
    response = np.zeros(steps + 1)
    for n in range(steps):
        force = np.array([0.0, 1e-3 if n == 0 else 0.0])
        for _ in range(device.ticks_per(dt)):
            out = operator.step(force)
        response[n + 1] = out[1] / 1e-3
    theta = np.linspace(1e-4, np.pi, 50_001)
    H = np.exp(-1j * np.outer(theta, np.arange(steps + 1))) @ response
    P = device.velocity_gain / 2 * (1 + np.exp(-1j * theta)) * H
    flips = np.flatnonzero((np.sign(P.imag[:-1]) != np.sign(P.imag[1:])) & (P.real[:-1] < 0))
    expected = min(-1 / P.real[i] for i in flips) * hand.l2_gain(device)
    assert linear_critical_number(SCENARIO) == pytest.approx(expected, rel=2e-3)
    assert 1.0 < expected < 1.1  # just above the small-gain theorem's sufficient 1
