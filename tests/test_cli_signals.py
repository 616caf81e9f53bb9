"""A signal at any moment of a command's life ends it cleanly: 130 or 143, no traceback.

The start-up (NumPy, Numba, Matplotlib loading; the scenario read; the kernels compiled)
takes about two seconds, so the signals are sent at several moments across it and after
it. Whatever was logged by then is a finished log (no ``.part`` left).
"""

import signal
import subprocess
import sys
import time

import pytest

MOMENTS_S = (0.15, 0.5, 1.0, 1.8, 3.0)


def signalled(argv, signum, after_s, cwd):
    process = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", *argv],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(after_s)
    process.send_signal(signum)
    out, err = process.communicate(timeout=60)
    return process.returncode, out, err


@pytest.mark.parametrize("after_s", MOMENTS_S)
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_reproduce_stops_cleanly_at_any_moment(tmp_path, signum, after_s):
    code, out, err = signalled(
        ["reproduce", "--out", str(tmp_path / "run")], signum, after_s, tmp_path
    )
    assert "Traceback" not in err + out, err
    assert code == 128 + signum, (code, err)
    assert not list(tmp_path.rglob("*.part"))


@pytest.mark.parametrize("after_s", (0.3, 1.5, 4.0))
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["INT", "TERM"])
def test_fly_stops_cleanly_at_any_moment(tmp_path, signum, after_s):
    code, out, err = signalled(
        ["fly", "--input", "keyboard", "--port", "0", "--out", str(tmp_path / "flights")],
        signum,
        after_s,
        tmp_path,
    )
    assert "Traceback" not in err + out, err
    assert code == 128 + signum, (code, out, err)
    assert not list(tmp_path.rglob("*.part"))
    if after_s >= 4.0:  # flying by then: the log is there, finished
        assert list((tmp_path / "flights").glob("flight-*.mcap")), out


def test_an_interrupt_wrapped_by_c_code_still_reads_interrupted(tmp_path, monkeypatch, capsys):
    """A KeyboardInterrupt that a Numba dispatcher turned into a SystemError mid-run."""
    from safeteleop.apps import cli
    from safeteleop.io.recording import McapRecorder
    from safeteleop.study import reproduce

    def interrupted(scenario, out, **_):
        McapRecorder(out / "logs" / "closed_loop" / "cut.mcap")  # left open by the signal
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as stop:
            raise SystemError(
                "<built-in function dispatch> returned a result with an exception set"
            ) from stop

    monkeypatch.setattr(reproduce, "reproduce", interrupted)
    assert cli.main(["reproduce", "--out", str(tmp_path)]) == 130
    assert "interrupted" in capsys.readouterr().out
    assert (tmp_path / "logs" / "closed_loop" / "cut.mcap").exists()
    assert not list(tmp_path.rglob("*.part"))


def test_a_signal_swallowed_in_a_callback_is_delivered_again(monkeypatch):
    """A handler that ran inside a garbage collector's callback: the exception was lost."""
    import types

    from safeteleop.apps import cli

    with pytest.raises(KeyboardInterrupt):
        cli._redeliver(types.SimpleNamespace(exc_value=KeyboardInterrupt()))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            time.sleep(0.01)
    seen = []
    monkeypatch.setattr(sys, "__unraisablehook__", seen.append)
    other = types.SimpleNamespace(exc_value=ValueError("x"))
    cli._redeliver(other)  # any other error is printed as before
    time.sleep(0.1)
    assert seen == [other]
