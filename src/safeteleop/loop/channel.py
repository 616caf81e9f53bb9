r"""A network between the operator station and the UAV: delay, jitter, loss, duplicates, reordering.

The paper's guarantees are about the ideal loop; a real teleoperation link is not
ideal. :class:`ChannelModel` describes one link the way ``tc netem`` does, so a
network measured with netem can be replayed here:

- every packet waits ``delay_s`` plus a random jitter: ``uniform`` in
  ``±jitter_s``, ``normal`` with standard deviation ``jitter_s``, or ``exponential``
  with mean ``jitter_s`` (a one-sided random queueing delay); never below zero;
- it is lost with probability ``loss``, independently, or — with ``burst`` — in
  bursts of mean length ``burst`` packets (a Gilbert channel whose long-run loss is
  ``loss``);
- it is duplicated with probability ``duplicate`` (the copy has its own delay);
- it skips the delay with probability ``reorder`` (netem's reordering: it overtakes
  the packets sent before it); large jitter reorders packets too.

Each packet's fate uses six uniform numbers drawn in sending order from one seeded
stream per link and per loop, so a run is deterministic and the batch simulator
(:func:`schedule`) and the real-time :class:`Channel` give the same fates for the
same seed.

The receiver keeps the newest packet by send time and drops older ones that arrive
late (as a sequence-numbered UDP link does). Which links carry a model: the
UAV state to the station (``state``) and the command to the UAV (``command``) —
the device and the generator sit together at the operator station, as in the
paper's set-up.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtri

from safeteleop import validation
from safeteleop.validation import FloatArray

DISTRIBUTIONS = ("uniform", "normal", "exponential")
#: The links a channel model applies to, and their stream numbers.
LINKS = ("state", "command")
_DRAWS = 6  # uniforms per packet: loss, duplicate, reorder, jitter, copy's reorder and jitter


#: A packet counts as arrived at time t if it arrives by t + this (s): the rounding of
#: a send time plus a delay. One rule for the real-time channel and the batch schedule.
ARRIVAL_SLACK_S = 1e-12


@dataclass(frozen=True)
class ChannelModel:
    """One network link (see the module docstring); the default is the ideal link.

    Parameters
    ----------
    delay_s : float
        Fixed one-way delay, s, >= 0.
    jitter_s : float
        Scale of the random delay, s, >= 0 (see ``distribution``).
    distribution : str
        ``uniform`` (±jitter), ``normal`` (std jitter) or ``exponential`` (mean jitter).
    loss : float
        Long-run fraction of packets lost, in [0, 1).
    burst : float
        Mean length of a loss burst in packets; 0 (default) for independent losses,
        otherwise >= 1.
    duplicate : float
        Probability that a packet is delivered twice, in [0, 1].
    reorder : float
        Probability that a packet skips the delay, in [0, 1].
    seed : int
        Seed of the packet fates, >= 0.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    distribution: str = "uniform"
    loss: float = 0.0
    burst: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        validation.nonnegative("delay_s", self.delay_s)
        validation.nonnegative("jitter_s", self.jitter_s)
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(
                f"distribution must be one of {list(DISTRIBUTIONS)}, got {self.distribution!r}"
            )
        if not 0.0 <= validation.real("loss", self.loss) < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {self.loss!r}")
        if validation.nonnegative("burst", self.burst) and self.burst < 1.0:
            raise ValueError(f"burst must be 0 (independent losses) or >= 1, got {self.burst!r}")
        for name in ("duplicate", "reorder"):
            if not 0.0 <= validation.real(name, getattr(self, name)) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")

    @property
    def ideal(self) -> bool:
        """No delay, loss, duplication or reordering."""
        return (
            self.delay_s == 0.0
            and self.jitter_s == 0.0
            and self.loss == 0.0
            and self.duplicate == 0.0
            and self.reorder == 0.0
        )

    @classmethod
    def parse(cls, text: str) -> ChannelModel:
        """Parse ``"delay=0.1,loss=0.05,jitter=0.02,distribution=normal,seed=3"``.

        Keys: ``delay``, ``jitter`` (seconds), ``distribution``, ``loss``, ``burst``,
        ``duplicate``, ``reorder``, ``seed``; the ``_s`` suffixes may be written.

        Parameters
        ----------
        text : str
            Comma-separated ``key=value`` pairs (empty: the ideal link).

        Returns
        -------
        ChannelModel
            The model.
        """
        names = {f.name: f.name for f in fields(cls)}
        names.update(delay="delay_s", jitter="jitter_s")
        values: dict[str, Any] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or key not in names:
                raise ValueError(
                    f"channel: expected key=value with a key of "
                    f"{sorted(set(names) - {'delay_s', 'jitter_s'})}, got {item!r}"
                )
            name = names[key]
            if name in values:
                raise ValueError(f"channel: {key} given twice")
            raw = raw.strip()
            if name == "distribution":
                values[name] = raw
            elif name == "seed":
                try:
                    values[name] = int(raw)
                except ValueError:
                    raise ValueError(f"channel: seed must be a whole number, got {raw!r}") from None
            else:
                try:
                    number = float(raw)
                except ValueError:
                    raise ValueError(f"channel: {key} must be a number, got {raw!r}") from None
                if not math.isfinite(number):
                    raise ValueError(f"channel: {key} must be finite, got {raw!r}")
                values[name] = number
        try:
            return cls(**values)
        except ValueError as error:
            raise ValueError(f"channel: {error}") from None

    def describe(self) -> str:
        """Return the model as the text :meth:`parse` reads (``ideal`` for the ideal link)."""
        default = ChannelModel()
        parts = [
            f"{f.name.removesuffix('_s')}={getattr(self, f.name)}"
            for f in fields(self)
            if getattr(self, f.name) != getattr(default, f.name)
        ]
        return ",".join(parts) or "ideal"

    def mean_delay_s(self) -> float:
        """Mean one-way delay of a delivered packet, s (zero-clipping ignored)."""
        extra = self.jitter_s if self.distribution == "exponential" else 0.0
        return (1.0 - self.reorder) * (self.delay_s + extra)

    def delays(self, u_reorder: FloatArray, u_jitter: FloatArray) -> FloatArray:
        """Return the delays (s) of packets with the given uniform numbers.

        Parameters
        ----------
        u_reorder, u_jitter : numpy.ndarray
            Uniform numbers in [0, 1), one per packet.

        Returns
        -------
        numpy.ndarray
            Delays >= 0, s.
        """
        if self.distribution == "uniform":
            extra = self.jitter_s * (2.0 * u_jitter - 1.0)
        elif self.distribution == "normal":
            extra = self.jitter_s * ndtri(np.clip(u_jitter, 1e-12, 1.0 - 1e-12))
        else:
            extra = -self.jitter_s * np.log1p(-u_jitter)
        delay = np.maximum(self.delay_s + extra, 0.0)
        return np.where(u_reorder < self.reorder, 0.0, delay)


def stream(model: ChannelModel, link: str, loop: int = 0) -> np.random.Generator:
    """Return the random stream of one link of one loop.

    Parameters
    ----------
    model : ChannelModel
        The link model (its ``seed``).
    link : str
        One of :data:`LINKS`.
    loop : int
        Loop index (the batch simulator's loops; 0 for a single loop).

    Returns
    -------
    numpy.random.Generator
        The generator.
    """
    if link not in LINKS:
        raise ValueError(f"link must be one of {list(LINKS)}, got {link!r}")
    return np.random.default_rng(np.random.SeedSequence([model.seed, LINKS.index(link), loop]))


class _LossState:
    """Independent or Gilbert (bursty) losses, for a vector of loops."""

    def __init__(self, model: ChannelModel, n: int) -> None:
        self.model = model
        self.bad = np.zeros(n, dtype=bool)
        if model.burst:
            self.leave = 1.0 / model.burst  # P(bad → good)
            self.enter = model.loss * self.leave / (1.0 - model.loss)  # P(good → bad)

    def lost(self, u: FloatArray) -> np.ndarray:
        if not self.model.burst:
            return u < self.model.loss
        self.bad = np.where(self.bad, u >= self.leave, u < self.enter)
        return self.bad.copy()


def _fates(model: ChannelModel, u: FloatArray, losses: _LossState) -> tuple[FloatArray, FloatArray]:
    """Delays of the original and of the copy (inf where absent) from ``u (..., 6)``."""
    lost = losses.lost(u[..., 0])
    first = np.where(lost, math.inf, model.delays(u[..., 2], u[..., 3]))
    copy = np.where(
        lost | (u[..., 1] >= model.duplicate), math.inf, model.delays(u[..., 4], u[..., 5])
    )
    return first, copy


@dataclass
class ChannelStats:
    """What a link did: packets sent, lost, duplicated, delivered, and dropped as out of date.

    ``out_of_date`` counts the deliveries :meth:`Channel.receive` dropped because a newer
    packet was already held (late ones and second copies).
    """

    sent: int = 0
    lost: int = 0
    duplicated: int = 0
    delivered: int = 0
    out_of_date: int = 0

    def as_dict(self) -> dict[str, int]:
        """Return the counts as plain data."""
        return {
            "sent": self.sent,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "delivered": self.delivered,
            "out_of_date": self.out_of_date,
        }


@dataclass(frozen=True)
class Schedule:
    """When each loop of a batch holds which packet, on a link sampled every ``dt``.

    Packet ``j`` is sent at ``j·dt``; the receiver looks at ``i·dt``.

    Attributes
    ----------
    held : numpy.ndarray
        ``(steps, N)`` index of the newest packet received by step ``i`` (-1: none yet).
    arrival_s : numpy.ndarray
        ``(steps, N)`` when that packet arrived, s (-inf: none yet).
    lost : numpy.ndarray
        ``(N,)`` packets lost per loop.
    duplicated : numpy.ndarray
        ``(N,)`` packets delivered twice per loop.
    """

    held: np.ndarray
    arrival_s: FloatArray
    lost: np.ndarray
    duplicated: np.ndarray

    @property
    def lag(self) -> int:
        """Largest number of steps between a held packet and the present."""
        steps = np.arange(self.held.shape[0])[:, None]
        valid = self.held >= 0
        return int((steps - self.held)[valid].max()) if valid.any() else 0


def schedule(
    model: ChannelModel, link: str, steps: int, dt: float, loops: int | ArrayLike = 1
) -> Schedule:
    """Draw the fates of ``steps`` packets per loop, one sent every ``dt``, and who holds what.

    Parameters
    ----------
    model : ChannelModel
        The link.
    link : str
        One of :data:`LINKS` (its own random stream).
    steps : int
        Packets per loop (and receiving instants).
    dt : float
        Sending and receiving period, s.
    loops : int or array_like of int
        Number of loops, or their indices (each loop has its own stream).

    Returns
    -------
    Schedule
        The held packets and when they arrived.
    """
    indices = np.arange(loops) if isinstance(loops, int) else np.asarray(loops, dtype=np.int64)
    n = indices.size
    u = np.empty((steps, n, _DRAWS))
    for index, loop in enumerate(indices.tolist()):
        u[:, index, :] = stream(model, link, int(loop)).random((steps, _DRAWS))
    losses = _LossState(model, n)
    first = np.empty((steps, n))
    copy = np.empty((steps, n))
    for j in range(steps):
        first[j], copy[j] = _fates(model, u[j], losses)
    sent = np.arange(steps)[:, None] * dt
    arrival = sent + np.minimum(first, copy)
    # A packet is seen at the first instant i·dt with arrival <= i·dt + ARRIVAL_SLACK_S, the
    # rule of Channel.deliveries exactly: the division's estimate, then corrected by the
    # comparison itself (the quotient can round across the step).
    with np.errstate(invalid="ignore"):
        seen = np.ceil((arrival - ARRIVAL_SLACK_S) / dt)
        seen -= (seen - 1) * dt + ARRIVAL_SLACK_S >= arrival
        seen += seen * dt + ARRIVAL_SLACK_S < arrival
    newest = np.full((steps, n), -1, dtype=np.int64)
    column = np.broadcast_to(np.arange(n), (steps, n))
    packet = np.broadcast_to(np.arange(steps)[:, None], (steps, n))
    inside = seen < steps
    np.maximum.at(newest, (seen[inside].astype(np.int64), column[inside]), packet[inside])
    held = np.maximum.accumulate(newest, axis=0)
    arrival_s = np.where(
        held >= 0, np.take_along_axis(arrival, np.maximum(held, 0), axis=0), -math.inf
    )
    return Schedule(
        held=held,
        arrival_s=arrival_s,
        lost=np.isinf(first).sum(axis=0),
        duplicated=np.isfinite(copy).sum(axis=0),
    )


@dataclass(frozen=True)
class Delivery:
    """The packet a receiver holds: its payload, send time and arrival time (s)."""

    payload: Any
    sent_s: float
    arrival_s: float


class Channel:
    """One link in real time: :meth:`send` packets, :meth:`receive` the newest one arrived.

    The same fates as :func:`schedule` for the same model, link and sending order.

    Parameters
    ----------
    model : ChannelModel
        The link.
    link : str
        One of :data:`LINKS`.
    loop : int
        Stream index (0 unless several loops share a model).
    """

    def __init__(self, model: ChannelModel, link: str, loop: int = 0) -> None:
        self.model = model
        self._rng = stream(model, link, loop)
        self._losses = _LossState(model, 1)
        self._queue: list[tuple[float, int, float, Any]] = []
        self._sequence = 0
        self.held: Delivery | None = None
        self.stats = ChannelStats()

    def send(self, t: float, payload: Any) -> None:
        """Send ``payload`` at time ``t`` (s).

        Parameters
        ----------
        t : float
            Sending time, s.
        payload : Any
            What the packet carries.
        """
        first, copy = _fates(self.model, self._rng.random((1, _DRAWS)), self._losses)
        self.stats.sent += 1
        if math.isinf(first[0]):
            self.stats.lost += 1
            return
        for delay in (first[0], copy[0]):
            if math.isfinite(delay):
                heapq.heappush(self._queue, (t + delay, self._sequence, t, payload))
                self._sequence += 1
        self.stats.duplicated += bool(math.isfinite(copy[0]))

    def receive(self, t: float) -> Delivery | None:
        """Take every packet arrived by ``t`` (s); return the newest one held (None: none yet)."""
        for delivery in self.deliveries(t):
            if self.held is not None and delivery.sent_s <= self.held.sent_s:
                self.stats.out_of_date += 1
                continue
            self.held = delivery
        return self.held

    def deliveries(self, t: float) -> list[Delivery]:
        """Take and return every packet arrived by ``t`` (s), in arrival order, copies too.

        :meth:`receive` is this plus the newest-packet rule; use this one for a
        receiver that wants every message.
        """
        arrived = []
        while self._queue and self._queue[0][0] <= t + ARRIVAL_SLACK_S:
            arrival, _, sent, payload = heapq.heappop(self._queue)
            self.stats.delivered += 1
            arrived.append(Delivery(payload, sent, arrival))
        return arrived
