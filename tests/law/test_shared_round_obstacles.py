"""Shared autonomy enforces its theorem: gains refused, round obstacles never entered.

Theorem 3 (half-spaces) and Theorem 4 (spheres and vertical cylinders, the sampled-data
constraint) of docs/theory/shared_autonomy.md: with real negative roots, ``dt·k1 ≤ 2``
and ``1 − λ2 dt − λ1 k1 dt²/2 ≥ 0`` a UAV flying the filtered command, its acceleration
held over the period, never enters an obstacle, whatever the person commands — checked
here against an adversary that reverses the tangential velocity, at the samples and
between them; gains outside the theorem are refused naming ``K``.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from safeteleop.config.scenario import load_scenario
from safeteleop.law.authority import check_shared_gains
from safeteleop.law.cbf.barriers import HalfSpace, Sphere, VerticalCylinder
from safeteleop.law.cbf.filter import constraint_rows
from safeteleop.law.registry import L2Law, NoForceLaw, RawLaw, make_law
from safeteleop.loop.batch.simulator import simulate_batch
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.population import OperatorPopulation

SCENARIO = load_scenario()
WALL = [HalfSpace((0.0, -1.0), 4.0)]


@pytest.mark.parametrize(
    ("K", "dt", "condition"),
    [
        ((4.0, 1.0), 0.05, "real roots"),  # complex: 0.45 m into the wall before
        ((25.0, 2.0), 0.05, "real roots"),
        ((1.0, 50.0), 0.05, r"dt·k1 <= 2"),
        ((100.0, 20.0), 0.1, r"1 − λ2·dt − λ1·k1·dt²/2 >= 0"),
    ],
)
def test_shared_autonomy_refuses_gains_outside_its_theorem_naming_K(K, dt, condition):
    for law in (
        L2Law(authority="shared"),
        RawLaw(authority="shared"),
        NoForceLaw(authority="shared"),
        make_law("risk_field", {"authority": "shared"}),
    ):
        with pytest.raises(ValueError, match=r"^K .*" + condition):
            law.create(WALL, dt, K)
        law_operator = type(law)()  # the person in authority: the CBF only makes the cue
        law_operator.create(WALL, dt, K)


def test_the_theorems_ordering_of_the_roots_is_returned():
    assert check_shared_gains((1.0, 2.0), 0.05) == pytest.approx((1.0, 1.0))
    lam1, lam2 = check_shared_gains((6.0, 5.0), 0.2)  # roots 2 and 3
    assert sorted((lam1, lam2)) == pytest.approx([2.0, 3.0])
    assert 1 - lam2 * 0.2 - lam1 * 5.0 * 0.04 / 2 >= 0
    assert check_shared_gains((9.0, 10.0), 0.1) == pytest.approx((1.0, 9.0))  # both work
    # Roots 1 and 15 at 0.08 s: only λ1 = 15, λ2 = 1 satisfies the theorem
    # (1 − 15·0.08 − 1·16·0.0032 < 0, 1 − 0.08 − 15·16·0.0032 = 0.152).
    assert check_shared_gains((15.0, 16.0), 0.08) == pytest.approx((15.0, 1.0))


@settings(max_examples=40, deadline=None)
@given(
    p=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3)),
    v=st.tuples(st.floats(-4, 4), st.floats(-4, 4), st.floats(-4, 4)),
    radius=st.floats(0.05, 3.0),
    k0=st.floats(0.1, 20.0),
    k1=st.floats(0.1, 20.0),
    shape=st.sampled_from(["sphere", "cylinder"]),
)
def test_the_sampled_row_demands_the_tangential_speed_over_8r(p, v, radius, k0, k1, shape):
    # Independently: n = q/|q| in the shape's axes, v_t the rest of v in them, and
    # b = −(k0 h + k1 nᵀv) + |v_t|²/(8r) in place of −(|v_t|²/|q| + k0 h + k1 nᵀv).
    p, v = np.array(p), np.array(v)
    centre = np.array([0.3, -0.2, 0.5])
    axes = 3 if shape == "sphere" else 2
    q = np.zeros(3)
    q[:axes] = (p - centre)[:axes]
    assume(np.linalg.norm(q) > 1e-3)
    barrier = Sphere(centre, radius) if shape == "sphere" else VerticalCylinder(centre[:2], radius)
    n = q / np.linalg.norm(q)
    radial = n @ v
    tangential = (v - radial * n)[:axes]
    h = np.linalg.norm(q) - radius
    A, b = constraint_rows(p, v, [barrier], k0, k1, sampled=True)
    np.testing.assert_allclose(A[0], n, atol=1e-12)
    expected = -(k0 * h + k1 * radial) + tangential @ tangential / (8 * radius)
    assert b[0] == pytest.approx(expected, rel=1e-9, abs=1e-9)
    _, continuous = constraint_rows(p, v, [barrier], k0, k1)
    assert continuous[0] == pytest.approx(
        -(tangential @ tangential / np.linalg.norm(q) + k0 * h + k1 * radial), rel=1e-9, abs=1e-9
    )
    # A plane has no curvature: both forms agree.
    wall = HalfSpace((0.0, -1.0, 0.0), 4.0)
    np.testing.assert_array_equal(
        constraint_rows(p, v, [wall], k0, k1, sampled=True)[1],
        constraint_rows(p, v, [wall], k0, k1)[1],
    )


def adversary_flight(generator, barriers, dt, rng, N=2000, duration=6.0, v_max=1.4, sub=8):
    """Fly ``N`` sampled UAVs on the generator's command against a tangential-reversing person.

    Each period the person pushes into the nearest shape and sets the velocity along its
    surface to full speed, to minus half the UAV's (the reversal the proof bounds), or at
    random. Returns the smallest ``h`` over the samples and ``sub`` points between them.
    """
    centre = barriers[0].center[:2] if isinstance(barriers[0], Sphere) else barriers[0].center_xy
    radius = barriers[0].radius
    angle = rng.uniform(0.0, 2 * np.pi, N)
    distance = radius + rng.uniform(0.0, 0.3, N)
    p = centre + np.stack([np.cos(angle), np.sin(angle)], axis=1) * distance[:, None]
    v = np.zeros((N, 2))
    phase = rng.integers(0, 6, N)
    worst = np.inf

    def clearance(q):
        return np.min(np.stack([b.value(q) for b in barriers]), axis=0)

    for i in range(round(duration / dt)):
        n = (p - centre) / np.linalg.norm(p - centre, axis=1, keepdims=True)
        t = np.stack([-n[:, 1], n[:, 0]], axis=1)
        along = np.sum(t * v, axis=1)
        pattern = (i + phase) % 6
        tangential = np.where(
            pattern < 2,
            v_max,
            np.where(pattern < 4, -0.5 * along, rng.uniform(-v_max, v_max, N)),
        )
        x2d = -rng.uniform(0.3, 1.0, N)[:, None] * v_max * n + tangential[:, None] * t
        x2d *= v_max / np.maximum(v_max, np.linalg.norm(x2d, axis=1, keepdims=True))
        generator.step(p, v, x2d)
        u = (generator.command - v) / dt
        for s in range(1, sub + 1):
            tau = dt * s / sub
            worst = min(worst, clearance(p + v * tau + 0.5 * tau * tau * u).min())
        p, v = p + dt * v + 0.5 * dt * dt * u, v + dt * u
    return worst


@pytest.mark.parametrize("dt", [0.05, 0.1, 0.15, 0.2])
@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
@pytest.mark.parametrize("radius", [0.2, 0.45, 1.5])
def test_no_accepted_filter_lets_the_adversary_into_a_round_obstacle(dt, shape, radius):
    rng = np.random.default_rng(round(1000 * dt + 10 * radius))
    barrier = (
        Sphere((0.0, 2.5), radius) if shape == "sphere" else VerticalCylinder((0.0, 2.5), radius)
    )
    for law in (NoForceLaw(authority="shared"), L2Law(energy_rate="sampled", authority="shared")):
        generator = law.create([barrier], dt, (1.0, 2.0))
        assert adversary_flight(generator, [barrier], dt, rng) >= -1e-9, law.label


def test_the_continuous_time_constraint_lets_the_same_adversary_in():
    # Why the sampled form: the paper's constraint, its curvature credit taken over a
    # held period, lets the tangential reversal through (this is what the check above
    # would catch if the filter went back to it).
    class Continuous:
        def __init__(self, barrier, dt):
            self.barrier, self.dt = barrier, dt

        def step(self, p, v, x2d):
            A, b = constraint_rows(p, v, [self.barrier], 1.0, 2.0)
            u_ref = (x2d - v) / self.dt
            a = np.sum(A[:, 0] * u_ref, axis=1)
            u = u_ref + np.maximum(0.0, b[:, 0] - a)[:, None] * A[:, 0]
            self.command = v + self.dt * u

    barrier = Sphere((0.0, 2.5), 0.45)
    worst = adversary_flight(Continuous(barrier, 0.1), [barrier], 0.1, np.random.default_rng(0))
    assert worst < -0.1


@pytest.mark.parametrize("dt", [0.1, 0.15, 0.2])
def test_random_operators_never_enter_spheres_under_shared_autonomy(dt):
    # The case: spheres of 0.3 and 0.45 m at coarse periods (the airframe was
    # 0.11 and 0.17 m inside at 0.2 s), random hands flying random 2-D intentions at
    # them from random sides.
    rng = np.random.default_rng(round(dt * 100))
    device = DeviceProfile()
    for radius in (0.3, 0.45):
        for _ in range(3):
            angle = rng.uniform(0, 2 * np.pi)
            centre = (radius + rng.uniform(0.6, 2.5)) * np.array([np.cos(angle), np.sin(angle)])
            toward = centre / np.linalg.norm(centre)
            side = np.array([-toward[1], toward[0]])
            N, keys = 200, 25
            intent = (
                rng.uniform(-0.3, 1.0, (N, keys, 1)) * toward
                + rng.uniform(-1.0, 1.0, (N, keys, 1)) * side
            ) * 1.4
            intent[:, 0] = 0.0

            def draw(lo, hi, n=N):
                return rng.uniform(lo, hi, n)

            population = OperatorPopulation(
                draw(0.3, 1.0),
                draw(3.0, 12.0),
                draw(50.0, 400.0),
                draw(0.0, 0.15),
                draw(0.1, 0.3),
                draw(0.1, 0.6),
                np.arange(keys) * 0.5,
                np.stack([device.displacement_for(x) for x in intent]),
            )
            for law in (NoForceLaw(authority="shared"), L2Law(authority="shared")):
                result = simulate_batch(
                    law, [Sphere(centre, radius)], population, device, 12.0, dt=dt,
                    start_position=(0.0, 0.0),
                )  # fmt: skip
                assert not result.collided.any(), (law.label, radius, dt)
                assert result.min_distance_m.min() >= 0.0
                assert np.all(result.override_energy > 0)  # the filter did act


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), dt=st.sampled_from([0.02, 0.05, 0.1, 0.2]))
def test_the_compiled_kernel_flies_the_sampled_rows_of_the_numpy_path(seed, dt):
    rng = np.random.default_rng(seed)
    barriers = [
        Sphere((0.0, 2.5, 1.0), rng.uniform(0.1, 1.0)),
        VerticalCylinder((1.5, 1.0), rng.uniform(0.1, 1.0)),
        HalfSpace((0.0, -1.0, 0.0), 4.0),
    ]
    p = rng.uniform(-1.0, 3.0, (64, 3))
    v = rng.uniform(-2.0, 2.0, (64, 3))
    x2d = rng.uniform(-2.0, 2.0, (64, 3))
    for law in (L2Law(energy_rate="sampled", authority="shared"), RawLaw(authority="shared")):
        out = {}
        for backend in ("numba", "numpy"):
            generator = law.create(barriers, dt, (1.0, 2.0), backend=backend)
            F = generator.step(p, v, x2d)
            out[backend] = F, generator.reference_force, generator.command
        for fast, slow in zip(out["numba"], out["numpy"], strict=True):
            np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=1e-9)
        # And the rows are the sampled ones: F_ref differs from the operator law's filter.
        operator = dataclasses.replace(law, authority="operator").create(barriers, dt, (1.0, 2.0))
        operator.step(p, v, x2d)
        assert not np.allclose(operator.reference_force, out["numba"][1])
