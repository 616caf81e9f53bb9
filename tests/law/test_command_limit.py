"""No state makes a generator command the UAV faster than its device can ask for.

The issue's cases first (shared autonomy stepped 1e6 m inside the wall commanded
−49,999.8 m/s; an odometry twist of −1000 m/s or 1e300 gave 899.95 m/s), then every law
in both authorities over random states of any size, NaN and infinity included, 2-D and
3-D; then :func:`~safeteleop.law.authority.limit_command` against its promises: the
speed bounded, a command within the limit untouched, the constraint's normal component
kept so that Theorems 3 and 4 still hold (a bounded filter never lets the adversary in).
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeteleop.law import limits
from safeteleop.law.authority import limit_command
from safeteleop.law.cbf.barriers import HalfSpace, Sphere, VerticalCylinder
from safeteleop.law.generators import L2GainGenerator
from safeteleop.law.registry import L2Law, NoForceLaw, make_law
from safeteleop.loop.device import DeviceProfile
from tests.law.test_shared_round_obstacles import adversary_flight

EVERY_LAW = (
    "raw",
    "saturation",
    "risk_field",
    "time_to_collision",
    "none",
    "passivity",
    "l2",
    "passivity_tank",
)
WALL = HalfSpace([0.0, -1.0], 4.0)


def speed(w):
    return np.linalg.norm(np.asarray(w, dtype=float), axis=-1)


def test_the_issues_state_deep_inside_the_wall_commands_no_more_than_the_limit():
    generator = L2GainGenerator(WALL, 0.05, authority="shared")
    generator.step(np.array([0.0, 1e6]), np.zeros(2), np.zeros(2))
    assert speed(generator.command) <= limits.COMMAND_LIMIT * (1 + 1e-12)
    # It still points out of the wall (the filter's direction is kept).
    assert generator.command[1] < 0


@pytest.mark.parametrize("vy", [-1000.0, 1e300, -1e300])
@pytest.mark.parametrize("authority", ["operator", "shared"])
def test_the_issues_absurd_velocities_command_no_more_than_the_device_can(vy, authority):
    device = DeviceProfile()
    limit = device.max_command_speed(2)
    generator = L2Law(authority=authority).create(WALL, 0.05, command_limit=limit)
    generator.step(np.array([0.0, 3.0]), np.array([0.0, vy]), np.zeros(2))
    assert np.all(np.isfinite(generator.command))
    assert speed(generator.command) <= limit * (1 + 1e-12)


def test_the_default_limit_covers_the_default_device():
    device = DeviceProfile()
    assert device.max_command_speed(2) <= device.max_command_speed(3) <= limits.COMMAND_LIMIT
    # The device's own limit is what the stylus at a corner of its workspace commands.
    for m in (2, 3):
        corner = device.commanded_velocity(device.workspace(m))
        assert device.max_command_speed(m) == pytest.approx(np.linalg.norm(corner))


wild = st.one_of(
    st.floats(-1e300, 1e300),
    st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e-300, 5e150, -7e149]),
)


@settings(max_examples=400, deadline=None)
@given(
    method=st.sampled_from(EVERY_LAW),
    authority=st.sampled_from(["operator", "shared"]),
    m=st.sampled_from([2, 3]),
    limit=st.floats(0.05, 20.0),
    p=st.lists(wild, min_size=3, max_size=3),
    v=st.lists(wild, min_size=3, max_size=3),
    x2d=st.lists(wild, min_size=3, max_size=3),
    backend=st.sampled_from(["numba", "numpy"]),
)
def test_no_state_makes_any_law_command_faster_than_its_limit(
    method, authority, m, limit, p, v, x2d, backend
):
    barriers = [
        HalfSpace(np.r_[0.0, -1.0, np.zeros(m - 2)], 4.0),
        Sphere(np.r_[2.0, 1.0, 0.0][:m], 0.5),
    ]
    if m == 3:
        barriers.append(VerticalCylinder((-2.0, 1.0), 0.4))
    law = make_law(method, {"authority": authority})
    generator = law.create(barriers, 0.05, backend=backend, command_limit=limit)
    generator.step(np.array(p[:m]), np.array(v[:m]), np.array(x2d[:m]))
    command = generator.command
    assert np.all(np.isfinite(command))
    assert speed(command) <= limit * (1 + 1e-12)


def test_a_hundred_thousand_random_states_command_within_the_limit_under_every_law():
    rng = np.random.default_rng(5)
    N = 100_000
    magnitude = 10.0 ** rng.uniform(-3, 300, (N, 1))
    P = rng.normal(size=(N, 2)) * magnitude
    V = rng.normal(size=(N, 2)) * 10.0 ** rng.uniform(-3, 300, (N, 1))
    X = rng.normal(size=(N, 2)) * 10.0 ** rng.uniform(-3, 3, (N, 1))
    for bad in (np.nan, np.inf, -np.inf):
        P[rng.integers(0, N, 500), rng.integers(0, 2, 500)] = bad
        V[rng.integers(0, N, 500), rng.integers(0, 2, 500)] = bad
    worst = 0.0
    for method in EVERY_LAW:
        for authority in ("operator", "shared"):
            generator = make_law(method, {"authority": authority}).create(
                [WALL, Sphere((1.0, 2.0), 0.5)], 0.05, command_limit=1.8
            )
            generator.step(P, V, X)
            command = generator.command
            assert np.all(np.isfinite(command)), (method, authority)
            worst = max(worst, float(speed(command).max()))
    assert worst <= 1.8 * (1 + 1e-12)


@settings(max_examples=300, deadline=None)
@given(
    w=st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=3),
    direction=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
    push=st.floats(0.0, 1e3),
    limit=st.floats(0.01, 10.0),
)
def test_limit_command_bounds_the_speed_and_keeps_the_push_out(w, direction, push, limit):
    w = np.array(w)
    F_ref = np.array(direction[: w.size]) * push
    out = limit_command(w, F_ref, limit)
    assert speed(out) <= limit * (1 + 1e-12)
    if speed(w) <= limit:
        assert np.array_equal(out, w)
    largest = np.max(np.abs(F_ref))
    if largest > 0:
        unit = F_ref / largest  # scaled first: the norm of a tiny F_ref underflows
        unit /= np.linalg.norm(unit)
        along = float(w @ unit)
        # The component along the correction, where it points away, is kept up to the
        # limit (else the command is scaled down whole); across it, it only loses speed.
        if speed(w) <= limit:
            expected = along
        elif along > 0:
            expected = min(along, limit)
        else:
            expected = along * limit / speed(w)
        assert float(out @ unit) == pytest.approx(expected, rel=1e-9, abs=1e-9)
        across_in, across_out = w - along * unit, out - float(out @ unit) * unit
        assert speed(across_out) <= speed(across_in) * (1 + 1e-12) + 1e-12


def test_limit_command_gives_zero_for_a_non_finite_row_and_keeps_the_others():
    w = np.array([[np.nan, 1.0], [3.0, 4.0], [0.3, 0.4], [np.inf, 0.0]])
    out = limit_command(w, np.zeros_like(w), 1.0)
    assert np.array_equal(out[[0, 3]], np.zeros((2, 2)))
    np.testing.assert_allclose(out[1], [0.6, 0.8])
    assert np.array_equal(out[2], w[2])


@pytest.mark.parametrize("limit", [0.5, 1.0])
@pytest.mark.parametrize("shape", ["sphere", "cylinder"])
def test_a_bounded_filter_still_keeps_the_adversary_out(limit, shape):
    # The adversary of Theorem 4's test, its commands (1.4 m/s) above the limit: the
    # bounded command keeps the constraint's normal component, so nobody gets in.
    rng = np.random.default_rng(int(limit * 10))
    barrier = Sphere((0.0, 2.5), 0.45) if shape == "sphere" else VerticalCylinder((0.0, 2.5), 0.45)
    for law in (NoForceLaw(authority="shared"), L2Law(energy_rate="sampled", authority="shared")):
        for dt in (0.05, 0.2):
            generator = law.create([barrier], dt, (1.0, 2.0), command_limit=limit)
            assert adversary_flight(generator, [barrier], dt, rng, N=500) >= -1e-9, (law, dt)


@pytest.mark.parametrize("method", ["risk_field", "time_to_collision"])
@pytest.mark.parametrize("authority", ["operator", "shared"])
def test_the_field_laws_at_a_spheres_centre_give_zero_force_and_a_status(method, authority):
    # They raised ValueError there, where the CBF laws return zero force and a status.
    from safeteleop.law.kernels import compiled

    barriers = [Sphere((1.0, 2.0), 0.5), VerticalCylinder((3.0, 3.0), 0.3)]
    generator = make_law(method, {"authority": authority}).create(barriers, 0.05)
    P = np.array([[1.0, 2.0], [3.0, 3.0], [0.0, 0.0], [np.nan, 0.0]])
    F = generator.step(P, np.array([[0.0, 1.0]] * 4), np.zeros((4, 2)))
    assert np.array_equal(F[[0, 1, 3]], np.zeros((3, 2)))
    assert list(generator.status) == [
        compiled.STATUS_CENTRE,
        compiled.STATUS_CENTRE,
        compiled.STATUS_OK,
        compiled.STATUS_NONFINITE,
    ]
    assert np.all(np.isfinite(generator.command))
