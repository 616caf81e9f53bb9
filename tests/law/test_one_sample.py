"""The one-sample paths: the public kernels and the generators on vectors ``(m,)``.

A 1-D call takes a compiled path (cheap checks, one compiled call); a batch of one
``(1, m)`` takes the general path. Both must give the same numbers, the same errors and
the same generator state, for every law, dimension, rate and obstacle kind.
"""

import logging
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safeteleop as stp
from safeteleop.law.baselines import PassivityTankGenerator, SaturationGenerator
from safeteleop.law.kernels import one_sample
from tests.strategies import barrier_sets, states

CLOSE = {"rtol": 1e-11, "atol": 1e-11}


def batch_of_one(function, *arrays, **keywords):
    """``function`` on ``(1, m)`` arrays (the general path), its vectors back as ``(m,)``."""
    out = function(*(np.asarray(a)[None] for a in arrays), **keywords)
    if isinstance(out, tuple):
        return tuple(np.asarray(x)[0] for x in out)
    return np.asarray(out)[0]


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(
    m=st.sampled_from([2, 3]),
    data=st.data(),
    k0=st.floats(0.1, 5.0),
    k1=st.floats(0.1, 5.0),
    dt=st.floats(0.001, 0.2),
)
def test_reference_force_and_filter_of_one_sample_equal_the_general_path(m, data, k0, k1, dt):
    barriers = data.draw(barrier_sets(m))
    p, v, x2d = data.draw(states(m))
    u_ref = (x2d - v) / dt
    try:
        general = batch_of_one(stp.reference_force, p, v, x2d, barriers=barriers, dt=dt, K=(k0, k1))
    except ValueError as error:  # at a round shape's centre: the same error
        with pytest.raises(ValueError, match=re.escape(str(error))):
            stp.reference_force(p, v, x2d, barriers, dt, (k0, k1))
        return
    np.testing.assert_allclose(
        stp.reference_force(p, v, x2d, barriers, dt, (k0, k1)), general, **CLOSE
    )
    np.testing.assert_allclose(
        stp.safe_acceleration(p, v, u_ref, barriers, (k0, k1)),
        batch_of_one(stp.safe_acceleration, p, v, u_ref, barriers=barriers, K=(k0, k1)),
        **CLOSE,
    )


@settings(max_examples=150, deadline=None)
@given(
    m=st.sampled_from([1, 2, 3]),
    data=st.data(),
    k=st.floats(0.2, 5.0),
    dt=st.floats(0.001, 0.2),
    ratio=st.floats(0.0, 1.0),
    fill=st.floats(0.0, 1.0),
    E_max=st.floats(0.0, 2.0),
    rate=st.sampled_from(["paper", "sampled"]),
)
def test_projections_of_one_sample_equal_the_general_path(m, data, k, dt, ratio, fill, E_max, rate):
    F_ref, x2d, v = data.draw(states(m))
    E = fill * E_max
    upper = 2.0 if rate == "paper" else 1.0
    k_v = ratio * upper * dt / k
    F, E_next = stp.l2_projection(F_ref, x2d, v, E, k, k_v, dt, E_max, rate)
    F_general, E_general = batch_of_one(
        stp.l2_projection,
        F_ref,
        x2d,
        v,
        E=np.array([E]),
        k=k,
        k_v=k_v,
        dt=dt,
        E_max=E_max,
        energy_rate=rate,
    )
    np.testing.assert_allclose(F, F_general, **CLOSE)
    assert E_next == pytest.approx(float(E_general), rel=1e-11, abs=1e-11)
    assert 0.0 <= E_next <= E_max
    passive_k_v = k_v / 2.0  # the passivity ball needs half the L2 ratio
    # At the ratio's limit (ρ = 1/2) the ball's radius is the square root of a difference
    # that cancels: the two paths' round-offs (ε‖x2d‖²/4k²) come out as √ε·‖x2d‖/2k.
    conditioning = np.sqrt(np.finfo(float).eps) * np.linalg.norm(x2d) / (2 * k)
    np.testing.assert_allclose(
        stp.passivity_projection(F_ref, x2d, v, k, passive_k_v, dt, rate),
        batch_of_one(
            stp.passivity_projection, F_ref, x2d, v, k=k, k_v=passive_k_v, dt=dt, energy_rate=rate
        ),
        rtol=CLOSE["rtol"],
        atol=CLOSE["atol"] + conditioning,
    )


WALL = stp.HalfSpace((0.0, -1.0), 4.0)
P, V, X = np.array([0.1, 3.5]), np.array([0.2, 1.0]), np.array([0.3, 1.5])


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (
            lambda: stp.reference_force(np.array([np.nan, 1.0]), V, X, WALL, 0.05),
            "p must be finite",
        ),
        (
            lambda: stp.reference_force(P, V, np.array([0.0, np.inf]), WALL, 0.05),
            "x2d must be finite",
        ),
        (lambda: stp.reference_force(P, V, X, WALL, 0.0), "dt must be > 0"),
        (lambda: stp.reference_force(P, V, X, WALL, 0.05, (1.0, -2.0)), "K must have both"),
        (
            lambda: stp.reference_force(np.zeros(3), np.zeros(3), np.zeros(3), WALL, 0.05),
            "last dimension 2",
        ),
        (lambda: stp.reference_force(P, V, X, stp.Sphere((0.1, 3.5), 0.2), 0.05), "centre"),
        (lambda: stp.l2_projection(P, V, X, -1.0, 1.0, 0.025, 0.05, 0.05), "E must be >= 0"),
        (lambda: stp.l2_projection(P, V, X, 0.0, 0.0, 0.025, 0.05, 0.05), "k must be > 0"),
        (lambda: stp.l2_projection(P, V, X, 0.0, 1.0, 0.2, 0.05, 0.05), "k\\*k_v/dt"),
        (lambda: stp.l2_projection(P, V, X, 0.0, 1.0, 0.025, 0.05, 0.05, "bogus"), "energy_rate"),
        (lambda: stp.l2_projection(P, V, X, 0.0, 1.0, 0.025, 0.05, np.nan), "E_max must be finite"),
        (lambda: stp.passivity_projection(P, V, X, 1.0, 0.06, 0.05), "k\\*k_v/dt"),
    ],
)
def test_one_sample_errors_are_the_general_paths(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_the_fast_path_is_taken_for_the_common_case_and_not_otherwise():
    assert one_sample.cbf(P, V, X, True, WALL, 0.05, (1.0, 2.0)) is not None
    assert (
        one_sample.cbf(P, V, X, True, [WALL, stp.Sphere((5.0, 5.0), 0.5)], 0.05, (1.0, 2.0))
        is not None
    )
    for args in (
        (list(P), V, X, True, WALL, 0.05, (1.0, 2.0)),  # a list
        (P.astype(np.float32), V, X, True, WALL, 0.05, (1.0, 2.0)),
        (P[None], V[None], X[None], True, WALL, 0.05, (1.0, 2.0)),  # a batch
        (P, V, X, True, WALL, np.array(0.05), (1.0, 2.0)),  # an array dt
        (P, V, X, True, WALL, True, (1.0, 2.0)),
    ):  # a bool dt
        assert one_sample.cbf(*args) is None
    assert one_sample.projection(2, P, V, X, 0.0, 1.0, 0.025, 0.05, 0.05, "paper") is not None
    # The chain of a 1 kHz loop: the reference force a compiled kernel made, projected.
    F_ref = stp.reference_force(P, V, X, WALL, 0.05)
    assert one_sample.projection(2, F_ref, X, V, 0.0, 1.0, 0.025, 0.05, 0.05, "paper") is not None
    generator = stp.L2GainGenerator(WALL, 0.05)
    generator.step(P, V, X)
    assert generator._one_sample  # the next step of one sample takes the compiled path
    F_again = generator.step(P, V, X)
    assert one_sample.projection(2, F_again, X, V, 0.0, 1.0, 0.025, 0.05, 0.05, "paper") is not None
    assert one_sample.projection(2, P, V, X, 0.0, 1.0, 0.025, 0.05, 0.05, "bogus") is None


GENERATORS = [
    lambda b, dt: stp.RawCBFGenerator(b, dt),
    lambda b, dt: stp.PassivityGenerator(b, dt, k=1.7),
    lambda b, dt: stp.PassivityGenerator(b, dt, k=0.6, energy_rate="sampled"),
    lambda b, dt: stp.L2GainGenerator(b, dt, k=1.3, E_max=0.2, E0=0.1),
    lambda b, dt: stp.L2GainGenerator(b, dt, k=0.7, E_max=0.05, energy_rate="sampled"),
    lambda b, dt: PassivityTankGenerator(b, dt, k=2.0, E_max=0.3),
    lambda b, dt: SaturationGenerator(b, dt, max_force=1.5),
]


@pytest.mark.parametrize("factory", GENERATORS)
@pytest.mark.parametrize("m", [2, 3])
@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_a_generator_on_vectors_equals_it_on_a_batch_of_one(factory, m, seed):
    rng = np.random.default_rng(seed)
    spheres = [stp.Sphere(rng.uniform(-2, 2, m), rng.uniform(0.3, 1.0)) for _ in range(3)]
    barriers = [stp.HalfSpace(np.eye(m)[1] * -1.0, 4.0), *spheres]
    one, batch = factory(barriers, 0.05), factory(barriers, 0.05)
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = records.append  # type: ignore[method-assign]
    logger = logging.getLogger("safeteleop.law.generators")
    logger.addHandler(handler)
    try:
        fly_both(one, batch, rng, m)
    finally:
        logger.removeHandler(handler)
    assert one.fault_count == batch.fault_count == 2
    warnings = [r for r in records if "zero force" in r.getMessage()]
    assert len(warnings) == 2  # one per generator: a fault that persists is logged once


def fly_both(one, batch, rng, m):
    """Step ``one`` on vectors and ``batch`` on batches of one; compare every step."""
    for i in range(60):
        p, v = rng.uniform(-3, 4, m), rng.normal(0, 1.5, m)
        x2d = v + rng.normal(0, 1.0, m)
        if i in (20, 21):  # a fault, twice: zero force, the tank kept, one warning
            p = np.full(m, np.nan)
        F = one.step(p, v, x2d)
        F_batch = batch.step(p[None], v[None], x2d[None])[0]
        np.testing.assert_array_equal(F, F_batch)  # the same compiled math: the same bits
        np.testing.assert_array_equal(one.energy, batch.energy[0])
        np.testing.assert_array_equal(one.reference_force, batch.reference_force[0])
        np.testing.assert_array_equal(one.status, batch.status[0])


def test_a_generators_parameters_are_fixed_when_it_is_made():
    generator = stp.L2GainGenerator(WALL, 0.05, k=2.0)
    generator.step(P, V, X)
    for name, value in (("k", 1.0), ("dt", 0.01), ("K", (2.0, 3.0)), ("E_max", 1.0)):
        with pytest.raises(AttributeError, match=f"{name} is fixed"):
            setattr(generator, name, value)
    assert generator.k == 2.0 and generator.dt == 0.05
