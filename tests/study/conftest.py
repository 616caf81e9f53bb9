"""Fixtures of the study tests: the paper's experiment, reproduced once for all of them."""

import pytest

from safeteleop.config.scenario import load_scenario
from safeteleop.study.reproduce import reproduce


@pytest.fixture(scope="session")
def paper(tmp_path_factory):
    """``(scenario, out, metrics)`` of ``reproduce`` on the paper's wall (about 30 s)."""
    out = tmp_path_factory.mktemp("reproduce")
    scenario = load_scenario()
    return scenario, out, reproduce(scenario, out)
