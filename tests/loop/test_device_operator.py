"""The device model, the simulated operator and the double-integrator plant."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate

from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.operator import IntentionPlan, OperatorModel, SimulatedOperator
from safeteleop.loop.plants import NEGLIGIBLE, DoubleIntegrator, settled
from safeteleop.validation import finite_rows
from tests.strategies import vectors

TOUCH = DeviceProfile()


def test_paper_gain_and_dead_zone():
    # 0.2 (m/s)/cm beyond a 1 cm radial dead-zone.
    np.testing.assert_allclose(TOUCH.commanded_velocity([0.0, 0.05]), [0.0, 0.8])
    np.testing.assert_array_equal(TOUCH.commanded_velocity([0.006, 0.008]), [0.0, 0.0])
    np.testing.assert_allclose(TOUCH.commanded_velocity([0.03, 0.04]), [0.48, 0.64])


@given(vectors(2, 0.1), vectors(2, 0.1))
def test_dead_zone_map_adds_no_gain(d1, d2):
    # The radial shrinkage is 1-Lipschitz: ‖x(d1) − x(d2)‖ ≤ G ‖d1 − d2‖.
    gap = np.linalg.norm(TOUCH.commanded_velocity(d1) - TOUCH.commanded_velocity(d2))
    assert gap <= TOUCH.velocity_gain * np.linalg.norm(d1 - d2) * (1 + 1e-12) + 1e-15


@given(vectors(3, 0.35))  # commands within the Touch's reach on every axis
def test_displacement_for_inverts_the_map(x2d):
    d = TOUCH.displacement_for(x2d)
    assert np.all(np.abs(d) <= TOUCH.workspace(3))
    np.testing.assert_allclose(TOUCH.commanded_velocity(d), x2d, atol=1e-12)


@given(vectors(2, 50.0))
def test_device_force_is_scaled_and_clamped(F):
    force = TOUCH.device_force(F)
    assert np.linalg.norm(force) <= TOUCH.peak_force_n * (1 + 1e-12)
    scaled = TOUCH.force_scale * F
    if np.linalg.norm(scaled) <= TOUCH.peak_force_n:
        np.testing.assert_allclose(force, scaled)
    else:
        np.testing.assert_allclose(force, scaled / np.linalg.norm(scaled) * 3.3)


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"velocity_gain": 0.0}, "velocity_gain must be > 0"),
        ({"force_scale": -1.0}, "force_scale must be > 0"),
        ({"peak_force_n": np.nan}, "peak_force_n must be finite"),
        ({"dead_zone_m": -0.01}, "dead_zone_m must be >= 0"),
        ({"workspace_half_m": (0.005, 0.08)}, "larger than dead_zone_m"),
    ],
)
def test_bad_device_profiles_are_rejected(fields, match):
    with pytest.raises(ValueError, match=match):
        DeviceProfile(**fields)


def constant_plan(m=1, value=0.0):
    return IntentionPlan([0.0, 100.0], [[value] * m, [value] * m])


def test_passive_hand_settles_at_force_over_stiffness():
    model = OperatorModel(reaction_gain_m_per_n=0.0)
    operator = SimulatedOperator(model, constant_plan(2), DeviceProfile())
    for _ in range(3000):
        d = operator.step(np.array([0.0, 1.35]))
    np.testing.assert_allclose(d, [0.0, 1.35 / 135.0], atol=1e-9)


@pytest.mark.slow
def test_hand_matches_an_ode_solver():
    model = OperatorModel(reaction_gain_m_per_n=0.0)
    operator = SimulatedOperator(model, constant_plan(1), DeviceProfile())
    force = lambda t: 0.8 * np.sin(9.0 * t) + 0.3  # noqa: E731
    M, B, K = model.mass_kg, model.damping_ns_per_m, model.stiffness_n_per_m
    ticks = 1500
    times = (np.arange(ticks) + 1) * 1e-3
    simulated = []
    for i in range(ticks):
        # The operator holds the force over each tick (zero-order hold at the tick start).
        simulated.append(operator.step(np.array([force(i * 1e-3)]))[0])

    def held(t, z):
        f = force(np.floor(t / 1e-3 + 1e-9) * 1e-3)
        return [z[1], (f - B * z[1] - K * z[0]) / M]

    solution = integrate.solve_ivp(
        held, (0, ticks * 1e-3), [0.0, 0.0], t_eval=times, rtol=1e-10, atol=1e-12, max_step=1e-4
    )
    np.testing.assert_allclose(simulated, solution.y[0], atol=1e-7)


def test_voluntary_reaction_starts_after_the_reaction_time():
    plan = constant_plan(1)
    passive = SimulatedOperator(OperatorModel(reaction_gain_m_per_n=0.0), plan, TOUCH)
    reactive = SimulatedOperator(
        OperatorModel(reaction_gain_m_per_n=0.05, reaction_delay_s=0.2), plan, TOUCH
    )
    gaps = []
    for _ in range(400):
        f = np.array([-1.0])
        gaps.append(reactive.step(f)[0] - passive.step(f)[0])
    gaps = np.abs(gaps)
    assert np.max(gaps[:199]) == 0.0  # nothing voluntary before τ
    assert gaps[-1] > 0.01  # then the intention moves by G_v·f = 5 cm


def test_workspace_stops_the_stylus():
    operator = SimulatedOperator(OperatorModel(), constant_plan(2), TOUCH)
    for _ in range(2000):
        d = operator.step(np.array([0.0, 30.0]))
    assert d[1] == pytest.approx(TOUCH.workspace(2)[1])


@pytest.mark.parametrize("delay", [0.0, 0.2])
def test_gamma_h_matches_measured_sinusoid_gains(delay):
    # Without dead-zone or end stops the operator is linear: the worst measured gain
    # over sinusoids approaches γ_h from below.
    device = DeviceProfile(dead_zone_m=0.0, workspace_half_m=(10.0, 10.0))
    model = OperatorModel(reaction_gain_m_per_n=0.05, reaction_delay_s=delay)
    gamma = model.l2_gain(device)
    omega_grid = np.linspace(0.5, 40.0, 80)
    peak_omega = omega_grid[np.argmax(model.frequency_response(omega_grid))]
    measured = []
    for omega in (0.3 * peak_omega, peak_omega, 2.0 * peak_omega):
        operator = SimulatedOperator(model, constant_plan(1), device)
        t = np.arange(20000) * 1e-3
        out = np.array([operator.step(np.array([np.sin(omega * ti)]))[0] for ti in t])
        x2d = device.velocity_gain * out[10000:]  # after the transient
        measured.append((x2d.max() - x2d.min()) / 2.0)
    assert max(measured) <= gamma * 1.01
    assert max(measured) >= gamma * 0.95


def test_double_integrator_is_exact_under_constant_acceleration():
    plant = DoubleIntegrator(2)
    plant.reset([1.0, 2.0], [0.5, -1.0])
    for _ in range(100):
        plant.step(np.array([0.2, 0.4]), 0.01)
    t = 1.0
    np.testing.assert_allclose(
        plant.position, [1 + 0.5 * t + 0.1 * t**2, 2 - t + 0.2 * t**2], atol=1e-12
    )
    np.testing.assert_allclose(plant.velocity, [0.5 + 0.2, -1.0 + 0.4], atol=1e-12)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_settled_zeroes_only_the_negligible(x):
    out = float(settled(x))
    if np.isnan(x):
        assert np.isnan(out)
    elif abs(x) < NEGLIGIBLE:
        assert out == 0.0
    else:
        assert out == x
    np.testing.assert_array_equal(settled(np.array([x, 1.0])), [out, 1.0])


def test_a_velocity_that_converges_to_zero_never_goes_subnormal():
    # u = (0 − v)/dt held over 50 ticks leaves a round-off residue each period, which
    # decays into subnormal numbers (5x slower arithmetic) unless it is settled to 0.
    plant = DoubleIntegrator(3)
    plant.reset([0.0, 0.0, 0.0], [0.3, -0.7, 1e-3])
    speeds = []
    for _ in range(400):
        u = (0.0 - plant.velocity) / 0.05
        for _ in range(50):
            plant.step(u, 0.001)
        speeds.append(plant.velocity.copy())
    speeds = np.abs(np.array(speeds))
    assert not np.any((speeds > 0) & (speeds < np.finfo(float).tiny))
    np.testing.assert_array_equal(speeds[-1], 0.0)


@given(st.integers(1, 3), st.integers(1, 3), st.integers(0, 2**31 - 1))
def test_finite_rows_matches_numpy(m, count, seed):
    rng = np.random.default_rng(seed)
    arrays = [rng.normal(size=(17, m)) for _ in range(count)]
    for array in arrays:
        array[rng.random(array.shape) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
    expected = np.logical_and.reduce([np.isfinite(a).all(axis=1) for a in arrays])
    np.testing.assert_array_equal(finite_rows(*arrays), expected)


@given(st.floats(0.0, 3.0))
def test_plan_holds_outside_its_keyframes(t):
    plan = IntentionPlan([1.0, 2.0], [[0.0, 0.0], [0.0, 0.05]])
    d = plan(t)
    assert 0.0 <= d[1] <= 0.05 + 1e-15  # shape-preserving: no overshoot
    if t >= 2.0:
        assert d[1] == pytest.approx(0.05)
