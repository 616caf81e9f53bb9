"""The channel model: its statistics match its parameters; real time and batch agree."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import stats

from safeteleop.loop.channel import Channel, ChannelModel, schedule

PACKETS = 40_000


def fates(model, packets=PACKETS, period=0.01):
    """Send ``packets`` through a real-time Channel; return (delays of delivered copies,
    lost flags, number of duplicates)."""
    channel = Channel(model, "state")
    delays, lost = [], []
    for j in range(packets):
        sent = channel.stats.sent
        before = channel.stats.lost
        channel.send(j * period, j)
        assert channel.stats.sent == sent + 1
        lost.append(channel.stats.lost > before)
    for delivery in channel.deliveries(math.inf):
        delays.append(delivery.arrival_s - delivery.sent_s)
    return np.array(delays), np.array(lost), channel.stats.duplicated


def binomial_ok(successes, n, p):
    return stats.binomtest(int(successes), n, p).pvalue > 1e-4


def test_fixed_delay_is_exact():
    delays, lost, duplicated = fates(ChannelModel(delay_s=0.123))
    assert not lost.any() and duplicated == 0
    np.testing.assert_allclose(delays, 0.123, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(
    "distribution, mean, std",
    [
        ("uniform", 0.2, 0.05 / math.sqrt(3.0)),  # delay ± jitter, uniform
        ("normal", 0.2, 0.05),  # delay + N(0, jitter²)
        ("exponential", 0.25, 0.05),  # delay + Exp(mean jitter)
    ],
)
def test_jitter_distributions_have_their_moments(distribution, mean, std):
    delays, _, _ = fates(
        ChannelModel(delay_s=0.2, jitter_s=0.05, distribution=distribution, seed=3)
    )
    assert delays.mean() == pytest.approx(mean, abs=4 * std / math.sqrt(delays.size))
    assert delays.std() == pytest.approx(std, rel=0.03)
    if distribution == "uniform":
        assert delays.min() >= 0.15 - 1e-12 and delays.max() <= 0.25 + 1e-12
        assert stats.kstest(delays, "uniform", args=(0.15, 0.1)).pvalue > 1e-4
    if distribution == "normal":
        assert stats.kstest(delays, "norm", args=(0.2, 0.05)).pvalue > 1e-4


def test_delays_never_go_negative():
    delays, _, _ = fates(ChannelModel(delay_s=0.01, jitter_s=0.1, distribution="normal"))
    assert delays.min() == 0.0  # clipped, and the clip is reached
    assert (delays == 0.0).mean() == pytest.approx(stats.norm.cdf(-0.1), abs=0.01)


@pytest.mark.parametrize("loss", [0.05, 0.3])
def test_independent_loss_rate(loss):
    _, lost, _ = fates(ChannelModel(delay_s=0.05, loss=loss, seed=1))
    assert binomial_ok(lost.sum(), lost.size, loss)
    # Independent: a loss after a loss is as likely as after a delivery.
    after_loss = lost[1:][lost[:-1]]
    assert binomial_ok(after_loss.sum(), after_loss.size, loss)


def burst_lengths(lost):
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.slow
def test_bursty_loss_has_its_rate_and_mean_burst():
    _, lost, _ = fates(ChannelModel(loss=0.2, burst=5.0, seed=2), packets=100_000)
    assert lost.mean() == pytest.approx(0.2, abs=0.02)
    assert burst_lengths(lost).mean() == pytest.approx(5.0, rel=0.08)
    # Independent losses at the same rate have bursts of mean 1/(1 − loss) = 1.25.
    _, independent, _ = fates(ChannelModel(loss=0.2, seed=2), packets=100_000)
    assert burst_lengths(independent).mean() == pytest.approx(1.25, rel=0.05)


def test_duplicates_and_reordering_rates():
    delays, lost, duplicated = fates(ChannelModel(delay_s=0.1, duplicate=0.1, reorder=0.25, seed=4))
    assert not lost.any()
    assert binomial_ok(duplicated, PACKETS, 0.1)
    assert delays.size == PACKETS + duplicated
    # Reordered packets skip the delay (netem): a quarter of all copies arrive at once.
    assert binomial_ok((delays == 0.0).sum(), delays.size, 0.25)


def test_the_receiver_keeps_the_newest_packet_and_counts_the_late_ones():
    channel = Channel(ChannelModel(delay_s=0.1, jitter_s=0.09, seed=5), "command")
    newest = -1
    for j in range(5000):
        channel.send(j * 0.01, j)
        held = channel.receive(j * 0.01)
        if held is not None:
            assert held.payload >= newest  # never goes back to an older packet
            assert held.arrival_s <= j * 0.01 + 1e-12
            newest = held.payload
    assert channel.stats.out_of_date > 0  # jitter reorders; late ones are dropped
    still_in_flight = len(channel.deliveries(math.inf))
    assert channel.stats.delivered == (
        channel.stats.sent - channel.stats.lost + channel.stats.duplicated
    )
    assert still_in_flight > 0


@settings(max_examples=30)
# An arrival a hair after a step (jitter 1e-10 s): the batch rounded it onto the step.
@example(
    seed=0,
    delay=0.0,
    jitter=1e-10,
    loss=0.0,
    burst=0.0,
    duplicate=0.0,
    reorder=0.0,
    distribution="uniform",
)
@given(
    seed=st.integers(0, 2**31),
    delay=st.floats(0.0, 0.3),
    jitter=st.floats(0.0, 0.2),
    loss=st.floats(0.0, 0.6),
    burst=st.sampled_from([0.0, 1.0, 4.0]),
    duplicate=st.floats(0.0, 1.0),
    reorder=st.floats(0.0, 1.0),
    distribution=st.sampled_from(["uniform", "normal", "exponential"]),
)
def test_batch_schedule_equals_the_real_time_channel(
    seed, delay, jitter, loss, burst, duplicate, reorder, distribution
):
    model = ChannelModel(
        delay_s=delay,
        jitter_s=jitter,
        distribution=distribution,
        loss=loss,
        burst=burst,
        duplicate=duplicate,
        reorder=reorder,
        seed=seed,
    )
    dt, steps = 0.05, 200
    batch = schedule(model, "state", steps, dt, [0, 3])
    for column, loop in enumerate((0, 3)):
        channel = Channel(model, "state", loop)
        for i in range(steps):
            channel.send(i * dt, i)
            held = channel.receive(i * dt)
            assert batch.held[i, column] == (-1 if held is None else held.payload)
            if held is not None:
                assert batch.arrival_s[i, column] == pytest.approx(held.arrival_s, abs=1e-9)
        assert batch.lost[column] == channel.stats.lost


def test_seeded_and_deterministic():
    model = ChannelModel(delay_s=0.05, jitter_s=0.05, loss=0.2, seed=9)
    first = schedule(model, "state", 300, 0.05, 4)
    again = schedule(model, "state", 300, 0.05, 4)
    other = schedule(
        ChannelModel(delay_s=0.05, jitter_s=0.05, loss=0.2, seed=10), "state", 300, 0.05, 4
    )
    np.testing.assert_array_equal(first.held, again.held)
    assert not np.array_equal(first.held, other.held)
    command = schedule(model, "command", 300, 0.05, 4)  # each link its own stream
    assert not np.array_equal(first.held, command.held)


def test_parse_reads_the_cli_form_and_round_trips():
    model = ChannelModel.parse("delay=0.1, loss=0.05,jitter=0.02,distribution=normal,seed=3")
    assert model == ChannelModel(
        delay_s=0.1, loss=0.05, jitter_s=0.02, distribution="normal", seed=3
    )
    assert ChannelModel.parse(model.describe()) == model
    assert ChannelModel.parse("").ideal and ChannelModel().describe() == "ideal"


@pytest.mark.parametrize(
    "text, message",
    [
        ("delay", "key=value"),
        ("latency=1", "key=value"),
        ("delay=-1", "delay_s must be"),
        ("loss=1", "loss must be in"),
        ("loss=abc", "loss must be a number"),
        ("delay=nan", "finite"),
        ("burst=0.5", "burst must be"),
        ("distribution=pareto", "distribution must be one of"),
        ("seed=1.5", "seed"),
        ("delay=1,delay=2", "given twice"),
        ("duplicate=2", "duplicate must be in"),
    ],
)
def test_parse_rejects_bad_text_naming_the_key(text, message):
    with pytest.raises(ValueError, match=message):
        ChannelModel.parse(text)
