"""Hundreds of mutants of the shipped scenario and sweeps: a clear refusal or a sane experiment.

Each mutant is loaded by the loader it was made for. The only admissible outcomes are a
:class:`ScenarioError` that names the file, or a loaded experiment whose every number is
finite and whose checks hold (dt a whole number of servo periods, the start strictly
inside the safe set, ``0 <= E0 <= E_max``). A number replaced by NaN, an infinity, text,
a list, a table or a boolean must always be refused: that is nonsense, and accepting it
silently is counted as a failure. Bombs (deep nesting, dotted keys, huge files, bad bytes)
are among the mutants.
"""

import math
import random
import re
import time
from importlib import resources

import numpy as np
import pytest

from safeteleop.config.scenario import load_scenario
from safeteleop.config.sweep import load_sweep
from safeteleop.config.toml import MAX_BYTES, ScenarioError

SHIPPED = {
    "scenario": (resources.files("safeteleop.config") / "scenarios" / "paper_wall.toml"),
    "stability": (resources.files("safeteleop.config") / "sweeps" / "stability.toml"),
    "network": (resources.files("safeteleop.config") / "sweeps" / "network.toml"),
}
NUMBER = re.compile(r"(?<![\w.\"'])-?\d+(?:\.\d+)?(?:e[+-]?\d+)?(?![\w.\"'])")
NONSENSE = ("nan", "inf", "-inf", '"text"', "[]", "{}", "true", "[nan]", "+nan")
ODD_NUMBERS = ("0", "-1", "1e308", "-1e308", "1e-308", "0.0", "123456789", "-0.0", "7")


def number_spots(lines):
    """``(line, match)`` of every number outside comments and multi-line strings."""
    spots, inside = [], False
    for i, line in enumerate(lines):
        quotes = line.count('"""')
        if not inside and quotes == 0:
            spots += [(i, m) for m in NUMBER.finditer(line.split("#")[0])]
        if quotes % 2:
            inside = not inside
    return spots


def nonsense_mutants(text, rng, count):
    """Replace one number (outside comments and text) by a value no field may accept."""
    lines = text.splitlines()
    spots = number_spots(lines)
    for _ in range(count):
        i, match = rng.choice(spots)
        value = rng.choice(NONSENSE)
        mutated = lines.copy()
        mutated[i] = lines[i][: match.start()] + value + lines[i][match.end() :]
        yield f"line {i + 1}: {match.group()} -> {value}", "\n".join(mutated) + "\n", True


def odd_mutants(text, rng, count):
    """Replace one number by an extreme or odd one, remove a line, or duplicate one."""
    lines = text.splitlines()
    spots = number_spots(lines)
    for _ in range(count):
        mutated = lines.copy()
        kind = rng.random()
        if kind < 0.6:
            i, match = rng.choice(spots)
            value = rng.choice(ODD_NUMBERS)
            mutated[i] = lines[i][: match.start()] + value + lines[i][match.end() :]
            what = f"line {i + 1}: {match.group()} -> {value}"
        elif kind < 0.8:
            i = rng.randrange(len(lines))
            del mutated[i]
            what = f"line {i + 1} removed"
        else:
            i = rng.randrange(len(lines))
            mutated.insert(i, lines[i])
            what = f"line {i + 1} twice"
        yield what, "\n".join(mutated) + "\n", False


def byte_mutants(text, rng, count):
    """Flip, insert or cut bytes anywhere."""
    data = text.encode()
    for _ in range(count):
        kind = rng.random()
        at = rng.randrange(len(data))
        if kind < 0.4:
            mutated = data[:at] + bytes([rng.randrange(256)]) + data[at + 1 :]
            what = f"byte {at} replaced"
        elif kind < 0.7:
            mutated = data[:at] + bytes(rng.randrange(256) for _ in range(8)) + data[at:]
            what = f"8 bytes inserted at {at}"
        else:
            mutated = data[:at]
            what = f"cut at byte {at}"
        yield what, mutated, False


def bomb_mutants(text):
    yield "dotted key of 100,000 parts", text + "a" + ".a" * 99_999 + " = 1\n", False
    yield "nesting 5,000 deep", text + "x = " + "[" * 5000 + "]" * 5000 + "\n", False
    yield "tables 5,000 deep", text + "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n", False
    yield "a 2 MiB comment", text + "# " + "x" * (2 * MAX_BYTES) + "\n", False
    yield "a 10^5-entry array", text + "junk = [" + "1," * 100_000 + "]\n", False
    yield "a \\xff byte", text.encode() + b"\xff\n", False
    yield "a NUL byte", text.encode() + b"\x00\n", False
    yield "a UTF-16 file", text.encode("utf-16"), False
    yield "empty", "", False
    yield "one table header of 10^5 parts", "[" + "a." * 100_000 + "a]\n", False


def every_mutant():
    rng = random.Random(20261215)
    for name, source in SHIPPED.items():
        text = source.read_text()
        loader = load_scenario if name == "scenario" else load_sweep
        yield from ((name, loader, *m) for m in nonsense_mutants(text, rng, 80))
        yield from ((name, loader, *m) for m in odd_mutants(text, rng, 60))
        yield from ((name, loader, *m) for m in byte_mutants(text, rng, 40))
        yield from ((name, loader, *m) for m in bomb_mutants(text))


def sane_scenario(scenario):
    """Assert what an accepted scenario must be: every number finite, every check held."""
    for name in ("dt", "duration"):
        value = getattr(scenario, name)
        assert math.isfinite(value) and value > 0, name
    assert np.isfinite(scenario.start_position).all() and np.isfinite(scenario.start_velocity).all()
    assert all(float(b.value(scenario.start_position)) > 0 for b in scenario.barriers)
    ticks = scenario.dt / scenario.device.servo_period
    assert abs(ticks - round(ticks)) < 1e-9 and round(ticks) >= 1
    for condition in scenario.conditions:
        law = condition.law
        if hasattr(law, "E0"):
            assert 0 <= law.E0 <= law.E_max
        for value in law.as_dict().values():
            if isinstance(value, float):
                assert math.isfinite(value), condition.label


def sane_sweep(config):
    tasks = config.tasks()
    assert tasks
    for task in tasks[:5]:
        for value in vars(task).values():
            if isinstance(value, float):
                assert math.isfinite(value)


MUTANTS = list(every_mutant())


def test_there_are_at_least_500_mutants_bombs_included():
    assert len(MUTANTS) >= 500
    assert sum("deep" in what or "parts" in what for _, _, what, _, _ in MUTANTS) >= 9


@pytest.mark.slow
def test_no_mutant_crashes_the_loader_or_is_silently_nonsense(tmp_path):
    outcomes = {"refused": 0, "accepted": 0}
    silent, crashed, slow = [], [], []
    for index, (name, loader, what, content, nonsense) in enumerate(MUTANTS):
        path = tmp_path / f"{name}_{index}.toml"
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
        started = time.perf_counter()
        try:
            loaded = loader(path)
        except ScenarioError as error:
            outcomes["refused"] += 1
            if str(path) not in str(error):
                crashed.append((name, what, f"error does not name the file: {error}"))
        except Exception as error:  # the test is that none escapes
            crashed.append((name, what, f"{type(error).__name__}: {error}"))
        else:
            outcomes["accepted"] += 1
            if nonsense:
                silent.append((name, what))
            try:
                (sane_scenario if name == "scenario" else sane_sweep)(loaded)
            except AssertionError as error:
                silent.append((name, what, f"accepted but not sane: {error}"))
        if time.perf_counter() - started > 2.0:
            slow.append((name, what))
    assert crashed == [], crashed[:10]
    assert silent == [], silent[:10]
    assert slow == [], slow
    assert outcomes["refused"] > 300 and outcomes["accepted"] > 10, outcomes


@pytest.mark.parametrize("value", NONSENSE)
def test_each_kind_of_nonsense_in_a_number_is_named(tmp_path, value):
    text = SHIPPED["scenario"].read_text()
    path = tmp_path / "s.toml"
    path.write_text(re.sub(r"^dt = .*$", f"dt = {value}", text, flags=re.M))
    with pytest.raises(ScenarioError, match=r"dt"):
        load_scenario(path)
