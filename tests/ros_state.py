"""The bridge's ``/safeteleop/state`` as the ROS tests read it, and what they check on it."""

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
