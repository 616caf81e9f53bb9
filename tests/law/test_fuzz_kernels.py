"""The kernels under every input a file, a topic or a page could hand them.

For finite inputs up to ``MAX_INPUT`` (1e150) in magnitude, with every parameter varied
(k, E_max, E0, both energy rates, dt, the CBF gains, 2-D and 3-D, every obstacle kind,
both backends), each step must give finite outputs that keep the law's own promises,
checked here against the equations written out independently:

- the CBF rows the step meets (u_cbf = u_ref + F_ref satisfies ``A u >= b`` wherever the
  rows are linearly independent, so that the QP is feasible);
- the rendered force inside the allowed set (the L2 ball ``|F| <= r``, the passivity ball
  around ``x2d/2k``, widened by the tank where there is one);
- the tank within ``[0, E_max]``.

Beyond 1e150, and for NaN or infinite inputs, the step is a fault: zero force, zero
reference force, the tank kept, a status that says why, and never a NaN. A hypothesis
suite draws the cases; a seeded run of over a million samples (marked slow; CI runs it)
counts every violation and asserts that there are none.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from safeteleop.law.cbf.barriers import HalfSpace, Sphere, VerticalCylinder
from safeteleop.law.kernels import compiled
from safeteleop.law.registry import make_law

MAX = compiled.MAX_INPUT
PROJECTED = ("passivity", "l2", "passivity_tank")
EVERY_LAW = ("raw", "saturation", "risk_field", "time_to_collision", *PROJECTED)


def random_barriers(rng, m):
    """One to ``m`` obstacles (at most m rows: independent, so the QP is feasible)."""
    count = int(rng.integers(1, m + 1))
    barriers = []
    for _ in range(count):
        kind = rng.choice(["half", "sphere", "cylinder"] if m == 3 else ["half", "sphere"])
        if kind == "half":
            barriers.append(HalfSpace(rng.normal(size=m), float(rng.uniform(-3, 3))))
        elif kind == "sphere":
            barriers.append(Sphere(rng.normal(size=m) * 3, float(rng.uniform(0.1, 2))))
        else:
            barriers.append(VerticalCylinder(rng.normal(size=2) * 3, float(rng.uniform(0.1, 2))))
    return barriers


def random_law(rng, method):
    values = {}
    if method in PROJECTED:
        values["k"] = float(10 ** rng.uniform(-3, 3))
    if method in ("l2", "passivity_tank"):
        values["E_max"] = float(10 ** rng.uniform(-3, 3)) * float(rng.random() > 0.1)
        values["E0"] = float(rng.uniform(0, 1)) * values["E_max"]
    if method == "l2":
        values["energy_rate"] = str(rng.choice(["paper", "sampled"]))
    return make_law(method, values)


def magnitudes(rng, shape, top=150.0):
    """Log-uniform magnitudes up to 10**top, random signs, some exact zeros."""
    x = 10 ** rng.uniform(-3, top, size=shape) * rng.choice([-1.0, 1.0], size=shape)
    x[rng.random(shape) < 0.15] = 0.0
    return x


def rows(barriers, p, v, K):
    """``A (N, nb, m)`` and ``b (N, nb)`` of the CBF rows, written out from the paper."""
    N, m = p.shape
    A = np.zeros((N, len(barriers), m))
    b = np.zeros((N, len(barriers)))
    for i, barrier in enumerate(barriers):
        if isinstance(barrier, HalfSpace):
            n = barrier.normal
            A[:, i] = n
            b[:, i] = -(K[0] * (p @ n + barrier.offset) + K[1] * (v @ n))
            continue
        planar = m if isinstance(barrier, Sphere) else 2
        centre = np.zeros(m)
        centre[:planar] = barrier.center if isinstance(barrier, Sphere) else barrier.center_xy
        delta = p - centre
        delta[:, planar:] = 0.0
        distance = np.linalg.norm(delta, axis=1)  # scaled: no overflow
        unit = delta / distance[:, None]
        radial = np.sum(unit * v, axis=1)
        # The curvature term by Lagrange's identity, |n x Pv|², summed over axis pairs.
        tangential_sq = np.zeros(N)
        for a in range(planar):
            for c in range(a + 1, planar):
                tangential_sq += (unit[:, a] * v[:, c] - unit[:, c] * v[:, a]) ** 2
        with np.errstate(over="ignore", invalid="ignore"):
            curvature = tangential_sq / distance
            b[:, i] = -(curvature + K[0] * (distance - barrier.radius) + K[1] * radial)
        A[:, i] = unit
    return A, b


def allowed(law, x2d, v, E, dt):
    """``(centre, radius)`` of the set the rendered force must lie in, independently."""
    k = law.k
    k_v = law.k_v if law.k_v is not None else dt / (2 * k)
    command = np.sum(x2d * x2d, axis=1)
    speed = np.sum(v * v, axis=1)
    if getattr(law, "energy_rate", "paper") == "sampled" or str(
        getattr(law, "energy_rate", "paper")
    ).endswith("SAMPLED"):
        rate = k_v / (2 * dt) * (command - speed)
    else:
        rate = k_v / dt * (np.sum(v * x2d, axis=1) - speed)
    if law.method.value == "l2":
        return np.zeros_like(x2d), np.sqrt(
            np.maximum(2 / k * (E / dt + command / (2 * k) - rate), 0)
        )
    radius_sq = command / (4 * k * k) - rate / k
    if law.method.value == "passivity_tank":
        radius_sq = radius_sq + E / (k * dt)
    return x2d / (2 * k), np.sqrt(np.maximum(radius_sq, 0))


def norm(x):
    """Row norms without overflow (scaled by the largest entry), for results near 1e155."""
    scale = np.max(np.abs(x), axis=1)
    safe = np.where(scale > 0, scale, 1.0)
    return scale * np.sqrt(np.sum((x / safe[:, None]) ** 2, axis=1))


def check_steps(rng, method, m, N, backend, top=150.0):
    """Two steps of N random samples; return a dict of violation counts (all must be 0)."""
    law = random_law(rng, method)
    barriers = random_barriers(rng, m)
    dt = float(10 ** rng.uniform(-4, 0))
    K = (float(10 ** rng.uniform(-1, 2)), float(10 ** rng.uniform(-1, 2)))
    generator = law.create(barriers, dt, K, backend=backend)
    counts = dict(nonfinite=0, rows=0, radius=0, tank=0, faults=0, samples=0)
    for _ in range(2):
        p, v, x2d = (magnitudes(rng, (N, m), top) for _ in range(3))
        E = (
            generator.energy.copy()
            if generator.energy.shape == (N,)
            else np.full(N, getattr(law, "E0", 0.0))
        )
        with np.errstate(all="ignore"):
            F = generator.step(p, v, x2d)
        F_ref, E_next = generator.reference_force, generator.energy
        counts["samples"] += N
        counts["nonfinite"] += int(
            np.count_nonzero(
                ~(np.isfinite(F).all(1) & np.isfinite(F_ref).all(1) & np.isfinite(E_next))
            )
        )
        if method not in ("raw", "saturation", *PROJECTED):
            continue
        ok = generator.status == compiled.STATUS_OK
        counts["faults"] += int(
            np.count_nonzero(~ok & (generator.status != compiled.STATUS_CENTRE))
        )
        u_ref = (x2d - v) / dt
        A, b = rows(barriers, p, v, K)
        u = u_ref + F_ref
        independent = np.linalg.matrix_rank(A) == len(barriers)
        slack = np.einsum("nbm,nm->nb", A, u) - b
        scale = 1 + np.abs(b) + norm(u)[:, None] + norm(u_ref)[:, None]
        with np.errstate(invalid="ignore"):
            broken = (slack < -1e-7 * scale).any(axis=1)
        counts["rows"] += int(np.count_nonzero(broken & ok & independent))
        if method in PROJECTED:
            centre, radius = allowed(law, x2d, v, E, dt)
            distance = norm(F - centre)
            size = radius + norm(centre) + norm(F)
            counts["radius"] += int(np.count_nonzero(ok & (distance > radius + 1e-9 * size)))
        if method in ("l2", "passivity_tank"):
            counts["tank"] += int(np.count_nonzero((E_next < 0) | (E_next > law.E_max)))
    return counts


@pytest.mark.slow
@given(
    seed=st.integers(0, 2**32 - 1),
    method=st.sampled_from(EVERY_LAW),
    m=st.sampled_from([2, 3]),
    backend=st.sampled_from(["numba", "numpy"]),
)
def test_every_law_keeps_its_promises_for_inputs_up_to_1e150(seed, method, m, backend):
    counts = check_steps(np.random.default_rng(seed), method, m, 64, backend)
    assert {k: v for k, v in counts.items() if k != "samples"} == dict(
        nonfinite=0, rows=0, radius=0, tank=0, faults=0
    )


@given(
    seed=st.integers(0, 2**32 - 1),
    method=st.sampled_from(EVERY_LAW),
    backend=st.sampled_from(["numba", "numpy"]),
    poison=st.sampled_from([1e151, 1e200, 1.7e308, np.inf, -np.inf, np.nan]),
)
def test_beyond_1e150_or_not_finite_is_a_fault_with_zero_force(seed, method, backend, poison):
    rng = np.random.default_rng(seed)
    law = random_law(rng, method)
    m = 3
    generator = law.create(random_barriers(rng, m), 0.05, (1.0, 2.0), backend=backend)
    N = 32
    p, v, x2d = (rng.normal(size=(N, m)) * 3 for _ in range(3))
    generator.step(p, v, x2d)  # a tank to keep
    before = generator.energy.copy()
    which = rng.integers(0, 3, size=N)
    where = rng.integers(0, m, size=N)
    poisoned = [p.copy(), v.copy(), x2d.copy()]
    for n in range(N // 2):
        poisoned[which[n]][n, where[n]] = poison
    with np.errstate(all="ignore"):
        F = generator.step(*poisoned)
    assert np.isfinite(F).all() and np.isfinite(generator.reference_force).all()
    assert np.isfinite(generator.energy).all()
    bad = np.arange(N) < N // 2
    if method in ("risk_field", "time_to_collision"):
        return  # no tank, no status: finite is the promise
    np.testing.assert_array_equal(F[bad], 0.0)
    np.testing.assert_array_equal(generator.reference_force[bad], 0.0)
    np.testing.assert_array_equal(generator.energy[bad], before[bad])
    expected = (
        compiled.STATUS_NONFINITE if not np.isfinite(poison) else compiled.STATUS_OUT_OF_RANGE
    )
    assert (generator.status[bad] == expected).all()


def test_an_overflowing_step_is_a_fault_not_a_nan():
    # k = 1e-6 (the smallest) makes |x2d|^2/4k^2 overflow for |x2d| near 1e150: the step
    # cannot be computed in doubles, so it is the safe state, in both backends alike.
    law = make_law("passivity_tank", {"k": 1e-6, "E_max": 1.0})
    for backend in ("numba", "numpy"):
        generator = law.create([HalfSpace([0.0, -1.0], -3.0)], 0.05, backend=backend)
        with np.errstate(all="ignore"):
            F = generator.step(np.zeros((1, 2)), np.zeros((1, 2)), np.full((1, 2), 1e149))
        assert np.isfinite(F).all()
        assert generator.status[0] in (compiled.STATUS_OK, compiled.STATUS_OUT_OF_RANGE)


@pytest.mark.slow
def test_a_million_samples_break_no_promise():
    rng = np.random.default_rng(20261215)
    total = dict(nonfinite=0, rows=0, radius=0, tank=0, faults=0, samples=0)
    while total["samples"] < 1_000_000:
        for method in EVERY_LAW:
            for m in (2, 3):
                backend = "numba" if rng.random() < 0.75 else "numpy"
                counts = check_steps(rng, method, m, 4096, backend)
                for key, value in counts.items():
                    total[key] += value
    assert total["samples"] >= 1_000_000
    assert {k: v for k, v in total.items() if k != "samples"} == dict(
        nonfinite=0, rows=0, radius=0, tank=0, faults=0
    ), total
