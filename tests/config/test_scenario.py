"""Scenario files: the shipped paper wall, and malformed files rejected by name and field."""

import textwrap

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from safeteleop.config.scenario import load_scenario, parse_scenario
from safeteleop.config.toml import ScenarioError
from safeteleop.law.authority import Authority
from safeteleop.law.projection.storage import EnergyRate
from safeteleop.law.protocol import Method
from tests.scenarios import MINIMAL, added, refusal, with_table


def write(tmp_path, text, name="scenario.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_the_paper_wall_ships_with_the_package():
    scenario = load_scenario()
    assert scenario.name == "paper_wall"
    assert scenario.dt == 0.05
    np.testing.assert_array_equal(scenario.barriers[0].normal, [0.0, -1.0])
    assert scenario.barriers[0].offset == 4.0
    labels = [c.label for c in scenario.conditions]
    paper = [
        "raw CBF",
        "passivity k=1",
        "passivity k=1 sampled",
        "L2 k=1 E_max=0",
        "L2 k=1 E_max=0 sampled",
        "L2 k=1 E_max=0.05",
        "L2 k=1 E_max=0.05 sampled",
        "L2 k=0.5 E_max=0",
        "L2 k=0.5 E_max=0 sampled",
    ]
    # The paper's conditions, then each under shared autonomy (the file's authorities).
    assert labels == paper + [f"{label} shared" for label in paper]
    assert scenario.authorities == (Authority.OPERATOR, Authority.SHARED)
    sampled = scenario.condition("L2 k=0.5 E_max=0 sampled").law
    assert sampled.energy_rate is EnergyRate.SAMPLED
    assert sampled.storage_scale(scenario.dt) == pytest.approx(0.05)  # dt/(2k)
    assert scenario.shadow_render == "L2 k=1 E_max=0.05"


def test_a_minimal_file_gets_the_documented_defaults(tmp_path):
    scenario = load_scenario(write(tmp_path, MINIMAL))
    assert scenario.K == (1.0, 2.0)
    assert [c.label for c in scenario.conditions] == ["L2 k=1 E_max=0", "L2 k=1 E_max=0 sampled"]
    assert scenario.authorities == (Authority.OPERATOR,)  # the paper's, by default
    assert scenario.conditions[0].law.method is Method.L2
    np.testing.assert_array_equal(scenario.start_velocity, [0.0, 0.0])


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        (("dt = 0.05", "dt = 0.0"), "dt", "a finite number > 0"),
        (("dt = 0.05", 'dt = "fast"'), "dt", "a finite number"),
        (("dt = 0.05", "dt = inf"), "dt", "a finite number"),
        (("dt = 0.05", "dt = nan"), "dt", "a finite number"),
        (("dt = 0.05", "dt = true"), "dt", "a finite number"),
        (("duration = 2.0", "duration = 1e9"), "duration", "<= 3600"),
        (('name = "tiny"', ""), "name", "missing"),
        (("position = [0.0, 0.0]", "position = [0.0]"), "start.position", "2 or 3"),
        (("position = [0.0, 0.0]", 'position = [0.0, "a"]'), "start.position", "finite numbers"),
        (('type = "half_space"', 'type = "cone"'), "barriers[0].type", "one of"),
        (("normal = [0.0, -1.0]", "normal = [0.0, 0.0]"), "barriers[0].normal", "zero vector"),
        (
            ("normal = [0.0, -1.0]", "normal = [0.0, -1.0, 0.0]"),
            "barriers[0].normal",
            "a list of 2 finite numbers",
        ),
        (added("offset = 4.0", 'colour = "red"'), "barriers[0].colour", "unknown"),
        (("times = [0.0, 1.0]", "times = [1.0, 0.0]"), "plan.times", "strictly increasing"),
        (
            ("velocity = [[0.0, 0.0], [0.0, 1.0]]", "velocity = [[0.0, 0.0]]"),
            "plan.velocity",
            "a list of 2 lists",
        ),
        (("velocity = [[0.0, 0.0], [0.0, 1.0]]", ""), "plan", "exactly one of"),
        (('method = "l2"', 'method = "pid"'), "conditions[0].method", "one of"),
        (added('method = "l2"', "k = -1"), "conditions[0].k", ">= 1e-06"),
        (
            added('method = "l2"', "k_v = 1.0"),
            "conditions (L2 k=1 E_max=0)",
            "k*k_v/dt must be in",
        ),
        (added('method = "l2"', "E_max = -0.1"), "conditions[0].E_max", ">= 0"),
        (
            ("[[conditions]]", '[shadow]\nrender = "nope"\n[[conditions]]'),
            "shadow.render",
            "one of",
        ),
        (added("dt = 0.05", 'energy_rates = ["exact"]'), "energy_rates", "'paper'"),
        (added("dt = 0.05", "speed = 3"), "speed", "unknown"),
        (with_table("device", "force_scale = 0.0"), "device.force_scale", "> 0"),
        (with_table("operator", "mass_kg = -1"), "operator.mass_kg", "> 0"),
        (
            with_table("operator", 'reaction_delay_s = "soon"'),
            "operator.reaction_delay_s",
            "a finite number",
        ),
        (
            with_table("device", "force_rate_n_per_s = 0"),
            "device.force_rate_n_per_s",
            "> 0",
        ),
        (with_table("device", "force_ramp_s = -1"), "device.force_ramp_s", "> 0"),
        (with_table("channel", "delay_s = -0.1"), "channel.delay_s", ">= 0"),
        (with_table("channel", "delay_s = inf"), "channel.delay_s", "finite"),
        (with_table("channel", "loss = 1.0"), "channel.loss", "<= 0.99"),
        (with_table("channel", "burst = 0.5"), "channel", "burst must be 0"),
        (
            with_table("channel", 'distribution = "pareto"'),
            "channel.distribution",
            "one of",
        ),
        (with_table("channel", "seed = 1.5"), "channel.seed", "whole number"),
        (with_table("channel", "latency = 1"), "channel.latency", "unknown"),
        (with_table("faults", "stale_state_s = 0"), "faults.stale_state_s", "> 0"),
        (with_table("faults", "rearm = 1"), "faults.rearm", "true or false"),
        (with_table("faults", "stale_input_s = 1e9"), "faults.stale_input_s", "<= 60"),
    ],
)
def test_malformed_files_name_the_file_the_field_and_the_expectation(
    tmp_path, change, field, expected
):
    path, message = refusal(tmp_path, change)
    assert str(path) in message
    assert f"'{field}'" in message or field in message
    assert expected in message


def test_invalid_toml_and_missing_files(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(write(tmp_path, "name = \n"))
    with pytest.raises(ScenarioError, match="cannot be read"):
        load_scenario(tmp_path / "absent.toml")


def test_duplicate_condition_labels_are_rejected(tmp_path):
    text = MINIMAL + '\n[[conditions]]\nmethod = "l2"\n'
    with pytest.raises(ScenarioError, match="labels must be unique"):
        load_scenario(write(tmp_path, text))


def test_channel_faults_and_device_limits_are_read(tmp_path):
    text = MINIMAL.replace(
        "[start]",
        """[device]
force_rate_n_per_s = 50.0
force_ramp_s = 0.5
[channel]
delay_s = 0.1
jitter_s = 0.02
distribution = "normal"
loss = 0.05
burst = 3
seed = 4
[faults]
stale_input_s = 0.3
rearm = false
[start]""",
    )
    scenario = load_scenario(write(tmp_path, text))
    assert scenario.device.force_rate_n_per_s == 50.0 and scenario.device.force_ramp_s == 0.5
    assert scenario.channel.describe() == (
        "delay=0.1,jitter=0.02,distribution=normal,loss=0.05,burst=3.0,seed=4"
    )
    assert scenario.faults.stale_input_s == 0.3 and scenario.faults.rearm is False
    assert scenario.faults.stale_state_s == 0.1  # the default


@given(
    st.dictionaries(
        st.sampled_from(
            [
                "name",
                "dt",
                "duration",
                "start",
                "plan",
                "barriers",
                "conditions",
                "K",
                "device",
                "channel",
                "faults",
                "x",
            ]
        ),
        st.one_of(
            st.none(),
            st.integers(),
            st.floats(),
            st.text(max_size=5),
            st.lists(st.floats(), max_size=3),
            st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
        ),
        max_size=8,
    )
)
def test_any_malformed_data_gives_the_documented_error(data):
    data = {k: v for k, v in data.items() if v is not None}
    try:
        parse_scenario(data, source=__import__("pathlib").Path("fuzz.toml"))
    except ScenarioError as error:
        assert str(error).startswith("fuzz.toml: ")


def test_a_vehicle_radius_grows_every_barrier_and_overrides_the_plants(tmp_path):
    text = (
        MINIMAL.replace("dt = 0.05", "dt = 0.05\nvehicle_radius = 0.3")
        + """
[[barriers]]
type = "sphere"
center = [2.0, 1.0]
radius = 0.5
"""
    )
    scenario = load_scenario(write(tmp_path, text))
    assert scenario.vehicle_radius == scenario.airframe_radius == 0.3
    assert scenario.barriers[0].offset == pytest.approx(3.7)
    assert scenario.barriers[1].radius == pytest.approx(0.8)

    def sizes(barriers):
        return [b.offset if hasattr(b, "offset") else b.radius for b in barriers]

    assert sizes(scenario.geometry) == [4.0, 0.5]
    for plant in ("point", "mujoco"):  # the file's radius wins
        assert sizes(scenario.for_plant(plant).barriers) == sizes(scenario.barriers)
    plain = load_scenario(write(tmp_path, MINIMAL, "plain.toml"))
    assert plain.vehicle_radius is None and plain.airframe_radius == 0.0
    assert sizes(plain.for_plant("point").barriers) == [4.0]  # the paper's point
    assert plain.for_plant("mujoco").airframe_radius == pytest.approx(0.23)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("-0.1", "vehicle_radius"),
        ("nan", "vehicle_radius"),
        ("1e9", "vehicle_radius"),
        ("4.5", "start.position"),  # the airframe would start inside the wall
    ],
)
def test_a_bad_vehicle_radius_is_refused_by_name(tmp_path, value, match):
    text = MINIMAL.replace("dt = 0.05", f"dt = 0.05\nvehicle_radius = {value}")
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, text))
