"""Hypothesis strategies shared by the tests."""

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import safeteleop as stp

finite = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


def vectors(m: int, bound: float = 5.0):
    return hnp.arrays(np.float64, (m,), elements=st.floats(-bound, bound, allow_nan=False))


@st.composite
def states(draw, m: int = 2, bound: float = 5.0):
    """(p, v, x2d) with every entry in [-bound, bound]."""
    return tuple(draw(vectors(m, bound)) for _ in range(3))


@st.composite
def unit_vectors(draw, m: int):
    x = draw(vectors(m, 1.0))
    norm = np.linalg.norm(x)
    if norm < 1e-3:
        x = np.eye(m)[0]
        norm = 1.0
    return x / norm


@st.composite
def barrier_sets(draw, m: int = 2, max_size: int = 4):
    """A list of random half-spaces, spheres and vertical cylinders in dimension m."""
    size = draw(st.integers(1, max_size))
    items = []
    for _ in range(size):
        kind = draw(st.sampled_from(["half", "sphere", "cylinder"]))
        if kind == "half":
            items.append(stp.HalfSpace(draw(unit_vectors(m)), draw(st.floats(-1.0, 6.0))))
        elif kind == "sphere":
            items.append(stp.Sphere(draw(vectors(m, 6.0)), draw(st.floats(0.1, 2.0))))
        else:
            items.append(stp.VerticalCylinder(draw(vectors(2, 6.0)), draw(st.floats(0.1, 2.0))))
    return items


@st.composite
def projection_cases(draw, m: int = 2):
    """(F_ref, x2d, v, k, dt) with k*k_v/dt = ratio drawn later by the test."""
    F_ref = draw(vectors(m, 20.0))
    x2d = draw(vectors(m, 3.0))
    v = draw(vectors(m, 3.0))
    k = draw(st.floats(0.1, 3.0))
    dt = draw(st.floats(0.001, 0.2))
    return F_ref, x2d, v, k, dt
