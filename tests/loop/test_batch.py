"""The batch simulator, the operator populations and the related-work baselines."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import linalg

import safeteleop as stp
import safeteleop.loop.channel as stp_channel
from safeteleop.config.scenario import load_scenario
from safeteleop.law.baselines import (
    PassivityTankGenerator,
    RiskFieldGenerator,
    SaturationGenerator,
    TimeToCollisionGenerator,
)
from safeteleop.law.registry import L2Law, PassivityLaw, RawLaw, SaturationLaw
from safeteleop.loop.operator import expm_batch
from safeteleop.loop.population import sample_population
from tests.flights import fly_one, fly_population

SCENARIO = load_scenario()
LAWS = [RawLaw(), PassivityLaw(), L2Law(k=1.0, E_max=0.05, energy_rate="sampled"), SaturationLaw()]


@pytest.mark.slow
@pytest.mark.parametrize("law", LAWS, ids=lambda law: law.label)
@settings(max_examples=5)
@given(seed=st.integers(0, 2**31 - 1), profile=st.sampled_from(["approach_retreat", "held_push"]))
def test_batch_equals_the_single_loop(law, seed, profile):
    population = sample_population(3, seed, device=SCENARIO.device, duration=8.0, profile=profile)
    batch = fly_population(SCENARIO, law, population, 8.0, record=[0, 1, 2])
    for i in range(3):
        run = fly_one(SCENARIO, law, population, i, 8.0)
        for name in ("p", "v", "x2d", "F", "F_ref"):  # the same rules: the same numbers
            np.testing.assert_array_equal(batch.trajectories[name][:, i], getattr(run, name))
        assert batch.force_energy[i] == pytest.approx(np.sum(run.F**2) * SCENARIO.dt)


@pytest.mark.slow
@pytest.mark.parametrize("law", LAWS[:3], ids=lambda law: law.label)
@settings(max_examples=3)
@given(seed=st.integers(0, 2**31 - 1))
def test_batch_equals_the_single_loop_over_a_faulty_network(law, seed):
    channel = stp_channel.ChannelModel(
        delay_s=0.07,
        jitter_s=0.05,
        distribution="normal",
        loss=0.2,
        burst=3.0,
        duplicate=0.1,
        reorder=0.1,
        seed=seed % 1000,
    )
    population = sample_population(
        3, seed, device=SCENARIO.device, duration=8.0, profile="held_push"
    )
    batch = fly_population(
        SCENARIO, law, population, 8.0, record=[0, 1, 2], channel=channel, loops=[7, 8, 9]
    )
    assert batch.stale_state.sum() > 0
    for i in range(3):
        run = fly_one(SCENARIO, law, population, i, 8.0, channel=channel, loop=7 + i)
        for name in ("p", "v", "x2d", "F", "F_ref"):  # the same rules: the same numbers
            np.testing.assert_array_equal(batch.trajectories[name][:, i], getattr(run, name))
        assert batch.stale_state[i] == run.faults["stale_state"]
        assert batch.stale_command[i] == run.faults["stale_command"]
        assert batch.paused_fraction[i] == pytest.approx(1.0 - run.enabled.mean())


def test_population_gains_match_the_operator_model():
    population = sample_population(50, 3, device=SCENARIO.device, duration=5.0)
    gains = population.l2_gain(SCENARIO.device)
    for i in range(0, 50, 7):
        assert gains[i] == pytest.approx(population.model(i).l2_gain(SCENARIO.device), rel=1e-6)


def test_expm_batch_matches_scipy():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3, 3)) * rng.uniform(0.01, 3.0, size=(20, 1, 1))
    expected = np.stack([linalg.expm(a) for a in A])
    np.testing.assert_allclose(expm_batch(A), expected, rtol=1e-12, atol=1e-13)


def test_l2_keeps_runs_bounded_under_the_small_gain_condition_and_raw_does_not():
    population = sample_population(
        300, 11, device=SCENARIO.device, duration=20.0, profile="held_push"
    )
    l2 = fly_population(SCENARIO, L2Law(k=1.0), population, 20.0)
    raw = fly_population(SCENARIO, RawLaw(), population, 20.0)
    well_inside = l2.small_gain < 0.9
    assert well_inside.sum() > 100
    assert l2.bounded[well_inside].all()
    assert raw.oscillating[well_inside].mean() > 0.3  # the raw cue shakes them
    assert np.isinf(raw.small_gain).all()


def test_sampled_l2_never_violates_over_random_loops():
    population = sample_population(400, 5, device=SCENARIO.device, duration=15.0)
    sampled = fly_population(
        SCENARIO, L2Law(k=1.0, E_max=0.05, energy_rate="sampled"), population, 15.0
    )
    assert np.all(sampled.margin >= -1e-9 * np.maximum(1.0, sampled.bound))


def test_risk_field_magnitude():
    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    law = RiskFieldGenerator(
        wall, 0.05, max_force=5.0, max_deceleration=3.0, look_ahead_s=1.0, critical_radius_m=0.5
    )
    # 1.5 m from the wall approaching at 1.2 m/s: depth 0.24 + 1.2 = 1.44 m.
    F = law.step([0.0, 2.5], [0.0, 1.2], [0.0, 1.2])
    expected = 5.0 * (1.0 - (1.5 - 0.5) / (1.2**2 / 6.0 + 1.2))
    np.testing.assert_allclose(F, [0.0, -expected])
    np.testing.assert_array_equal(law.step([0.0, 2.5], [0.0, -1.0], [0.0, 0.0]), [0.0, 0.0])
    np.testing.assert_allclose(law.step([0.0, 3.8], [0.0, 0.0], [0.0, 0.0]), [0.0, -5.0])


def test_time_to_collision_magnitude():
    law = TimeToCollisionGenerator(
        stp.HalfSpace((0.0, -1.0), 4.0), 0.05, max_force=5.0, horizon_s=3.0
    )
    F = law.step([0.0, 2.0], [0.0, 1.0], [0.0, 1.0])  # 2 s to collision
    np.testing.assert_allclose(F, [0.0, -5.0 * (1 - 2.0 / 3.0)])
    np.testing.assert_array_equal(law.step([0.0, 0.0], [0.0, 1.0], [0.0, 1.0]), [0.0, 0.0])


def test_saturation_and_passivity_tank():
    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    p, v, x2d = np.array([0.0, 3.0]), np.array([0.0, 1.0]), np.array([0.0, 1.5])
    F_ref = stp.reference_force(p, v, x2d, wall, 0.05)
    np.testing.assert_allclose(
        SaturationGenerator(wall, 0.05, max_force=2.0).step(p, v, x2d),
        F_ref / np.linalg.norm(F_ref) * 2.0,
    )
    tank = PassivityTankGenerator(wall, 0.05, k=1.0, E_max=0.05)
    rng = np.random.default_rng(2)
    for _ in range(200):
        E = float(tank.energy)
        p, v, x2d = rng.uniform(0, 4, 2), rng.normal(size=2), rng.normal(size=2)
        F = tank.step(p, v, x2d)
        v_dot = 0.025 / 0.05 * v @ (x2d - v)
        assert x2d @ F - v_dot - F @ F >= -E / 0.05 - 1e-9
        assert 0.0 <= tank.energy <= 0.05
