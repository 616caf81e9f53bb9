"""Fly it live: a real-time loop, a browser page, keyboard/gamepad input, recording.

``safeteleop fly`` runs the one loop of :mod:`safeteleop.loop.simulation` in real time:

- a 1 kHz thread reads the input (keyboard or gamepad from the page, the simulated
  operator, or a haptic device over ROS), steps the generator every ``dt`` with the
  force held between steps, and advances the plant; it measures its own period jitter
  and missed deadlines;
- the page (``http://127.0.0.1:PORT/``, bound to ``--host``) is a thin bar that turns
  keys (↑↓←→ / WASD) or a gamepad's left stick into a stylus displacement over a
  WebSocket (and rumbles the gamepad with ``|F|``), around a `viser
  <https://viser.studio>`_ view: the 3D scene (UAV, obstacles, ``F`` as an arrow and
  ``F_ref`` as a ghost one), the first-person image on the MuJoCo plant, the tank
  gauge, live plots, and controls for the method, ``k`` and ``E_max`` and a reset;
- every session writes an MCAP log (the schemas of ``reproduce``), finished on Ctrl-C.

**Safety** is :mod:`safeteleop.loop.faults`' (the scenario's ``[faults]`` timeouts):
input older than 0.5 s (page closed, gamepad unplugged) or non-finite, or a UAV
state older than 0.1 s, → commanded velocity zero and the force ramped to zero by
the device output (:class:`~safeteleop.loop.device.ForceOutput`, which also limits the
force rate and ramps the output on at the start); the page and the log say why.
After an input fault the operator re-arms (Space, or the page's *arm* link) with
the stylus at rest. ``--channel`` puts a network between the station and the UAV.
"""

from safeteleop.apps.live.page import LivePage, SessionView
from safeteleop.apps.live.session import INPUTS, InputChannel, LiveSession, LoopStats

__all__ = ["INPUTS", "InputChannel", "LivePage", "LiveSession", "LoopStats", "SessionView"]
