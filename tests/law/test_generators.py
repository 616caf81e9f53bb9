"""The stateful generators: compiled and NumPy paths, the tank, faults, the L2 bound."""

import logging

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import safeteleop as stp
from safeteleop.law.baselines import PassivityTankGenerator
from safeteleop.law.kernels import compiled
from tests.strategies import barrier_sets

WALL = stp.HalfSpace((0.0, -1.0), 4.0)
DT = 0.05

CONDITIONS = [
    ("raw", {}),
    ("passivity", {"k": 1.0}),
    ("l2", {"k": 1.0, "E_max": 0.0}),
    ("l2", {"k": 1.0, "E_max": 0.05}),
    ("l2", {"k": 0.5, "E_max": 0.0}),
    ("l2", {"k": 1.0, "E_max": 0.05, "energy_rate": "sampled"}),
    ("passivity", {"k": 0.7, "energy_rate": "sampled"}),
]


def random_flight(rng, n_steps, batch, m):
    """Positions near the obstacles, and random velocities and commands."""
    P = rng.uniform(-1.0, 4.5, size=(n_steps, *batch, m))
    V = rng.normal(scale=1.5, size=(n_steps, *batch, m))
    X = rng.normal(scale=1.5, size=(n_steps, *batch, m))
    return P, V, X


@pytest.mark.parametrize(
    ("method", "options"),
    [
        *CONDITIONS,
        ("passivity_tank", {"k": 0.7, "E_max": 0.05}),
        ("passivity_tank", {"k": 1.3, "E_max": 0.05, "energy_rate": "sampled"}),
    ],
)
@pytest.mark.slow
@given(barriers=barrier_sets(m=3, max_size=5), seed=st.integers(0, 2**31 - 1))
def test_compiled_equals_numpy(method, options, barriers, seed):
    rng = np.random.default_rng(seed)
    fast = stp.create_generator(method, barriers, DT, backend="numba", **options)
    plain = stp.create_generator(method, barriers, DT, backend="numpy", **options)
    P, V, X = random_flight(rng, 5, (7,), 3)
    P[2, 3] = np.nan  # a faulty sample in the middle of the flight
    for p, v, x in zip(P, V, X, strict=True):
        np.testing.assert_allclose(fast.step(p, v, x), plain.step(p, v, x), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(
            fast.reference_force, plain.reference_force, rtol=1e-9, atol=1e-9
        )
        np.testing.assert_allclose(fast.energy, plain.energy, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(fast.status, plain.status)


@pytest.mark.parametrize(("method", "options"), CONDITIONS)
def test_generator_composes_the_public_kernels(method, options):
    rng = np.random.default_rng(7)
    barriers = [WALL, stp.Sphere((1.0, 3.0), 0.5)]
    generator = stp.create_generator(method, barriers, DT, **options)
    k = options.get("k", 1.0)
    rate = options.get("energy_rate", "paper")
    E = 0.0
    for p, v, x in zip(*random_flight(rng, 40, (), 2), strict=True):
        F = generator.step(p, v, x)
        F_ref = stp.reference_force(p, v, x, barriers, DT)
        if method == "raw":
            expected = F_ref
        elif method == "passivity":
            expected = stp.passivity_projection(F_ref, x, v, k, DT / (2 * k), DT, energy_rate=rate)
        else:
            expected, E = stp.l2_projection(
                F_ref, x, v, E, k, DT / (2 * k), DT, options["E_max"], energy_rate=rate
            )
        np.testing.assert_allclose(generator.reference_force, F_ref, atol=1e-9)
        np.testing.assert_allclose(F, expected, atol=1e-9)
        assert generator.energy == pytest.approx(E, abs=1e-12)


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 6))
def test_batch_equals_per_sample(seed, n):
    rng = np.random.default_rng(seed)
    barriers = [WALL, stp.VerticalCylinder((0.5, 2.0), 0.4), stp.Sphere((-1, 3), 0.3)]
    batch = stp.L2GainGenerator(barriers, DT, E_max=0.05)
    singles = [stp.L2GainGenerator(barriers, DT, E_max=0.05) for _ in range(n)]
    for p, v, x in zip(*random_flight(rng, 6, (n,), 2), strict=True):
        F = batch.step(p, v, x)
        for i, single in enumerate(singles):
            np.testing.assert_allclose(F[i], single.step(p[i], v[i], x[i]), atol=1e-12)
            assert batch.energy[i] == pytest.approx(single.energy, abs=1e-15)


def deadbeat_flight(generator, commands, p0, v0):
    """The sampled double-integrator loop: v⁺ = v + dt·u_ref = x2d, p⁺ = p + dt(v + v⁺)/2."""
    p, v = np.array(p0, float), np.array(v0, float)
    forces = []
    for x in commands:
        forces.append(generator.step(p, v, x))
        p, v = p + DT * (v + x) / 2, x.copy()
    return np.array(forces)


def l2_margin(forces, commands, v0, k, E0=0.0):
    """(1/k²)∫‖x2d‖²dt + (2/k)(V(0)+E0) − ∫‖F‖²dt."""
    V0 = 0.5 * DT / (2 * k) * np.sum(np.square(v0))
    return np.sum(commands**2) * DT / k**2 + 2 / k * (V0 + E0) - np.sum(forces**2) * DT


@given(seed=st.integers(0, 2**31 - 1), k=st.floats(0.3, 2.0), E_max=st.floats(0.0, 0.2))
def test_sampled_l2_keeps_the_bound_on_the_sampled_loop(seed, k, E_max):
    rng = np.random.default_rng(seed)
    commands = rng.normal(scale=1.5, size=(200, 2)) + [0.0, 0.8]
    v0 = rng.normal(size=2)
    generator = stp.L2GainGenerator(WALL, DT, k=k, E_max=E_max, energy_rate="sampled")
    forces = deadbeat_flight(generator, commands, [0.0, 0.0], v0)
    assert l2_margin(forces, commands, v0, k) >= -1e-9
    raw = deadbeat_flight(stp.RawCBFGenerator(WALL, DT), commands, [0.0, 0.0], v0)
    assert np.sum(raw**2) >= np.sum(forces**2) - 1e-9


def test_paper_rate_can_exceed_the_bound_on_the_sampled_loop():
    # Reversing hard near the wall: the paper's V̇ under-counts each step by (k_v/2)‖x2d − v‖².
    k = 1.0
    commands = np.tile([[0.0, 3.0], [0.0, -3.0]], (30, 1))
    paper = stp.L2GainGenerator(WALL, DT, k=k, energy_rate="paper")
    sampled = stp.L2GainGenerator(WALL, DT, k=k, energy_rate="sampled")
    p0 = [0.0, 2.0]
    margin_paper = l2_margin(deadbeat_flight(paper, commands, p0, [0, 0]), commands, [0, 0], k)
    margin_sampled = l2_margin(deadbeat_flight(sampled, commands, p0, [0, 0]), commands, [0, 0], k)
    assert margin_paper < 0.0
    assert margin_sampled >= -1e-12


def passivity_prefix_margins(forces, commands, v0, k, energies=None):
    """Σ_{i<N} (Fᵢᵀx2dᵢ − k‖Fᵢ‖²)dt − (V_N − V_0) − (E_N − E_0), for every N (deadbeat loop)."""
    k_v = DT / (2 * k)
    velocities = np.vstack([v0, commands])  # v_{i+1} = x2d_i
    V = 0.5 * k_v * np.sum(velocities**2, axis=1)
    supply = (np.sum(forces * commands, axis=1) - k * np.sum(forces**2, axis=1)) * DT
    tank = np.zeros(len(commands) + 1) if energies is None else np.concatenate([[0.0], energies])
    return np.cumsum(supply) - (V[1:] - V[0]) - (tank[1:] - tank[0])


@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.floats(0.3, 2.0),
    E_max=st.floats(0.0, 0.2),
    m=st.integers(2, 3),
)
def test_sampled_passivity_is_strictly_output_passive_on_every_prefix(seed, k, E_max, m):
    """With ΔV/dt the supply covers k‖F‖² and the storage's growth exactly, every step."""
    rng = np.random.default_rng(seed)
    wall = stp.HalfSpace(np.eye(m)[1] * -1.0, 4.0)
    commands = rng.normal(scale=1.5, size=(150, m)) + np.eye(m)[1] * 0.8
    v0 = rng.normal(size=m)
    plain = stp.PassivityGenerator(wall, DT, k=k, energy_rate="sampled")
    forces = deadbeat_flight(plain, commands, np.zeros(m), v0)
    margins = passivity_prefix_margins(forces, commands, v0, k)
    assert margins.min() >= -1e-9 * max(1.0, np.abs(margins).max())
    tank = PassivityTankGenerator(wall, DT, k=k, E_max=E_max, energy_rate="sampled")
    energies = []
    p, v = np.zeros(m), v0.copy()
    forces = []
    for x in commands:
        forces.append(tank.step(p, v, x))
        energies.append(float(tank.energy))
        p, v = p + DT * (v + x) / 2, x.copy()
    margins = passivity_prefix_margins(np.array(forces), commands, v0, k, np.array(energies))
    assert margins.min() >= -1e-9 * max(1.0, np.abs(margins).max())


def test_the_paper_rate_breaks_passivity_on_the_sampled_loop_where_the_sampled_keeps_it():
    k = 1.0
    commands = np.tile([[0.0, 3.0], [0.0, -3.0]], (30, 1))  # reversing hard by the wall
    p0, v0 = [0.0, 2.0], np.zeros(2)
    margins = {}
    for rate in ("paper", "sampled"):
        forces = deadbeat_flight(
            stp.PassivityGenerator(WALL, DT, k=k, energy_rate=rate), commands, p0, v0
        )
        margins[rate] = passivity_prefix_margins(forces, commands, v0, k).min()
    assert margins["paper"] < -1e-3 and margins["sampled"] >= -1e-12, margins


def test_the_sampled_passivity_ball_needs_k_kv_over_dt_at_most_a_half():
    stp.PassivityGenerator(WALL, DT, k=1.0, energy_rate="sampled")  # dt/(2k): exactly 1/2
    with pytest.raises(ValueError, match=r"k\*k_v/dt must be in \[0, 0.5\].*sampled"):
        stp.PassivityGenerator(WALL, DT, k=1.0, k_v=0.03, energy_rate="sampled")
    stp.PassivityGenerator(WALL, DT, k=1.0, k_v=0.03)  # paper: up to 1
    with pytest.raises(ValueError, match=r"\[0, 0.5\]"):
        stp.passivity_projection(
            [0.0, 1.0], [0.0, 1.0], [0.0, 0.5], 1.0, 0.04, DT, energy_rate="sampled"
        )
    rng = np.random.default_rng(3)  # at the limit the ball is never empty
    x, v = rng.normal(size=(1000, 2)), rng.normal(size=(1000, 2))
    from safeteleop.law.projection.passivity import passivity_ball
    from safeteleop.law.projection.storage import EnergyRate

    _, radius_sq = passivity_ball(x, v, 1.0, DT / 2, DT, EnergyRate.SAMPLED)
    assert radius_sq.min() >= -1e-12


@given(seed=st.integers(0, 2**31 - 1), E_max=st.floats(0.0, 0.5))
def test_tank_stays_in_range(seed, E_max):
    rng = np.random.default_rng(seed)
    generator = stp.L2GainGenerator([WALL, stp.Sphere((1, 2), 0.5)], DT, E_max=E_max)
    for p, v, x in zip(*random_flight(rng, 30, (5,), 2), strict=True):
        generator.step(p, v, x)
        assert np.all(generator.energy >= 0.0)
        assert np.all(generator.energy <= E_max)


def test_tank_fills_when_far_and_lets_more_force_through():
    # Cruise far from the wall (no F_ref: the tank fills), then approach fast.
    cruise = [np.array([0.0, 1.0])] * 20 + [np.array([0.0, 0.0])] * 5
    approach = np.array([0.0, 3.0])
    forces = {}
    for E_max in (0.0, 0.05):
        generator = stp.L2GainGenerator(WALL, DT, E_max=E_max)
        for x in cruise:
            generator.step([0.0, -10.0], x, x)
        if E_max:
            assert generator.energy == pytest.approx(E_max)
        forces[E_max] = np.linalg.norm(generator.step([0.0, 3.0], approach, approach))
    assert forces[0.05] > forces[0.0]


def test_nonfinite_input_gives_zero_force_keeps_the_tank_and_logs(caplog):
    generator = stp.L2GainGenerator(WALL, DT, E_max=0.05, E0=0.02)
    with caplog.at_level(logging.WARNING, logger="safeteleop"):
        F = generator.step([0.0, np.nan], [0.0, 1.0], [0.0, 2.0])
    np.testing.assert_array_equal(F, [0.0, 0.0])
    assert generator.energy == 0.02
    assert generator.status == compiled.STATUS_NONFINITE
    assert generator.fault_count == 1
    assert "non-finite" in caplog.text
    # Recovers on the next good sample.
    F = generator.step([0.0, 3.5], [0.0, 1.0], [0.0, 2.0])
    assert generator.status == compiled.STATUS_OK
    assert np.linalg.norm(F) > 0


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_inside_a_sphere_at_its_centre_is_a_fault_not_a_crash(backend):
    generator = stp.PassivityGenerator(stp.Sphere((1.0, 1.0), 0.5), DT, backend=backend)
    F = generator.step([1.0, 1.0], [0.0, 1.0], [0.0, 1.0])
    np.testing.assert_array_equal(F, [0.0, 0.0])
    assert generator.status == compiled.STATUS_CENTRE


def test_reset_restores_the_initial_tank_and_unbinds_the_batch():
    generator = stp.L2GainGenerator(WALL, DT, E_max=0.05, E0=0.01)
    generator.step(np.zeros((3, 2)), np.zeros((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError, match="call reset"):
        generator.step(np.zeros(2), np.zeros(2), np.zeros(2))
    generator.reset()
    np.testing.assert_array_equal(generator.energy, 0.01)
    generator.step(np.zeros(2), np.zeros(2), np.zeros(2))
    assert generator.energy.shape == ()


def test_generators_share_the_protocol():
    for method in stp.Method:
        generator = stp.create_generator(method, WALL, DT)
        assert isinstance(generator, stp.HapticGenerator)
        assert generator.method is method


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: stp.L2GainGenerator(WALL, 0.0), "dt must be >= 0.0001"),
        (lambda: stp.L2GainGenerator(WALL, 1e300), "dt must be <= 1"),
        (lambda: stp.L2GainGenerator(WALL, DT, k=0.0), "k must be >= 1e-06"),
        (lambda: stp.L2GainGenerator(WALL, DT, k=1e300), r"k must be <= 1e\+06"),
        (lambda: stp.L2GainGenerator(WALL, DT, k_v=-1.0), "k_v must be > 0"),
        (lambda: stp.L2GainGenerator(WALL, DT, k_v=0.0), "k_v must be > 0"),
        (lambda: stp.L2GainGenerator(WALL, DT, K=(1e300, 1e300)), "K must have both entries at"),
        (lambda: stp.L2GainGenerator(WALL, DT, E_max=1e300), r"E_max must be <= 1e\+06"),
        (lambda: stp.HalfSpace((0.0, -1e300), 4.0), r"normal must have a norm <= 1e\+09"),
        (lambda: stp.HalfSpace((0.0, -1.0), 1e300), r"offset/\|normal\| must be at most"),
        (lambda: stp.Sphere((0.0, 0.0), 1e300), r"radius must be <= 1e\+06"),
        (lambda: stp.Sphere((1e300, 0.0), 1.0), "center must have every entry at most"),
        (lambda: stp.L2GainGenerator(WALL, DT, k_v=0.2), r"k\*k_v/dt must be in \[0, 2\]"),
        (
            lambda: stp.L2GainGenerator(WALL, DT, k_v=0.06, energy_rate="sampled"),
            r"k\*k_v/dt must be in \[0, 1\]",
        ),
        (lambda: stp.PassivityGenerator(WALL, DT, k_v=0.06), r"k\*k_v/dt must be in \[0, 1\]"),
        (lambda: stp.L2GainGenerator(WALL, DT, E_max=-0.1), "E_max must be >= 0"),
        (lambda: stp.L2GainGenerator(WALL, DT, E0=-0.1), "E0 must be >= 0"),
        (lambda: stp.L2GainGenerator(WALL, DT, K=(1.0, 0.0)), "K must have both entries"),
        (lambda: stp.L2GainGenerator(WALL, DT, energy_rate="exact"), "energy_rate must be"),
        (lambda: stp.L2GainGenerator(WALL, DT, backend="cuda"), "backend must be"),
        (lambda: stp.create_generator("pid", WALL, DT), "method must be one of"),
        (lambda: stp.L2GainGenerator([], DT), "at least one barrier"),
    ],
)
def test_bad_configuration_is_rejected(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_bad_step_shapes_are_rejected():
    generator = stp.L2GainGenerator(WALL, DT)
    with pytest.raises(ValueError, match=r"p must have shape \(\.\.\., 2\)"):
        generator.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="p, v and x2d must have one shape"):
        generator.step([0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0])


def test_a_one_dimensional_scene_is_refused_by_name():
    with pytest.raises(ValueError, match=r"m >= 2 .*got m = 1"):
        stp.L2GainGenerator([stp.HalfSpace([1.0], -1.0)], 0.05)
