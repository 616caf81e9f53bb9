"""The one simulation loop: rates, holds, the deadbeat plant, disturbances, shadow runs."""

import dataclasses

import numpy as np
import pytest

import safeteleop as stp
from safeteleop.config.scenario import load_scenario
from safeteleop.loop.device import DeviceProfile
from safeteleop.loop.plants import Gust
from safeteleop.loop.simulation import shadow_forces

SCENARIO = load_scenario().shortened(6.0)


def fly(condition_label="L2 k=1 E_max=0.05", scenario=SCENARIO, **options):
    return scenario.simulate(scenario.condition(condition_label).law, **options)


def test_rates_and_holds():
    run = fly()
    assert run.t.size == 120  # 6 s at 20 Hz
    assert run.servo_t.size == 6000  # 6 s at 1 kHz
    # The device force is held over each control period.
    held = run.servo_force_n.reshape(120, 50, 2)
    np.testing.assert_array_equal(held, np.repeat(held[:, :1], 50, axis=1))
    np.testing.assert_array_equal(held[:, 0], run.force_n)


def test_the_deadbeat_plant_reaches_the_command_in_one_period():
    run = fly()
    np.testing.assert_allclose(run.v[1:], run.x2d[:-1], atol=1e-12)
    np.testing.assert_allclose(run.u_ref, (run.x2d - run.v) / SCENARIO.dt)
    np.testing.assert_allclose(run.u_cbf - run.u_ref, run.F_ref)


def test_a_gust_pushes_the_uav_only_while_it_blows():
    calm = fly()
    gust = Gust(start_s=4.0, duration_s=0.5, acceleration=(2.0, 0.0))
    gusty = fly(disturbance=gust)
    before = calm.servo_t < 4.0
    np.testing.assert_array_equal(calm.servo_p[before], gusty.servo_p[before])
    # The deadbeat controller rejects it within a period, but the drift stays.
    assert gusty.servo_p[-1, 0] > calm.servo_p[-1, 0] + 0.01
    assert gust(3.9) is None
    np.testing.assert_allclose(gust(4.25), [2.0, 0.0])


def test_shadow_of_the_rendered_law_reproduces_the_flight():
    flight = fly()
    again = shadow_forces(
        SCENARIO.condition("L2 k=1 E_max=0.05").law.create(
            SCENARIO.barriers, SCENARIO.dt, SCENARIO.K
        ),
        flight,
    )
    np.testing.assert_array_equal(again.F, flight.F)
    np.testing.assert_array_equal(again.energy, flight.energy)


def test_the_same_generator_objects_as_the_library():
    condition = SCENARIO.condition("passivity k=1")
    generator = condition.law.create(SCENARIO.barriers, SCENARIO.dt, SCENARIO.K)
    assert isinstance(generator, stp.PassivityGenerator)
    assert isinstance(generator, stp.HapticGenerator)


def test_control_period_must_be_whole_servo_periods():
    scenario = dataclasses.replace(SCENARIO, device=DeviceProfile(servo_rate_hz=333.0))
    with pytest.raises(ValueError, match="whole number of servo periods"):
        fly(scenario=scenario)


def test_the_cue_makes_the_operator_stop_short_of_the_wall():
    # Without the voluntary reaction the person never responds: the plan's fast approach
    # ends in the wall; with it, the L2 force keeps the UAV out.
    full = load_scenario()
    ignoring = dataclasses.replace(
        full, operator=dataclasses.replace(full.operator, reaction_gain_m_per_n=0.0)
    )
    blind = fly("L2 k=1 E_max=0.05", scenario=ignoring)
    heeding = fly("L2 k=1 E_max=0.05", scenario=full)
    assert np.max(blind.servo_p[:, 1]) > 4.0
    assert np.max(heeding.servo_p[:, 1]) < 4.0
