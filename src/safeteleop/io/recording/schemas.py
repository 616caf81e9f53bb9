"""The log format: each channel's JSON schema, strict JSON and the chunk size.

Every message is strict JSON (RFC 8259): a number that is not finite (a NaN or an
infinity from a faulted step) is written as ``null`` and the message lists the fields
that held one in ``nonfinite`` (:func:`encode`), so strict readers accept every log and
nothing is hidden. The channels and their fields are described in
:mod:`safeteleop.io.recording`.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

#: Chunk size of the logs: what a SIGKILL can lose at most (see :func:`repair`).
CHUNK_BYTES = 64 * 1024


_VECTOR = {"type": "array", "items": {"type": ["number", "null"]}}


#: Present only when some field held a NaN or an infinity, written as ``null``.
_NONFINITE = {
    "nonfinite": {
        "type": "array",
        "items": {"type": "string"},
        "description": "fields that held a non-finite number, written as null",
    }
}


CONTROL_FIELDS = ("p", "v", "x2d", "u_ref", "u_cbf", "F_ref", "F", "h", "d_m", "force_n")


def message_schema(title: str, **properties: Any) -> dict[str, Any]:
    """Return the JSON schema of a channel's messages: ``t`` (s) and ``properties``, all required.

    Parameters
    ----------
    title : str
        The schema's name (``safeteleop.ControlStep``).
    **properties : Any
        Each field's JSON schema, in order after ``t``.

    Returns
    -------
    dict
        The schema; ``nonfinite`` is allowed besides (fields written as ``null``).
    """
    return {
        "title": title,
        "type": "object",
        "properties": {"t": {"type": "number"}, **properties, **_NONFINITE},
        "required": ["t", *properties],
    }


_NUMBER_OR_NULL = {"type": ["number", "null"]}
_BOOLEAN = {"type": "boolean"}
_STRING = {"type": "string"}
CONTROL_SCHEMA = message_schema(
    "safeteleop.ControlStep", energy=_NUMBER_OR_NULL, **dict.fromkeys(CONTROL_FIELDS, _VECTOR)
)
FAULT_SCHEMA = message_schema(
    "safeteleop.FaultEvent",
    fault=_STRING,
    reason=_STRING,
    active=_BOOLEAN,
    counts={"type": "object", "additionalProperties": {"type": "integer"}},
)
SERVO_SCHEMA = message_schema(
    "safeteleop.ServoTick", d_m=_VECTOR, force_n=_VECTOR, contact=_BOOLEAN
)
COLLISION_SCHEMA = message_schema(
    "safeteleop.Collision", active=_BOOLEAN, depth_m=_NUMBER_OR_NULL, contact=_BOOLEAN
)


def finite_or_null(value: Any) -> tuple[Any, bool]:
    """Return ``value`` with every non-finite float replaced by ``None``, and whether any was.

    Parameters
    ----------
    value : object
        Nested lists, dicts, floats and other JSON values.

    Returns
    -------
    tuple
        ``(cleaned copy, whether a NaN or an infinity was replaced)``.
    """
    if isinstance(value, float):
        return (value, False) if np.isfinite(value) else (None, True)
    if isinstance(value, list):
        cleaned = [finite_or_null(item) for item in value]
        return [item for item, _ in cleaned], any(flag for _, flag in cleaned)
    if isinstance(value, dict):
        pairs = {key: finite_or_null(item) for key, item in value.items()}
        return {key: item for key, (item, _) in pairs.items()}, any(
            flag for _, flag in pairs.values()
        )
    return value, False


def strict_json(value: Any, indent: int | None = None) -> str:
    """Return ``value`` as strict JSON text, every NaN or infinity written as ``null``.

    Parameters
    ----------
    value : object
        A JSON-serialisable value.
    indent : int, optional
        As for :func:`json.dumps`.

    Returns
    -------
    str
        JSON that strict readers (a browser's ``JSON.parse``, ``jq``) accept.
    """
    try:
        return json.dumps(value, indent=indent, allow_nan=False)
    except ValueError:
        return json.dumps(finite_or_null(value)[0], indent=indent, allow_nan=False)


def encode(message: dict[str, Any]) -> bytes:
    """Return ``message`` as strict JSON: non-finite numbers as ``null``, listed in ``nonfinite``.

    Parameters
    ----------
    message : dict
        A JSON-serialisable payload (floats may be NaN or infinite).

    Returns
    -------
    bytes
        UTF-8 JSON that any strict reader accepts.
    """
    try:
        return json.dumps(message, allow_nan=False).encode()
    except ValueError:  # a NaN or an infinity somewhere: rare, so only then walk the message
        cleaned: dict[str, Any] = {}
        flagged = []
        for key, value in message.items():
            cleaned[key], nonfinite = finite_or_null(value)
            if nonfinite:
                flagged.append(key)
        cleaned["nonfinite"] = flagged
        return json.dumps(cleaned, allow_nan=False).encode()
