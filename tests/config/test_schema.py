"""The configuration schema is what the parsers read: no key more, no key less.

The documentation's configuration reference is generated from
:mod:`safeteleop.config.schema`, so it must list exactly the keys the scenario and sweep
parsers accept. Every ``Table`` the parsers finish records the keys it was asked for;
those must be the schema's (and the fields of the dataclass or the laws a section
names), and a file that gives every key of the schema must parse.
"""

import dataclasses
import re

import pytest

from safeteleop.config import schema, toml
from safeteleop.config.scenario import load_scenario
from safeteleop.config.sweep import load_sweep
from safeteleop.law.laws import LAWS


def declared(section):
    """Every key a table of ``section`` may give."""
    names = {key.name for key in section.keys}
    names |= {key.name for _, keys in section.variants for key in keys}
    if section.fields_of is not None:
        names |= {spec.name for spec in dataclasses.fields(section.fields_of)}
    if section.laws:
        names |= {"method"} | {
            spec.name for law in LAWS.values() for spec in dataclasses.fields(law)
        }
    return names


@pytest.fixture
def asked(monkeypatch):
    """The keys each table path was asked for, as the parser finishes it."""
    seen = {}
    finish = toml.Table.finish

    def recording(table):
        path = re.sub(r"\[\d+\]", "", table.path)
        seen.setdefault(table.source.suffix and table.source.stem, {}).setdefault(
            path, set()
        ).update(table.used | set(table.data))
        finish(table)

    monkeypatch.setattr(toml.Table, "finish", recording)
    return seen


def sections_of(sections):
    return {section.path: section for section in sections}


@pytest.mark.parametrize(
    ("load", "sections", "name"),
    [
        (load_scenario, schema.SCENARIO, None),
        (load_sweep, schema.SWEEP, "stability"),
        (load_sweep, schema.SWEEP, "network"),
    ],
)
def test_every_key_the_parser_reads_is_in_the_schema(asked, load, sections, name):
    source = load(name).source if name else load().source
    known = sections_of(sections)
    # a sweep's scenes hold barriers: their tables are the scenario's [[barriers]]
    known.setdefault("scenes.barriers", schema.section(schema.SCENARIO, "barriers"))
    for path, keys in asked[source.stem].items():
        assert path in known, f"the parser reads a table {path!r} the schema does not declare"
        extra = (
            keys
            - declared(known[path])
            - {
                section.path.split(".")[-1]
                for section in sections
                if section.path.startswith(f"{path}.") or (not path and "." not in section.path)
            }
        )
        assert not extra, f"{path or 'top level'}: keys {sorted(extra)} not in the schema"


def full_scenario():
    """A scenario that gives every key of the schema once (the plan by velocity)."""
    return """
name = "full"
description = "every key"
dt = 0.05
duration = 2.0
K = [1.0, 2.0]
energy_rates = ["paper"]
authorities = ["operator", "shared"]
vehicle_radius = 0.1
[start]
position = [0.0, 0.0]
velocity = [0.0, 0.0]
[[barriers]]
type = "half_space"
normal = [0.0, -1.0]
offset = 4.0
[[barriers]]
type = "sphere"
center = [3.0, 3.0]
radius = 0.5
[[barriers]]
type = "vertical_cylinder"
center_xy = [-3.0, 3.0]
radius = 0.5
[device]
force_rate_n_per_s = 100.0
workspace_half_m = [0.06, 0.08, 0.035]
velocity_gain = 20.0
dead_zone_m = 0.01
force_scale = 0.3
peak_force_n = 3.3
continuous_force_n = 0.88
servo_rate_hz = 1000.0
force_ramp_s = 0.2
thermal_time_constant_s = 30.0
max_stylus_speed_m_per_s = 10.0
[operator]
mass_kg = 0.554
damping_ns_per_m = 6.45
stiffness_n_per_m = 135.0
reaction_gain_m_per_n = 0.05
reaction_delay_s = 0.2
[plan]
times = [0.0, 2.0]
velocity = [[0.0, 0.0], [0.0, 0.5]]
[[conditions]]
method = "l2"
label = "mine"
k = 1.0
k_v = 0.025
E_max = 0.05
E0 = 0.0
energy_rate = "sampled"
[shadow]
render = "mine sampled"
[disturbance]
type = "gust"
start_s = 1.0
duration_s = 0.5
acceleration = [0.1, 0.0]
[channel]
delay_s = 0.01
jitter_s = 0.0
distribution = "uniform"
loss = 0.0
burst = 0.0
duplicate = 0.0
reorder = 0.0
seed = 1
[faults]
stale_input_s = 0.5
stale_state_s = 0.1
stale_command_s = 0.5
rearm = true
"""


def test_a_file_with_every_key_of_the_schema_parses(tmp_path, asked):
    path = tmp_path / "full.toml"
    path.write_text(full_scenario())
    load_scenario(path)
    asked = asked["full"]
    for section in schema.SCENARIO:
        own = {key.name for key in section.keys}
        own |= {key.name for _, keys in section.variants for key in keys}
        if section.path == "plan":
            own -= {"displacement_m"}  # one of velocity and displacement_m, not both
        missing = own - asked.get(section.path, set())
        assert not missing, f"{section.path}: the full file leaves out {sorted(missing)}"
    known = sections_of(schema.SCENARIO)
    for path, keys in asked.items():  # and the parser asked for no key beyond them
        subsections = {section.path for section in schema.SCENARIO} if not path else set()
        assert not keys - declared(known[path]) - subsections, (path, keys)
    device = {
        spec.name
        for spec in dataclasses.fields(schema.section(schema.SCENARIO, "device").fields_of)
        if "minimum" in spec.metadata
    }
    assert device <= asked["device"]


def test_the_dataclass_sections_defaults_are_the_dataclasses_own():
    from safeteleop.config.sweep import ProbeSpec
    from safeteleop.loop.device import DeviceProfile

    probe = schema.section(schema.SWEEP, "probe")
    assert {key.name: key.default for key in probe.keys} == dataclasses.asdict(ProbeSpec())
    device = schema.section(schema.SCENARIO, "device")
    assert device["force_rate_n_per_s"].default == DeviceProfile().force_rate_n_per_s
    assert tuple(device["workspace_half_m"].default) == DeviceProfile().workspace_half_m


def test_the_schema_ranges_are_the_ones_the_parser_enforces(tmp_path):
    """Each number of the schema is refused just beyond its range, by field name."""
    from safeteleop.config.toml import ScenarioError

    text = full_scenario()
    for section in schema.SCENARIO:
        for key in section.keys:
            if key.kind != "number" or key.maximum is None:
                continue
            pattern = rf"(?m)^{key.name} = .*$"
            start = text.index(f"[{section.path}]") if section.path else 0
            head, tail = text[:start], text[start:]
            changed = head + re.sub(
                pattern, f"{key.name} = {key.maximum * 1.01 + 1:g}", tail, count=1
            )
            path = tmp_path / f"{section.path or 'top'}_{key.name}.toml"
            path.write_text(changed)
            where = f"{section.path}.{key.name}" if section.path else key.name
            with pytest.raises(ScenarioError, match=re.escape(where)):
                load_scenario(path)
