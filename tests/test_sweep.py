"""Sweeps: the shipped study loads, a local Dask cluster gives the local results, the CLI."""

import subprocess
import sys

import numpy as np
import pytest

from safeteleop.scenario import ScenarioError
from safeteleop.sweep import load_sweep, run_sweep, shortened

TINY = """
name = "tiny"
scenario = "paper_wall"
duration = 4.0
seed = 3
chunk = 10
[population]
size = 20
profiles = ["held_push"]
[[methods]]
method = "raw"
[[methods]]
method = "l2"
k = [1.0]
energy_rate = ["paper", "sampled"]
"""


def test_the_shipped_study_loads():
    config = load_sweep()
    labels = [c.label for c in config.conditions]
    assert "raw" in labels and "L2 k=1 E_max=0.05 sampled" in labels
    assert {"risk_field", "time_to_collision", "saturation"} <= set(labels)
    assert [s.name for s in config.scenes] == ["paper_wall", "wall_pole_sphere"]
    assert config.size * len(config.profiles) * sum(
        c.method.value == "l2" for c in config.conditions) >= 10_000


def test_a_local_dask_cluster_gives_the_local_results(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    config = load_sweep(path)
    assert len(config.tasks()) == 3 * 2
    local = run_sweep(config, local=True)
    distributed = run_sweep(config)             # a LocalCluster on this machine's cores
    assert local.keys() == distributed.keys()
    for key in local:
        np.testing.assert_array_equal(local[key], distributed[key])


@pytest.mark.parametrize(
    ("change", "match"),
    [(("size = 20", "size = 0"), "population.size"),
     (('profiles = ["held_push"]', 'profiles = ["nap"]'), "population.profiles"),
     (('method = "raw"', 'method = "magic"'), r"methods\[0\].method"),
     (("k = [1.0]", "k = [-1.0]"), r"methods\[1\].k"),
     (("duration = 4.0", "duration = 4.0\ncolour = 1"), "unknown field")],
)
def test_malformed_sweeps_are_rejected(tmp_path, change, match):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.replace(*change))
    with pytest.raises(ScenarioError, match=match):
        load_sweep(path)


def test_cli_sweep_writes_report_table_and_figure(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    result = subprocess.run([sys.executable, "-m", "safeteleop.cli", "sweep", str(path), "--local",
                             "--out", str(tmp_path / "out")], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "out" / "report.md").read_text()
    assert "paper rate against sampled rate" in report
    rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 20 * 3
    assert (tmp_path / "out" / "stability.png").stat().st_size > 10_000


def test_shortened_keeps_the_grid():
    config = shortened(load_sweep(), 10, 2.0)
    assert config.size == 10 and config.duration == 2.0
