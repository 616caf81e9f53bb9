"""The exact linear model of the saturated push (safeteleop.study.linear).

Checked against an independent tick-by-tick flight of the same linear loop
(tests/study/linear_ticks.py), against the simulator itself, and against the numbers an
independent re-derivation found (issue 26): 1.0605 and 1.0186 for the paper's hand.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeteleop.config.scenario import load_scenario
from safeteleop.law.registry import L2Law
from safeteleop.loop.batch.probe import stability_probe
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import Nudge, OperatorModel
from safeteleop.loop.population import OperatorPopulation
from safeteleop.study.linear import (
    closed_loop_matrix,
    delay_split,
    hand_segment,
    linear_boundaries,
    linear_boundary,
    loop_transfer,
    radius_table,
)
from tests.study.linear_ticks import BOUNDARIES, HANDS, envelope_factor, fly_ticks

DEVICE = DeviceProfile()
DT = 0.05
PAPER, ISSUE, EXTRA = HANDS["paper"], HANDS["issue"], HANDS["extra"]


def linear(model, first, hand, authority, k=1.0, dt=DT):
    """``closed_loop_matrix`` or ``loop_transfer`` (``model``) of the paper's device."""
    return model(
        first,
        hand,
        velocity_gain=DEVICE.velocity_gain,
        k=k,
        dt=dt,
        authority=authority,
        servo_period=DEVICE.servo_period,
    )


def matrix(force_scale, hand, authority, k=1.0, dt=DT):
    return linear(closed_loop_matrix, force_scale, hand, authority, k, dt)


def flight(force_scale, hand, push, authority):
    """The independent tick-by-tick flight's ``x2d`` at each period (the paper's device)."""
    return fly_ticks(
        force_scale,
        hand,
        push,
        velocity_gain=DEVICE.velocity_gain,
        k=1.0,
        servo_period=DEVICE.servo_period,
        ticks_per_period=50,
        authority=authority,
    )


def test_the_delay_is_split_into_periods_and_an_offset_rounded_to_servo_ticks():
    assert delay_split(0.2, DT, 1e-3) == delay_split(0.2, DT)
    split = delay_split(0.223, DT, 1e-3)
    assert (split.whole, split.history) == (4, 5)
    assert split.offset_s == pytest.approx(0.023)
    assert delay_split(0.2235, DT, 1e-3).delay_s == pytest.approx(0.224)  # rint, as simulated
    assert delay_split(0.2235, DT).offset_s == pytest.approx(0.0235)
    assert delay_split(0.0, DT).history == 0
    with pytest.raises(ValueError, match="whole number of servo periods"):
        delay_split(0.2, 0.0505, 1e-3)
    with pytest.raises(ValueError, match="delay_s"):
        delay_split(-0.1, DT)
    with pytest.raises(ValueError, match="reaction_delay_s must be <= 2"):
        linear_boundary(OperatorModel(reaction_delay_s=2.5), DEVICE)


def test_a_hand_segment_is_the_exact_zoh_and_pieces_compose():
    phi, gamma = hand_segment(PAPER, 0.0)
    np.testing.assert_allclose(phi, np.eye(2))
    np.testing.assert_allclose(gamma, 0.0)
    phi2, gamma2 = hand_segment(ISSUE, 0.02)
    phi1, gamma1 = hand_segment(ISSUE, 0.01)
    np.testing.assert_allclose(phi2, phi1 @ phi1, rtol=1e-12)
    np.testing.assert_allclose(gamma2, phi1 @ gamma1 + gamma1, rtol=1e-12)
    # A held force F settles the hand at F / K_h.
    phi, gamma = hand_segment(ISSUE, 50.0)
    assert (gamma / ISSUE.stiffness_n_per_m * ISSUE.stiffness_n_per_m)[0] == pytest.approx(
        1.0 / ISSUE.stiffness_n_per_m, rel=1e-9
    )


@pytest.mark.parametrize(("name", "authority"), list(BOUNDARIES))
def test_the_boundaries_of_three_hands_and_both_authorities(name, authority):
    found = linear_boundary(HANDS[name], DEVICE, authority=authority)
    assert found.number == pytest.approx(BOUNDARIES[name, authority], abs=1e-4)
    assert found.gamma_h == pytest.approx(HANDS[name].l2_gain(DEVICE))
    radius = np.abs(np.linalg.eigvals(matrix(found.force_scale, HANDS[name], authority))).max()
    assert radius == pytest.approx(1.0, abs=1e-6)
    assert 1.0 < found.frequency_hz < 6.0  # the oscillation seen at the boundary (1.6–4.6 Hz)
    below, above = radius_table(
        HANDS[name], DEVICE, found.number * np.array([0.999, 1.001]), authority=authority
    )
    assert below < 1.0 < above


@pytest.mark.parametrize(("name", "authority"), list(BOUNDARIES))
def test_the_tick_by_tick_flight_turns_at_the_boundary(name, authority):
    # The independent flight decays 0.5 % below the reported boundary and grows 0.5 % above,
    # at the rate of the model's spectral radius.
    hand, found = HANDS[name], linear_boundary(HANDS[name], DEVICE, authority=authority)
    push = np.zeros(60_000)
    push[:300] = 0.05 * np.sin(np.pi * np.arange(300) / 300)
    for factor in (0.995, 1.005):
        c = factor * found.force_scale
        x2d = flight(c, hand, push, authority)
        measured = envelope_factor(x2d, 200, 40)
        radius = np.abs(np.linalg.eigvals(matrix(c, hand, authority))).max()
        assert measured == pytest.approx(radius, abs=1e-5)  # the slower modes, nearly gone
        assert (measured < 1.0) == (factor < 1.0)


@pytest.mark.parametrize("authority", ["operator", "shared"])
def test_the_number_does_not_depend_on_k_and_c_f_scales_with_it(authority):
    found = [linear_boundary(ISSUE, DEVICE, k=k, authority=authority) for k in (0.5, 1.0, 3.0)]
    assert np.ptp([f.number for f in found]) < 1e-5
    assert found[2].force_scale == pytest.approx(6.0 * found[0].force_scale, rel=1e-5)


@pytest.mark.parametrize("authority", ["operator", "shared"])
def test_the_nyquist_test_of_the_exact_transfer_finds_the_same_boundary(authority):
    found = linear_boundary(EXTRA, DEVICE, authority=authority)
    theta = np.linspace(1e-7, math.pi, 200_001)
    P = linear(loop_transfer, np.exp(1j * theta), EXTRA, authority)
    a, b = P[:-1], P[1:]
    real = a.real - (b.real - a.real) * a.imag / (b.imag - a.imag)
    crossing = (np.sign(a.imag) != np.sign(b.imag)) & (real < 0)
    assert np.min(-1.0 / real[crossing]) == pytest.approx(found.force_scale, rel=2e-6)
    # The characteristic equation 1 + c_F P(z) = 0 at the eigenvalue leaving the disc.
    eigenvalues = np.linalg.eigvals(matrix(found.force_scale, EXTRA, authority))
    leaving = eigenvalues[np.argmax(np.abs(eigenvalues))]
    P_there = linear(loop_transfer, np.array([leaving]), EXTRA, authority)
    assert abs(1.0 + found.force_scale * P_there[0]) < 1e-5


@settings(max_examples=25, deadline=None)
@given(
    mass=st.floats(0.3, 1.0),
    damping=st.floats(3.0, 12.0),
    stiffness=st.floats(50.0, 400.0),
    gain=st.floats(0.0, 0.15),
    delay=st.floats(0.05, 0.4),
    authority=st.sampled_from(["operator", "shared"]),
)
def test_the_populations_nyquist_twin_agrees_with_the_bisection(
    mass, damping, stiffness, gain, delay, authority
):
    hand = OperatorModel(mass, damping, stiffness, gain, delay)
    exact = linear_boundary(hand, DEVICE, authority=authority).number
    twin = linear_boundaries(mass, damping, stiffness, gain, delay, DEVICE, DT, 4001, authority)
    assert twin.shape == (1,)
    assert twin[0] == pytest.approx(exact, rel=2e-4)


def test_the_twin_takes_a_population_and_refuses_a_period_off_the_servo_grid():
    pairs = zip((0.554, 6.45, 135.0, 0.05, 0.2), vars(ISSUE).values(), strict=True)
    hands = [np.array(pair) for pair in pairs]
    twin = linear_boundaries(*hands, DEVICE, DT, 20_001, "shared")
    np.testing.assert_allclose(twin, [1.0186, 1.6109], atol=1e-4)
    with pytest.raises(ValueError, match="whole number of servo periods"):
        linear_boundaries(*hands, DEVICE, 0.0505)


def test_the_simulator_flies_the_model_in_a_calm_shared_push():
    # Held at the wall from the start, the simulator's response to a push is the
    # independent linear flight's to round-off: the model is what the package flies.
    number = 0.97 * linear_boundary(ISSUE, DEVICE, authority="shared").number
    gamma = ISSUE.l2_gain(DEVICE)
    plan = DEVICE.displacement_for(np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 0.5]]))
    fields = (
        ISSUE.mass_kg,
        ISSUE.damping_ns_per_m,
        ISSUE.stiffness_n_per_m,
        ISSUE.reaction_gain_m_per_n,
        ISSUE.reaction_delay_s,
    )
    population = OperatorPopulation(
        *(np.array([x]) for x in fields),
        np.array([number / gamma]),
        np.array([0.0, 10.0, 40.0]),
        plan[None],
    )
    response = np.zeros(800)

    def observe(i, signals):
        response[i] = signals["x2d"][1, 1] - signals["x2d"][0, 1]

    scenario = load_scenario()
    nudge = Nudge(20.0, 0.3, (0.0, -0.05))
    stability_probe(
        L2Law(k=1.0, E_max=0.0, energy_rate="sampled", authority="shared"),
        scenario.barriers,
        population,
        DEVICE,
        40.0,
        nudge=nudge,
        dt=DT,
        K=scenario.K,
        start_position=(0.0, 4.0),
        observe=observe,
    )
    ticks = nudge.ticks(DEVICE.servo_period)[:, 1]
    push = np.zeros(40_000)
    push[: ticks.size] = ticks
    model = flight(number / gamma, ISSUE, push, "shared")
    assert np.abs(model[400:]).max() > 1e-3  # the push moved it
    assert np.abs(response[400:] - model[400:]).max() < 1e-6 * np.abs(model).max()
