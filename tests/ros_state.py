"""The bridge's ``/safeteleop/state`` as the ROS tests read it, and what they check on it."""

import time

import numpy as np

#: The generator's flags for the scenario's condition "L2 k=1 E_max=0.05 sampled shared".
SHARED_L2 = (
    "--method",
    "l2",
    "--k",
    "1",
    "--E-max",
    "0.05",
    "--energy-rate",
    "sampled",
    "--authority",
    "shared",
)


def state_columns(data, m):
    """The named columns of state rows ``data`` (N, ·) in dimension ``m``.

    A row is the time, then ``p``, ``v``, ``x2d``, ``F_ref`` and ``F`` (``m`` entries each),
    the tank's energy, and last the fault bits (0: flying).
    """
    return {
        "t": data[:, 0],
        "p": data[:, 1 : 1 + m],
        "v": data[:, 1 + m : 1 + 2 * m],
        "x2d": data[:, 1 + 2 * m : 1 + 3 * m],
        "F_ref": data[:, 1 + 3 * m : 1 + 4 * m],
        "F": data[:, 1 + 4 * m : 1 + 5 * m],
        "energy": data[:, 1 + 5 * m],
        "fault": data[:, -1],
    }


def replay_shared_autonomy(generator, data, sent, rtol):
    """Step an in-process ``generator`` (shared authority) on the recorded flying steps.

    Each force must be the recorded one (``rtol``, atol 1e-9); where the filter acted
    (``|F_ref| > 0.05``) the command must differ from the person's ``x2d``. Returns how
    many steps it acted on, and of those how many commands are among the ``sent`` ones.
    """
    acted = matched = 0
    for i in np.flatnonzero(data["fault"] == 0):
        F = generator.step(data["p"][i], data["v"][i], data["x2d"][i])
        np.testing.assert_allclose(F, data["F"][i], rtol=rtol, atol=1e-9)
        if np.linalg.norm(generator.reference_force) > 0.05:
            acted += 1
            command = generator.command
            assert not np.allclose(command, data["x2d"][i])  # filtered, not the person's
            matched += bool(np.min(np.abs(sent - command).max(axis=1)) < 1e-9)
    return acted, matched


#: The issue's bad UAV states ``(p, v)`` in the scenario's plane, after a calm one: a twist
#: of −1000 m/s, of 1e300, and a position 1 km inside the paper's wall (y = 4).
CALM_STATE = ((0.0, 1.0), (0.0, 0.0))
BAD_STATES = (((0.0, 1.0), (0.0, -1000.0)), ((0.0, 1.0), (0.0, 1e300)), ((0.0, 1004.0), (0.0, 0.0)))


def send_bad_states(send, seconds=2.0, period=0.01):
    """Call ``send(p, v)`` with each of :data:`BAD_STATES` for ``seconds``; their start times."""
    marks = []
    for state in BAD_STATES:
        marks.append(time.monotonic())
        until = time.monotonic() + seconds
        while time.monotonic() < until:
            send(*state)
            time.sleep(period)
    return marks


def assert_no_fast_command(speeds_at, marks, limit, log):
    """Every command within ``limit``; zero once the bad states began; the fault named."""
    speeds = [speed for _, speed in speeds_at]
    assert speeds and max(speeds) <= limit * (1 + 1e-9), max(speeds)
    during = [speed for t, speed in speeds_at if t > marks[0] + 0.3]
    assert during and max(during) == 0.0, max(during)
    # One onset (the fault holds through all three states), named with its numbers.
    assert "UAV state implausible (speed 1e+03 m/s above the UAV's 20 m/s)" in log, log[-3000:]
    assert "Traceback" not in log, log[-3000:]
