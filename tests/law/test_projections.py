"""The passivity and finite-L2-gain projections and the energy tank."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import safeteleop as stp
from tests import reference_solvers
from tests.strategies import projection_cases, vectors

ratios = st.floats(0.0, 1.0)


def paper_v_dot(x2d, v, k_v, dt):
    """V̇ = k_v vᵀ v̇ with v̇ = u_ref = (x2d − v)/dt, derived directly."""
    return k_v * v @ ((x2d - v) / dt)


def sampled_rate(x2d, v, k_v, dt):
    """ΔV/dt for the deadbeat step v⁺ = x2d."""
    return (0.5 * k_v * x2d @ x2d - 0.5 * k_v * v @ v) / dt


def printed_l2_radius_sq(x2d, v, E, k, k_v, dt):
    """The paper's printed eq. (L2 gain sphere), with x2ᵀx2d and x2dᵀx2d swapped."""
    c = 2 * k * k_v / dt
    return (2 * k * E / dt + v @ x2d - c * x2d @ x2d + c * v @ v) / k**2


@pytest.mark.slow
@given(projection_cases(), ratios)
def test_passivity_matches_cvxpy(case, ratio):
    F_ref, x2d, v, k, dt = case
    k_v = ratio * dt / k
    F = stp.passivity_projection(F_ref, x2d, v, k, k_v, dt)
    expected = reference_solvers.passivity(F_ref, x2d, v, k, k_v, dt)
    scale = 1.0 + np.linalg.norm(F_ref) + np.linalg.norm(x2d) / k
    if not np.allclose(F, expected, rtol=0, atol=1e-6 * scale):
        # Near a degenerate ball the interior-point solver is less exact than the closed
        # form (a case found in CI: 6e-5 apart). Then ours must be what a projection is:
        # inside the ball, and no farther from F_ref than the solver's answer.
        centre = x2d / (2 * k)
        radius_sq = x2d @ x2d / (4 * k * k) - paper_v_dot(x2d, v, k_v, dt) / k
        assert (F - centre) @ (F - centre) <= radius_sq + 1e-9 * scale * scale
        assert np.linalg.norm(F - F_ref) <= np.linalg.norm(expected - F_ref) + 1e-9 * scale


@pytest.mark.slow
@given(projection_cases(), st.floats(0.0, 2.0), st.floats(0.0, 0.2))
def test_l2_paper_matches_cvxpy(case, ratio, E):
    F_ref, x2d, v, k, dt = case
    k_v = ratio * dt / k
    F, _ = stp.l2_projection(F_ref, x2d, v, E, k, k_v, dt, E_max=1.0)
    expected = reference_solvers.l2_tank(F_ref, x2d, v, E, k, k_v, dt, paper_v_dot(x2d, v, k_v, dt))
    scale = 1.0 + np.linalg.norm(F_ref)
    np.testing.assert_allclose(F, expected, atol=1e-6 * scale)


@pytest.mark.slow
@given(projection_cases(), ratios, st.floats(0.0, 0.2))
def test_l2_sampled_matches_cvxpy(case, ratio, E):
    F_ref, x2d, v, k, dt = case
    k_v = ratio * dt / k
    F, _ = stp.l2_projection(F_ref, x2d, v, E, k, k_v, dt, E_max=1.0, energy_rate="sampled")
    expected = reference_solvers.l2_tank(
        F_ref, x2d, v, E, k, k_v, dt, sampled_rate(x2d, v, k_v, dt)
    )
    scale = 1.0 + np.linalg.norm(F_ref)
    np.testing.assert_allclose(F, expected, atol=1e-6 * scale)


@given(projection_cases(), ratios)
def test_passivity_force_satisfies_strict_output_passivity(case, ratio):
    F_ref, x2d, v, k, dt = case
    k_v = ratio * dt / k
    F = stp.passivity_projection(F_ref, x2d, v, k, k_v, dt)
    slack = x2d @ F - paper_v_dot(x2d, v, k_v, dt) - k * F @ F
    scale = x2d @ x2d / k + abs(paper_v_dot(x2d, v, k_v, dt)) + k * F @ F + 1e-300
    assert slack >= -1e-9 * scale


@given(projection_cases(), ratios)
def test_passivity_keeps_feasible_reference(case, ratio):
    F_ref, x2d, v, k, dt = case
    k_v = ratio * dt / k
    if x2d @ F_ref - paper_v_dot(x2d, v, k_v, dt) - k * F_ref @ F_ref >= 0:
        np.testing.assert_allclose(
            stp.passivity_projection(F_ref, x2d, v, k, k_v, dt), F_ref, rtol=1e-12, atol=1e-12
        )


@given(
    projection_cases(),
    st.floats(0.0, 2.0),
    st.floats(0.0, 0.2),
    st.floats(0.0, 0.3),
    st.sampled_from(["paper", "sampled"]),
)
def test_l2_force_is_a_thresholding_that_satisfies_its_constraint(case, ratio, E, E_max, rate):
    F_ref, x2d, v, k, dt = case
    if rate == "sampled":
        ratio = min(ratio, 1.0)
    k_v = ratio * dt / k
    F, E_next = stp.l2_projection(F_ref, x2d, v, E, k, k_v, dt, E_max, energy_rate=rate)
    v_rate = paper_v_dot(x2d, v, k_v, dt) if rate == "paper" else sampled_rate(x2d, v, k_v, dt)
    supply = x2d @ x2d / (2 * k) - v_rate
    bound = 2 / k * (E / dt + supply)
    # The constraint of paper eq. (new form).
    assert F @ F <= bound * (1 + 1e-9) + 1e-12
    # Parallel to F_ref, same direction, no larger.
    assert np.linalg.norm(F) <= np.linalg.norm(F_ref) * (1 + 1e-12)
    cross = F_ref[0] * F[1] - F_ref[1] * F[0]
    assert abs(cross) <= 1e-9 * (1 + np.linalg.norm(F_ref) ** 2)
    assert F @ F_ref >= 0
    # Feasible reference passes unchanged.
    if F_ref @ F_ref <= bound:
        np.testing.assert_array_equal(F, F_ref)
    # The tank stays in [0, E_max] and follows E + dt·ε where that fits.
    assert 0.0 <= E_next <= E_max
    eps = supply - k / 2 * F @ F
    assert eps >= -E / dt - 1e-9 * (1 + abs(supply) + E / dt)
    assert E_next == pytest.approx(min(E_max, max(E + dt * eps, 0.0)), abs=1e-12)


@given(projection_cases(), st.floats(0.0, 2.0))
def test_paper_l2_ball_is_never_empty_in_its_range(case, ratio):
    # Feasibility condition of §III-D for the corrected form: r² >= 0 for 0 <= k k_v/dt <= 2.
    _, x2d, v, k, dt = case
    k_v = ratio * dt / k
    supply = x2d @ x2d / (2 * k) - paper_v_dot(x2d, v, k_v, dt)
    assert supply >= -1e-12 * (1 + x2d @ x2d + v @ v) / min(k, dt)


def test_printed_l2_sphere_is_a_misprint():
    # Flying at 1 m/s, commanding 2 m/s, k = 1, dt = 0.05, k_v = dt/(2k), empty tank.
    k, dt = 1.0, 0.05
    k_v = dt / (2 * k)
    x2d = np.array([0.0, 2.0])
    v = np.array([0.0, 1.0])
    # From the constraint ‖F‖² <= (2/k)(E/dt + ‖x2d‖²/(2k) − V̇), with V̇ = k_v vᵀ(x2d − v)/dt:
    derived_sq = 2 / k * (x2d @ x2d / (2 * k) - paper_v_dot(x2d, v, k_v, dt))
    assert derived_sq == pytest.approx(3.0)  # 4 − 2 + 1
    assert printed_l2_radius_sq(x2d, v, 0.0, k, k_v, dt) == pytest.approx(-1.0)  # 2 − 4 + 1
    F, _ = stp.l2_projection([0.0, -3.0], x2d, v, 0.0, k, k_v, dt, 0.0)
    np.testing.assert_allclose(F, [0.0, -np.sqrt(3.0)])


def test_printed_sphere_breaks_its_own_feasibility_condition():
    # At k k_v/dt = 0.5 (the paper's own choice) the printed radius² is negative
    # for v = 0, x2d != 0: the paper's condition 0 <= k k_v/dt <= 2 cannot hold for it.
    k, dt = 1.0, 0.05
    k_v = dt / (2 * k)
    assert printed_l2_radius_sq(np.array([1.0, 0.0]), np.zeros(2), 0.0, k, k_v, dt) < 0


def test_l2_force_is_zero_when_reference_is_zero_c1():
    rng = np.random.default_rng(1)
    for _ in range(100):
        F, _ = stp.l2_projection(
            np.zeros(2),
            rng.normal(size=2),
            rng.normal(size=2),
            rng.uniform(0, 0.1),
            1.0,
            0.025,
            0.05,
            0.05,
        )
        np.testing.assert_array_equal(F, [0.0, 0.0])


def test_l2_force_is_zero_when_stationary_with_empty_tank_c1():
    F, E_next = stp.l2_projection([0.0, -5.0], [0.0, 0.0], [0.0, 0.0], 0.0, 1.0, 0.025, 0.05, 0.05)
    np.testing.assert_array_equal(F, [0.0, 0.0])
    assert E_next == 0.0


def test_passivity_gives_force_without_reference_the_papers_drawback():
    # F_ref = 0 but the ball centred at x2d/(2k) excludes the origin: F != 0.
    x2d = np.array([0.0, 1.0])
    v = np.array([0.0, 0.5])  # accelerating: V̇ > 0, the ball shrinks off the origin
    F = stp.passivity_projection([0.0, 0.0], x2d, v, 1.0, 0.025, 0.05)
    assert np.linalg.norm(F) > 0.05
    F_l2, _ = stp.l2_projection([0.0, 0.0], x2d, v, 0.0, 1.0, 0.025, 0.05, 0.0)
    np.testing.assert_array_equal(F_l2, [0.0, 0.0])


@given(st.integers(1, 8), st.integers(0, 2**31 - 1), st.sampled_from(["paper", "sampled"]))
def test_batch_equals_per_sample(n, seed, rate):
    rng = np.random.default_rng(seed)
    F_ref, x2d, v = (rng.normal(size=(n, 3)) * 3 for _ in range(3))
    E = rng.uniform(0, 0.1, size=n)
    k = rng.uniform(0.2, 2.0, size=n)
    F, E_next = stp.l2_projection(F_ref, x2d, v, E, k, 0.5 * 0.05 / k, 0.05, 0.05, energy_rate=rate)
    P = stp.passivity_projection(F_ref, x2d, v, k, 0.5 * 0.05 / k, 0.05)
    for i in range(n):
        Fi, Ei = stp.l2_projection(
            F_ref[i], x2d[i], v[i], E[i], k[i], 0.5 * 0.05 / k[i], 0.05, 0.05, energy_rate=rate
        )
        np.testing.assert_allclose(F[i], Fi, rtol=1e-14, atol=1e-14)
        assert E_next[i] == pytest.approx(Ei, abs=1e-15)
        np.testing.assert_allclose(
            P[i],
            stp.passivity_projection(F_ref[i], x2d[i], v[i], k[i], 0.5 * 0.05 / k[i], 0.05),
            rtol=1e-14,
            atol=1e-14,
        )


BASE = {"F_ref": [0.0, 1.0], "x2d": [0.0, 1.0], "v": [0.0, 0.5]}


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"k": 0.0}, "k must be > 0"),
        ({"k": -1.0}, "k must be > 0"),
        ({"k": np.nan}, "k must be finite"),
        ({"dt": 0.0}, "dt must be > 0"),
        ({"k_v": -0.01}, "k_v must be >= 0"),
        ({"k_v": 0.06}, r"k\*k_v/dt must be in \[0, 1\]"),
        ({"F_ref": [0.0, np.nan]}, "F_ref must be finite"),
        ({"x2d": [0.0, 1.0, 2.0]}, "x2d must have last dimension 2"),
        ({"v": [[0.0, 1.0]] * 3, "F_ref": [[0.0, 1.0]] * 2}, "batch shapes do not broadcast"),
    ],
)
def test_passivity_rejects_bad_arguments(overrides, match):
    args = {**BASE, "k": 1.0, "k_v": 0.025, "dt": 0.05, **overrides}
    with pytest.raises(ValueError, match=match):
        stp.passivity_projection(**args)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"E": -0.1}, "E must be >= 0"),
        ({"E": np.inf}, "E must be finite"),
        ({"E_max": -1.0}, "E_max must be >= 0"),
        ({"k": 0.0}, "k must be > 0"),
        ({"dt": -1.0}, "dt must be > 0"),
        ({"k_v": -1.0}, "k_v must be >= 0"),
        ({"k_v": 0.11}, r"k\*k_v/dt must be in \[0, 2\]"),
        ({"k_v": 0.06, "energy_rate": "sampled"}, r"k\*k_v/dt must be in \[0, 1\]"),
        ({"energy_rate": "discrete"}, "energy_rate must be 'paper' or 'sampled'"),
        ({"v": [np.inf, 0.0]}, "v must be finite"),
    ],
)
def test_l2_rejects_bad_arguments(overrides, match):
    args = {**BASE, "E": 0.0, "k": 1.0, "k_v": 0.025, "dt": 0.05, "E_max": 0.05, **overrides}
    with pytest.raises(ValueError, match=match):
        stp.l2_projection(**args)


def test_ratio_limits_are_inclusive():
    stp.passivity_projection([0, 1], [0, 1], [0, 1], 1.0, 0.05, 0.05)
    stp.l2_projection([0, 1], [0, 1], [0, 1], 0.0, 1.0, 0.1, 0.05, 0.0)
    stp.l2_projection([0, 1], [0, 1], [0, 1], 0.0, 1.0, 0.05, 0.05, 0.0, energy_rate="sampled")


@given(vectors(2, 3.0), vectors(2, 3.0))
def test_sampled_rate_is_the_exact_step_change(x2d, v):
    # ΔV/dt − V̇ = (k_v/(2dt))‖x2d − v‖² >= 0: the paper's rate under-counts the step.
    k_v, dt = 0.025, 0.05
    paper = stp.storage_rate(x2d, v, k_v, dt)
    sampled = stp.storage_rate(x2d, v, k_v, dt, stp.EnergyRate.SAMPLED)
    assert sampled - paper == pytest.approx(k_v / (2 * dt) * np.sum((x2d - v) ** 2), abs=1e-12)
    assert sampled * dt == pytest.approx(stp.storage(x2d, k_v) - stp.storage(v, k_v), abs=1e-12)
