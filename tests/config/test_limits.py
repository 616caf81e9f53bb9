"""Configuration files cannot exhaust memory or crash the loader: every failure names the file."""

import re
import time

import numpy as np
import pytest

import safeteleop as stp
from safeteleop.config.scenario import load_scenario
from safeteleop.config.sweep import load_sweep
from safeteleop.config.toml import MAX_BYTES, MAX_DEPTH, MAX_KEY_PARTS, ScenarioError
from safeteleop.law.registry import L2Law
from tests.scenarios import MINIMAL, added, refusal, with_table


def bombs():
    yield "a dotted key of 100,000 parts", "a" + ".a" * 99_999 + " = 1\n"
    yield "inline nesting 2,000 deep", "x = " + "[" * 2000 + "]" * 2000 + "\n"
    yield "inline tables 2,000 deep", "x = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n"
    yield "a quoted dotted key", MINIMAL + "\n" + '"a".' * 200 + '"b" = 1\n'
    yield "more than the size cap", MINIMAL + "# " + "x" * (MAX_BYTES + 10) + "\n"


@pytest.mark.parametrize(("what", "text"), list(bombs()), ids=[w for w, _ in bombs()])
@pytest.mark.parametrize("loader", [load_scenario, load_sweep], ids=["scenario", "sweep"])
def test_a_bomb_is_refused_quickly_by_name(tmp_path, what, text, loader):
    path = tmp_path / "bomb.toml"
    path.write_text(text)
    started = time.perf_counter()
    with pytest.raises(ScenarioError, match=str(path)):
        loader(path)
    assert time.perf_counter() - started < 2.0


@pytest.mark.parametrize("loader", [load_scenario, load_sweep], ids=["scenario", "sweep"])
def test_bytes_that_are_not_utf8_are_a_scenario_error(tmp_path, loader):
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"not UTF-8.*offset 11"):
        loader(path)


def test_an_endless_device_file_is_read_no_further_than_the_cap():
    with pytest.raises(ScenarioError, match="larger than"):
        load_scenario("/dev/zero")


def test_strings_and_comments_may_hold_dots_and_brackets(tmp_path):
    path = tmp_path / "ok.toml"
    dots = "." * (MAX_KEY_PARTS * 4)
    brackets = "[" * (MAX_DEPTH * 4)
    path.write_text(
        MINIMAL.replace('name = "tiny"', f'name = "tiny{dots}{brackets}"')
        + f"# {dots} {brackets}\n"
    )
    assert load_scenario(path).name.startswith("tiny...")


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        (
            added('method = "l2"', "E_max = 0.0\nE0 = 0.1"),
            "conditions[0]",
            "E0 must be <= E_max",
        ),
        (("dt = 0.05", "dt = 0.0505"), "dt", "whole number of servo periods"),
        (
            ("position = [0.0, 0.0]", "position = [0.0, 5.0]"),
            "start.position",
            r"strictly inside the safe set, but barriers\[0\] has h = -1",
        ),
        (("position = [0.0, 0.0]", "position = [0.0, 4.0]"), "start.position", "h = 0"),
        (
            (
                "offset = 4.0",
                'offset = 4.0\n[[barriers]]\ntype = "half_space"\nnormal = [0.0, 1.0]\n'
                "offset = -5.0",
            ),
            "start.position",
            r"barriers\[1\] has h = -5",
        ),  # no safe set
        (
            (
                "offset = 4.0",
                'offset = 4.0\n[[barriers]]\ntype = "sphere"\ncenter = [0.0, 0.0]\nradius = 0.5',
            ),
            "start.position",
            "barriers",
        ),  # at its centre
        (
            (
                "offset = 4.0",
                'offset = 4.0\n[[barriers]]\ntype = "vertical_cylinder"\n'
                "center_xy = [0.0, 0.0]\nradius = 0.2",
            ),
            "start.position",
            "barriers",
        ),  # on its axis
        (("normal = [0.0, -1.0]", "normal = [1e-200, 0.0]"), "barriers[0].normal", "norm >= 1e-09"),
        (
            with_table("operator", "reaction_delay_s = 1e308"),
            "operator.reaction_delay_s",
            "<= 10",
        ),
        (with_table("device", "servo_rate_hz = 1e9"), "device.servo_rate_hz", "<= 10000"),
        (with_table("device", "workspace_half_m = [1e6, 1e6]"), "device", "<= 10 m"),
    ],
)
def test_nonsense_is_refused_before_anything_runs(tmp_path, change, field, expected):
    _, message = refusal(tmp_path, change)
    assert re.search(rf"field '{re.escape(field)}.*{expected}", message)


def test_a_tank_cannot_start_fuller_than_its_capacity():
    with pytest.raises(ValueError, match="E0 must be <= E_max"):
        L2Law(E_max=0.0, E0=0.1)
    with pytest.raises(ValueError, match="E0 must be <= E_max"):  # the law's check, once
        stp.L2GainGenerator(stp.HalfSpace((0.0, -1.0), 4.0), 0.05, E_max=0.0, E0=0.1)


def test_a_half_space_is_normalised_and_a_vanishing_normal_refused():
    wall = stp.HalfSpace((0.0, -2.0), 8.0)
    np.testing.assert_array_equal(wall.normal, [0.0, -1.0])
    assert wall.offset == 4.0
    assert wall.value([0.0, 3.0]) == pytest.approx(1.0)  # the signed distance
    with pytest.raises(ValueError, match="norm >= 1e-09"):
        stp.HalfSpace((1e-150, 0.0), 1e-150)  # no underflow: refused
    with pytest.raises(ValueError, match="norm >= 1e-09"):
        stp.HalfSpace((1e-200, 0.0), 0.0)
