"""The stability probe: a finite-energy push on the stylus, paired flights, the response.

A loop stable about its trajectory lets the response to a push die out; the probe must
say so below the small-gain condition ``c_F γ_h / k < 1`` and see the response last
above it, on the saturated regime where the condition is nearly tight (the held push).
"""

import numpy as np
import pytest

from safeteleop.config.scenario import load_scenario
from safeteleop.law.registry import L2Law
from safeteleop.loop.batch.probe import stability_probe
from safeteleop.loop.operator import IntentionPlan, Nudge, SimulatedOperator
from safeteleop.loop.population import sample_population
from safeteleop.study.stability import (
    critical_number,
    half_crossing,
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
    numbers = np.repeat([0.6, 0.8, 1.3, 1.5], 10)
    law = L2Law(k=k, E_max=0.0, energy_rate=energy_rate)
    probe = stability_probe(
        law,
        SCENARIO.barriers,
        one_hand(SCENARIO, numbers, k, seed=3),
        SCENARIO.device,
        24.0,
        nudge=Nudge(14.0, 0.3, (0.0, -0.5)),
        dt=SCENARIO.dt,
        K=SCENARIO.K,
        start_position=SCENARIO.start_position,
    )
    np.testing.assert_allclose(probe.small_gain, numbers, rtol=1e-9)
    inside, outside = numbers < 1.0, numbers > 1.0
    assert not probe.diverging[inside].any()
    assert probe.diverging[outside].mean() >= 0.7
    # The response's energy converges inside (the last horizon adds almost nothing) and
    # its gain grows towards the boundary.
    gain = probe.empirical_gain
    assert (
        np.median(gain[numbers == 0.6]) < np.median(gain[numbers == 0.8]) < np.median(gain[outside])
    )
    added = probe.response_energy[:, -1] - probe.response_energy[:, -2]
    assert np.all(added[inside] <= 1e-3 * probe.response_energy[inside, -1])
    assert probe.horizons_s[0] == pytest.approx(14.3)
    assert probe.nudge_energy == pytest.approx(0.25 * 0.3 / 2)


def test_a_probe_needs_room_after_the_push():
    population = sample_population(2, 0, device=SCENARIO.device, duration=5.0)
    with pytest.raises(ValueError, match="two windows"):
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


def test_the_measured_critical_number_lies_between_the_theorem_and_the_linear_loop():
    # Sufficient: 1 (the small-gain theorem). The saturated loop's own boundary is a
    # little above it; the measurement must find it there, with an interval around it.
    found = critical_number(
        L2Law(k=0.8, E_max=0.0, energy_rate="sampled"),
        SCENARIO,
        low=0.7,
        high=1.3,
        size=300,
        resamples=100,
    )
    assert 0.97 <= found.estimate <= linear_critical_number(SCENARIO) + 0.02
    assert found.low <= found.estimate <= found.high
    assert not found.probe.diverging[found.numbers < 0.9].any()
    with pytest.raises(ValueError, match="size"):
        critical_number(L2Law(), SCENARIO, size=10)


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
