"""The watchdogs on the wire: the generator's fault code, its diagnostics and its state.

The station's watchdogs (:mod:`safeteleop.loop.faults`) decide every control step; a
node says what they decided on ``/safeteleop/state`` (a ``Float64MultiArray`` of
:data:`STATE_FIELDS`, its ``fault`` field :func:`fault_code`) and on ``/diagnostics`` (a
``diagnostic_msgs/DiagnosticArray`` whenever the fault or its reason changes,
:class:`Diagnostics`). A UAV stack with a failsafe of its own gets no setpoint while its
state is stale (:func:`refuses_setpoints`).
"""

from __future__ import annotations

from typing import Any

from safeteleop.apps.ros.transport import Transport
from safeteleop.apps.ros.uavs import UavPreset
from safeteleop.loop.faults import Fault, Verdict

#: Order of the values in a ``/safeteleop/state`` message (m = scenario dimension).
STATE_FIELDS = (
    "t",
    "p[m]",
    "v[m]",
    "x2d[m]",
    "F_ref[m]",
    "F[m]",
    "energy",
    "h_min",
    "pose_age_s",
    "odom_age_s",
    "fault",
)
#: The ``fault`` field of a state message: 0 flying, else the sum of these bits
#: (:data:`NOT_ARMED`: input fresh again but not re-armed; :data:`WAITING`: no data yet).
FAULT_BITS = {
    Fault.STALE_STATE: 1,
    Fault.STALE_INPUT: 2,
    Fault.NONFINITE_STATE: 4,
    Fault.NONFINITE_INPUT: 8,
    Fault.IMPLAUSIBLE_STATE: 64,
}
NOT_ARMED, WAITING = 16, 32
FAULT_NONE = 0
#: ``diagnostic_msgs/DiagnosticStatus`` levels (the same in ROS 1 and ROS 2).
DIAGNOSTIC_OK, DIAGNOSTIC_WARN = 0, 1


def fault_code(verdict: Verdict) -> int:
    """Return the ``fault`` field of a state message for the station's ``verdict``.

    Parameters
    ----------
    verdict : Verdict
        The watchdogs' decision of this control step.

    Returns
    -------
    int
        0 flying, else the sum of :data:`FAULT_BITS` of the active faults, or
        :data:`WAITING` (no data yet) or :data:`NOT_ARMED` (fresh again, not re-armed).
    """
    fault = sum(FAULT_BITS[f] for f in verdict.active)
    if not verdict.enabled and not verdict.active:
        fault = WAITING if verdict.waiting else NOT_ARMED
    return fault


def refuses_setpoints(uav: UavPreset, has_state: bool, verdict: Verdict) -> bool:
    """Return whether the UAV gets no setpoint at all this control step.

    A stack that has its own failsafe (``refuse_stale``: PX4 leaves OFFBOARD without
    setpoints) gets none while its state is missing, stale or not finite; any other gets
    the safe state, a zero command.

    Parameters
    ----------
    uav : UavPreset
        The stack.
    has_state : bool
        Whether any state has arrived.
    verdict : Verdict
        The watchdogs' decision.

    Returns
    -------
    bool
        True: send nothing.
    """
    stale = bool(verdict.active & {Fault.STALE_STATE, Fault.NONFINITE_STATE})
    return uav.refuse_stale and (not has_state or stale)


class Diagnostics:
    """A node's ``/diagnostics``: one status whenever its fault code or its reason changes.

    Parameters
    ----------
    transport : Transport
        The middleware.
    name : str
        The status's name.
    reason : str
        What the node waits for before the first report.
    """

    def __init__(self, transport: Transport, name: str, reason: str) -> None:
        self.transport = transport
        self.name = name
        self.fault = FAULT_NONE
        self.reason = reason
        self.publisher = transport.publisher(
            "/diagnostics", "diagnostic_msgs/DiagnosticArray", "diagnostics"
        )

    def report(self, fault: int, reason: str, values: dict[str, Any]) -> None:
        """Publish the status if ``fault`` or ``reason`` changed (``values`` as key-values)."""
        if fault == self.fault and reason == self.reason:
            return
        make = self.transport.message
        array = make("diagnostic_msgs/DiagnosticArray")
        array.header.stamp = self.transport.stamp()
        status = make("diagnostic_msgs/DiagnosticStatus")
        status.level = DIAGNOSTIC_OK if fault == FAULT_NONE else DIAGNOSTIC_WARN
        status.name = self.name
        status.message = reason or "ok"
        status.values = [self._pair(key, value) for key, value in values.items()]
        array.status = [status]
        self.publisher.publish(array)
        self.fault = fault
        self.reason = reason

    def _pair(self, key: str, value: Any) -> Any:
        pair = self.transport.message("diagnostic_msgs/KeyValue")
        pair.key, pair.value = key, str(value)
        return pair
