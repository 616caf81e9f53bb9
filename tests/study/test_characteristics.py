"""C1–C4 each fail on a law or a log made to break them (negative controls), and pass on
the paper's own flight; the L2 margin is judged with one rounding tolerance."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as scipy_stats

from safeteleop.config.scenario import load_scenario
from safeteleop.law.projection.l2_gain import MARGIN_RTOL, l2_holds
from safeteleop.law.registry import L2Law, PassivityLaw, RawLaw, SaturationLaw
from safeteleop.loop.population import sample_population
from safeteleop.study import characteristics as checks
from tests.flights import fly_one, fly_population

SCENARIO = load_scenario()
LAW = L2Law(k=1.0, E_max=0.0)


@pytest.fixture(scope="module")
def flight():
    return SCENARIO.simulate(LAW, SCENARIO.plant("point"))


def norms(x):
    return np.linalg.norm(x, axis=-1)


def stats(run, law=LAW):
    return checks.run_characteristics(run, SCENARIO.barriers, law.k)


def c3_and_c4(run, law=LAW):
    c3 = checks.check_c3(checks.l2_inequality(run, law.k, law.storage_scale(run.dt), law.E0))
    return c3, checks.check_c4(stats(run, law), law, c3)


def nearest(run):
    rows = np.arange(len(run.h))
    index = np.argmin(run.h, axis=1)
    barrier = SCENARIO.barriers[0]
    rate = np.sum(barrier.gradient(run.p) * run.v, axis=-1)
    return run.h[rows, index], -rate


def test_the_paper_condition_passes_all_four(flight):
    assert checks.check_c1(stats(flight)).passed
    assert checks.check_c2(stats(flight)).passed
    c3, c4 = c3_and_c4(flight)
    assert c3.passed and c4.passed, c4.reason


def test_c1_fails_on_a_force_far_from_every_obstacle(flight):
    F = flight.F.copy()
    quiet = np.flatnonzero(norms(flight.F_ref) == 0)
    F[quiet[len(quiet) // 2]] = [0.0, 0.01]
    check = checks.check_c1(stats(dataclasses.replace(flight, F=F)))
    assert not check.passed and "far" in check.reason.split("FAILS")[0]


def test_c1_fails_on_a_force_while_stationary_even_where_the_cbf_asks_for_it(flight):
    still = np.flatnonzero(
        (norms(flight.v) <= checks.STATIONARY_SPEED)
        & (norms(flight.x2d) <= checks.STATIONARY_SPEED)
    )
    assert len(still) > 10
    F, F_ref = flight.F.copy(), flight.F_ref.copy()
    F[still[:5]] = F_ref[still[:5]] = [0.0, -0.2]  # a law with memory, still pushing
    check = checks.check_c1(stats(dataclasses.replace(flight, F=F, F_ref=F_ref)))
    assert not check.passed
    assert check.reason.count("FAILS") == 1 and check.reason.endswith("FAILS")


def test_c2_fails_on_a_force_that_falls_as_the_uav_gets_closer(flight):
    h, _ = nearest(flight)
    F_ref = flight.F_ref
    warned = norms(F_ref) > 0
    F = np.zeros_like(F_ref)
    F[warned] = F_ref[warned] / norms(F_ref[warned])[:, None] * h[warned, None]
    check = checks.check_c2(stats(dataclasses.replace(flight, F=F)))
    assert not check.passed and "closeness -h: rho = -" in check.reason


def test_c2_fails_on_a_force_that_falls_as_the_approach_gets_faster(flight):
    _, speed = nearest(flight)
    F_ref = flight.F_ref
    warned = norms(F_ref) > 0
    F = np.zeros_like(F_ref)
    F[warned] = F_ref[warned] / norms(F_ref[warned])[:, None] * np.exp(-speed[warned, None])
    check = checks.check_c2(stats(dataclasses.replace(flight, F=F)))
    assert not check.passed and "approach speed -dh/dt: rho = -" in check.reason


def test_c2_fails_on_a_force_while_moving_away(flight):
    retreating = np.flatnonzero((flight.v[:, 1] < -0.05) & (flight.x2d[:, 1] <= flight.v[:, 1]))
    assert len(retreating)
    F = flight.F.copy()
    F[retreating[0]] = [0.0, -0.05]
    check = checks.check_c2(stats(dataclasses.replace(flight, F=F)))
    assert not check.passed and check.reason.endswith("FAILS")


def test_c3_fails_on_a_force_above_the_bound_and_not_on_rounding(flight):
    c3, c4 = c3_and_c4(dataclasses.replace(flight, F=flight.F * 10.0))
    assert not c3.passed and not c4.passed
    assert l2_holds(-1.8e-15, 14.3) and l2_holds(-7.1e-15, 14.3)  # the report's "violations"
    assert not l2_holds(-1e-6, 14.3) and not l2_holds(np.nan, 1.0)
    assert l2_holds(-0.5 * MARGIN_RTOL * 1e6, 1e6) and not l2_holds(-2 * MARGIN_RTOL * 1e6, 1e6)
    np.testing.assert_array_equal(l2_holds([0.0, -1.0, 1.0], [1.0, 1.0, 1.0]), [True, False, True])


def test_c4_fails_on_a_static_saturation_at_the_instants_own_bound(flight):
    """F = F_ref clipped to |x2d|/k: C3 holds by construction, yet nothing has memory."""
    F_ref = flight.F_ref
    cap = norms(flight.x2d) / LAW.k
    scale = np.minimum(1.0, cap / np.maximum(norms(F_ref), 1e-300))
    clipped = dataclasses.replace(flight, F=F_ref * scale[:, None])
    c3, c4 = c3_and_c4(clipped)
    assert c3.passed and not c4.passed and "at 0 samples" in c4.reason


def test_c4_fails_for_a_law_without_a_trajectory_bound(flight):
    c3, c4 = c3_and_c4(flight, RawLaw())  # C3 holds on this log, by accident
    assert c3.passed and not c4.passed and "guarantees no" in c4.reason


@settings(max_examples=60, deadline=None)
@given(data=st.data(), T=st.integers(1, 40), N=st.integers(1, 5))
def test_the_runs_rank_correlation_is_scipys_spearman(data, T, N):
    """Ties (small integers), masks and constants included."""
    values = st.integers(-3, 3).map(float) | st.floats(-1e3, 1e3)
    x = np.array(data.draw(st.lists(values, min_size=T * N, max_size=T * N))).reshape(T, N)
    y = np.array(data.draw(st.lists(values, min_size=T * N, max_size=T * N))).reshape(T, N)
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=T * N, max_size=T * N))).reshape(
        T, N
    )
    rho, p_value, count = checks.spearman_columns(x, y, mask)
    for j in range(N):
        a, b = x[mask[:, j], j], y[mask[:, j], j]
        assert count[j] == len(a)
        if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
            assert np.isnan(rho[j]) and np.isnan(p_value[j])
            continue
        expected = scipy_stats.spearmanr(a, b)
        assert rho[j] == pytest.approx(expected.statistic, abs=1e-12)
        assert p_value[j] == pytest.approx(expected.pvalue, rel=1e-9, abs=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize(
    "law",
    [
        RawLaw(),
        PassivityLaw(),
        SaturationLaw(),
        L2Law(k=1.6, E_max=0.05, energy_rate="sampled"),
        L2Law(k=0.7),
    ],
    ids=lambda law: law.label,
)
def test_a_batchs_characteristics_are_each_runs_own(law):
    """The tally fed at every control step of a batch gives every run's single-log checks."""
    population = sample_population(
        4, 11, device=SCENARIO.device, duration=12.0, profile="approach_retreat"
    )
    tally = checks.CharacteristicsTally(SCENARIO.barriers, 4, law.k)
    batch = fly_population(
        SCENARIO,
        law,
        population,
        12.0,
        observe=lambda i, s: tally.add(s["p"], s["v"], s["x2d"], s["F"], s["F_ref"]),
    )
    many = tally.result()
    c3 = l2_holds(batch.margin, batch.bound)
    verdicts = {"C1": many.c1(), "C2": many.c2(), "C3": c3, "C4": many.c4(law.guaranteed, c3)}
    for i in range(4):
        run = fly_one(SCENARIO, law, population, i, 12.0)
        one = checks.check_all(run, law, SCENARIO.barriers)
        assert {name: bool(v[i]) for name, v in verdicts.items()} == {
            name: check.passed for name, check in one.items()
        }
        alone = checks.run_characteristics(run, SCENARIO.barriers, law.k)
        for spec in dataclasses.fields(alone):
            np.testing.assert_allclose(
                getattr(many, spec.name)[i], getattr(alone, spec.name)[0], rtol=1e-12, atol=0
            )
