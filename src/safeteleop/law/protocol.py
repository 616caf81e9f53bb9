"""What a loop needs of a force law: the law's name, the kernels' backend, the generator.

Every force law is one :class:`Method`; its generator runs on one :class:`Backend` and
offers a loop the :class:`HapticGenerator` protocol — the simulation loop, the batch
simulator, the live loop and the ROS nodes call nothing else. The laws and their
parameters are in :mod:`.laws`, the generators in :mod:`.generators` and
:mod:`.baselines`.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from safeteleop import validation
from safeteleop.validation import FloatArray

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


class Method(enum.Enum):
    """The force-feedback laws: the paper's experiment and the baselines of its related work."""

    RAW = "raw"
    PASSIVITY = "passivity"
    L2 = "l2"
    #: Baselines of the related work (:mod:`safeteleop.law.baselines`).
    RISK_FIELD = "risk_field"
    TIME_TO_COLLISION = "time_to_collision"
    SATURATION = "saturation"
    PASSIVITY_TANK = "passivity_tank"
    #: No force (with shared autonomy: a plain CBF safety filter).
    NONE = "none"


class Backend(validation.Choice):
    """Which implementation of the kernels a generator runs."""

    NUMBA = "numba"
    NUMPY = "numpy"


@runtime_checkable
class HapticGenerator(Protocol):
    """What a control loop needs of a force-feedback law."""

    method: Method
    dt: float

    def step(
        self, p: ArrayLike, v: ArrayLike, x2d: ArrayLike, paused: ArrayLike | None = None
    ) -> FloatArray:
        """Advance one control period and return the rendered force ``F`` (m/s²).

        Loops where ``paused`` (batch shape) are in the safe state: zero force and
        reference force, the tank kept as it was.
        """
        ...

    @property
    def energy(self) -> FloatArray:
        """Tank energy after the last step (zeros for methods without a tank)."""
        ...

    @property
    def reference_force(self) -> FloatArray:
        """``F_ref`` of the last step (m/s²)."""
        ...

    @property
    def command(self) -> FloatArray:
        """The velocity command the UAV flies after the last step (m/s).

        The person's ``x2d``, or with shared autonomy the CBF-filtered ``x2d + dt·F_ref``.
        """
        ...

    def reset(self) -> None:
        """Return to the initial state (tank at ``E0``, no last step)."""
        ...
