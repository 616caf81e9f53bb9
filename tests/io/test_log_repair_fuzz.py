"""Repair never lies: over damaged copies of a real log, every output is readable, each
message kept is one the log held, and the report's counts add up to the log's total."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safeteleop.io.foxglove import FoxgloveScene
from safeteleop.io.recording import McapRecorder, read_log, repair
from safeteleop.law.cbf.barriers import HalfSpace, Sphere
from safeteleop.loop.station import ControlStep


def write_log(path: Path, steps: int = 3000) -> int:
    """A log of every kind of channel (JSON and Foxglove's Protobuf); its message count."""
    scene = FoxgloveScene([HalfSpace((0.0, -1.0), 4.0), Sphere((1.0, 2.0), 0.5)], 0.2)
    rng = np.random.default_rng(0)
    with McapRecorder(path, {"evaluation": "fuzz"}, scene=scene) as recorder:
        for i in range(steps):
            t = i * 1e-3
            recorder.servo(t, rng.normal(size=2) * 0.01, rng.normal(size=2), contact=False)
            if i % 20 == 0:
                vectors = {name: rng.normal(size=2) for name in ("p", "v", "x2d", "u_ref",
                           "u_cbf", "F_ref", "F", "d_m", "force_n")}  # fmt: skip
                recorder.control(ControlStep(t=t, energy=0.0, h=rng.normal(size=2), **vectors))
            if i % 50 == 0:
                recorder.write(
                    "/faults",
                    t,
                    {"t": t, "fault": "stale_device", "reason": f"tick {i}", "active": True,
                     "counts": {"stale_device": i}},
                )  # fmt: skip
    messages, _ = read_log(path)
    return sum(len(v) for v in messages.values()) + _foxglove_count(path)


def _foxglove_count(path: Path) -> int:
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        return sum(
            channel.message_encoding != "json"
            for _, channel, _ in make_reader(stream).iter_messages()
        )


def _all_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as stream:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


def damaged_copies(blob: bytes, count: int, seed: int = 1):
    """Yield ``(kind, bytes)``: truncations, zero runs and bit flips at random offsets."""
    rng = np.random.default_rng(seed)
    n = len(blob)
    for i in range(count):
        kind = ("truncate", "zeros", "flip", "flip256", "garbage")[i % 5]
        data = bytearray(blob)
        if kind == "truncate":
            data = data[: int(rng.integers(9, n))]
        elif kind == "zeros":
            start = int(rng.integers(8, n - 4096))
            data[start : start + 4096] = bytes(4096)
        elif kind == "flip":
            position = int(rng.integers(8, n))
            data[position] ^= 1 << int(rng.integers(0, 8))
        elif kind == "flip256":
            start = int(rng.integers(8, n - 256))
            data[start : start + 256] = bytes(b ^ 0xFF for b in data[start : start + 256])
        else:
            start = int(rng.integers(8, n - 512))
            data[start : start + 512] = rng.integers(0, 256, 512, dtype=np.uint8).tobytes()
        yield kind, bytes(data)


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "flight.mcap"
    total = write_log(path)
    return path, total, _all_messages(path)


def test_a_clean_log_is_kept_whole(original, tmp_path):
    path, total, _ = original
    report = repair(path, tmp_path / "copy.mcap")
    assert (report.kept, report.dropped, report.total) == (total, 0, total)
    assert report.damaged == () and report.cut_at is None


@pytest.mark.slow
def test_repair_of_damaged_copies_never_lies(original, tmp_path):
    path, total, messages = original
    genuine = set(messages)
    blob = path.read_bytes()
    tally = {"copies": 0, "known": 0, "dropped": 0, "refused": 0}
    for i, (kind, data) in enumerate(damaged_copies(blob, 250)):
        damaged = tmp_path / f"damaged{i}.mcap"
        damaged.write_bytes(data)
        target = tmp_path / f"repaired{i}.mcap"
        try:
            report = repair(damaged, target)
        except ValueError as error:  # only a file whose magic is gone
            assert "not an MCAP log" in str(error), (kind, error)
            tally["refused"] += 1
            continue
        tally["copies"] += 1
        # The output is always readable, strictly, and holds exactly what it reports.
        kept = _all_messages(target)
        read_log(target)
        assert len(kept) == report.kept, kind
        # Nothing invented: every message kept is one of the original's, byte for byte.
        assert set(kept) <= genuine, kind
        if kind != "truncate":
            assert report.total is not None, (kind, report)
        if report.total is not None:
            tally["known"] += 1
            if kind == "truncate":
                assert report.total <= total
            else:
                assert report.total == total, (kind, report)
            assert report.kept + report.dropped == report.total, (kind, report)
            tally["dropped"] += report.dropped
        target.unlink()
        damaged.unlink()
    assert tally["copies"] >= 200 and tally["known"] >= 200, tally
    print(tally)


@pytest.mark.slow
def test_the_command_reports_a_damaged_log_without_a_traceback(original, tmp_path):
    path, total, _ = original
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 3 : len(blob) // 3 + 4096] = bytes(4096)  # a run of zeros in a chunk
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(blob))
    for command in (["log", "repair", str(damaged)], ["replay", str(damaged), "--figures-only"]):
        result = subprocess.run(
            [sys.executable, "-m", "safeteleop", *command],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        assert "Traceback" not in result.stderr, result.stderr
        if command[0] == "log":
            assert result.returncode == 0, result.stderr
            assert "dropped" in result.stdout and f"of {total} messages" in result.stdout
            repaired = tmp_path / "damaged.repaired.mcap"
            messages, metadata = read_log(repaired)
            assert metadata["evaluation"] == "fuzz" and messages["/servo"]
        else:
            assert result.returncode == 2
            assert "damaged" in result.stderr and "log repair" in result.stderr


def test_a_message_that_does_not_match_its_schema_is_dropped(tmp_path):
    # A log whose chunk is intact (its CRC right) but one message breaks the channel's
    # schema: the CRC cannot see it, the schema can.
    path = tmp_path / "odd.mcap"
    with McapRecorder(path, {"evaluation": "odd"}) as recorder:
        for i in range(10):
            recorder.write(
                "/servo",
                i * 1e-3,
                {"t": i * 1e-3, "d_m": [0.0], "force_n": [0.0], "contact": False},
            )
        recorder.write("/servo", 0.5, {"t": "late", "d_m": [0.0], "force_n": [0.0], "contact": 1})
    report = repair(path, tmp_path / "fixed.mcap")
    assert (report.kept, report.dropped, report.total) == (10, 1, 11)
    assert any("/servo" in reason for reason in report.reasons)
    messages, _ = read_log(report.path)
    assert [m["t"] for m in messages["/servo"]] == [i * 1e-3 for i in range(10)]
    assert all(json.dumps(m) for m in messages["/servo"])


def test_repair_refuses_to_overwrite_its_own_input(tmp_path):
    path = tmp_path / "x.mcap"
    write_log(path, steps=10)
    with pytest.raises(ValueError, match="output"):
        repair(path, path)
