"""A UAV state no airframe can be in is a fault: the safe state, a named reason, a re-arm.

The issue's states (a twist of −1000 m/s or 1e300, a position 1 km inside the wall), a
jump, a position beyond the workspace; each gives the safe state at the station that
checks states (the ROS generator's), with the numbers in the log, and the loop flies
again only after the state is plausible and the person re-armed. A modelled plant's
station does not check (the simulated study flies through walls on purpose).
"""

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeteleop.config.scenario import load_scenario
from safeteleop.loop.faults import Fault, FaultHandler, FaultPolicy, implausibility
from safeteleop.loop.station import Station

SCENARIO = load_scenario()  # the paper's wall at y = 4
POLICY = FaultPolicy()


def station(plausible=True, policy=POLICY, authority="shared"):
    law = SCENARIO.condition("L2 k=1 E_max=0.05 sampled").law
    law = type(law)(**{**law.__dict__, "authority": authority})
    generator = law.create(
        SCENARIO.barriers,
        SCENARIO.dt,
        SCENARIO.K,
        command_limit=SCENARIO.device.max_command_speed(2),
    )
    return Station(generator, SCENARIO.device, SCENARIO.barriers, 2, policy, plausible=plausible)


def fly(s, states, start=0.0):
    """Step the station through ``(p, v)`` states at 20 Hz, the stylus at rest."""
    steps = []
    for i, (p, v) in enumerate(states):
        t = start + i * SCENARIO.dt
        steps.append(s.control(t, np.array(p, float), np.array(v, float), np.zeros(2), t))
    return steps


CALM = [((0.0, 1.0 + 0.01 * i), (0.0, 0.2)) for i in range(10)]


@pytest.mark.parametrize(
    "bad, words",
    [
        (((0.0, 1.2), (0.0, -1000.0)), "speed 1e+03 m/s"),
        (((0.0, 1.2), (0.0, 1e300)), "speed 1e+300 m/s"),
        (((0.0, 1004.0), (0.0, 0.0)), "1e+03 m inside an obstacle"),
        (((0.0, 60.0), (0.0, 0.0)), "inside an obstacle"),
        (((3.0, 1.1), (0.0, 0.2)), "jumped 3 m"),
        (((-2e4, 1.1), (0.0, 0.2)), "beyond 10000 m"),
    ],
)
@pytest.mark.parametrize("authority", ["operator", "shared"])
def test_an_implausible_state_is_the_safe_state_with_its_reason(bad, words, authority, caplog):
    s = station(authority=authority)
    s.handler.arm(0.0)
    with caplog.at_level(logging.WARNING, logger="safeteleop.loop.faults"):
        steps = fly(s, [*CALM, bad, bad])
    calm, faulted = steps[:10], steps[10:]
    if "jumped" in words:  # the second is where the first was: no jump, but not armed
        assert "not armed" in faulted.pop().fault
    assert all(step.enabled for step in calm[1:])
    for step in faulted:
        assert not step.enabled
        assert np.array_equal(step.command, np.zeros(2)) and np.array_equal(step.F, np.zeros(2))
        assert Fault.IMPLAUSIBLE_STATE.value in step.fault and words in step.fault
    assert any(words in record.getMessage() for record in caplog.records), caplog.text
    assert s.handler.counts[Fault.IMPLAUSIBLE_STATE] == 1


def test_the_loop_flies_again_only_after_a_plausible_state_and_a_re_arm():
    s = station()
    s.handler.arm(0.0)
    fly(s, CALM)
    fly(s, [((0.0, 1.1), (0.0, -1000.0))], start=0.5)
    back = fly(s, [((0.0, 1.1), (0.0, 0.2))] * 3, start=0.55)
    assert not any(step.enabled for step in back)  # plausible again, but not re-armed
    assert "not armed" in back[-1].fault
    assert s.handler.arm(0.7) is None
    again = fly(s, [((0.0, 1.1), (0.0, 0.2))] * 2, start=0.75)
    assert all(step.enabled for step in again)


def test_a_modelled_plants_station_does_not_judge_its_state():
    # The simulated study flies through the wall on purpose (the person keeps authority).
    s = station(plausible=False)
    s.handler.arm(0.0)
    steps = fly(s, [*CALM, ((0.0, 6.0), (0.0, 25.0))])
    assert steps[-1].enabled
    # ... and its command is still bounded by the generator's limit.
    assert np.linalg.norm(steps[-1].command) <= SCENARIO.device.max_command_speed(2) * (1 + 1e-12)


def test_the_limits_come_from_the_policy():
    policy = FaultPolicy(max_speed_m_s=3.0, max_depth_m=0.1, jump_slack_m=0.0, workspace_m=50.0)
    assert implausibility(policy, [0, 0], [2.9, 0], 1.0, None, 0.0) is None
    assert "speed" in implausibility(policy, [0, 0], [3.1, 0], 1.0, None, 0.0)
    assert implausibility(policy, [0, 0], [0, 0], -0.09, None, 0.0) is None
    assert "inside" in implausibility(policy, [0, 0], [0, 0], -0.11, None, 0.0)
    assert implausibility(policy, [0.29, 0], [0, 0], 1.0, (0.0, np.zeros(2)), 0.1) is None
    assert "jumped" in implausibility(policy, [0.31, 0], [0, 0], 1.0, (0.0, np.zeros(2)), 0.1)
    assert "beyond" in implausibility(policy, [51.0, 0], [0, 0], 1.0, None, 0.0)
    with pytest.raises(ValueError, match="max_speed_m_s"):
        FaultPolicy(max_speed_m_s=0.0)
    with pytest.raises(ValueError, match="max_depth_m"):
        FaultPolicy(max_depth_m=math.nan)


finite = st.floats(-1e300, 1e300)
special = st.sampled_from([math.nan, math.inf, -math.inf])


@settings(max_examples=300, deadline=None)
@given(
    p=st.lists(st.one_of(finite, special), min_size=2, max_size=2),
    v=st.lists(st.one_of(finite, special), min_size=2, max_size=2),
    authority=st.sampled_from(["operator", "shared"]),
)
def test_no_random_state_makes_the_station_command_faster_than_the_device(p, v, authority):
    s = station(authority=authority)
    s.handler.arm(0.0)
    fly(s, CALM)
    step = fly(s, [(p, v)], start=0.5)[0]
    assert np.all(np.isfinite(step.command))
    assert np.linalg.norm(step.command) <= SCENARIO.device.max_command_speed(2) * (1 + 1e-12)
    plausible = (
        all(map(math.isfinite, p + v))
        and np.hypot(*v) <= POLICY.max_speed_m_s
        and np.hypot(p[0], p[1] - 1.09) <= POLICY.max_speed_m_s * 0.05 + POLICY.jump_slack_m
    )
    if not plausible:
        assert not step.enabled and np.array_equal(step.command, np.zeros(2))


def test_the_handler_alone_needs_a_clearance_to_judge():
    handler = FaultHandler(POLICY)
    handler.input(0.0, np.zeros(2))
    handler.state(0.0, [0.0, 0.0], [0.0, 5000.0])  # no clearance given: not judged
    assert handler.assess(0.0).enabled
    handler.state(0.05, [0.0, 0.0], [0.0, 5000.0], clearance=4.0)
    verdict = handler.assess(0.05)
    assert Fault.IMPLAUSIBLE_STATE in verdict.active and "speed 5e+03" in verdict.reason
