"""The rate check the ROS tests rely on: it passes a servo stream that the machine
interrupted for a while, and fails a stream that is slower or sent per control step."""

import numpy as np
import pytest

from tests.waiting import best_rate_hz


def test_a_steady_kilohertz_stream_is_a_kilohertz():
    assert 996.0 <= best_rate_hz(np.arange(3000) * 1e-3) <= 1000.0


def test_a_kilohertz_stream_with_long_pauses_still_shows_its_rate():
    t = np.arange(3000) * 1e-3
    paused = t[(t % 1.0) < 0.55]  # 45 % of every second lost: 550 Hz
    assert (len(paused) - 1) / (paused[-1] - paused[0]) < 700
    assert best_rate_hz(paused) >= 900.0


@pytest.mark.parametrize("period", [1 / 500, 1 / 850, 0.02])
def test_a_slower_stream_never_reaches_900_hz_even_delivered_in_batches(period):
    sent = np.arange(0.0, 3.0, period)
    batched = np.floor(sent / 0.02) * 0.02 + 0.02  # delivered in 20 ms batches
    for times in (sent, batched):
        assert best_rate_hz(times) < 900.0


def test_too_short_a_stream_is_refused():
    with pytest.raises(ValueError, match="window_s"):
        best_rate_hz([0.0, 0.1, 0.2])
