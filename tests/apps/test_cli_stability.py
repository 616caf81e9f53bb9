"""``safeteleop stability``: the probe's verdicts for a hand, beside the exact linear model.

Three hands whose reaction delays are not whole periods (the paper's 0.2 s is 4 periods;
0.223 s is 4.46, 0.137 s 2.74), both authorities, pushes of 0.05 N and 0.5 N, at 0.9,
0.97, 1.03 and 1.15 × the boundary: every verdict must be the model's, and the reported
boundary within 0.5 % of the one an independent re-derivation found (issue 26).
"""

import json

import pytest

from safeteleop.apps.cli.main import main
from tests.cli import run_cli
from tests.study.linear_ticks import BOUNDARIES
from tests.study.linear_ticks import HANDS as LINEAR_HANDS

HANDS = {  # as the command line takes them
    name: ",".join(f"{getattr(hand, field):g}" for field in ("mass_kg", "damping_ns_per_m",
                   "stiffness_n_per_m", "reaction_gain_m_per_n", "reaction_delay_s"))
    for name, hand in LINEAR_HANDS.items()
}  # fmt: skip


def stability(capsys, *args):
    assert main(["stability", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.slow
@pytest.mark.parametrize("push", ["0.05", "0.5"])
@pytest.mark.parametrize(("name", "authority"), list(BOUNDARIES))
def test_the_verdicts_match_the_exact_model_at_both_push_sizes(capsys, name, authority, push):
    report = stability(capsys, "--hand", HANDS[name], "--authority", authority, "--push-n", push)
    boundary = report["linear_boundary"]
    assert boundary == pytest.approx(BOUNDARIES[name, authority], rel=5e-3)
    assert [run["number"] / boundary for run in report["runs"]] == pytest.approx(
        [0.9, 0.97, 1.03, 1.15]
    )
    for run in report["runs"]:
        expected = "unstable" if run["number"] > boundary else "stable"
        assert run["linear_verdict"] == expected
        assert (run["linear_radius"] >= 1.0) == (expected == "unstable")
        assert run["verdict"] == expected, run
        assert run["agrees"]
        assert run["force_scale"] == pytest.approx(run["number"] * 1.0 / report["gamma_h"])
    assert report["push_n"] == float(push) and report["authority"] == authority
    # The recommendation: the theorem's 1 less the margin, never past the boundary.
    assert report["recommended_number"] == pytest.approx(0.9)
    assert report["recommended_force_scale"] == pytest.approx(0.9 / report["gamma_h"])


def test_numbers_k_and_margin_are_the_users(capsys):
    report = stability(
        capsys,
        "--hand", HANDS["issue"], "--authority", "shared", "--k", "2.5",
        "--numbers", "1.2", "1.9", "--margin", "0.25", "--duration", "60",
    )  # fmt: skip
    assert [run["number"] for run in report["runs"]] == [1.2, 1.9]
    assert [run["verdict"] for run in report["runs"]] == ["stable", "unstable"]
    assert report["runs"][0]["force_scale"] == pytest.approx(1.2 * 2.5 / report["gamma_h"])
    assert report["linear_boundary"] == pytest.approx(1.6109, abs=2e-4)  # k does not move it
    assert report["recommended_force_scale"] == pytest.approx(0.75 * 2.5 / report["gamma_h"])
    assert report["duration_s"] == 60.0 and report["k"] == 2.5


def test_the_table_reads_the_same_verdicts():
    done = run_cli("stability", "--hand", HANDS["extra"], "--numbers", "1.3", "1.7")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "linear boundary (exact model): 1.4807" in done.stdout
    rows = [line.split() for line in lines if line.strip().startswith(("1.3000", "1.7000"))]
    assert [(row[2], row[5], row[6]) for row in rows] == [
        ("stable", "stable", "yes"),
        ("unstable", "unstable", "yes"),
    ]
    assert "recommended largest safe c_F" in done.stdout


@pytest.mark.parametrize(
    ("hand", "message"),
    [
        ("0,6,135,0.05,0.2", "mass_kg must be > 0"),
        ("-0.5,6,135,0.05,0.2", "mass_kg must be > 0"),
        ("nan,6,135,0.05,0.2", "mass_kg must be finite"),
        ("0.5,6,inf,0.05,0.2", "stiffness_n_per_m must be finite"),
        ("0.5,6,135,0.05,2.5", "reaction_delay_s must be <= 2 s"),
        ("0.5,6,135,0.05,-0.1", "reaction_delay_s must be >= 0"),
        ("0.5,6,135", "expected five numbers"),
        ("0.5,6,135,x,0.2", "expected numbers"),
    ],
)
def test_a_bad_hand_is_refused_naming_the_field(hand, message, capsys):
    assert main(["stability", f"--hand={hand}"]) == 2  # = : a leading minus is a value
    error = capsys.readouterr().err
    assert "argument --hand" in error and message in error


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--k", "0"),
        ("--push-n", "-1"),
        ("--numbers", "nan"),
        ("--margin", "1"),
        ("--duration", "10"),
    ],
)
def test_bad_settings_are_refused_naming_the_flag(flag, value, capsys):
    assert main(["stability", f"{flag}={value}"]) == 2
    assert f"argument {flag}" in capsys.readouterr().err
