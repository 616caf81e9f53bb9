"""The law registry: one entry per method, its parameters, labels and generators."""

import dataclasses
import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import safeteleop as stp
from safeteleop.config.scenario import load_scenario
from safeteleop.config.sweep import load_sweep
from safeteleop.config.toml import ScenarioError
from safeteleop.law.registry import (
    LAWS,
    METHODS,
    L2Law,
    PassivityLaw,
    PassivityTankLaw,
    RawLaw,
    RiskFieldLaw,
    make_law,
)
from tests.scenarios import MINIMAL

WALL = stp.HalfSpace((0.0, -1.0), 4.0)
DT = 0.05


def test_every_method_has_one_law_and_its_generator():
    assert set(LAWS) == set(stp.Method)
    assert METHODS == tuple(method.value for method in stp.Method)
    for method, law in LAWS.items():
        generator = law().create(WALL, DT)
        assert law.method is method and generator.method is method
        assert isinstance(generator, stp.HapticGenerator)


def test_default_labels_are_unique_and_name_the_law():
    labels = [law().label for law in LAWS.values()]
    assert len(set(labels)) == len(labels)
    assert RawLaw().label == "raw CBF"
    assert L2Law(k=0.5, E_max=0.05, energy_rate="sampled").label == "L2 k=0.5 E_max=0.05 sampled"
    assert RiskFieldLaw().label == "risk_field"
    assert RiskFieldLaw(max_force=3.0).label == "risk_field max_force=3"


@pytest.mark.parametrize("law", list(LAWS.values()), ids=lambda law: law.method.value)
def test_a_generator_declares_no_parameter_of_its_law(law):
    """The law holds each parameter and its default; the generator forwards its keywords."""
    signature = inspect.signature(law.generator).parameters
    names = {spec.name for spec in dataclasses.fields(law)}
    assert not names & set(signature), names & set(signature)
    assert inspect.Parameter.VAR_KEYWORD in {p.kind for p in signature.values()}


@pytest.mark.parametrize("law", list(LAWS.values()), ids=lambda law: law.method.value)
def test_a_generator_made_of_keywords_runs_the_law_of_those_keywords(law):
    changed = {
        spec.name: (
            2 * spec.default
            if isinstance(spec.default, float) and spec.name != "E0"
            else spec.default
        )
        for spec in dataclasses.fields(law)
    }
    changed["authority"] = "shared"
    generator = law.generator(WALL, DT, **changed)
    assert generator.law == law(**changed)
    assert law(**changed).create(WALL, DT).law == generator.law
    assert law.generator(WALL, DT).law == law()


def test_a_generator_takes_the_law_or_its_keywords_not_both():
    with pytest.raises(TypeError, match="not both"):
        stp.L2GainGenerator(WALL, DT, L2Law(), k=2.0)
    with pytest.raises(TypeError, match=r"no parameter\(s\) \['kk'\]"):
        stp.L2GainGenerator(WALL, DT, kk=2.0)
    with pytest.raises(ValueError, match="law must be a L2Law"):
        stp.L2GainGenerator(WALL, DT, PassivityLaw())


def test_defaults_are_the_laws_own():
    law = L2Law().create(WALL, DT)
    plain = stp.L2GainGenerator(WALL, DT)
    assert (law.k, law.k_v, law.E_max, law.E0, law.energy_rate) == (
        plain.k,
        plain.k_v,
        plain.E_max,
        plain.E0,
        plain.energy_rate,
    )
    assert (plain.k, plain.k_v, plain.E_max, plain.E0) == (1.0, DT / 2, 0.0, 0.0)
    assert PassivityTankLaw().E_max == 0.05 and L2Law().E_max == 0.0


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: L2Law(k=0.0), "k must be >= 1e-06"),
        (lambda: L2Law(E_max=-1.0), "E_max must be >= 0"),
        (lambda: L2Law(energy_rate="exact"), "energy_rate must be"),
        (lambda: PassivityLaw(k_v=-0.1), "k_v must be > 0"),
        (lambda: RiskFieldLaw(max_force=float("nan")), "max_force must be finite"),
        (lambda: make_law("l2", {"kk": 1.0}), r"no parameter\(s\) \['kk'\]"),
        (lambda: make_law("pid"), "method must be one of"),
    ],
)
def test_bad_law_parameters_are_rejected(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_a_control_panel_may_ignore_parameters_a_law_has_not():
    assert make_law("raw", {"k": 2.0, "E_max": 0.1}, ignore_unknown=True) == RawLaw()
    assert make_law("l2", {"k": 2.0, "E_max": 0.1}).label == "L2 k=2 E_max=0.1"


def test_the_bound_parameters_of_a_law_without_them():
    law = RawLaw()
    assert (law.k, law.E0, law.storage_scale(DT)) == (1.0, 0.0, DT / 2)
    assert not law.guaranteed and L2Law().guaranteed and PassivityTankLaw().guaranteed
    assert L2Law(k=0.5).storage_scale(DT) == pytest.approx(0.05)
    assert L2Law(k=0.5, k_v=0.01).storage_scale(DT) == 0.01


@settings(max_examples=20)
@given(seed=st.integers(0, 2**31 - 1), k=st.floats(0.3, 3.0))
def test_a_tank_that_never_fills_is_the_passivity_projection(seed, k):
    rng = np.random.default_rng(seed)
    tank = PassivityTankLaw(k=k, E_max=0.0).create(WALL, DT)
    plain = PassivityLaw(k=k).create(WALL, DT)
    for _ in range(30):
        p, v, x2d = rng.uniform(0, 4.5, 2), rng.normal(size=2), rng.normal(size=2)
        np.testing.assert_allclose(tank.step(p, v, x2d), plain.step(p, v, x2d), atol=1e-12)
        assert tank.energy == 0.0


def scenario_text(conditions):
    """The minimal scenario of the scenario tests with other ``[[conditions]]``."""
    return MINIMAL.replace('[[conditions]]\nmethod = "l2"\n', conditions)


def test_scenario_conditions_read_any_law_of_the_registry(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        scenario_text("""
[[conditions]]
method = "passivity_tank"
E_max = 0.1
[[conditions]]
method = "risk_field"
max_force = 4.0
[[conditions]]
method = "l2"
label = "mine"
""")
    )
    scenario = load_scenario(path)
    assert [c.label for c in scenario.conditions] == [
        "passivity_tank k=1 E_max=0.1",
        "passivity_tank k=1 E_max=0.1 sampled",
        "risk_field max_force=4",
        "mine",
        "mine sampled",
    ]
    assert scenario.conditions[2].law == RiskFieldLaw(max_force=4.0)
    assert dataclasses.asdict(scenario.conditions[0].law)["E_max"] == 0.1


@pytest.mark.parametrize(
    ("conditions", "match"),
    [
        ('[[conditions]]\nmethod = "raw"\nk = 2.0', r"unknown field\(s\) conditions\[0\]\.k"),
        (
            '[[conditions]]\nmethod = "risk_field"\nmax_force = 0.0',
            r"conditions\[0\]\.max_force': expected a finite number > 0",
        ),
        ('[[conditions]]\nmethod = "l2"\nenergy_rate = "exact"', r"conditions\[0\]\.energy_rate"),
    ],
)
def test_scenario_law_fields_are_checked_against_the_law(tmp_path, conditions, match):
    path = tmp_path / "s.toml"
    path.write_text(scenario_text(conditions))
    with pytest.raises(ScenarioError, match=match):
        load_scenario(path)


def test_sweep_methods_cross_any_parameter(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text("""
name = "t"
[population]
size = 4
[[methods]]
method = "risk_field"
max_force = [3.0, 4.0]
look_ahead_s = [0.5, 1.0]
[[methods]]
method = "passivity_tank"
""")
    labels = [c.label for c in load_sweep(path).conditions]
    assert labels == [
        "risk_field max_force=3 look_ahead_s=0.5",
        "risk_field max_force=3",
        "risk_field max_force=4 look_ahead_s=0.5",
        "risk_field max_force=4",
        "passivity_tank k=1 E_max=0.05",
    ]


@pytest.mark.parametrize(
    "law",
    [
        PassivityLaw(k=0.7),
        L2Law(k=0.5, E_max=0.05),
        L2Law(k=2.0, E_max=0.1, energy_rate="sampled"),
        PassivityTankLaw(k=1.3, E_max=0.08),
    ],
    ids=lambda law: law.label,
)
@settings(max_examples=15)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(2, 3))
def test_no_rendered_force_exceeds_what_the_law_allows(law, seed, m):
    rng = np.random.default_rng(seed)
    barriers = [stp.HalfSpace(np.eye(m)[1] * -1.0, 4.0), stp.Sphere(np.full(m, 1.0), 0.5)]
    generator = law.create(barriers, DT)
    for _ in range(40):
        p, v, x2d = rng.uniform(-1, 4, m), rng.normal(size=m) * 1.5, rng.normal(size=m) * 1.5
        before = np.asarray(generator.energy, dtype=float)
        F = generator.step(p, v, x2d)
        allowed = law.allowed_force(x2d, v, before, DT)
        assert np.linalg.norm(F) <= allowed * (1 + 1e-9) + 1e-12
    assert np.all(
        np.isinf(RawLaw().allowed_force(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3), DT))
    )
