"""The MuJoCo quadrotor plant, flown by the same force laws."""

import dataclasses

import numpy as np
import pytest

import safeteleop as stp
from safeteleop.config.scenario import load_scenario
from safeteleop.io.recording import read_log
from safeteleop.law.registry import RawLaw
from safeteleop.loop.quadrotor import MujocoQuadrotor, QuadrotorParams
from safeteleop.study.reproduce import reproduce, slug

WALL = stp.HalfSpace((0.0, -1.0), 4.0)


@pytest.fixture(scope="module")
def quadrotor():
    return MujocoQuadrotor([WALL], 2, [0.0, 0.0])


def test_hover_holds_position(quadrotor):
    quadrotor.reset([0.5, 1.0], [0.0, 0.0])
    for _ in range(5000):
        quadrotor.step(np.zeros(2), 0.001)
    np.testing.assert_allclose(quadrotor.position, [0.5, 1.0], atol=1e-3)
    assert quadrotor.data.qpos[2] == pytest.approx(1.5, abs=1e-3)
    assert quadrotor.tilt_deg < 0.1


def test_a_step_in_commanded_acceleration_is_tracked(quadrotor):
    # 1 m/s² along y from hover: measured 10–90 % rise time about 0.05 s (attitude loop at
    # 40 rad/s), steady-state error below 0.1 %.
    quadrotor.reset([0.0, 0.0], [0.0, 0.0])
    velocity = []
    for _ in range(1500):
        quadrotor.step(np.array([0.0, 1.0]), 0.001)
        velocity.append(quadrotor.velocity[1])
    acceleration = np.gradient(np.array(velocity), 0.001)
    t = (np.arange(1500) + 1) * 1e-3
    rise = t[np.argmax(acceleration >= 0.9)] - t[np.argmax(acceleration >= 0.1)]
    assert 0.0 < rise < 0.1
    assert abs(acceleration[-500:].mean() - 1.0) < 1e-3
    assert quadrotor.tilt_deg == pytest.approx(np.degrees(np.arctan(1.0 / 9.81)), abs=0.05)


def test_tilt_is_limited(quadrotor):
    quadrotor.reset([0.0, 0.0], [0.0, 0.0])
    for _ in range(300):
        quadrotor.step(np.array([0.0, 40.0]), 0.001)
    assert quadrotor.tilt_deg <= QuadrotorParams().max_tilt_deg + 1.0
    assert quadrotor.data.qpos[2] == pytest.approx(1.5, abs=0.05)


def test_flying_into_the_wall_with_the_raw_command_registers_a_collision():
    scenario = load_scenario()
    ignoring = dataclasses.replace(
        scenario, operator=dataclasses.replace(scenario.operator, reaction_gain_m_per_n=0.0)
    )
    plant = MujocoQuadrotor(scenario.barriers, 2, scenario.start_position)
    run = ignoring.simulate(RawLaw(), plant)
    assert run.servo_contact.any()
    assert not run.servo_contact[: int(19.0 / 0.001)].any()  # only in the fast approach


def test_the_first_person_view_shows_the_wall(quadrotor):
    quadrotor.reset([0.0, 2.0], [0.0, 0.0])
    frame = quadrotor.render("fpv")
    assert frame.shape == (240, 320, 3)
    assert frame.std() > 10
    red = frame[..., 0].astype(int) > frame[..., 2].astype(int) + 40
    assert red.mean() > 0.3  # the brick wall fills much of the view


@pytest.mark.slow
def test_reproduce_on_mujoco_uses_the_same_force_laws(tmp_path):
    scenario = load_scenario().shortened(6.0)
    metrics = reproduce(scenario, tmp_path, plant="mujoco", video=True)
    assert metrics["plant"] == "mujoco"
    comparison = metrics["plant_comparison"]
    assert comparison["condition"] == scenario.shadow_render
    for plant in ("point", "mujoco"):
        assert np.isfinite(comparison[plant]["margin"])
    assert (tmp_path / "plant_comparison.png").exists()
    messages, metadata = read_log(
        tmp_path / "logs" / "closed_loop" / f"{slug('L2 k=1 E_max=0')}.mcap"
    )
    assert metadata["plant"] == "mujoco"
    assert len(messages["/servo"]) == 6000
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(tmp_path / "video" / "shadow_fpv.mp4"))
    meta = next(reader)
    assert meta["size"] == (320, 240)
    assert sum(1 for _ in reader) == pytest.approx(90, abs=2)  # 6 s at 15 fps


@pytest.mark.slow
def test_the_airframe_radius_keeps_the_rotors_off_the_wall_with_every_l2_law():
    """MuJoCo's barriers are grown by its rotor tips (0.23 m): no L2 law touches the wall."""
    from safeteleop.law.cbf.barriers import barrier_values

    base = load_scenario()
    scenario = base.for_plant("mujoco")
    assert scenario.airframe_radius == pytest.approx(QuadrotorParams().airframe_radius_m)
    assert scenario.airframe_radius == pytest.approx(0.23)
    assert scenario.barriers[0].offset == pytest.approx(4.0 - 0.23)
    assert scenario.geometry[0].offset == 4.0  # the wall MuJoCo builds
    for condition in scenario.conditions:
        if condition.law.method.value != "l2":
            continue
        run = scenario.simulate(condition.law, scenario.plant("mujoco"))
        assert not run.servo_contact.any(), condition.label
        centre = barrier_values(scenario.geometry, run.servo_p).min()
        assert centre > 0.2, (condition.label, centre)  # the centre kept away
    # Without the airframe, the same law lets the centre come within a rotor of the wall.
    run = base.simulate(base.condition("L2 k=1 E_max=0").law, base.plant("mujoco"))
    assert barrier_values(base.barriers, run.servo_p).min() < 0.2
