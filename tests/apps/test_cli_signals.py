"""A signal at any moment of a command's life ends it cleanly: 130 or 143, no traceback.

The start-up (NumPy, Numba, Matplotlib loading; the scenario read; the kernels compiled)
takes about two seconds on a quiet machine and several on a loaded one, so the signals
are sent at several moments across it and after it, counted from the moment the
command's handlers are in place (the kernel's own record of the process's caught
signals): before that instant the interpreter itself is still starting, which no
program can change, and how long it takes is the scheduler's, not the code's. Whatever
was logged by then is a finished log (no ``.part`` left), and what the command says it
wrote is there.
"""

import signal
import subprocess
import sys
import time

import pytest

from tests.stopping import handlers_installed

pytestmark = pytest.mark.slow

MOMENTS_S = (0.0, 0.15, 0.5, 1.0, 1.8, 3.0)


def signalled(argv, signum, after_s, cwd):
    """Run ``safeteleop ARGV``, signal it ``after_s`` after its handlers are in place."""
    process = subprocess.Popen(
        [sys.executable, "-m", "safeteleop", *argv],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not handlers_installed(process.pid) and time.monotonic() < deadline:
        time.sleep(0.002)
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


@pytest.mark.parametrize("after_s", (0.0, 0.3, 1.5, 4.0))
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
    logs = list((tmp_path / "flights").glob("flight-*.mcap"))
    if "stopped before flying: no log written" in out:
        assert not logs, out
        assert "recording to" not in out, out  # a log is announced only once it exists
    elif "loop period p50" in out:  # it flew: the log it names is there, finished
        assert len(logs) == 1 and str(logs[0].name) in out, (out, logs)
    if "recording to" in out:  # every log announced is there and reads back
        from safeteleop.io.recording import read_log

        assert len(logs) == 1
        read_log(logs[0])


@pytest.mark.parametrize("command", [["reproduce"], ["sweep", "--size", "2"], ["fly"]])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path, command):
    # '--out /proc/nope' once started a progress bar and then failed with a raw [Errno 2].
    result = subprocess.run(
        [sys.executable, "-m", "safeteleop", *command, "--out", "/proc/nope"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 2, result.stderr
    assert "argument --out: '/proc/nope' cannot be written" in result.stderr
    assert "Errno" not in result.stderr and "Traceback" not in result.stderr
    assert result.stdout == ""  # no progress bar, nothing started


def test_an_interrupt_wrapped_by_c_code_still_reads_interrupted(tmp_path, monkeypatch, capsys):
    """A KeyboardInterrupt that a Numba dispatcher turned into a SystemError mid-run."""
    from safeteleop.apps.cli import main as cli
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

    from safeteleop.apps import signals

    with pytest.raises(KeyboardInterrupt):
        signals.redeliver(types.SimpleNamespace(exc_value=KeyboardInterrupt()))
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            time.sleep(0.01)
    seen = []
    monkeypatch.setattr(sys, "__unraisablehook__", seen.append)
    other = types.SimpleNamespace(exc_value=ValueError("x"))
    signals.redeliver(other)  # any other error is printed as before
    time.sleep(0.1)
    assert seen == [other]


@pytest.mark.parametrize("count, refused", [(10_000, True), (1, False)])
def test_fly_measures_a_heavy_scenario_before_flying(tmp_path, count, refused):
    # 10^4 barriers once flew with a p99 period of 112 ms and 69 % of the 1 kHz ticks
    # missed, unannounced. Now a control step longer than dt is refused before flying.
    from importlib import resources

    text = (resources.files("safeteleop.config") / "scenarios" / "paper_wall.toml").read_text()
    spheres = "".join(
        f'\n[[barriers]]\ntype = "sphere"\ncenter = [{-50.0 - i % 100:.1f}, {-50.0 - i // 100:.1f}]'
        "\nradius = 0.1\n"
        for i in range(count)
    )
    scenario = tmp_path / "heavy.toml"
    scenario.write_text(text.replace("[device]", spheres + "\n[device]", 1))
    result = subprocess.run(
        [sys.executable, "-m", "safeteleop", "fly", "--no-page", "--duration", "1",
         "--scenario", str(scenario), "--out", str(tmp_path / "flights")],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert "Traceback" not in result.stderr, result.stderr
    if refused:
        assert result.returncode == 2, (result.stdout, result.stderr)
        assert "one control step takes" in result.stderr and "10001 barriers" in result.stderr
        assert "recording to" not in result.stdout
        assert not list((tmp_path / "flights").glob("*.mcap"))
    else:
        assert result.returncode == 0, result.stderr
        assert "loop period p50" in result.stdout


@pytest.mark.parametrize("load_logging", [False, True], ids=["bare", "logging"])
def test_exit_now_imports_nothing_and_exits_with_the_signal(load_logging):
    # A second signal once landed while exit_now imported logging for the first time:
    # the nested exit_now found a half-made module and printed a traceback.
    code = (
        "import sys\n"
        + ("import logging; logging.getLogger('x').warning('said')\n" if load_logging else "")
        + "from safeteleop.apps import signals\n"
        "sys.modules['re'] = None  # an import now would fail loudly\n"
        "signals.exit_now(15, None)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 143, result.stderr
    assert "Traceback" not in result.stderr
    assert ("said" in result.stderr) is load_logging


def test_a_signal_during_the_log_writers_import_stops_the_command(monkeypatch):
    # The lazy start imports the log writer after the handlers are in: a signal can land
    # while its module is half made (in sys.modules, without its functions yet). It was
    # an AttributeError in the handler (exit 1, a traceback, or a hang); it is a stop.
    import types

    from safeteleop.apps import signals

    half_made = types.ModuleType("safeteleop.io.recording.writer")
    monkeypatch.setitem(sys.modules, "safeteleop.io.recording.writer", half_made)
    monkeypatch.setattr(signals, "RECEIVED", [])
    with pytest.raises(signals.Terminated):
        signals._terminate(15, None)
    with pytest.raises(KeyboardInterrupt):
        signals._interrupt(2, None)
    assert signals.RECEIVED == [15, 2]
