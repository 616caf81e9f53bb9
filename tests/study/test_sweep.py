"""Sweeps: the shipped study loads, a local Dask cluster gives the local results, the CLI."""

import numpy as np
import pytest

from safeteleop.config.sweep import load_sweep, shortened
from safeteleop.config.toml import ScenarioError
from safeteleop.study.sweep import run_sweep
from tests.cli import run_cli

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
    assert "raw CBF" in labels and "L2 k=1 E_max=0.05 sampled" in labels
    assert {"risk_field", "time_to_collision", "saturation"} <= set(labels)
    assert [s.name for s in config.scenes] == ["paper_wall", "wall_pole_sphere"]
    assert config.probe is not None and config.probe.fits(config.duration)
    assert (
        config.size
        * len(config.profiles)
        * sum(c.law.method.value == "l2" for c in config.conditions)
        >= 10_000
    )


@pytest.mark.slow
def test_a_local_dask_cluster_gives_the_local_results(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    config = load_sweep(path)
    assert len(config.tasks()) == 3 * 2
    local = run_sweep(config, local=True)
    distributed = run_sweep(config)  # a LocalCluster on this machine's cores
    assert local.keys() == distributed.keys()
    for key in local:
        np.testing.assert_array_equal(local[key], distributed[key])


@pytest.mark.slow
def test_cli_sweep_writes_report_table_and_figure(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    result = run_cli("sweep", str(path), "--local", "--out", str(tmp_path / "out"), timeout=600)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "out" / "report.md").read_text()
    assert "paper rate against sampled rate" in report
    rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 20 * 3
    assert (tmp_path / "out" / "stability.png").stat().st_size > 10_000
    # The report again from the results, without flying: the same report.
    (tmp_path / "out" / "report.md").unlink()
    again = run_cli(
        "sweep", str(path), "--report-only", "--out", str(tmp_path / "out"), timeout=600
    )
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "out" / "report.md").read_text() == report
    empty = run_cli(
        "sweep", str(path), "--report-only", "--out", str(tmp_path / "none"), timeout=600
    )
    assert empty.returncode == 2 and "no results to report" in empty.stderr


NETWORK = TINY.replace(
    "[[methods]]",
    """[channel]
delay_s = [0.0, 0.4]
loss = [0.0, 0.3]
burst = 4
[[methods]]""",
    1,
)


@pytest.mark.slow
def test_channel_variants_are_crossed_and_reported(tmp_path):
    path = tmp_path / "network.toml"
    path.write_text(NETWORK)
    config = load_sweep(path)
    assert [c.describe() for c in config.channels] == [
        "burst=4.0",
        "loss=0.3,burst=4.0",
        "delay=0.4,burst=4.0",
        "delay=0.4,loss=0.3,burst=4.0",
    ]
    assert len(config.tasks()) == 3 * 2 * 4
    result = run_cli("sweep", str(path), "--local", "--out", str(tmp_path / "out"), timeout=600)
    assert result.returncode == 0, result.stderr
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Delay and packet loss" in report and "stops being bounded" in report
    assert (tmp_path / "out" / "network.png").stat().st_size > 10_000
    import csv

    with (tmp_path / "out" / "results.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 20 * 3 * 4
    lossy = [r for r in rows if float(r["loss"]) == 0.3]
    clean = [r for r in rows if float(r["loss"]) == 0.0]
    assert all(int(r["lost_packets"]) > 0 for r in lossy)
    assert all(int(r["lost_packets"]) == 0 and int(r["stale_state"]) == 0 for r in clean)
    assert sum(int(r["stale_state"]) for r in lossy) > 0


def test_critical_delay_is_the_first_unbounded_delay():
    from safeteleop.study.report import critical_delays

    n = 40
    columns = {
        "condition": np.array(["a"] * (3 * n) + ["b"] * (3 * n)),
        "loss": np.zeros(6 * n),
        "jitter_s": np.zeros(6 * n),
        "delay_s": np.tile(np.repeat([0.0, 0.2, 0.4], n), 2),
        "bounded": np.concatenate(
            [np.ones(n), np.r_[np.ones(n - 3), np.zeros(3)], np.zeros(n), np.ones(3 * n)]
        ).astype(bool),
    }
    rows = critical_delays(columns, np.ones(6 * n, dtype=bool))
    assert [(r["condition"], r["critical_delay_s"]) for r in rows] == [("a", 0.2), ("b", None)]


def test_shortened_keeps_the_grid():
    config = shortened(load_sweep(), 10, 2.0)
    assert config.size == 10 and config.duration == 2.0


def test_a_sweep_runs_where_it_pays():
    """In this process on a small machine or a small sweep; a cluster only where it pays."""
    from safeteleop.study.sweep import CLUSTER_MIN_CORES, CLUSTER_MIN_LOOPS, where_to_run

    big = load_sweep()
    small = shortened(big, 2)
    loops = sum(task.size for task in big.tasks())
    assert loops >= CLUSTER_MIN_LOOPS
    assert where_to_run(big, cores=2)[0] == "local"  # 2 cores: never
    assert where_to_run(big, cores=CLUSTER_MIN_CORES)[0] == "cluster"
    assert where_to_run(small, cores=64)[0] == "local"  # too small to pay
    assert where_to_run(small, cluster=True, cores=2)[0] == "cluster"  # as asked
    assert where_to_run(big, local=True, cores=64)[0] == "local"
    mode, reason = where_to_run(big, scheduler="tcp://10.0.0.1:8786", local=False)
    assert mode == "scheduler" and "tcp://10.0.0.1:8786" in reason
    assert "--cluster" in where_to_run(big, cores=2)[1]


@pytest.mark.slow
def test_the_terminal_gets_a_summary_and_the_report_its_file(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    result = run_cli("sweep", str(path), "--out", str(tmp_path / "out"), timeout=600)
    assert result.returncode == 0, result.stderr
    out = " ".join(result.stdout.split())
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## " in report and "## " not in result.stdout  # the sections stay in the file
    assert report.splitlines()[0] in result.stdout  # the title is said
    assert "in this process" in out  # too small for a cluster
    assert "report.md" in out


PROBED = (
    TINY.replace("duration = 4.0", "duration = 9.0")
    + """
[probe]
start_s = 5.0
force_n = 0.4
window_s = 0.5
"""
)


@pytest.mark.slow
def test_a_probed_sweep_flies_every_run_twice_and_keeps_the_quiet_ones_metrics(tmp_path):
    from safeteleop.study.report import write_report

    path = tmp_path / "probed.toml"
    path.write_text(PROBED)
    config = load_sweep(path)
    assert config.probe is not None and config.probe.force_n == 0.4
    probed = run_sweep(config, local=True)
    quiet = run_sweep(load_sweep(_without_probe(tmp_path)), local=True)
    n = len(quiet["bounded"])
    for name in ("empirical_gain", "growth_rate", "lasting", "linear_boundary", "probe_collided"):
        assert probed[name].shape == (n,)
    for name in quiet:  # the pushed flights change nothing of the quiet ones' metrics
        np.testing.assert_array_equal(probed[name], quiet[name])
    assert np.all(probed["empirical_gain"] >= 0) and np.all(probed["linear_boundary"] > 1.0)
    report = write_report(config, probed, tmp_path, 1.0)
    assert "## Responses to a push: the stability probe" in report
    assert "0.4 N half-sine" in report
    # A shorter flight drops the probe that no longer fits, rather than failing.
    assert shortened(config, 10, duration=4.0).probe is None
    assert shortened(config, 10).probe == config.probe


def _without_probe(tmp_path):
    path = tmp_path / "quiet.toml"
    path.write_text(PROBED.split("[probe]")[0])
    return path


@pytest.mark.parametrize(
    ("sweep", "change", "match"),
    [
        ("tiny", ("size = 20", "size = 0"), "population.size"),
        ("tiny", ('profiles = ["held_push"]', 'profiles = ["nap"]'), "population.profiles"),
        ("tiny", ('method = "raw"', 'method = "magic"'), r"methods\[0\].method"),
        ("tiny", ("k = [1.0]", "k = [-1.0]"), r"methods\[1\].k"),
        ("tiny", ("duration = 4.0", "duration = 4.0\ncolour = 1"), "unknown field"),
        ("network", ("burst = 4", "burst = 0.5"), "burst must be 0"),
        ("network", ("loss = [0.0, 0.3]", "loss = []"), r"channel.loss"),
        ("network", ("loss = [0.0, 0.3]", "loss = [0.0, 2.0]"), r"channel.loss"),
        ("network", ("burst = 4", "burst = 4\nlatency = 1"), "unknown"),
        ("probed", ("start_s = 5.0", "start_s = 8.0"), r"probe.start_s.*four windows"),
        ("probed", ("force_n = 0.4", "force_n = -1.0"), "probe.force_n"),
        ("probed", ("force_n = 0.4", "force_n = 0.4\nkick = 1"), "unknown field"),
    ],
)
def test_malformed_sweeps_are_rejected(tmp_path, sweep, change, match):
    """A change to the tiny sweep, its network variant or its probed one, refused by field."""
    path = tmp_path / "bad.toml"
    path.write_text({"tiny": TINY, "network": NETWORK, "probed": PROBED}[sweep].replace(*change))
    with pytest.raises(ScenarioError, match=match):
        load_sweep(path)


@pytest.mark.slow
def test_a_sweep_stopped_half_way_keeps_its_finished_tasks_and_reports_them(tmp_path):
    import json
    import signal

    from safeteleop.study.sweep import read_csv
    from tests.cli import start_cli
    from tests.waiting import wait_for

    out = tmp_path / "out"
    # Five times the quick sweep's operators: a task takes a second or two, so the stop
    # lands with most tasks still to fly.
    tasks = shortened(load_sweep("quick"), 120).tasks()
    total = len(tasks)
    sweep = start_cli("sweep", "quick", "--size", "120", "--local", "--out", str(out), text=True)
    try:
        # The finished tasks are written as the sweep goes (every few seconds).
        assert wait_for(lambda: (out / "run.json").is_file(), 120), "no rows were ever written"
        sweep.send_signal(signal.SIGINT)
        output, _ = sweep.communicate(timeout=60)
    finally:
        sweep.kill()
    assert sweep.returncode == 130, output
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] is False and 1 <= run["tasks_done"] < total == run["tasks"]
    assert f"the {run['tasks_done']} of {total} finished tasks are in" in output
    assert "Traceback" not in output
    rows = read_csv(out / "results.csv")
    # In this process the tasks finish in order: the first ones, each whole.
    assert len(rows["bounded"]) == sum(task.size for task in tasks[: run["tasks_done"]])
    reported = run_cli("sweep", "quick", "--size", "120", "--report-only", "--out", str(out))
    assert reported.returncode == 0, reported.stderr
    assert f"a sweep cut short: {run['tasks_done']} of {total} tasks" in reported.stdout
    assert (out / "report.md").is_file()


@pytest.mark.slow
def test_the_quick_sweep_is_quick_and_complete(tmp_path):
    config = load_sweep("quick")
    assert sum(task.size for task in config.tasks()) == 24 * 6 * 2
    result = run_cli("sweep", "quick", "--local", "--out", str(tmp_path), timeout=300)
    assert result.returncode == 0, result.stderr
    assert '"complete": true' in (tmp_path / "run.json").read_text()
