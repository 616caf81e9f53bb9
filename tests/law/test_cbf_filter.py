"""The CBF filter (safe_acceleration) and the reference force."""

import numpy as np
import pytest
from hypothesis import assume, given, reject
from hypothesis import strategies as st
from scipy.optimize import nnls

import safeteleop as stp
from safeteleop.law.cbf.filter import constraint_rows
from tests import reference_solvers
from tests.strategies import barrier_sets, states, vectors

WALL = stp.HalfSpace((0.0, -1.0), 4.0)


def clear_of_centres(p, barriers, margin=0.05):
    for b in barriers:
        if isinstance(b, stp.Sphere) and np.linalg.norm(p - b.center) < margin:
            return False
        if isinstance(b, stp.VerticalCylinder) and np.linalg.norm(p[:2] - b.center_xy) < margin:
            return False
    return True


def reference_or_reject(p, v, u_ref, barriers, K):
    """The CVXPY solution; hypothesis rejects instances it cannot solve accurately."""
    try:
        return reference_solvers.cbf_qp(p, v, u_ref, barriers, K)
    except reference_solvers.InaccurateReference:
        reject()


def residuals(p, v, u, barriers, K):
    """Left-hand side of every CBF constraint, from the barrier's own derivatives."""
    return np.array(
        [
            b.gradient(p) @ u + b.curvature(p, v) + K[0] * b.value(p) + K[1] * b.gradient(p) @ v
            for b in barriers
        ]
    )


def test_paper_wall_closed_form():
    # h = 1, ḣ = −1: the constraint is −u_y + k0·1 − k1·1 ≥ 0, i.e. u_y ≤ −1.
    u = stp.safe_acceleration([0.0, 3.0], [0.0, 1.0], [2.0, 10.0], WALL)
    np.testing.assert_allclose(u, [2.0, -1.0])
    F_ref = stp.reference_force([0.0, 3.0], [0.0, 1.0], [0.0, 1.5], WALL, 0.05)
    np.testing.assert_allclose(F_ref, [0.0, -11.0])


@pytest.mark.slow
@given(barrier_sets(m=2, max_size=1), states(m=2), st.floats(0.2, 3.0), st.floats(0.2, 3.0))
def test_one_barrier_matches_cvxpy(barriers, state, k0, k1):
    p, v, u_ref = state
    assume(clear_of_centres(p, barriers))
    u = stp.safe_acceleration(p, v, u_ref * 10, barriers, K=(k0, k1))
    expected = reference_or_reject(p, v, u_ref * 10, barriers, (k0, k1))
    np.testing.assert_allclose(u, expected, atol=1e-6, rtol=1e-7)


@pytest.mark.slow
@given(barrier_sets(m=3, max_size=5), states(m=3))
def test_several_barriers_match_cvxpy(barriers, state):
    p, v, u_ref = state
    assume(clear_of_centres(p, barriers))
    expected = reference_or_reject(p, v, u_ref * 10, barriers, (1.0, 2.0))
    u = stp.safe_acceleration(p, v, u_ref * 10, barriers)
    lhs = residuals(p, v, u, barriers, (1.0, 2.0))
    scale = 1.0 + np.abs(lhs - np.array([b.gradient(p) @ u for b in barriers]))
    if expected is None and np.all(lhs >= -1e-9 * scale):
        # OSQP called it infeasible, yet u meets every row: feasible rows whose optimum
        # lies beyond OSQP's tolerances (nearly facing rows; |u| ~ 1e5). u must then be
        # the optimum: stationary, u − u_ref a non-negative sum of the tight rows.
        tight = lhs <= 1e-7 * scale
        A = np.array([b.gradient(p) for b in barriers])[tight]
        _, residual = nnls(A.T, u - u_ref * 10)
        assert residual <= 1e-7 * (1.0 + np.linalg.norm(u - u_ref * 10))
    elif expected is None:  # conflicting constraints: least-violation solution
        expected, _ = reference_solvers.least_violation(p, v, u_ref * 10, barriers, (1.0, 2.0))
        np.testing.assert_allclose(u, expected, atol=1e-4, rtol=1e-5)
    else:
        np.testing.assert_allclose(u, expected, atol=1e-6, rtol=1e-7)


@pytest.mark.slow
@given(barrier_sets(m=3, max_size=6), states(m=3), st.floats(0.2, 3.0), st.floats(0.2, 3.0))
def test_u_cbf_satisfies_every_constraint_when_feasible(barriers, state, k0, k1):
    p, v, u_ref = state
    assume(clear_of_centres(p, barriers))
    _, b = constraint_rows(p, v, barriers, k0, k1)
    u = stp.safe_acceleration(p, v, u_ref * 10, barriers, K=(k0, k1))
    assert np.all(np.isfinite(u))
    if reference_or_reject(p, v, u_ref * 10, barriers, (k0, k1)) is not None:
        scale = 1.0 + np.abs(b)
        assert np.all(residuals(p, v, u, barriers, (k0, k1)) >= -1e-9 * scale)


@given(barrier_sets(m=2, max_size=4), states(m=2))
def test_u_ref_is_kept_when_it_is_safe(barriers, state):
    p, v, u_ref = state
    assume(clear_of_centres(p, barriers))
    if np.all(residuals(p, v, u_ref, barriers, (1.0, 2.0)) >= 0):
        np.testing.assert_array_equal(stp.safe_acceleration(p, v, u_ref, barriers), u_ref)


def test_conflicting_walls_give_least_violation_not_nan():
    # Two half-spaces that do not overlap (an empty safe set): u_y <= -6.1 and u_y >= -5.9.
    walls = [stp.HalfSpace((0.0, -1.0), -0.1), stp.HalfSpace((0.0, 1.0), -0.1)]
    p = np.array([0.0, 0.0])
    v = np.array([0.0, 3.0])
    u_ref = np.array([1.0, 5.0])
    assert reference_solvers.cbf_qp(p, v, u_ref, walls, (1.0, 2.0)) is None
    u = stp.safe_acceleration(p, v, u_ref, walls)
    expected, violation = reference_solvers.least_violation(p, v, u_ref, walls, (1.0, 2.0))
    np.testing.assert_allclose(u, expected, atol=1e-6)
    # Least violation splits the conflict evenly; the free axis keeps u_ref.
    np.testing.assert_allclose(u, [1.0, -6.0], atol=1e-6)
    assert violation == pytest.approx(0.02, rel=1e-6)


@given(st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_batch_equals_per_sample(n, seed):
    rng = np.random.default_rng(seed)
    barriers = [WALL, stp.Sphere((1.0, 2.0), 0.5), stp.VerticalCylinder((-1.0, 3.0), 0.3)]
    P = rng.uniform(-2, 3.5, size=(n, 2))
    V = rng.normal(size=(n, 2))
    X = rng.normal(size=(n, 2))
    batch = stp.reference_force(P, V, X, barriers, 0.05)
    for i in range(n):
        np.testing.assert_allclose(
            batch[i], stp.reference_force(P[i], V[i], X[i], barriers, 0.05), atol=1e-12
        )


def test_reference_force_is_zero_when_the_command_is_safe():
    # Far from the wall, flying towards it slowly.
    np.testing.assert_array_equal(
        stp.reference_force([0.0, 0.0], [0.0, 0.5], [0.0, 0.5], WALL, 0.05), [0.0, 0.0]
    )


@given(vectors(2, 3.0), st.floats(0.5, 3.9))
def test_no_force_when_moving_away_from_the_wall(x2d, y):
    # C2 at the kernel level: commanded and actual motion away from (or along) the wall.
    x2d = np.array([x2d[0], -abs(x2d[1])])
    v = x2d * 0.5
    F_ref = stp.reference_force([0.0, y], v, x2d, WALL, 0.05)
    np.testing.assert_array_equal(F_ref, [0.0, 0.0])


@given(st.floats(0.1, 3.0), st.floats(0.1, 3.0), st.floats(0.0, 2.0))
def test_force_grows_with_closeness_and_approach_speed(gap, speed, extra):
    # C2 in steady flight towards the wall (v = x2d, the deadbeat loop's state):
    # closer or faster, larger |F_ref|.
    def force(distance, approach):
        velocity = np.array([0.0, approach])
        return np.linalg.norm(
            stp.reference_force([0.0, 4.0 - distance], velocity, velocity, WALL, 0.05)
        )

    near = force(gap, speed)
    assert force(gap / (1.0 + extra), speed) >= near - 1e-12
    assert force(gap, speed + extra) >= near - 1e-12
    if near > 0.0 and extra > 1e-6:
        assert force(gap, speed + extra) > near


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: stp.safe_acceleration([0, np.nan], [0, 0], [0, 0], WALL), "p must be finite"),
        (lambda: stp.safe_acceleration([0, 0], [0, np.inf], [0, 0], WALL), "v must be finite"),
        (
            lambda: stp.safe_acceleration([0, 0], [0, 0], [0, 0, 0], WALL),
            "u_ref must have last dimension 2",
        ),
        (
            lambda: stp.safe_acceleration([0, 0], [0, 0], [0, 0], WALL, K=(0.0, 1.0)),
            "K must have both entries finite and > 0",
        ),
        (
            lambda: stp.safe_acceleration([0, 0], [0, 0], [0, 0], WALL, K=(1.0, -1.0)),
            "K must have both entries",
        ),
        (lambda: stp.safe_acceleration([0, 0], [0, 0], [0, 0], WALL, K=(1.0,)), "K must be a pair"),
        (lambda: stp.safe_acceleration(0.0, [0, 0], [0, 0], WALL), "p must be a vector"),
        (
            lambda: stp.safe_acceleration([[0, 0]] * 2, [[0, 0]] * 3, [0, 0], WALL),
            "batch shapes do not broadcast",
        ),
        (
            lambda: stp.safe_acceleration([0, 0], [0, 0], [0, 0], "wall"),
            "barriers must be a barrier",
        ),
        (lambda: stp.reference_force([0, 0], [0, 0], [0, 0], WALL, 0.0), "dt must be > 0"),
        (lambda: stp.reference_force([0, 0], [0, 0], [0, 0], WALL, -0.05), "dt must be > 0"),
        (
            lambda: stp.reference_force([0, 0], [0, 0], [0, np.nan], WALL, 0.05),
            "x2d must be finite",
        ),
        (
            lambda: stp.reference_force([1, 1], [0, 0], [0, 0], stp.Sphere((1, 1), 0.5), 0.05),
            "centre",
        ),
    ],
)
def test_bad_arguments_are_rejected(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_a_near_degenerate_conflict_that_stalls_daqp_still_gets_a_finite_answer():
    # Found by hypothesis: DAQP stops with exit flag 4 in a proximal iteration here.
    from safeteleop.law.cbf.filter import solve_qp

    A = np.array(
        [
            [1.0, 0.0, 0.0],
            [-0.27293915, 0.96202818, 0.00245099],
            [0.02327054, 0.9997292, 0.0],
            [-0.70710678, -0.70710678, 0.0],
        ]
    )
    b = np.array([-2.84979889, -5.57445265, -6.87514477, 7.2352761])
    u_ref = np.array([-56.79212442, -32.6587718, -0.38834829])
    u = solve_qp(u_ref, A, b)
    assert np.all(np.isfinite(u))
    violation = np.sum(np.maximum(b - A @ u, 0.0) ** 2)
    assert violation <= np.sum(np.maximum(b - A @ u_ref, 0.0) ** 2)
