"""Haptic shared autonomy: each step of docs/theory/shared_autonomy.md, checked numerically.

The UAV flies the CBF-filtered command ``w = x2d + dt·F_ref``; the rendered force is
thresholded so that the storage along *that* loop pays for it (S3–S6); the feasibility
theorem (Theorem 1), the counterexample outside it (Theorem 2), the debt's bookkeeping
(S8, S9), forward invariance on the sampled plant (Theorem 3), the batch equal to the
single loop, and the switch in files, labels and the command line.
"""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import safeteleop as stp
from safeteleop.config.scenario import load_scenario
from safeteleop.config.sweep import load_sweep, under_authorities
from safeteleop.law.authority import Authority, reached_velocity
from safeteleop.law.projection.l2_gain import l2_bound, l2_holds
from safeteleop.law.registry import L2Law, NoForceLaw, PassivityLaw, RawLaw, make_law
from safeteleop.loop.population import sample_population
from safeteleop.study.stability import linear_critical_number
from tests import reference_solvers
from tests.flights import fly_one, fly_population
from tests.loop.test_stability_probe import measured_near
from tests.strategies import unit_vectors, vectors

SCENARIO = load_scenario()
WALL = SCENARIO.barriers


def independent_step(F_ref, x2d, v, E, k, k_v, dt, E_max, rate):
    """(S5)-(S8) written out from the storage along the shared loop, not the kernel."""
    w = x2d + dt * F_ref  # (S1): what the UAV reaches
    if rate == "sampled":
        dV_dt = 0.5 * k_v / dt * (w @ w - v @ v)  # the exact step change / dt
    else:
        dV_dt = k_v * v @ (w - v) / dt  # k_v vᵀu with u = (w − v)/dt
    supply = x2d @ x2d / (2 * k) - dV_dt
    room = E / dt + supply
    if room < 0:  # (S8): empty ball, a debt
        return np.zeros_like(F_ref), min(E_max, E + dt * supply), room
    radius = np.sqrt(2 / k * room)
    norm = np.linalg.norm(F_ref)
    F = F_ref if norm <= radius else F_ref * radius / norm
    return F, min(E_max, max(0.0, E + dt * (supply - k / 2 * F @ F))), room


@settings(max_examples=300, deadline=None)
@given(data=st.data(), m=st.integers(1, 3), rate=st.sampled_from(["paper", "sampled"]))
def test_the_shared_l2_step_is_the_dissipation_inequality_along_the_filtered_loop(data, m, rate):
    F_ref = data.draw(vectors(m, 20.0))
    x2d, v = data.draw(vectors(m, 3.0)), data.draw(vectors(m, 3.0))
    k = data.draw(st.floats(0.1, 3.0))
    dt = data.draw(st.floats(0.005, 0.2))
    ratio = data.draw(st.floats(0.0, 2.0 if rate == "paper" else 1.0))
    k_v = ratio * dt / k
    E_max = data.draw(st.sampled_from([0.0, 0.05, 1.0]))
    E = data.draw(st.floats(-0.5, E_max)) if E_max else data.draw(st.sampled_from([0.0, -0.1]))
    expected_F, expected_E, room = independent_step(F_ref, x2d, v, E, k, k_v, dt, E_max, rate)
    F, E_next = stp.l2_projection(F_ref, x2d, v, E, k, k_v, dt, E_max, rate, "shared")
    np.testing.assert_allclose(F, expected_F, rtol=1e-9, atol=1e-9)
    assert E_next == pytest.approx(expected_E, rel=1e-9, abs=1e-9)
    if room >= 0:  # (S3): the step pays for its force out of the person's supply and E
        assert k / 2 * F @ F <= room + 1e-9 * (1 + abs(room))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize(
    "law",
    [
        L2Law(k=0.8, E_max=0.1, energy_rate="sampled", authority="shared"),
        L2Law(k=1.5, authority="shared"),
        PassivityLaw(k=0.7, energy_rate="sampled", authority="shared"),
    ],
    ids=lambda law: law.label,
)
def test_the_generators_kernels_are_the_projections_along_the_filtered_loop(law, backend):
    """Compiled, one-sample and NumPy kernels against the public projections, step by step."""
    rng = np.random.default_rng(3)
    # Commands up to ~6 m/s: the limit set beyond them (limit_command is tested apart).
    generator = law.create(WALL, 0.05, (1.0, 2.0), backend=backend, command_limit=100.0)
    E = law.E0
    k_v = law.storage_scale(0.05)
    for _ in range(300):
        p = np.array([rng.uniform(-1, 1), rng.uniform(-0.5, 4.5)])  # some inside the wall
        v, x2d = rng.normal(0, 1.5, 2), rng.normal(0, 1.5, 2)
        F = generator.step(p, v, x2d)
        F_ref = stp.reference_force(p, v, x2d, WALL, 0.05, (1.0, 2.0))
        np.testing.assert_allclose(generator.reference_force, F_ref, atol=1e-9)
        np.testing.assert_allclose(generator.command, x2d + 0.05 * F_ref, atol=1e-9)
        if isinstance(law, L2Law):
            expected, E = stp.l2_projection(
                F_ref, x2d, v, E, law.k, k_v, 0.05, law.E_max, law.energy_rate, "shared"
            )
            assert float(generator.energy) == pytest.approx(float(E), abs=1e-9)
        else:
            expected = stp.passivity_projection(
                F_ref, x2d, v, law.k, k_v, 0.05, law.energy_rate, "shared"
            )
        np.testing.assert_allclose(F, expected, atol=1e-9)


def test_the_operator_law_is_the_shared_law_with_the_persons_command():
    """With ``F_ref = 0`` (nothing to filter) both authorities are the paper's law."""
    rng = np.random.default_rng(1)
    for _ in range(200):
        x2d, v = rng.normal(size=2), rng.normal(size=2)
        F_ref = np.zeros(2)
        for rate in ("paper", "sampled"):
            a = stp.l2_projection(F_ref, x2d, v, 0.02, 1.3, 0.01, 0.05, 0.05, rate)
            b = stp.l2_projection(F_ref, x2d, v, 0.02, 1.3, 0.01, 0.05, 0.05, rate, "shared")
            np.testing.assert_array_equal(a[0], b[0])
            assert a[1] == b[1]


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(data=st.data(), m=st.integers(2, 3), kind=st.sampled_from(["half", "sphere", "pole"]))
def test_theorem_1_one_convex_obstacle_in_the_safe_set_leaves_the_ball_non_empty(data, m, kind):
    """h ≥ 0, ‖∇h‖ = 1, ∇²h ⪰ 0, dt·k1 ≤ 2, k·k_v/dt ≤ 1: r² ≥ 0 with an empty tank."""
    if kind == "half":
        barrier = stp.HalfSpace(data.draw(unit_vectors(m)), data.draw(st.floats(0.0, 3.0)))
        p = np.zeros(m)
    else:
        radius = data.draw(st.floats(0.1, 2.0))
        barrier = (
            stp.Sphere(np.zeros(m), radius)
            if kind == "sphere"
            else stp.VerticalCylinder(np.zeros(2), radius)
        )
        direction = data.draw(unit_vectors(m))
        if kind == "pole":
            direction[2:] = 0.0
            assume(np.linalg.norm(direction) > 0.1)
            direction /= np.linalg.norm(direction)
        p = direction * (radius + data.draw(st.floats(0.0, 3.0)))
        if kind == "pole" and m == 3:
            p[2] = data.draw(st.floats(-2.0, 2.0))
    assume(barrier.value(p) >= 0.0)
    v, x2d = data.draw(vectors(m, 3.0)), data.draw(vectors(m, 3.0))
    dt = data.draw(st.floats(0.005, 0.2))
    K = (data.draw(st.floats(0.1, 5.0)), data.draw(st.floats(0.1, 2.0 / dt)))
    k = data.draw(st.floats(0.2, 3.0))
    k_v = data.draw(st.floats(0.0, 1.0)) * dt / k
    u_ref = (x2d - v) / dt
    try:
        u = reference_solvers.cbf_qp(p, v, u_ref, [barrier], K)  # an independent solver
    except reference_solvers.InaccurateReference:
        assume(False)
    assume(u is not None)
    w = v + dt * u  # the velocity the UAV reaches
    c = k * k_v / dt
    slack = x2d @ x2d - c * (w @ w - v @ v)  # (S7)
    assert slack >= -1e-6 * (1 + x2d @ x2d + c * (w @ w + v @ v))
    # The package's own F_ref and ball agree: the force is never forced to zero.
    F_ref = stp.reference_force(p, v, x2d, [barrier], dt, K)
    np.testing.assert_allclose(
        reached_velocity(x2d, F_ref, dt, Authority.SHARED), w, atol=1e-5 * (1 + np.abs(w).max())
    )


def test_theorem_2_outside_the_safe_set_no_force_keeps_the_step_and_the_tank_takes_a_debt():
    """Inside the wall, at rest, hands off: the filter pushes the UAV out with energy the
    person never supplied; the ball is empty, F = 0 and the debt is the deficit."""
    p, v, x2d = np.array([0.0, 4.3]), np.zeros(2), np.zeros(2)  # h = −0.3
    dt, K, k = 0.05, (1.0, 2.0), 1.0
    k_v = dt / (2 * k)
    F_ref = stp.reference_force(p, v, x2d, WALL, dt, K)
    w = x2d + dt * F_ref
    assert w[1] < 0  # pushed back out of the wall
    injected = 0.5 * k_v * (w @ w - v @ v)
    assert injected > 0
    F, E = stp.l2_projection(F_ref, x2d, v, 0.0, k, k_v, dt, 0.05, "sampled", "shared")
    np.testing.assert_array_equal(F, [0.0, 0.0])
    assert E == pytest.approx(-injected, rel=1e-12)  # the debt is the injection
    # The operator's law has no such state: the UAV flies x2d, the ball is never empty.
    F, E = stp.l2_projection(F_ref, x2d, v, 0.0, k, k_v, dt, 0.05, "sampled")
    assert E == 0.0


def _sampled_loop(law, p0, commands, dt=0.05, K=(1.0, 2.0), barriers=WALL, command_limit=100.0):
    """The deadbeat sampled loop with the station's command, step by step.

    Returns the forces, commands, V(0), V_N, the tank after each step, the smallest h,
    and the energy the tank's cap discarded (from :func:`independent_step`). The command
    limit is beyond every command by default (the identity (S9) is exact then).
    """
    generator = law.create(barriers, dt, K, command_limit=command_limit)
    p, v = np.array(p0, dtype=float), np.zeros(len(p0))
    k_v = law.storage_scale(dt)
    V0 = 0.5 * k_v * v @ v
    F_all, x_all, h_min, energies = [], [], np.inf, []
    E, discarded = law.E0, 0.0
    for x2d in commands:
        F = generator.step(p, v, x2d)
        w = generator.command
        if isinstance(law, L2Law):
            F_expected, E_next, room = independent_step(
                generator.reference_force,
                x2d,
                v,
                E,
                law.k,
                k_v,
                dt,
                law.E_max,
                law.energy_rate.value,
            )
            np.testing.assert_allclose(F, F_expected, atol=1e-9)
            assert float(generator.energy) == pytest.approx(E_next, abs=1e-12)
            uncapped = E + dt * (room - E / dt - law.k / 2 * F @ F) if room >= 0 else E_next
            discarded += max(0.0, uncapped - E_next)
            E = E_next
        u = (w - v) / dt
        p = p + dt * v + 0.5 * dt * dt * u
        v = v + dt * u  # = w
        F_all.append(F)
        x_all.append(x2d)
        energies.append(float(generator.energy))
        h_min = min(h_min, min(float(b.value(p)) for b in barriers))
    return (
        np.array(F_all),
        np.array(x_all),
        V0,
        0.5 * k_v * v @ v,
        np.array(energies),
        h_min,
        discarded,
    )


@pytest.mark.parametrize(
    "law",
    [
        L2Law(k=1.0, energy_rate="sampled", authority="shared"),
        L2Law(k=0.6, E_max=0.2, energy_rate="sampled", authority="shared"),
        L2Law(k=1.7, E_max=0.05, E0=0.05, energy_rate="sampled", authority="shared"),
    ],
    ids=lambda law: law.label,
)
@pytest.mark.parametrize("start", [(0.0, 0.0), (0.0, 4.3)], ids=["safe", "inside"])
def test_the_bound_holds_exactly_up_to_the_unpaid_debt(law, start):
    """(S9): ∫‖F‖² = (1/k²)∫‖x2d‖² + (2/k)(V0 + E0 − V_N − E_N − discarded)."""
    rng = np.random.default_rng(7)
    dt = 0.05
    commands = np.cumsum(rng.normal(0, 0.3, size=(400, 2)), axis=0).clip(-2, 2)
    commands[:, 1] = np.abs(commands[:, 1]) + 0.3  # towards the wall, all along
    commands[:20] = 0.0  # after a second's hands off
    F, x2d, V0, VN, E, h_min, discarded = _sampled_loop(law, start, commands)
    force = np.sum(F * F) * dt
    bound = float(l2_bound(np.sum(x2d * x2d) * dt, law.k, V0, law.E0))
    debt = max(0.0, -E[-1])
    assert force <= bound + 2 / law.k * debt + 1e-9 * bound
    if start == (0.0, 0.0):  # from the safe set: never a debt, the paper's bound exactly
        assert E.min() >= 0.0 and l2_holds(bound - force, bound)
        assert h_min >= 0.0
    else:  # from inside the wall: a debt, then repaid by the supply
        assert E.min() < 0.0
    # The identity itself, with the energy the cap discarded.
    identity = np.sum(x2d * x2d) * dt / law.k**2 + 2 / law.k * (
        V0 + law.E0 - VN - E[-1] - discarded
    )
    assert force == pytest.approx(identity, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("limit", [0.6, 1.0, 1.8])
@pytest.mark.parametrize("start", [(0.0, 0.0), (0.0, 4.3)], ids=["safe", "inside"])
def test_a_bounded_command_keeps_the_bound_and_the_wall(limit, start):
    # The command limit binds (commands up to 2.3 m/s, and the filter's push out of the
    # wall): the UAV moves less than the projection assumed, so the inequality (S9)
    # still holds, and from the safe set the wall is still never crossed.
    law = L2Law(k=0.8, E_max=0.05, energy_rate="sampled", authority="shared")
    rng = np.random.default_rng(11)
    commands = np.cumsum(rng.normal(0, 0.3, size=(400, 2)), axis=0).clip(-2, 2)
    commands[:, 1] = np.abs(commands[:, 1]) + 0.3
    F, x2d, V0, _, E, h_min, _ = _sampled_loop(law, start, commands, command_limit=limit)
    force = np.sum(F * F) * 0.05
    bound = float(l2_bound(np.sum(x2d * x2d) * 0.05, law.k, V0, law.E0))
    assert force <= bound + 2 / law.k * max(0.0, -E[-1]) + 1e-9 * bound
    if start == (0.0, 0.0):
        assert h_min >= 0.0


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    k0=st.floats(0.2, 4.0),
    root=st.floats(0.2, 3.0),
    dt=st.floats(0.01, 0.1),
)
def test_theorem_3_the_wall_is_never_crossed_on_the_sampled_plant(seed, k0, root, dt):
    """Real roots λ1 = root, λ2 = k0/root; dt·k1 ≤ 2 and 1 − λ2 dt − λ1 k1 dt²/2 ≥ 0."""
    lam1, lam2 = root, k0 / root
    k1 = lam1 + lam2
    assume(
        dt * k1 <= 2
        and 1 - lam2 * dt - lam1 * k1 * dt * dt / 2 >= 0
        and 1 - lam1 * dt - lam2 * k1 * dt * dt / 2 >= 0
    )
    rng = np.random.default_rng(seed)
    commands = rng.uniform(-3, 3, size=(int(8 / dt), 2))
    commands[:, 1] += 2.0  # mostly into the wall
    *_, h_min, _ = _sampled_loop(
        NoForceLaw(authority="shared"), (0.0, 0.0), commands, dt=dt, K=(k0, k1)
    )
    assert h_min >= -1e-12


def test_shared_autonomy_keeps_every_random_operator_clear_of_three_obstacles():
    scene = load_sweep().scenes[1].barriers
    population = sample_population(
        300,
        4,
        device=SCENARIO.device,
        duration=12.0,
        profile="held_push",
        direction=np.array([0.0, 1.0]),
    )
    for law in (
        L2Law(energy_rate="sampled", authority="shared"),
        RawLaw(authority="shared"),
        NoForceLaw(authority="shared"),
    ):
        result = fly_population(SCENARIO, law, population, 12.0, barriers=scene)
        assert not result.collided.any(), law.label
        assert np.all(result.override_energy > 0)  # the filter did act
    operator = fly_population(SCENARIO, NoForceLaw(), population, 12.0, barriers=scene)
    assert operator.collided.mean() > 0.9  # the person alone does not stop
    assert np.all(operator.override_energy == 0.0)


@pytest.mark.slow
@pytest.mark.parametrize(
    "law",
    [
        L2Law(k=1.2, E_max=0.05, energy_rate="sampled", authority="shared"),
        PassivityLaw(authority="shared"),
        RawLaw(authority="shared"),
        make_law("risk_field", {"authority": "shared"}),
    ],
    ids=lambda law: law.label,
)
def test_the_batch_flies_shared_autonomy_as_the_single_loop(law):
    population = sample_population(3, 5, device=SCENARIO.device, duration=8.0, profile="held_push")
    batch = fly_population(SCENARIO, law, population, 8.0, record=[0, 1, 2])
    for i in range(3):
        run = fly_one(SCENARIO, law, population, i, 8.0)
        for name in ("p", "v", "x2d", "F", "F_ref", "command"):
            np.testing.assert_allclose(
                batch.trajectories[name][:, i], getattr(run, name), rtol=1e-9, atol=1e-12
            )
        assert np.all(run.h >= 0.0)
        assert not np.array_equal(run.command, run.x2d)  # the UAV flew the filter


def test_the_linearised_shared_loop_is_nearly_tight_and_the_measurement_finds_it():
    """At the wall v = w = 0 along the push: ΔF = −Δx2d/k, without the operator loop's
    average of two periods, so less phase margin: 1.019 against 1.060."""
    shared = linear_critical_number(SCENARIO, authority="shared")
    operator = linear_critical_number(SCENARIO)
    assert 1.0 < shared < operator
    assert shared == pytest.approx(1.0186, abs=2e-3) and operator == pytest.approx(1.0605, abs=2e-3)
    law = L2Law(k=1.3, energy_rate="sampled", authority="shared")
    found = measured_near(shared, law, low=0.96, high=1.08, size=25, resamples=50)
    assert not found.probe.collided.any()  # at the wall, not behind it


def test_the_switch_is_one_field_of_every_law_in_files_labels_and_the_command_line(tmp_path):
    assert L2Law(authority="shared").label == "L2 k=1 E_max=0 shared"
    assert RawLaw().authority is Authority.OPERATOR
    assert make_law("none", {"authority": "shared"}).as_dict()["authority"] == "shared"
    with pytest.raises(ValueError, match="authority"):
        L2Law(authority="pilot")
    labels = [c.label for c in SCENARIO.conditions]
    assert "L2 k=1 E_max=0.05 shared" in labels and "L2 k=1 E_max=0.05" in labels
    shared = SCENARIO.with_authority("shared")
    assert all(c.law.authority is Authority.SHARED for c in shared.conditions)
    assert shared.shadow_render == "L2 k=1 E_max=0.05 shared"
    config = under_authorities(load_sweep(), ["shared"])
    assert all(c.label.endswith(" shared") for c in config.conditions)
    text = tmp_path / "s.toml"
    source = SCENARIO.source.read_text().replace(
        'authorities = ["operator", "shared"]', 'authorities = ["pilot"]'
    )
    text.write_text(source)
    with pytest.raises(stp.ScenarioError, match="authorities"):
        load_scenario(text)
    from safeteleop.apps.cli.main import build_parser

    for command in (
        ["fly", "--authority", "shared"],
        ["ros", "generator", "--authority", "shared"],
        ["reproduce", "--authority", "shared"],
        ["sweep", "--authority", "both"],
    ):
        assert build_parser().parse_args(command).authority in ("shared", "both")
