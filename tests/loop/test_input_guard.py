"""Every input path is bounded by the device: no command beyond its reach, glitches refused."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safeteleop.config.scenario import load_scenario
from safeteleop.law.registry import L2Law
from safeteleop.loop.device import DeviceProfile, InputGuard
from safeteleop.loop.faults import Fault, FaultPolicy
from safeteleop.loop.station import Station

SCENARIO = load_scenario()
huge = st.floats(-1e300, 1e300, allow_nan=False)


@pytest.mark.parametrize(
    "device",
    [
        DeviceProfile(),
        DeviceProfile(velocity_gain=35.0, dead_zone_m=0.004, workspace_half_m=(0.2, 0.05, 0.1)),
    ],
    ids=["touch", "other"],
)
@settings(max_examples=200)
@given(d=st.lists(huge, min_size=3, max_size=3))
def test_no_displacement_commands_more_than_the_device_reaches(device, d):
    for m in (2, 3):
        x2d = device.commanded_velocity(np.array(d[:m]))
        reach = device.workspace(m)
        assert np.all(np.isfinite(x2d))
        assert np.all(np.abs(x2d) <= device.velocity_gain * reach * (1 + 1e-12))
        assert np.linalg.norm(x2d) <= device.max_command_speed(m) * (1 + 1e-12)


def test_a_non_finite_displacement_stays_non_finite_for_the_watchdog():
    x2d = DeviceProfile().commanded_velocity(np.array([math.nan, 0.01]))
    assert np.isnan(x2d).any()


def test_the_guard_clamps_to_the_workspace_and_says_so():
    guard = InputGuard(DeviceProfile(), 2)
    d, flagged = guard.check(0.0, np.array([0.0, 1e6]))
    np.testing.assert_array_equal(d, [0.0, 0.08])
    assert flagged
    d, flagged = guard.check(0.05, np.array([0.0, 0.05]))
    np.testing.assert_array_equal(d, [0.0, 0.05])
    assert not flagged


def test_the_guard_refuses_a_jump_no_hand_can_make():
    device = DeviceProfile(max_stylus_speed_m_per_s=10.0)
    guard = InputGuard(device, 2)
    guard.check(0.0, np.array([0.0, -0.06]))
    d, flagged = guard.check(0.001, np.array([0.0, 0.06]))  # 12 cm in 1 ms: 120 m/s
    np.testing.assert_array_equal(d, [0.0, -0.06])  # the last plausible sample
    assert flagged
    d, flagged = guard.check(0.030, np.array([0.0, 0.06]))  # 12 cm in 30 ms: 4 m/s
    np.testing.assert_array_equal(d, [0.0, 0.06])
    assert not flagged


def test_a_key_press_of_the_page_is_a_plausible_jump():
    device = SCENARIO.device
    guard = InputGuard(device, 2)
    reach = device.workspace(2) * 0.7  # what a key sets (flight.html)
    guard.check(0.0, np.zeros(2))
    _, flagged = guard.check(0.016, reach)  # the page sends every 16 ms
    assert not flagged


def station():
    law = L2Law(k=1.0, E_max=0.05).create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    return Station(law, SCENARIO.device, SCENARIO.barriers, 2, FaultPolicy())


def test_the_station_flies_a_huge_displacement_at_the_device_s_reach_and_counts_it():
    s = station()
    p, v = np.array([0.0, 0.0]), np.zeros(2)
    s.control(0.0, p, v, np.zeros(2), 0.0)
    step = s.control(0.05, p, v, np.array([0.0, 1e6]), 0.05)
    assert np.linalg.norm(step.x2d) <= SCENARIO.device.max_command_speed(2) * (1 + 1e-12)
    np.testing.assert_allclose(step.x2d, SCENARIO.device.commanded_velocity([0.0, 0.08]))
    assert s.handler.summary()["input_out_of_range"] == 1
    assert (0.05, Fault.INPUT_OUT_OF_RANGE, True) in s.handler.events
    step = s.control(0.10, p, v, np.array([0.0, 0.04]), 0.10)
    assert (0.10, Fault.INPUT_OUT_OF_RANGE, False) in s.handler.events
    assert step.enabled  # a clamped input is flown; only non-finite or stale input stops


@pytest.mark.parametrize(
    "raw",
    [
        '{"d": 5}',
        '{"d": null}',
        '{"d": true}',
        '{"d": [true, 0]}',
        '{"d": [0]}',
        '{"d": "ab"}',
        "[1, 2]",
        "5",
        "not json",
        '{"d": [[0, 1], 2]}',
        "[" * 100_000 + "]" * 100_000,
        '{"d": [0, 0.01], "pad": "' + "x" * 5000 + '"}',
    ],
)
def test_a_malformed_page_message_is_ignored_not_an_error(raw):
    from safeteleop.apps.live.page import read_message

    assert read_message(raw, 2) == ("", None)


def test_page_messages_that_mean_something():
    from safeteleop.apps.live.page import read_message

    kind, d = read_message('{"d": [0.01, 0.02, 9], "source": "gamepad"}', 2)
    assert kind == "gamepad"
    np.testing.assert_array_equal(d, [0.01, 0.02])
    assert read_message('{"arm": true}', 2) == ("arm", None)
    kind, d = read_message('{"d": [NaN, 0], "source": "evil"}', 2)  # the watchdog names it
    assert kind == "keyboard" and np.isnan(d[0])


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_an_infinite_displacement_is_a_fault_not_full_stick(bad):
    # '{"d": [0, Infinity]}' from the page once flew 1.4 m/s with no fault: clipped to the
    # workspace, infinity became a full deflection. It stays non-finite now.
    assert np.isnan(DeviceProfile().commanded_velocity(np.array([0.0, bad]))).any()
    generator = L2Law().create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    s = Station(generator, SCENARIO.device, SCENARIO.barriers, 2, FaultPolicy())
    p, v = np.zeros(2), np.zeros(2)
    s.control(0.0, p, v, np.zeros(2), 0.0)
    step = s.control(0.05, p, v, np.array([0.0, bad]), 0.05)
    assert not step.enabled and Fault.NONFINITE_INPUT.value in step.fault
    assert np.array_equal(step.command, np.zeros(2))
    assert s.handler.summary()["nonfinite_input"] == 1


@pytest.mark.parametrize(
    "raw",
    ['{"d": [0, Infinity]}', '{"d": [-Infinity, 0]}', '{"d": ["x", 0]}', '{"d": [0, null]}'],
)
def test_a_page_message_that_is_not_a_finite_number_is_read_as_non_finite(raw):
    from safeteleop.apps.live.page import read_message

    kind, d = read_message(raw, 2)
    assert kind == "keyboard" and d.shape == (2,) and not np.all(np.isfinite(d))
