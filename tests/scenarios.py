"""Scenario files the tests share: the smallest valid one, to change a field at a time."""

import pytest

from safeteleop.config.scenario import load_scenario
from safeteleop.config.toml import ScenarioError

#: The smallest valid scenario: one wall, a two-keyframe plan, one L2 condition.
MINIMAL = """
name = "tiny"
dt = 0.05
duration = 2.0
[start]
position = [0.0, 0.0]
[[barriers]]
type = "half_space"
normal = [0.0, -1.0]
offset = 4.0
[plan]
times = [0.0, 1.0]
velocity = [[0.0, 0.0], [0.0, 1.0]]
[[conditions]]
method = "l2"
"""


def added(after, line):
    """The change ``(old, new)`` that adds ``line`` to :data:`MINIMAL` after its line ``after``."""
    return after, f"{after}\n{line}"


def with_table(table, line):
    """The change ``(old, new)`` that gives :data:`MINIMAL` a table ``[table]`` with ``line``."""
    return "[start]", f"[{table}]\n{line}\n[start]"


def refusal(tmp_path, change):
    """The file :data:`MINIMAL` becomes with ``change`` made, and why the loader refuses it."""
    old, new = change
    assert old in MINIMAL
    path = tmp_path / "scenario.toml"
    path.write_text(MINIMAL.replace(old, new, 1))
    with pytest.raises(ScenarioError) as raised:
        load_scenario(path)
    return path, str(raised.value)
