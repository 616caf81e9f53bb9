"""The human-subject study kit: its design, its data files, its statistics, its power.

The schedule is counted here position by position and pair by pair (not through the
kit's own :func:`balance`); the statistics are recomputed from ``trials.csv`` with the
csv module and SciPy, Holm's adjustment written out again; simulated participants fly
real closed loops (the double integrator, the paper's device) and every log is read back.
"""

import csv
import hashlib
import io
import itertools
import json
import math
from collections import Counter
from contextlib import redirect_stdout

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from safeteleop.apps.cli import main as cli
from safeteleop.config.toml import ScenarioError
from safeteleop.io.recording import read_log
from safeteleop.study.human import analysis, design, power, tlx
from safeteleop.study.human.protocol import (
    Protocol,
    default_conditions,
    init_study,
    parse_protocol,
    read_schedule,
)
from safeteleop.study.human.runner import Study, remaining, run_participant
from safeteleop.study.human.tables import TRIAL_COLUMNS, AppendOnlyTable
from safeteleop.study.human.trial import TrialTrace
from safeteleop.study.human.trial import completion_time as trial_completion

THREE = ("raw CBF", "passivity k=1", "L2 k=1 E_max=0.05")


def counted(slots):
    """Positions and adjacent ordered pairs of a schedule, counted from its rows."""
    by_participant = {}
    for slot in slots:
        by_participant.setdefault(slot.participant, []).append((slot.position, slot.condition))
    positions, pairs = Counter(), Counter()
    for rows in by_participant.values():
        order = [c for _, c in sorted(rows)]
        positions.update(enumerate(order))
        pairs.update(itertools.pairwise(order))
    return positions, pairs


@pytest.mark.parametrize("n", [3, 4])
def test_the_schedule_is_a_williams_design(n, tmp_path):
    labels = [f"C{i}" for i in range(n)]
    block = n if n % 2 == 0 else 2 * n
    for blocks in (1, 2, 3):
        slots = design.schedule(labels, blocks * block, seed=blocks)
        positions, pairs = counted(slots)
        # Every condition equally often at every position: once per n sequences.
        assert set(positions.values()) == {blocks * block // n}
        assert len(positions) == n * n
        # Every ordered pair of different conditions adjacent equally often.
        ordered = [(a, b) for a in labels for b in labels if a != b]
        assert {pairs[p] for p in ordered} == {blocks * block * (n - 1) // len(ordered)}
        assert all(a != b for a, b in pairs)
    # The file says the same as the schedule it was made from.
    init_study(
        tmp_path,
        participants=2 * block,
        conditions=list(THREE[:3])
        if n == 3
        else ["raw CBF", "passivity k=1", "L2 k=1 E_max=0", "L2 k=1 E_max=0.05"],
        seed=5,
    )
    positions, pairs = counted(read_schedule(tmp_path / "schedule.csv"))
    assert set(positions.values()) == {2 * block // n} and len(set(pairs.values())) == 1


@given(n=st.integers(2, 7), seed=st.integers(0, 2**32), blocks=st.integers(1, 3))
@settings(max_examples=60, deadline=None)
def test_any_number_of_conditions_is_balanced_over_whole_blocks(n, seed, blocks):
    labels = [f"c{i}" for i in range(n)]
    slots = design.schedule(labels, blocks * design.block_size(n), seed)
    positions, pairs = counted(slots)
    assert len(set(positions.values())) == 1
    assert len({pairs[(a, b)] for a in labels for b in labels if a != b}) == 1
    assert design.balance(slots).balanced
    # A participant short of a block is not balanced, and the kit says so.
    assert not design.balance(design.schedule(labels, design.block_size(n) + 1, seed)).balanced


def test_a_design_refuses_what_it_cannot_order():
    with pytest.raises(ValueError, match="at least 2 conditions"):
        design.williams_sequences(1)
    with pytest.raises(ValueError, match="differ"):
        design.schedule(["a", "a"], 2, 0)
    with pytest.raises(ValueError, match="participants must be >= 1"):
        design.schedule(["a", "b"], 0, 0)


def test_init_writes_a_protocol_that_reads_back_and_refuses_to_overwrite(tmp_path):
    written = init_study(tmp_path, participants=6, trials=2, practice=0, conditions=THREE, seed=9)
    assert parse_protocol(tmp_path / "protocol.toml") == written
    assert written.conditions == THREE and written.practice == 0
    before = (tmp_path / "schedule.csv").read_bytes()
    with pytest.raises(FileExistsError, match="--force"):
        init_study(tmp_path, participants=3, conditions=THREE)
    assert (tmp_path / "schedule.csv").read_bytes() == before
    init_study(tmp_path, participants=3, conditions=THREE, force=True)
    assert len(read_schedule(tmp_path / "schedule.csv")) == 9
    with pytest.raises(ScenarioError, match=r"'L2 k=9'.*not one of the scenario's"):
        init_study(tmp_path / "other", participants=3, conditions=["raw CBF", "L2 k=9"])


def test_the_default_conditions_are_the_scenarios_laws_once_each(tmp_path):
    protocol = init_study(tmp_path, participants=10)
    assert protocol.conditions == default_conditions(Study.open(tmp_path).scenario)
    assert protocol.conditions == (
        "raw CBF",
        "passivity k=1",
        "L2 k=1 E_max=0",
        "L2 k=1 E_max=0.05",
        "L2 k=0.5 E_max=0",
    )


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("trials = 3", "trials = 2.5"), "study.trials"),
        (("hold_s = 1.0", "hold_s = 20.0"), "trial.hold_s"),
        (("[trial]", "[trial]\nspeed = 3"), "unknown field.*trial.speed"),
        (("goal_radius_m = 0.2", "goal_radius_m = 0"), "trial.goal_radius_m"),
        (("conditions = [", 'conditions = ["raw CBF", '), "at least 2 different labels"),
    ],
)
def test_a_bad_protocol_names_its_field(tmp_path, edit, message):
    init_study(tmp_path, participants=2, conditions=THREE)
    path = tmp_path / "protocol.toml"
    text = path.read_text()
    assert edit[0] in text
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ScenarioError, match=message):
        parse_protocol(path)


def small_study(root, participants=2):
    """Three conditions, one practice and two measured trials, an 8 s time limit."""
    init_study(root, participants=participants, trials=2, practice=1, conditions=THREE, seed=4)
    path = root / "protocol.toml"
    path.write_text(path.read_text().replace("duration_s = 15.0", "duration_s = 8.0"))
    return Study.open(root)


def digest(root):
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.suffix == ".csv"
    }


class Cut(KeyboardInterrupt):
    pass


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """A small study whose three participants have all been flown, and its CSVs' digests."""
    study = small_study(tmp_path_factory.mktemp("whole"), participants=3)
    for participant in study.participants:
        assert run_participant(study, participant) == 3 * (1 + 2 + 1)
    return study, digest(study.root)


@pytest.mark.slow
def test_simulated_participants_fly_every_trial_and_rerunning_changes_nothing(flown):
    whole, before = flown
    rows = whole.trials.rows()
    # One row per trial of every schedule row, practice trials marked.
    assert len(rows) == 3 * 3 * 3
    assert Counter(r["practice"] for r in rows) == {"true": 9, "false": 18}
    assert {(s.participant, str(s.position), s.condition) for s in whole.slots} == {
        (r["participant"], r["position"], r["condition"]) for r in rows
    }
    for row in rows:
        messages, metadata = read_log(whole.root / row["mcap"])
        assert metadata["participant"] == row["participant"]
        assert metadata["condition"] == row["condition"]
        assert metadata["practice"] == row["practice"]
        assert len(messages["/servo"]) >= 7999 and messages["/control"]
        for column in ("min_clearance_m", "force_rms_n"):
            assert math.isfinite(float(row[column]))
        assert (row["completion_s"] == "") == (row["completed"] == "false")
    assert len(whole.responses.rows()) == 3 * 3
    # A rerun of finished participants flies nothing and changes no byte.
    assert all(run_participant(whole, p) == 0 for p in whole.participants)
    assert digest(whole.root) == before


@pytest.mark.slow
def test_a_study_cut_mid_block_resumes_exactly(flown, tmp_path):
    _, before = flown
    cut = small_study(tmp_path, participants=3)
    seen = []

    def stop_after_five(step, row):
        seen.append(step)
        if len(seen) == 5:
            raise Cut

    with pytest.raises(Cut):
        run_participant(cut, "P01", on_step=stop_after_five)
    earlier = (cut.root / "trials.csv").read_bytes()
    assert len(cut.trials.rows()) == 4 and len(cut.responses.rows()) == 1
    assert remaining(cut, "P01")[0].slot.position == 2
    for participant in cut.participants:
        run_participant(cut, participant)
    assert (cut.root / "trials.csv").read_bytes().startswith(earlier)
    assert digest(cut.root) == before  # the resumed study is the uncut one, byte for byte


def test_an_unknown_participant_gets_a_clear_error(tmp_path):
    study = small_study(tmp_path)
    with pytest.raises(ValueError, match=r"'P7' is not in .*schedule\.csv.*P01, P02"):
        run_participant(study, "P7")
    out = io.StringIO()
    with redirect_stdout(out):
        assert cli.main(["study", "run", str(tmp_path), "--participant", "P7"]) == 2
    assert cli.main(["study", "run", str(tmp_path / "none"), "--participant", "P01"]) == 2


def test_a_row_cut_while_written_is_dropped_and_nothing_else_is_rewritten(tmp_path):
    table = AppendOnlyTable(tmp_path / "t.csv", ("a", "b"))
    table.append({"a": 1, "b": 0.1})
    table.append({"a": 2, "b": float("nan")})
    whole = (tmp_path / "t.csv").read_bytes()
    (tmp_path / "t.csv").write_bytes(whole + b"3,0.")  # the power went mid-row
    assert table.rows() == [{"a": "1", "b": "0.1"}, {"a": "2", "b": ""}]
    table.append({"a": 3, "b": 0.3})
    assert (tmp_path / "t.csv").read_bytes() == whole + b"3,0.3\n"
    with pytest.raises(ValueError, match="missing \\['b'\\]"):
        table.append({"a": 4})
    with pytest.raises(ValueError, match="expected the columns"):
        AppendOnlyTable(tmp_path / "t.csv", ("a", "c")).rows()


def test_holm_and_the_rank_biserial_against_hand_computed_values():
    # Holm: sorted 0.01, 0.02, 0.04 → 3·0.01, max(0.03, 2·0.02), max(0.04, 1·0.04).
    assert analysis.holm([0.04, 0.01, None, 0.02]) == pytest.approx([0.04, 0.03, None, 0.04])
    assert analysis.holm([0.5, 0.9]) == [1.0, 1.0]
    # Differences 1, −2, 3 (0 dropped): ranks 1, 2, 3 → (1 + 3 − 2) / 6.
    assert analysis.rank_biserial([1, 0, 5, 7], [0, 2, 2, 7]) == pytest.approx(1 / 3)
    assert analysis.rank_biserial([1, 2], [1, 2]) is None


def test_the_tlx_scores_and_refusals():
    ratings = dict(zip(tlx.SUBSCALES, (50, 20, 35, 80, 60, 10), strict=True))
    choices = [a for a, _ in tlx.PAIRS]  # the first of every pair
    weights = tlx.weights(choices)
    assert sum(weights.values()) == 15 and weights["mental"] == 5 and weights["frustration"] == 0
    row = tlx.scored(ratings, choices)
    assert row["raw_tlx"] == pytest.approx(255 / 6)
    assert row["weighted_tlx"] == pytest.approx((5 * 50 + 4 * 20 + 3 * 35 + 2 * 80 + 60) / 15)
    assert math.isnan(tlx.scored(ratings)["weighted_tlx"])
    for bad in ("101", "-5", "12", "x", ""):
        with pytest.raises(ValueError, match="physical must be a whole number 0-100"):
            tlx.check_scores({**ratings, "physical": bad})
    with pytest.raises(ValueError, match="effort rating is missing"):
        tlx.check_scores({k: v for k, v in ratings.items() if k != "effort"})
    with pytest.raises(ValueError, match="must be one of them"):
        tlx.weights(["effort", *choices[1:]])


def synthetic_rows(shift, participants=12, seed=0):
    """``trials.csv`` rows of three conditions, the third ``shift`` larger."""
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(participants):
        person = rng.normal(0.0, 1.0)
        for c, label in enumerate(THREE):
            for trial in (1, 2):
                value = person + (shift if c == 2 else 0.0) + rng.normal(0.0, 0.5)
                rows.append(
                    {
                        "participant": f"P{p}",
                        "condition": label,
                        "practice": "false",
                        "trial": str(trial),
                        "collided": "false",
                        "completed": "true",
                        "min_clearance_m": repr(value),
                        "completion_s": repr(5.0 + value),
                        "force_rms_n": repr(abs(value)),
                    }
                )
        rows.append(
            {
                "participant": f"P{p}",
                "condition": THREE[0],
                "practice": "true",
                "trial": "1",
                "collided": "true",
                "completed": "false",
                "min_clearance_m": "-9",
                "completion_s": "",
                "force_rms_n": "9",
            }
        )
    return rows


def independent(rows, metric, conditions):
    """Friedman and Holm-adjusted pairwise Wilcoxon from the rows, computed anew."""
    cells = {}
    for row in rows:
        if row["practice"] == "true" or row[metric] == "":
            continue
        value = {"true": 1.0, "false": 0.0}.get(row[metric])
        value = float(row[metric]) if value is None else value
        cells.setdefault((row["participant"], row["condition"]), []).append(value)
    people = sorted({p for p, _ in cells if all((p, c) in cells for c in conditions)})
    if len(people) < 2:
        return None, None
    data = np.array([[np.mean(cells[(p, c)]) for c in conditions] for p in people])
    friedman = stats.friedmanchisquare(*data.T)
    pairs = list(itertools.combinations(range(len(conditions)), 2))
    raw = [stats.wilcoxon(data[:, i], data[:, j]).pvalue for i, j in pairs]
    order = np.argsort(raw)
    holm, running = [0.0] * len(raw), 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (len(raw) - rank) * raw[index]))
        holm[index] = running
    return friedman, holm


@pytest.mark.slow
def test_analyze_json_equals_scipy_from_trials_csv_and_the_report_has_its_figures(flown):
    study, _ = flown
    tmp_path = study.root
    out = io.StringIO()
    with redirect_stdout(out):
        assert cli.main(["study", "analyze", str(tmp_path), "--json"]) == 0
    result = json.loads(out.getvalue())
    with (tmp_path / "trials.csv").open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert tuple(rows[0]) == TRIAL_COLUMNS
    checked = 0
    for metric in ("min_clearance_m", "force_rms_n", "completion_s"):
        friedman, holm = independent(rows, metric, THREE)
        mine = result["metrics"][metric]
        if friedman is None or not math.isfinite(friedman.statistic):
            assert mine["friedman"] == {"statistic": None, "p": None}
            continue
        checked += 1
        assert mine["friedman"]["statistic"] == pytest.approx(friedman.statistic, abs=1e-6)
        assert mine["friedman"]["p"] == pytest.approx(friedman.pvalue, abs=1e-6)
        assert [p["p_holm"] for p in mine["pairs"]] == pytest.approx(holm, abs=1e-6)
        assert [(p["a"], p["b"]) for p in mine["pairs"]] == list(itertools.combinations(THREE, 2))
    assert checked >= 2
    page = (tmp_path / "report.html").read_text()
    images = page.count("src='data:image/png;base64,")
    assert images == len(analysis.METRICS) + 1  # every metric and the raw TLX
    first = page.split("src='data:image/png;base64,")[1].split("'")[0]
    import base64

    assert base64.b64decode(first)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Williams design" in page and "Exclusions" in page and "<script" not in page


def test_the_statistics_on_synthetic_data_equal_scipy_and_see_a_real_effect():
    rows = synthetic_rows(shift=2.0)
    result = analysis.analyze(rows, [], THREE, [f"P{p}" for p in range(12)])
    for metric in ("min_clearance_m", "completion_s", "force_rms_n"):
        friedman, holm = independent(rows, metric, THREE)
        mine = result["metrics"][metric]
        assert mine["friedman"]["statistic"] == pytest.approx(friedman.statistic, abs=1e-9)
        assert mine["friedman"]["p"] == pytest.approx(friedman.pvalue, abs=1e-9)
        assert [p["p_holm"] for p in mine["pairs"]] == pytest.approx(holm, abs=1e-9)
    clearance = result["metrics"]["min_clearance_m"]
    assert clearance["friedman"]["p"] < 1e-3
    assert clearance["kendall_w"] == pytest.approx(clearance["friedman"]["statistic"] / (12 * 2))
    # The third condition is larger: its pairs' r is −1 (b larger) with every participant.
    assert [p["r"] for p in clearance["pairs"] if p["b"] == THREE[2]] == [-1.0, -1.0]
    # Practice rows are left out: their −9 would have moved the first condition's median.
    assert clearance["conditions"][THREE[0]]["median"] > -3
    assert result["metrics"]["raw_tlx"]["excluded"] == sorted(f"P{p}" for p in range(12))


def test_power_finds_a_real_effect_and_holds_alpha_without_one():
    sizes = [4, 12]
    strong = power.power_from_rows(synthetic_rows(2.0, 30), [], THREE, sizes, replicates=200)
    assert strong["power"]["min_clearance_m"][1] >= 0.95
    assert strong["power"]["min_clearance_m"][0] <= strong["power"]["min_clearance_m"][1]
    # No effect in a large pool: drawn studies find one about alpha = 0.05 of the time
    # (a small pool's own chance differences would count as an effect).
    none = power.power_from_rows(
        synthetic_rows(0.0, 300, seed=3), [], THREE, [12], replicates=300, seed=1
    )
    assert none["power"]["min_clearance_m"][0] <= 0.12
    assert none["power"]["collided"] == [0.0]  # never varies: never tested
    text = power.power_table(strong)
    assert "N=12" in text and "30 simulated participants" in text


@pytest.mark.slow
def test_the_power_command_flies_a_pool_of_simulated_participants(tmp_path):
    small_study(tmp_path)
    out = io.StringIO()
    with redirect_stdout(out):
        assert (
            cli.main(
                [
                    "study",
                    "power",
                    str(tmp_path),
                    "--participants",
                    "3,4",
                    "--pool",
                    "2",
                    "--replicates",
                    "20",
                    "--json",
                ]
            )
            == 0
        )
    result = json.loads(out.getvalue())
    assert result["sizes"] == [3, 4] and result["pool"] == 2
    assert set(result["power"]) == {*analysis.METRICS, analysis.TLX}
    assert all(0.0 <= p <= 1.0 for powers in result["power"].values() for p in powers)
    assert not (tmp_path / "trials.csv").exists()  # the pool is not the study's data


def test_the_protocol_of_a_study_is_what_the_simulated_trials_fly(tmp_path):
    study = small_study(tmp_path)
    assert isinstance(study.protocol, Protocol) and study.protocol.duration_s == 8.0
    assert [s.participant for s in study.slots[:3]] == ["P01"] * 3


def test_the_goal_lies_in_front_of_the_nearest_obstacle_and_has_the_scenarios_dimension(tmp_path):
    protocol = init_study(tmp_path, participants=2, conditions=THREE)
    assert protocol.goal == (0.0, 3.6)  # 0.4 m short of the wall at y = 4
    path = tmp_path / "protocol.toml"
    path.write_text(path.read_text().replace("goal = [0.0, 3.6]", "goal = [0.0, 3.6, 1.0]"))
    with pytest.raises(ValueError, match=r"trial\.goal.*expected 2 numbers"):
        Study.open(tmp_path)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.booleans(), min_size=1, max_size=300),
    st.sampled_from([0.0, 0.004, 0.01, 0.05]),
    st.integers(1, 3),
)
def test_the_live_trace_ends_a_trial_when_completion_time_says(inside, hold_s, dim):
    # The live trial's O(1) hold rule and the metrics' rule over the whole record agree.
    protocol = Protocol("paper_wall", 0, 2, THREE[:2], goal=(0.0,) * dim, hold_s=hold_s)
    protocol = protocol.__class__(**{**protocol.__dict__, "goal_radius_m": 0.5})
    trace = TrialTrace(protocol, dim, capacity=4)  # grown by doubling on the way
    for i, here in enumerate(inside):
        p = np.full(dim, 0.1 if here else 0.9) / math.sqrt(dim)
        trace.record((i + 1) * 0.001, p, np.full(dim, float(i)), i % 7 == 0)
    t = trace.servo_t
    assert trace.count == len(inside) and np.array_equal(t, np.arange(1, len(inside) + 1) * 0.001)
    assert np.array_equal(trace.servo_force_n[:, 0], np.arange(len(inside)))
    assert np.array_equal(trace.servo_contact, np.arange(len(inside)) % 7 == 0)
    expected = trial_completion(t, np.array(inside), hold_s)
    if math.isnan(expected):
        assert trace.held is None
    else:
        assert trace.held == expected


def test_the_page_map_blocks_what_the_barriers_block(tmp_path):
    from safeteleop.apps.live.study import obstacle_map

    init_study(tmp_path, participants=2, conditions=list(THREE[:2]))
    study = Study.open(tmp_path)
    drawn = obstacle_map(study, cells=40)
    assert drawn["size"] > 0 and len(drawn["blocked"]) == 40 * 40
    step = drawn["size"] / 40
    for index, cell in enumerate(drawn["blocked"]):
        row, col = divmod(index, 40)
        x = drawn["x0"] + (col + 0.5) * step
        y = drawn["y0"] + (row + 0.5) * step
        # The paper's wall: the plane y = 4 (the barrier h = 4 - y).
        assert (cell == "1") == (y > 4.0), (x, y)
    assert "1" in drawn["blocked"] and "0" in drawn["blocked"]
