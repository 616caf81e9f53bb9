"""Reading logs back.

:func:`read_log` returns every JSON message by topic and the metadata, its chunks' CRCs
checked; :func:`read_summary` the ``safeteleop.summary`` record. A file cut short or
damaged is refused with a message that names :func:`~.repair.repair` (``safeteleop log
repair``), which recovers its intact messages.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from mcap.reader import make_reader


def read_log(path: str | Path) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str]]:
    """Read an MCAP log back: messages per topic (in log order) and the metadata.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    tuple
        ``({topic: [message, ...]}, metadata)``.
    """
    messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
    metadata: dict[str, str] = {}
    with Path(path).open("rb") as stream:
        try:
            reader = make_reader(stream, validate_crcs=True)
            for record in reader.iter_metadata():
                if record.name == "safeteleop":
                    metadata = dict(record.metadata)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                if channel.message_encoding == "json":  # not the Foxglove channels
                    messages[channel.topic].append(json.loads(message.data))
        except Exception as error:
            # Not MCAP, cut short, a chunk that does not decompress or fails its CRC, a
            # length that overflows, a message that is not JSON: all say "damaged".
            reason = str(error) or type(error).__name__
            raise ValueError(
                f"{path}: not a complete MCAP log, cut short or damaged "
                f"({type(error).__name__}: {reason:.200}); 'safeteleop log repair' "
                "recovers its intact messages"
            ) from None
    return dict(messages), metadata


def read_summary(path: str | Path) -> dict[str, Any]:
    """Return the ``safeteleop.summary`` record of the log at ``path`` (empty if none)."""
    with Path(path).open("rb") as stream:
        for record in make_reader(stream, validate_crcs=True).iter_metadata():
            if record.name == "safeteleop.summary":
                return {k: json.loads(v) for k, v in record.metadata.items()}
    return {}
