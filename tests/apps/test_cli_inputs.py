"""Every bad value or file given to the command line: one ``error:`` line, never a traceback.

Two fuzzers. The first reads the parser itself: every option of every subcommand that takes
a number is given the same list of values no experiment can mean (NaN, infinities,
negatives, 1e308, text), and every one must be refused at parse time, naming the option.
The second runs ``main`` on files and values that only the command can judge (a file as
the output folder, a log that is not MCAP, a duration longer than the scenario, a
scheduler that does not answer) and checks the exit status and the single error line.
Signals at any moment of start-up are in ``test_cli_signals.py``.
"""

import argparse
import os
import struct

import pytest

from safeteleop.apps.cli import arguments
from safeteleop.apps.cli import main as cli
from safeteleop.config.scenario import load_scenario
from safeteleop.io.recording import McapRecorder
from safeteleop.loop.faults import Fault
from safeteleop.study import sweep as study_sweep

#: Values that no numeric option of any subcommand may accept.
NONSENSE = (
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1",
    "-1e-9",
    "abc",
    "",
    "0x10",
    "1,5",
    "1e999",
    " ",
    "None",
)


def numeric_options():
    """Yield ``(subcommand, option, positional arguments)`` for every typed option."""
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    positionals = {"ros": ["generator"], "replay": ["log.mcap"], "log": ["repair", "x"]}
    for name, sub in commands.choices.items():
        for action in sub._actions:
            if (
                action.type is not None
                and action.type is not str
                and action.option_strings
                and getattr(action.type, "__name__", "")
                not in ("folder", "channel_model", "scheduler", "Path")
            ):
                yield name, action.option_strings[-1], positionals.get(name, [])


OPTIONS = list(numeric_options())


def test_the_fuzzer_sees_every_numeric_option():
    found = {(command, option) for command, option, _ in OPTIONS}
    assert {
        ("reproduce", "--duration"),
        ("sweep", "--size"),
        ("ros", "--k"),
        ("ros", "--E-max"),
        ("ros", "--rate"),
        ("fly", "--port"),
        ("fly", "--E-max"),
        ("fly", "--k"),
        ("fly", "--duration"),
        ("replay", "--port"),
        ("replay", "--speed"),
    } <= found


@pytest.mark.parametrize(
    ("command", "option", "positional"), OPTIONS, ids=[f"{c} {o}" for c, o, _ in OPTIONS]
)
def test_no_numeric_option_accepts_nonsense(command, option, positional, capsys):
    for value in NONSENSE:
        with pytest.raises(SystemExit) as stop:
            cli.build_parser().parse_args([command, *positional, f"{option}={value}"])
        assert stop.value.code == 2, (option, value)
        error = capsys.readouterr().err.strip().splitlines()[-1]
        assert "error: argument" in error and option in error, (option, value, error)


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["reproduce", "--port", "1"], "unrecognized arguments"),
        (["fly", "--port", "1.5"], "--port"),
        (["fly", "--port", "70000"], "0 to 65535"),
        (["fly", "--method", "nope"], "--method"),
        (["sweep", "--scheduler", "tcp://127.0.0.1:99999"], "Port out of range"),
        (["sweep", "--scheduler", "no-port-here"], "PROTOCOL://HOST:PORT"),
        (["fly", "--channel", "delay=abc"], "--channel"),
        (["fly", "--channel", "loss=2"], "--channel"),
        (["ros", "generator", "--rate", "1e9"], "10000"),
    ],
)
def test_other_bad_values_are_refused_by_name(argv, expected, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.build_parser().parse_args(argv)
    assert stop.value.code == 2
    assert expected in capsys.readouterr().err


def finished_log(path):
    with McapRecorder(path, {"scenario": "paper_wall", "dt": "0.05"}) as log:
        log.fault(0.0, Fault.STALE_INPUT, True)
    return path


def cases(tmp_path):
    """``(argv, exit status, words of the error line)`` for what only the command judges."""
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "junk.mcap").write_bytes(bytes(range(256)) * 4)
    whole = finished_log(tmp_path / "whole.mcap").read_bytes()
    (tmp_path / "truncated.mcap").write_bytes(whole[: len(whole) // 2])
    (tmp_path / "magic_only.mcap").write_bytes(b"\x89MCAP0\r\n")
    (tmp_path / "bad_length.mcap").write_bytes(b"\x89MCAP0\r\n\x01" + struct.pack("<Q", 2**62))
    (tmp_path / "bad.toml").write_text("dt = [")
    (tmp_path / "big.toml").write_text("# " + "x" * 2**21)
    (tmp_path / "latin1.toml").write_bytes(b"name = '\xff'\n")
    out = str(tmp_path / "out")
    return [
        (["reproduce", "--duration", "1e4", "--out", out], 2, "duration"),
        (["reproduce", "--duration", "1e-4", "--out", out], 2, "control period"),
        (["reproduce", "--duration", "30", "--out", out], 2, "25 s"),
        (["reproduce", "--out", str(tmp_path / "a_file")], 2, "is a file"),
        (["reproduce", "--out", "/dev/null/x"], 2, "not a folder"),
        (["reproduce", "--scenario", "/dev/zero", "--out", out], 2, "larger than"),
        (
            ["reproduce", "--scenario", str(tmp_path / "nope.toml"), "--out", out],
            2,
            "cannot be read",
        ),
        (["reproduce", "--scenario", str(tmp_path), "--out", out], 2, "cannot be read"),
        (["reproduce", "--scenario", str(tmp_path / "bad.toml"), "--out", out], 2, "bad.toml"),
        (["reproduce", "--scenario", str(tmp_path / "latin1.toml"), "--out", out], 2, "UTF-8"),
        (["sweep", str(tmp_path / "bad.toml"), "--out", out], 2, "bad.toml"),
        (["sweep", str(tmp_path / "big.toml"), "--out", out], 2, "larger than"),
        (["sweep", "--out", str(tmp_path / "a_file")], 2, "is a file"),
        (
            ["sweep", "--scheduler", "tcp://127.0.0.1:9", "--size", "1", "--out", out],
            1,
            "no Dask scheduler answered",
        ),
        (["fly", "--out", str(tmp_path / "a_file")], 2, "is a file"),
        (["fly", "--scenario", "/dev/zero"], 2, "larger than"),
        (["ros", "generator", "--scenario", "/dev/zero"], 2, "larger than"),
        (["ros", "generator", "--axis-map", "+x,+x,+y"], 2, "axis"),
        (
            [
                "ros",
                "generator",
                "--E-max",
                "0.01",
                "--method",
                "l2",
                "--energy-rate",
                "paper",
                "--scenario",
                str(tmp_path / "nope.toml"),
            ],
            2,
            "cannot be read",
        ),
        (["replay", str(tmp_path / "empty.mcap"), "--figures-only"], 2, "not a complete MCAP"),
        (["replay", str(tmp_path / "junk.mcap"), "--figures-only"], 2, "not a complete MCAP"),
        (["replay", str(tmp_path / "truncated.mcap"), "--figures-only"], 2, "log repair"),
        (["replay", str(tmp_path / "magic_only.mcap"), "--figures-only"], 2, "MCAP"),
        (["replay", str(tmp_path / "bad_length.mcap"), "--figures-only"], 2, "MCAP"),
        (["replay", str(tmp_path / "whole.mcap"), "--figures-only"], 2, "/control"),
        (["replay", str(tmp_path / "nope.mcap")], 2, "not a log file"),
        (["replay", str(tmp_path), "--figures-only"], 2, "not a log file"),
        (
            ["replay", str(tmp_path / "whole.mcap"), "--out", str(tmp_path / "a_file")],
            2,
            "is a file",
        ),
        (["log", "repair", str(tmp_path / "junk.mcap")], 2, "not an MCAP log"),
        (["log", "repair", str(tmp_path / "empty.mcap")], 2, "not an MCAP log"),
        (["log", "repair", str(tmp_path / "nope")], 2, "not a log file"),
    ]


def test_every_bad_file_or_value_is_one_error_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(study_sweep, "SCHEDULER_TIMEOUT_S", 1.0)
    for argv, status, words in cases(tmp_path):
        code = cli.main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == status, (argv, code, err)
        assert err and "error:" in err[-1] and words in err[-1], (argv, err)
        assert not any("Traceback" in line for line in err), argv
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").rglob("*.mcap"))


def test_a_duration_inside_the_scenario_is_still_accepted():
    scenario = load_scenario()
    assert scenario.shortened(scenario.dt).duration == scenario.dt
    assert scenario.shortened(scenario.duration).duration == scenario.duration
    with pytest.raises(ValueError, match="duration"):
        scenario.shortened(float("nan"))


@pytest.mark.slow
def test_reproduce_on_mujoco_has_its_own_folder_and_says_all_it_wrote(tmp_path):
    """``reproduce --plant mujoco`` leaves the demo's folder alone; the last line lists all."""
    import subprocess
    import sys

    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "safeteleop",
            "reproduce",
            "--plant",
            "mujoco",
            "--video",
            "--duration",
            "1",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out" / "reproduce-mujoco"
    assert (out / "plant_comparison.png").exists() and not (tmp_path / "out" / "reproduce").exists()
    last = " ".join(run.stdout.split())
    for name in (
        "metrics.json",
        "states.png",
        "forces.png",
        "closed_loop.png",
        "plant_comparison.png",
        "video/shadow_fpv.mp4",
        "logs/",
    ):
        assert f"out/reproduce-mujoco/{name}" in last.replace(" ", ""), (name, last[-400:])


def test_a_missing_optional_piece_is_one_line(monkeypatch, capsys):
    import builtins

    from safeteleop.apps.cli import main as cli

    real = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.startswith("dask"):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    assert cli.main(["sweep", "--size", "2", "--cluster"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: a sweep on a Dask cluster needs dask.distributed")
    assert "Traceback" not in err and err.count("\n") == 1


@pytest.mark.parametrize("command", [["fly"], ["ros", "generator"], ["ros2", "generator"]])
def test_every_law_flag_defaults_to_the_laws_own_default(command):
    """``--method M`` alone flies M's defaults, and the help names them, read from M."""
    import dataclasses
    import inspect

    from safeteleop.config.laws import condition_for
    from safeteleop.law.laws import LAWS, L2Law
    from safeteleop.law.protocol import Method

    parser = cli.build_parser()
    for method, law in LAWS.items():
        args = parser.parse_args([*command, "--method", method.value])
        assert condition_for(args.method, **arguments.law_values(args)).law == law()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    flags = {action.dest: action for action in sub.choices[command[0]]._actions}
    signature = inspect.signature(L2Law).parameters
    for name in ("k", "E_max", "E0", "energy_rate", "authority"):
        default = signature[name].default
        shown = f"{default:g}" if isinstance(default, float) else default.value
        assert (
            f"(default: {shown})" in flags[name].help
            or f"(default: l2 {shown}," in flags[name].help
        ), flags[name].help
    tank = dataclasses.fields(LAWS[Method.PASSIVITY_TANK])
    assert "passivity_tank 0.05" in flags["E_max"].help
    assert next(f for f in tank if f.name == "E_max").default == 0.05
    given = parser.parse_args([*command, "--k", "0.5", "--E-max", "0.1"])
    assert arguments.law_values(given) == {"k": 0.5, "E_max": 0.1}
    assert arguments.law_flags(given) == ["--method", "l2", "--k", "0.5", "--E-max", "0.1"]
