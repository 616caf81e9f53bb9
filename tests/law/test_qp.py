"""The compiled CBF-QP (Goldfarb–Idnani dual active set) against DAQP, the solver it spares.

Problems are built feasible by construction (a point ``x0`` and rows through or beyond
it), from 1-D to 3-D and up to 120 rows, at scales from 0.1 to 1e3; DAQP's answer
(:func:`safeteleop.law.cbf.filter.solve_qp_daqp`) is the reference, and the KKT conditions are
checked apart: ``u − u_ref = Aᵀλ`` with ``λ ≥ 0`` on the rows met with equality.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from safeteleop.law.cbf.filter import solve_qp_daqp as solve_qp
from safeteleop.law.kernels.qp import solve


def feasible_problem(seed, m, nb, scale, through):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(nb, m))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    A *= rng.uniform(0.5, 2.0, size=(nb, 1))  # rows of any length, as barrier rows are not
    x0 = rng.normal(size=m) * scale
    slack = rng.exponential(scale, size=nb)
    slack[: min(through, nb)] = 0.0  # a few rows through x0
    b = A @ x0 - slack
    u_ref = x0 + rng.normal(size=m) * 3.0 * scale
    return u_ref, A, b


@settings(max_examples=400, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(1, 3),
    st.integers(1, 120),
    st.sampled_from([0.1, 1.0, 30.0, 1e3]),
    st.integers(0, 1),
)
def test_the_compiled_qp_is_daqps_optimum(seed, m, nb, scale, through):
    u_ref, A, b = feasible_problem(seed, m, nb, scale, through)
    got = solve(u_ref, A, b)
    assert got is not None, "a generic feasible problem must be solved in compiled code"
    want = solve_qp(u_ref, A, b)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * (1.0 + np.abs(want).max()))
    slack = A @ got - b
    assert np.all(slack >= -1e-10 * (1.0 + np.abs(b)))
    tight = np.abs(slack) <= 1e-8 * (1.0 + np.abs(b))
    if tight.any():  # stationarity with non-negative multipliers on the tight rows
        _, residual = nnls(A[tight].T, got - u_ref)
        assert residual <= 1e-7 * (1.0 + np.linalg.norm(got - u_ref))
    else:
        np.testing.assert_allclose(got, u_ref, rtol=0, atol=1e-12 * (1.0 + np.abs(u_ref).max()))


@pytest.mark.parametrize("m", [1, 2, 3])
def test_conflicting_rows_are_left_to_the_least_violation_path(m):
    rng = np.random.default_rng(m)
    for _ in range(200):
        a = rng.normal(size=m)
        a /= np.linalg.norm(a)
        others = rng.normal(size=(4, m))
        A = np.vstack([a, -a, others])  # facing walls closer than their sum of bounds
        b = np.concatenate([[1.0, 1.0], -10.0 - np.abs(others @ np.zeros(m))])
        assert solve(rng.normal(size=m), A, b) is None


def test_a_satisfied_reference_is_returned_as_it_is():
    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    u_ref = np.array([0.3, -0.2])
    assert np.array_equal(solve(u_ref, A, np.array([0.0, -1.0])), u_ref)


def test_a_corner_is_the_intersection_of_its_two_rows():
    # Floor y >= 0 and wall x <= 1 (as -x >= -1): from (3, -2) the optimum is the corner.
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    np.testing.assert_allclose(solve(np.array([3.0, -2.0]), A, np.array([0.0, -1.0])), [1.0, 0.0])
    # A zero row is no constraint the solver may read: left to DAQP's path.
    assert solve(np.array([3.0, -2.0]), np.zeros((1, 2)), np.array([1.0])) is None


@settings(max_examples=300, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.integers(2, 3),
    st.sampled_from([1e-12, 1e-9, 1e-6, 1e-3]),
)
def test_nearly_dependent_rows_get_daqps_optimum_or_daqp(seed, m, closeness):
    # A row that is almost a combination of others (spheres that nearly touch, a wall
    # through a centre): the step out of their span is all round-off or nearly so.
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(m - 1, m))
    mix = rng.uniform(0.1, 2.0, size=(4, m - 1))
    near = mix @ base + closeness * rng.normal(size=(4, m))
    A = np.vstack([base, near, rng.normal(size=(3, m))])
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    x0 = rng.normal(size=m)
    b = A @ x0 - np.where(rng.random(len(A)) < 0.5, 0.0, rng.exponential(size=len(A)))
    u_ref = x0 + rng.normal(size=m) * 10.0
    got = solve(u_ref, A, b)
    if got is None:
        return  # left to DAQP's path: the generators' result is then DAQP's by definition
    want = solve_qp(u_ref, A, b)
    objective = np.sum((got - u_ref) ** 2)
    assert np.all(A @ got - b >= -1e-10 * (1.0 + np.abs(b)))
    assert objective <= np.sum((want - u_ref) ** 2) * (1 + 1e-9) + 1e-9
