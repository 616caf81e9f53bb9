"""Start-up: ``import safeteleop`` and ``safeteleop --help`` load nothing heavy, and a
command's parser, built alone, is the same as in the whole parser.

The timings are the benchmark's (``benchmarks/startup_bench.py``); here, what decides
them: which modules a process has loaded when it is done.
"""

import json
import subprocess
import sys

import pytest

from safeteleop.apps.cli import main as cli

HEAVY = ("numba", "scipy", "mujoco")
#: A minimal command line of every subcommand.
MINIMAL = {
    "reproduce": [],
    "sweep": [],
    "ros": ["generator"],
    "ros2": ["generator"],
    "fly": [],
    "replay": ["flight.mcap"],
    "log": ["repair", "flight.mcap.part"],
    "stability": [],
    "study": ["analyze", "mystudy"],
}


def loaded_after(code):
    """The heavy modules a fresh Python has loaded after running ``code``."""
    probe = (
        f"{code}\nimport sys, json\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_safeteleop_loads_no_numba_scipy_or_mujoco():
    assert loaded_after("import safeteleop") == []
    # …while the names are there, loaded on first use.
    assert "numba" in loaded_after("import safeteleop\nsafeteleop.L2GainGenerator")


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["study", "--help"], []])
def test_the_top_level_help_and_a_light_commands_help_load_nothing_heavy(argv):
    code = (
        "import contextlib, io\nfrom safeteleop.apps.cli.main import main\n"
        "quiet = io.StringIO()\n"
        "with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):\n"
        f"    main({argv!r})"
    )
    assert loaded_after(code) == []


def test_the_law_flags_load_no_compiled_kernel():
    assert "numba" not in loaded_after(
        "from safeteleop.apps.cli import main\nmain.build_parser('fly')"
    )


def test_every_command_is_listed_in_the_help_without_being_built(capsys):
    assert cli.main(["--help"]) == 0
    shown = capsys.readouterr().out
    for name, (_, help_text) in cli.COMMANDS.items():
        assert name in shown and help_text.split()[0] in shown


@pytest.mark.parametrize("name", sorted(MINIMAL))
def test_a_command_built_alone_parses_as_in_the_whole_parser(name, tmp_path, monkeypatch):
    assert set(MINIMAL) == set(cli.COMMANDS)
    monkeypatch.chdir(tmp_path)  # default output folders are made where the command runs
    alone = vars(cli.build_parser(name).parse_args([name, *MINIMAL[name]]))
    whole = vars(cli.build_parser().parse_args([name, *MINIMAL[name]]))
    assert alone == whole
    assert alone["command"] == name


def test_a_command_not_built_has_no_flags(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.build_parser("fly").parse_args(["fly", "--k", "1.5"]).k == 1.5
    with pytest.raises(SystemExit):
        cli.build_parser("study").parse_args(["fly", "--k", "1.5"])
