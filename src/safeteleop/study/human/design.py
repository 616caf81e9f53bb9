"""The order of conditions per participant: a Williams design.

A Williams design (Williams 1949) is a Latin square whose rows are the sequences of
conditions given to participants: over each block of participants, every condition
stands once at every position, and every ordered pair of conditions stands next to each
other equally often, so that first-order carry-over (practice, fatigue, the last law's
feel) is balanced against the conditions. For ``n`` conditions the square's first row is
``0, 1, n−1, 2, n−2, …`` and row ``i`` adds ``i`` to it modulo ``n``; with an even ``n``
the ``n`` rows balance carry-over, with an odd ``n`` the rows and their mirrors (``2n``
sequences) do.

:func:`schedule` assigns the sequences to participants: a seeded permutation names the
square's symbols by the conditions, and the sequences of every block are dealt in a
seeded random order. A number of participants that is a multiple of the block size
(:func:`block_size`) gives the full balance; any other leaves the last block partial,
which :func:`balance` reports.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def williams_sequences(n: int) -> list[list[int]]:
    """Return the sequences of a Williams design for ``n`` conditions (``0 … n−1``).

    Parameters
    ----------
    n : int
        Number of conditions, at least 2.

    Returns
    -------
    list of list of int
        ``n`` sequences for an even ``n``; ``2n`` (the square and its mirror) for an odd.

    Raises
    ------
    ValueError
        If ``n`` is below 2.
    """
    if n < 2:
        raise ValueError(f"a Williams design needs at least 2 conditions, got {n!r}")
    first = [0]
    low, high = 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    square = [[(symbol + row) % n for symbol in first] for row in range(n)]
    return square if n % 2 == 0 else square + [row[::-1] for row in square]


def block_size(n: int) -> int:
    """Return how many participants one balanced block of ``n`` conditions takes."""
    return n if n % 2 == 0 else 2 * n


@dataclass(frozen=True)
class Slot:
    """One participant's condition at one position of their sequence.

    Attributes
    ----------
    participant : str
        The participant's ID.
    position : int
        Place in their sequence, from 1.
    condition : str
        The condition's label.
    """

    participant: str
    position: int
    condition: str


def participant_ids(count: int) -> list[str]:
    """Return the IDs ``P01 … PNN`` of ``count`` participants (zero-padded to two digits)."""
    width = max(2, len(str(count)))
    return [f"P{i:0{width}d}" for i in range(1, count + 1)]


def schedule(conditions: Sequence[str], participants: int, seed: int) -> list[Slot]:
    """Return the Williams-ordered schedule of ``participants`` over ``conditions``.

    Parameters
    ----------
    conditions : sequence of str
        The condition labels, each once.
    participants : int
        Number of participants, at least 1.
    seed : int
        Seeds which condition is which symbol and the sequences' order in each block.

    Returns
    -------
    list of Slot
        ``participants × len(conditions)`` slots, by participant and position.

    Raises
    ------
    ValueError
        If a condition repeats, fewer than 2 are given, or ``participants`` is below 1.
    """
    labels = list(conditions)
    if len(set(labels)) != len(labels):
        raise ValueError(f"conditions must differ from each other, got {labels!r}")
    if participants < 1:
        raise ValueError(f"participants must be >= 1, got {participants!r}")
    sequences = williams_sequences(len(labels))
    rng = np.random.default_rng(seed)
    names = [labels[i] for i in rng.permutation(len(labels))]
    order: list[list[int]] = []
    while len(order) < participants:
        order.extend(sequences[i] for i in rng.permutation(len(sequences)))
    return [
        Slot(participant, position, names[symbol])
        for participant, sequence in zip(participant_ids(participants), order, strict=False)
        for position, symbol in enumerate(sequence, start=1)
    ]


@dataclass(frozen=True)
class Balance:
    """How balanced a schedule is.

    Attributes
    ----------
    positions : dict
        ``{(condition, position): count}``.
    carryover : dict
        ``{(before, after): count}``: how often ``after`` directly follows ``before``.
    balanced : bool
        Every condition equally often at every position and every ordered pair of
        different conditions equally often adjacent.
    """

    positions: dict[tuple[str, int], int]
    carryover: dict[tuple[str, str], int]
    balanced: bool


def balance(slots: Sequence[Slot]) -> Balance:
    """Count the positions and first-order carry-overs of a schedule.

    Parameters
    ----------
    slots : sequence of Slot
        A schedule (:func:`schedule`, or one read from ``schedule.csv``).

    Returns
    -------
    Balance
        The counts and whether they are all equal.
    """
    conditions = sorted({slot.condition for slot in slots})
    length = max((slot.position for slot in slots), default=0)
    positions = Counter((slot.condition, slot.position) for slot in slots)
    by_participant: dict[str, dict[int, str]] = {}
    for slot in slots:
        by_participant.setdefault(slot.participant, {})[slot.position] = slot.condition
    carryover: Counter[tuple[str, str]] = Counter()
    for sequence in by_participant.values():
        for position in range(1, length):
            carryover[(sequence[position], sequence[position + 1])] += 1
    cells = [positions[(c, p)] for c in conditions for p in range(1, length + 1)]
    pairs = [carryover[(a, b)] for a in conditions for b in conditions if a != b]
    balanced = len(set(cells)) == 1 and len(set(pairs)) <= 1
    return Balance(dict(positions), dict(carryover), balanced)
