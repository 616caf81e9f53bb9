"""The paper's experiment end to end: metrics, figures, logs, the command line."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from matplotlib import image

from safeteleop.io.recording import read_log
from safeteleop.study.reproduce import slug
from tests.cli import run_cli

pytestmark = pytest.mark.slow

L2 = ["L2 k=1 E_max=0", "L2 k=1 E_max=0.05", "L2 k=0.5 E_max=0"]


def test_sampled_l2_keeps_the_inequality_and_paper_rate_is_reported(paper):
    _, _, metrics = paper
    for evaluation in ("closed_loop", "shadow"):
        for label in L2:
            sampled = metrics[evaluation][label + " sampled"]
            assert sampled["energy_rate"] == "sampled"
            assert sampled["margin"] >= -1e-9
            assert sampled["C3"]["pass"]
            paper_rate = metrics[evaluation][label]
            assert paper_rate["energy_rate"] == "paper"
            assert np.isfinite(paper_rate["margin"])
            assert paper_rate["bound"] == pytest.approx(
                paper_rate["input_energy"] / paper_rate["k"] ** 2, rel=1e-12
            )  # V(0)=E0=0


def test_the_characteristics_as_the_paper_states_them(paper):
    """What each law passes, on the paper's flight: each check can come out either way."""
    _, _, metrics = paper
    closed, shadow = metrics["closed_loop"], metrics["shadow"]
    for rows in (closed, shadow):
        for label in L2:
            assert rows[label]["C1"]["pass"], rows[label]["C1"]["reason"]
            assert rows[label]["C3"]["pass"], rows[label]["C3"]["reason"]
        assert not rows["passivity k=1"]["C1"]["pass"]  # F with F_ref = 0
        assert not rows["raw CBF"]["C4"]["pass"]  # no trajectory bound
    paper_condition = closed["L2 k=1 E_max=0"]
    assert all(paper_condition[c]["pass"] for c in ("C1", "C2", "C3", "C4")), paper_condition
    # The raw closed loop: the force falls as the approach gets faster, and it breaks
    # the inequality.
    assert not closed["raw CBF"]["C2"]["pass"] and not closed["raw CBF"]["C3"]["pass"]
    assert "approach speed -dh/dt: rho = -" in closed["raw CBF"]["C2"]["reason"]
    # k = 0.5 allows twice |x2d|: the rendered force never needs more, so no memory shows.
    assert not closed["L2 k=0.5 E_max=0"]["C4"]["pass"]
    table = metrics["characteristics"]
    assert not table["saturation"]["C4"]["pass"]  # a static bound, every instant
    assert not table["passivity_tank k=1 E_max=0.05"]["C1"]["pass"]
    assert {row["guaranteed"] for row in table.values()} == {True, False}


def test_tank_and_smaller_k_allow_larger_forces(paper):
    _, _, metrics = paper
    for evaluation in ("closed_loop", "shadow"):
        rows = metrics[evaluation]
        assert rows["L2 k=1 E_max=0.05"]["max_force"] > rows["L2 k=1 E_max=0"]["max_force"]
        assert rows["L2 k=0.5 E_max=0"]["max_force"] > rows["L2 k=1 E_max=0"]["max_force"]
        assert rows["L2 k=0.5 E_max=0"]["force_energy"] > rows["L2 k=1 E_max=0"]["force_energy"]


def test_closed_loop_safety_and_small_gain(paper):
    _, _, metrics = paper
    closed = metrics["closed_loop"]
    for label in L2:
        assert not closed[label]["collided"]
        assert closed[label]["small_gain"] < 1.0
    assert closed["raw CBF"]["margin"] < 0  # no guarantee, and none kept
    assert closed["raw CBF"]["small_gain"] is None
    assert closed["passivity k=1"]["collided"]  # its feeble cue lets the UAV hit the wall
    assert metrics["operator"]["gamma_h"] > 0


def test_metrics_json_has_every_field(paper):
    _, out, metrics = paper
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["closed_loop"].keys() == metrics["closed_loop"].keys()
    row = on_disk["shadow"]["L2 k=1 E_max=0.05"]
    for key in (
        "method",
        "k",
        "E_max",
        "energy_rate",
        "max_force",
        "force_energy",
        "bound",
        "margin",
        "C1",
        "C2",
        "C3",
        "C4",
        "min_distance_m",
        "collided",
        "rms_force_error",
        "small_gain",
    ):
        assert key in row
    assert set(row["C2"]) == {"pass", "reason"}


def test_every_log_reads_back_and_matches_the_metrics(paper):
    scenario, out, metrics = paper
    steps = round(scenario.duration / scenario.dt)
    for evaluation in ("closed_loop", "shadow"):
        for label, row in metrics[evaluation].items():
            messages, metadata = read_log(out / "logs" / evaluation / f"{slug(label)}.mcap")
            assert metadata["condition"] == label
            control = messages["/control"]
            assert len(control) == steps
            F = np.array([m["F"] for m in control])
            assert np.max(np.linalg.norm(F, axis=1)) == pytest.approx(row["max_force"])
            assert np.sum(F**2) * scenario.dt == pytest.approx(row["force_energy"])
            if evaluation == "closed_loop":
                assert len(messages["/servo"]) == steps * 50
    flight, _ = read_log(out / "logs" / "shadow" / "flight.mcap")
    assert len(flight["/servo"]) == steps * 50


def test_figures_are_written_and_not_blank(paper):
    _, out, _ = paper
    for name in ("states.png", "forces.png", "closed_loop.png"):
        pixels = image.imread(out / name)
        assert pixels.shape[0] > 400 and pixels.shape[1] > 800
        assert pixels[..., :3].std() > 0.05


def test_cli_reproduces_a_shortened_scenario(tmp_path):
    result = run_cli("reproduce", "--duration", "2", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "closed loop" in result.stdout and "L2 k=1 E_max=0.05" in result.stdout
    for name in ("metrics.json", "states.png", "forces.png"):
        assert (tmp_path / name).exists()


def test_cli_rejects_a_malformed_scenario_by_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ndt = -1\n')
    result = run_cli("reproduce", "--scenario", str(bad), "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert str(bad) in result.stderr and "'dt'" in result.stderr


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_ctrl_c_and_sigterm_leave_complete_logs(tmp_path, stop):
    process = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", "reproduce", "--out", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    logs = tmp_path / "logs" / "closed_loop"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(logs.glob("*.mcap"))) < 2:
        time.sleep(0.05)
    time.sleep(0.2)
    process.send_signal(stop)
    stdout, _ = process.communicate(timeout=60)
    assert process.returncode == 128 + stop, stdout
    assert "interrupted" in stdout
    files = sorted(logs.glob("*.mcap"), key=lambda path: path.stat().st_mtime)
    assert len(files) >= 2
    counts = []
    for path in files:
        messages, metadata = read_log(path)  # a complete file: summary and footer present
        assert metadata["evaluation"] == "closed_loop"
        counts.append(len(messages.get("/control", [])))
    assert counts[0] == 500  # the runs finished before Ctrl-C are whole
    assert counts[-1] <= 500  # the interrupted one holds what it flew
