"""A run killed outright (SIGKILL) leaves a .part log; repair recovers its flushed messages."""

import signal
import subprocess
import sys
import time

import pytest

from safeteleop.io.recording import McapRecorder, read_log, repair


@pytest.mark.slow
def test_sigkill_then_repair_recovers_the_flushed_messages(tmp_path):
    process = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", "reproduce", "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    logs = tmp_path / "logs" / "closed_loop"
    deadline = time.monotonic() + 120
    part = None
    while time.monotonic() < deadline:
        parts = (
            [p for p in logs.glob("*.part") if p.stat().st_size > 300_000] if logs.exists() else []
        )
        if parts:
            part = parts[0]
            break
        time.sleep(0.02)
    assert part is not None, "no log in progress to kill"
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    assert part.exists()  # not finished: still under its .part name
    size = part.stat().st_size
    result = subprocess.run(
        [sys.executable, "-m", "safeteleop", "log", "repair", str(part)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    repaired = part.with_name(part.name.removesuffix(".part"))
    messages, metadata = read_log(repaired)
    assert metadata["evaluation"] == "closed_loop"
    control, servo = messages["/control"], messages["/servo"]
    assert control and servo
    # Every flushed 64 KB chunk came back: at least all but the last chunk's worth.
    recovered_bytes = sum(len(str(m)) for m in control + servo)
    assert recovered_bytes > 0.5 * size
    times = [m["t"] for m in control]
    assert times == sorted(times) and times[0] == 0.0


def test_repair_of_a_complete_log_keeps_every_message(tmp_path):
    path = tmp_path / "whole.mcap"
    with McapRecorder(path, {"evaluation": "test"}) as recorder:
        for i in range(1000):
            recorder.write(
                "/servo",
                i * 1e-3,
                {"t": i * 1e-3, "d_m": [0.0, 0.0], "force_n": [0.0, 0.0], "contact": False},
            )
    report = repair(path, tmp_path / "copy.mcap")
    assert (report.kept, report.dropped, report.total) == (1000, 0, 1000)
    messages, metadata = read_log(report.path)
    assert len(messages["/servo"]) == 1000 and metadata["evaluation"] == "test"
