"""Barrier values, gradients and Hessians against independent derivations."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import safeteleop as stp
from safeteleop.law.cbf.barriers import as_barriers, pack
from tests.strategies import barrier_sets, vectors


def numeric_gradient(barrier, p, eps=1e-6):
    grad = np.zeros_like(p)
    for j in range(p.size):
        step = np.zeros_like(p)
        step[j] = eps
        grad[j] = (barrier.value(p + step) - barrier.value(p - step)) / (2 * eps)
    return grad


def numeric_hessian(barrier, p, eps=1e-5):
    hess = np.zeros((p.size, p.size))
    for j in range(p.size):
        step = np.zeros_like(p)
        step[j] = eps
        hess[:, j] = (barrier.gradient(p + step) - barrier.gradient(p - step)) / (2 * eps)
    return hess


def test_paper_wall_is_the_line_y_equals_4():
    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    assert wall.value([0.0, 0.0]) == 4.0
    assert wall.value([10.0, 4.0]) == 0.0
    assert wall.value([0.0, 5.0]) == -1.0


def test_sphere_is_a_signed_distance():
    ball = stp.Sphere((1.0, 2.0, 3.0), 0.5)
    assert ball.value([1.0, 2.0, 4.5]) == pytest.approx(1.0)
    assert ball.value([1.0, 2.25, 3.0]) == pytest.approx(-0.25)
    np.testing.assert_allclose(ball.gradient([4.0, 2.0, 3.0]), [1.0, 0.0, 0.0])


def test_cylinder_ignores_height():
    pole = stp.VerticalCylinder((1.0, 1.0), 0.5)
    assert pole.value([1.0, 3.0, -7.0]) == pytest.approx(1.5)
    assert pole.value([1.0, 3.0, 100.0]) == pytest.approx(1.5)
    np.testing.assert_allclose(pole.gradient([1.0, 3.0, 2.0]), [0.0, 1.0, 0.0])


@given(barrier_sets(m=3, max_size=1), vectors(3, 8.0), vectors(3, 3.0))
def test_derivatives_match_finite_differences(barriers, p, v):
    (barrier,) = barriers
    if isinstance(barrier, stp.Sphere):
        distance = np.linalg.norm(p - barrier.center)
    elif isinstance(barrier, stp.VerticalCylinder):
        distance = np.linalg.norm(p[:2] - barrier.center_xy)
    else:
        distance = np.inf
    if distance < 0.05:
        return
    np.testing.assert_allclose(barrier.gradient(p), numeric_gradient(barrier, p), atol=1e-6)
    hessian = barrier.hessian(p)
    np.testing.assert_allclose(
        hessian,
        numeric_hessian(barrier, p),
        atol=2e-4 / distance**2 if np.isfinite(distance) else 1e-9,
    )
    assert barrier.curvature(p, v) == pytest.approx(v @ hessian @ v, abs=1e-9)


@given(barrier_sets(m=2, max_size=1), st.integers(1, 5))
def test_batch_equals_per_sample(barriers, n):
    (barrier,) = barriers
    rng = np.random.default_rng(n)
    P = rng.uniform(-8, 8, size=(n, 2)) + 10.0  # away from centres drawn in [-6, 6]
    V = rng.normal(size=(n, 2))
    batch = barrier.curvature(P, V)
    for i in range(n):
        assert barrier.value(P)[i] == pytest.approx(barrier.value(P[i]))
        np.testing.assert_allclose(barrier.gradient(P)[i], barrier.gradient(P[i]))
        assert batch[i] == pytest.approx(barrier.curvature(P[i], V[i]))


def test_round_shapes_raise_at_their_centre():
    with pytest.raises(ValueError, match="centre"):
        stp.Sphere((1.0, 2.0), 1.0).gradient([1.0, 2.0])
    with pytest.raises(ValueError, match="axis"):
        stp.VerticalCylinder((1.0, 2.0), 1.0).hessian([1.0, 2.0, 5.0])
    # A batch with one bad sample raises too.
    with pytest.raises(ValueError, match="centre"):
        stp.Sphere((0.0, 0.0), 1.0).curvature([[1.0, 0.0], [0.0, 0.0]], [[1.0, 0.0]] * 2)


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: stp.HalfSpace((0.0, 0.0), 1.0), "normal must not be the zero vector"),
        (lambda: stp.HalfSpace((0.0, np.nan), 1.0), "normal must be finite"),
        (lambda: stp.HalfSpace([[0.0, 1.0]], 1.0), "normal must be a single vector"),
        (lambda: stp.HalfSpace((0.0, 1.0), np.inf), "offset must be finite"),
        (lambda: stp.Sphere((0.0, 0.0), 0.0), "radius must be > 0"),
        (lambda: stp.Sphere((0.0, 0.0), -1.0), "radius must be > 0"),
        (lambda: stp.Sphere((np.inf, 0.0), 1.0), "center must be finite"),
        (
            lambda: stp.VerticalCylinder((0.0, 0.0, 0.0), 1.0),
            "center_xy must have last dimension 2",
        ),
        (lambda: stp.VerticalCylinder((0.0, 0.0), np.nan), "radius must be finite"),
        (lambda: as_barriers([]), "at least one barrier"),
        (
            lambda: as_barriers([stp.HalfSpace((0, 1), 0), "wall"]),
            r"barriers\[1\] must be a barrier",
        ),
        (
            lambda: as_barriers([stp.HalfSpace((0, 1), 0), stp.Sphere((0, 0, 0), 1)]),
            "share one position dimension",
        ),
    ],
)
def test_bad_barriers_are_rejected(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_wrong_dimension_query_is_rejected():
    with pytest.raises(ValueError, match="p must have last dimension 2"):
        stp.HalfSpace((0.0, 1.0), 0.0).value([1.0, 2.0, 3.0])


def test_pack_keeps_every_parameter():
    items = [
        stp.HalfSpace((0, -1, 0), 4),
        stp.Sphere((1, 2, 3), 0.5),
        stp.VerticalCylinder((4, 5), 0.25),
    ]
    packed = pack(items, 3)
    np.testing.assert_array_equal(packed.kinds, [0, 1, 2])
    np.testing.assert_array_equal(packed.vectors, [[0, -1, 0], [1, 2, 3], [4, 5, 0]])
    np.testing.assert_array_equal(packed.scalars, [4, 0.5, 0.25])


@given(barrier_sets(m=3, max_size=1), vectors(3, 8.0), st.floats(0.0, 2.0))
def test_growing_by_the_airframe_subtracts_its_radius_from_the_signed_distance(barriers, p, margin):
    """h ≥ 0 of the grown barrier: the centre is at least ``margin`` clear of the shape."""
    from safeteleop.law.cbf.barriers import inflate

    (barrier,) = barriers
    (grown,) = inflate(barriers, margin)
    assert type(grown) is type(barrier)
    assert grown.value(p) == pytest.approx(barrier.value(p) - margin, abs=1e-9)
    if abs(barrier.value(p) + getattr(barrier, "radius", 0.0)) > 1e-6:  # off a centre
        np.testing.assert_allclose(grown.gradient(p), barrier.gradient(p), atol=1e-12)
    assert inflate(barriers, 0.0) == tuple(barriers)
    assert barrier.value(p) == pytest.approx(grown.value(p) + margin)  # the original kept


def test_growing_refuses_a_bad_margin_and_a_shape_it_cannot_grow():
    from safeteleop.law.cbf.barriers import inflate

    wall = stp.HalfSpace((0.0, -1.0), 4.0)
    for margin in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="margin"):
            inflate([wall], margin)

    class Custom:
        dim = 2

    with pytest.raises(ValueError, match=r"barriers\[1\] \(Custom\) cannot be grown"):
        inflate([wall, Custom()], 0.2)
