"""Configuration files cannot exhaust memory or crash the loader: every failure names the file."""

import time

import pytest

from safeteleop.config.scenario import ScenarioError, load_scenario
from safeteleop.config.sweep import load_sweep
from safeteleop.config.toml import MAX_BYTES, MAX_DEPTH, MAX_KEY_PARTS

from .test_scenario import MINIMAL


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
    path.write_text(MINIMAL.replace('name = "tiny"', f'name = "tiny{dots}{brackets}"')
                    + f"# {dots} {brackets}\n")
    assert load_scenario(path).name.startswith("tiny...")
