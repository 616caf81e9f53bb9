"""Run-time faults: the fault handler, the device's force output, and the loops that use them."""

import dataclasses
import math
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from safeteleop.apps.live import LiveSession
from safeteleop.config.laws import condition_for
from safeteleop.config.scenario import load_scenario
from safeteleop.law.generators import L2GainGenerator
from safeteleop.loop.channel import ChannelModel
from safeteleop.loop.device import ForceOutput
from safeteleop.loop.faults import Fault, FaultHandler, FaultPolicy
from safeteleop.loop.plants import DoubleIntegrator

SCENARIO = load_scenario()
DEVICE = SCENARIO.device
SERVO = DEVICE.servo_period
DT = SCENARIO.dt
TICKS = round(DT / SERVO)
RAMP_TICKS = round(DEVICE.force_ramp_s / SERVO)


class Station(RuleBasedStateMachine):
    """The operator station as the loops run it: messages at any times, NaN in them,
    re-arm requests; the watchdogs, a real L2 law and the device output."""

    @initialize(timeout_input=st.floats(0.05, 1.0), timeout_state=st.floats(0.05, 0.5))
    def start(self, timeout_input, timeout_state):
        self.policy = FaultPolicy(stale_input_s=timeout_input, stale_state_s=timeout_state)
        self.handler = FaultHandler(self.policy)
        self.output = ForceOutput(DEVICE, 2)
        self.law = L2GainGenerator(SCENARIO.barriers, DT, k=1.0, E_max=0.05)
        self.now = 0.0
        self.last_input = -math.inf
        self.last_state = -math.inf
        self.input_finite = self.state_finite = True
        self.disabled_since = 0.0
        self.latched = False  # an input fault happened and no re-arm succeeded since
        self.x2d = np.zeros(2)
        self.p, self.v = np.array([0.0, 3.0]), np.zeros(2)
        self.command = np.zeros(2)
        self.forces = []

    @rule(x=st.floats(-2.0, 2.0) | st.just(math.nan), y=st.floats(-2.0, 2.0), rest=st.booleans())
    def input_arrives(self, x, y, rest):
        self.x2d = np.zeros(2) if rest and math.isfinite(x) else np.array([x, y])
        self.handler.input(self.now, self.x2d)
        self.last_input = self.now
        self.input_finite = bool(np.all(np.isfinite(self.x2d)))

    @rule(y=st.floats(-1.0, 3.9) | st.just(math.inf), vy=st.floats(-3.0, 3.0))
    def state_arrives(self, y, vy):
        self.p, self.v = np.array([0.0, y]), np.array([0.0, vy])
        self.handler.state(self.now, self.p, self.v)
        self.last_state = self.now
        self.state_finite = bool(np.all(np.isfinite(self.p)))

    @rule()
    def arm(self):
        if self.handler.arm(self.now) is None:
            self.latched = False

    @rule(periods=st.integers(1, 20))
    def time_passes(self, periods):
        for _ in range(periods):
            verdict = self.handler.assess(self.now)
            input_bad = self.last_input > -math.inf and (
                self.now - self.last_input > self.policy.stale_input_s or not self.input_finite
            )
            state_bad = self.last_state > -math.inf and (
                self.now - self.last_state > self.policy.stale_state_s or not self.state_finite
            )
            if input_bad:
                self.latched = True
            # Independent statement of the rules: any fault, no data yet, or not re-armed → off.
            expected = (
                not input_bad
                and not state_bad
                and self.last_input > -math.inf
                and self.last_state > -math.inf
                and not self.latched
            )
            assert verdict.enabled == expected, verdict
            assert bool(verdict.active) == (input_bad or state_bad)
            if verdict.enabled:
                F = self.law.step(self.p, self.v, self.x2d)
                self.command = self.x2d
            else:
                F = np.zeros(2)
                self.command = np.zeros(2)
                if self.disabled_since is None:
                    self.disabled_since = self.now
            if verdict.enabled:
                self.disabled_since = None
            self.output.hold(DEVICE.device_force(F) if verdict.enabled else None, verdict.enabled)
            for _ in range(TICKS):
                self.forces.append((self.now, self.output.tick().copy(), self.disabled_since))
            self.now += DT

    @invariant()
    def outputs_are_finite_and_within_the_device(self):
        assert np.all(np.isfinite(self.command))
        for _, force, _ in self.forces[-TICKS:]:
            assert np.all(np.isfinite(force))
            assert np.linalg.norm(force) <= DEVICE.peak_force_n + 1e-12

    @invariant()
    def stale_means_zero_command_and_then_zero_force(self):
        if (
            self.last_input > -math.inf
            and self.now - DT - self.last_input > self.policy.stale_input_s
        ):
            assert not self.command.any()
        for t, force, since in self.forces[-TICKS:]:
            if since is not None and t - since >= DEVICE.force_ramp_s - 1e-9:
                assert not force.any(), (t, since, force)


Station.TestCase.settings = settings(max_examples=150, stateful_step_count=40, deadline=None)
TestStation = Station.TestCase
TestStation = pytest.mark.slow(TestStation)


def test_recovery_needs_fresh_data_and_for_the_operator_a_re_arm():
    handler = FaultHandler(FaultPolicy())
    assert handler.assess(0.0).waiting and not handler.assess(0.0).enabled
    handler.input(0.0, [0.0, 0.5])
    handler.state(0.0, [0.0, 0.0], [0.0, 0.0])
    assert handler.assess(0.05).enabled  # the first input needs no arming
    assert handler.assess(0.2).active == {Fault.STALE_STATE}
    handler.state(0.25, [0.0, 0.1], [0.0, 0.0])
    assert handler.assess(0.25).enabled  # the UAV state recovers by itself
    handler.state(0.55, [0.0, 0.1], [0.0, 0.0])
    verdict = handler.assess(0.6)  # input 0.6 s old
    assert Fault.STALE_INPUT in verdict.active and not verdict.enabled
    handler.state(0.6, [0.0, 0.1], [0.0, 0.0])
    handler.input(0.6, [0.0, 0.5])  # fresh, but the hand is not at rest
    assert not handler.assess(0.6).enabled and "re-arm" in handler.assess(0.6).reason
    assert handler.arm(0.6) == "stylus not at rest (bring it into the dead-zone)"
    handler.input(0.62, [0.0, 0.0])
    assert handler.arm(0.62) is None
    assert handler.assess(0.62).enabled
    assert handler.summary()["stale_state"] == 1 and handler.summary()["stale_input"] == 1
    assert [(round(t, 2), f, a) for t, f, a in handler.events] == [
        (0.2, Fault.STALE_STATE, True),
        (0.25, Fault.STALE_STATE, False),
        (0.6, Fault.STALE_INPUT, True),
        (0.6, Fault.STALE_INPUT, False),
    ]


def test_non_finite_samples_are_faults_with_reasons():
    handler = FaultHandler(FaultPolicy())
    handler.input(0.0, [np.nan, 0.0])
    handler.state(0.0, [0.0, np.inf], [0.0, 0.0])
    verdict = handler.assess(0.0)
    assert verdict.active == {Fault.NONFINITE_INPUT, Fault.NONFINITE_STATE}
    assert "operator input not finite" in verdict.reason
    assert "UAV state not finite" in verdict.reason and "command zero" in verdict.reason


@pytest.mark.parametrize(
    "name, value", [("stale_input_s", 0.0), ("stale_state_s", -1.0), ("stale_command_s", math.nan)]
)
def test_policy_rejects_bad_timeouts(name, value):
    with pytest.raises(ValueError, match=name):
        FaultPolicy(**{name: value})


@pytest.mark.slow
@settings(max_examples=200)
@given(
    targets=st.lists(st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)), min_size=1, max_size=8),
    rate=st.floats(1.0, 1000.0),
)
def test_force_rate_is_limited_once_the_output_is_on(targets, rate):
    device = dataclasses.replace(DEVICE, force_rate_n_per_s=rate)
    output = ForceOutput(device, 2)
    output.hold(np.zeros(2), True)
    for _ in range(RAMP_TICKS):  # fully on
        output.tick()
    previous = output.force_n.copy()
    for target in targets:
        output.hold(np.array(target), True)
        for _ in range(TICKS):
            force = output.tick()
            assert np.linalg.norm(force - previous) <= rate * SERVO + 1e-12
            assert np.linalg.norm(force) <= device.peak_force_n + 1e-12
            previous = force.copy()
    # With time enough it reaches the (clamped) target.
    for _ in range(round((2 * device.peak_force_n / rate) / DT) + 1):
        output.hold(np.array(targets[-1]), True)
        for _ in range(TICKS):
            output.tick()
    np.testing.assert_allclose(output.force_n, device.clamped(np.array(targets[-1])), atol=1e-9)


def test_output_ramps_on_without_a_kick_and_ramps_off():
    device = dataclasses.replace(DEVICE, force_rate_n_per_s=math.inf)
    output = ForceOutput(device, 2)
    forces = []
    for _ in range(6):
        output.hold(np.array([0.0, 2.0]), True)
        forces += [output.tick()[1] for _ in range(TICKS)]
    # Linear ramp over force_ramp_s: 2 N · (j+1)/200 at tick j, then 2 N.
    expected = np.minimum(1.0, np.arange(1, len(forces) + 1) / RAMP_TICKS) * 2.0
    np.testing.assert_allclose(forces, expected, atol=1e-12)
    off = []
    for _ in range(6):
        output.hold(None, False)  # a fault: ramp the last force down
        off += [output.tick()[1] for _ in range(TICKS)]
    np.testing.assert_allclose(off, np.maximum(0.0, 2.0 - expected), atol=1e-12)


def test_continuous_force_budget_warns_when_its_thermal_model_says():
    tau = DEVICE.thermal_time_constant_s
    limit = DEVICE.continuous_force_n
    output = ForceOutput(dataclasses.replace(DEVICE, force_ramp_s=SERVO), 1)
    # Mean square of a 1 N step after t: 1 − exp(−t/τ); crosses 0.88² at −τ·ln(1 − 0.88²).
    crossing = -tau * math.log(1.0 - limit**2)
    t, warned_at = 0.0, None
    while t < crossing + 2.0 and warned_at is None:
        output.hold(np.array([1.0]), True)
        for _ in range(TICKS):
            output.tick()
        t += DT
        if output.over_budget:
            warned_at = t
    assert warned_at == pytest.approx(crossing, abs=0.1)
    quiet = ForceOutput(DEVICE, 1)
    for _ in range(round(200.0 / DT)):  # 0.85 N for 200 s never exceeds 0.88 N RMS
        quiet.hold(np.array([0.85]), True)
        for _ in range(TICKS):
            quiet.tick()
        assert not quiet.over_budget


def fly(channel=None, plant=None, duration=12.0):
    events = []
    run = SCENARIO.shortened(duration).simulate(
        SCENARIO.condition("L2 k=1 E_max=0.05").law,
        plant or "point",
        channel=channel,
        on_fault=lambda *event: events.append(event),
    )
    return run, events


def test_simulation_under_a_lossy_link_gives_the_safe_state_while_the_state_is_stale():
    run, events = fly(ChannelModel(delay_s=0.05, loss=0.4, burst=6.0, seed=3))
    assert run.faults["stale_state"] > 3 and run.channel["state"]["lost"] > 50
    assert (
        sum(active for _, f, active in events if f is Fault.STALE_STATE)
        == run.faults["stale_state"]
    )
    paused = ~run.enabled
    assert paused.any() and not np.all(paused)
    assert np.all(run.x2d[paused] == 0.0) and np.all(run.F[paused] == 0.0)
    # The device force is zero once a pause has lasted the ramp time.
    servo_paused = np.repeat(paused, TICKS)
    run_length = np.zeros(servo_paused.size)
    for i in range(1, servo_paused.size):
        run_length[i] = run_length[i - 1] + 1 if servo_paused[i] else 0
    settled = servo_paused & (run_length >= RAMP_TICKS)
    assert settled.any() and np.all(run.servo_force_n[settled] == 0.0)
    assert np.all(np.isfinite(run.servo_force_n))


class BlowsUp(DoubleIntegrator):
    """A plant whose state estimate turns to NaN after 5 s (a diverged estimator)."""

    def __init__(self):
        super().__init__(2)
        self.time = 0.0

    def reset(self, position, velocity):
        super().reset(position, velocity)
        self.time = 0.0

    def step(self, u, dt, w=None):
        super().step(u, dt, w)
        self.time += dt

    @property
    def position(self):
        p = super().position
        return np.full_like(p, np.nan) if 5.0 <= self.time < 6.0 else p


def test_non_finite_state_is_a_fault_not_a_crash():
    run, _ = fly(plant=BlowsUp(), duration=8.0)
    assert run.faults["nonfinite_state"] == 1
    bad = (run.t >= 5.0) & (run.t < 6.0)
    assert not run.enabled[bad].any() and np.all(run.F[bad] == 0.0)
    assert np.all(run.x2d[bad] == 0.0)
    assert run.enabled[run.t > 6.1].all()  # fresh finite state: recovered
    assert np.all(np.isfinite(run.F)) and np.all(np.isfinite(run.servo_force_n))


def test_a_delay_alone_is_not_a_fault():
    run, _ = fly(ChannelModel(delay_s=0.3))
    assert run.faults["stale_state"] == 0 and run.faults["stale_command"] == 0
    assert run.enabled[run.t >= 0.3].all()  # waiting for the first state only
    assert not run.enabled[run.t < 0.3].any()


def test_live_loop_input_faults_and_re_arm(tmp_path):
    session = LiveSession(
        SCENARIO,
        "point",
        condition_for("l2", k=1.0, E_max=0.05),
        "keyboard",
        tmp_path / "live.mcap",
    )
    thread = threading.Thread(target=session.run, daemon=True)
    feeding = threading.Event()
    value = [np.array([0.0, 0.04])]

    def feed():
        while not session.stop_event.is_set():
            if feeding.is_set():
                session.input.update(value[0].copy(), "keyboard")
            time.sleep(0.01)

    def until(predicate, timeout=5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate(session.status()):
                return True
            time.sleep(0.02)
        return False

    feeder = threading.Thread(target=feed, daemon=True)
    thread.start()
    feeder.start()
    try:
        assert until(lambda s: "waiting" in s["fault"])
        feeding.set()
        assert until(lambda s: s["fault"] == "" and s.get("x2d", [0, 0])[1] > 0.1)
        value[0] = np.array([np.nan, 0.04])  # a broken input device
        assert until(lambda s: "operator input not finite" in s["fault"])
        assert until(lambda s: s["x2d"] == [0.0, 0.0])
        value[0] = np.array([0.0, 0.04])
        assert until(lambda s: "re-arm" in s["fault"] and not s["armed"])
        session.request(arm=True)  # refused: the stylus is pushed
        assert until(lambda s: "not at rest" in s["arm"])
        value[0] = np.zeros(2)
        session.request(arm=True)
        assert until(lambda s: s["armed"] and s["fault"] == "")
        feeding.clear()  # the page goes away
        assert until(lambda s: "operator input stale" in s["fault"])
        assert until(lambda s: s["force_n"] == 0.0 and s["x2d"] == [0.0, 0.0])
    finally:
        session.stop()
        thread.join(timeout=10)
    counts = session.handler.summary()
    assert counts["nonfinite_input"] == 1 and counts["stale_input"] == 1
    from safeteleop.io.recording import read_log, read_summary

    messages, _ = read_log(tmp_path / "live.mcap")
    kinds = [(m["fault"], m["active"]) for m in messages["/faults"]]
    assert ("nonfinite_input", True) in kinds and ("stale_input", True) in kinds
    assert read_summary(tmp_path / "live.mcap")["faults"] == {
        "nonfinite_input": 1,
        "stale_input": 1,
    }
