"""Reading logs back, and repairing one a killed run left behind.

:func:`read_log` returns every JSON message by topic and the metadata;
:func:`read_summary` the ``safeteleop.summary`` record; :func:`repair` recovers what a
run killed outright (SIGKILL, power loss) flushed before it died.
"""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer

from safeteleop.io.recording.schemas import (
    CHUNK_BYTES,
)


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
    from mcap.exceptions import McapError

    messages: dict[str, list[dict[str, Any]]] = defaultdict(list)
    metadata: dict[str, str] = {}
    with Path(path).open("rb") as stream:
        try:
            reader = make_reader(stream)
            for record in reader.iter_metadata():
                if record.name == "safeteleop":
                    metadata = dict(record.metadata)
            for _, channel, message in reader.iter_messages(log_time_order=True):
                if channel.message_encoding == "json":  # not the Foxglove channels
                    messages[channel.topic].append(json.loads(message.data))
        except (
            McapError,
            EOFError,
            ValueError,
            RecursionError,
            struct.error,
            OSError,
        ) as error:  # OSError: a seek before the start of a tiny file
            # A file that is not MCAP, one cut short, or messages that are not JSON.
            reason = str(error) or type(error).__name__
            raise ValueError(
                f"{path}: not a complete MCAP log ({reason}); a log cut short "
                "is recovered with 'safeteleop log repair'"
            ) from None
    return dict(messages), metadata


def read_summary(path: str | Path) -> dict[str, Any]:
    """Return the ``safeteleop.summary`` record of the log at ``path`` (empty if none)."""
    with Path(path).open("rb") as stream:
        for record in make_reader(stream).iter_metadata():
            if record.name == "safeteleop.summary":
                return {k: json.loads(v) for k, v in record.metadata.items()}
    return {}


def repair(damaged: str | Path, output: str | Path | None = None) -> tuple[Path, int]:
    """Recover every message of a log cut short (a ``.part`` left by a killed run).

    Reads the file record by record up to the first truncated one and writes a
    complete MCAP with the schemas, channels, metadata and messages it found.

    Parameters
    ----------
    damaged : str or pathlib.Path
        The incomplete file.
    output : str or pathlib.Path, optional
        Where to write (default: the name without ``.part``, or ``NAME.repaired.mcap``).

    Returns
    -------
    tuple
        ``(path written, number of messages recovered)``.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    source = Path(damaged)
    if output is None:
        name = source.name.removesuffix(".part")
        target = source.with_name(name if name != source.name else source.stem + ".repaired.mcap")
    else:
        target = Path(output)
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    metadata: list[Any] = []
    messages: list[Any] = []
    with source.open("rb") as stream:
        reader = StreamReader(stream, skip_magic=False)
        records = reader.records
        try:
            next(records)  # the header, after the magic
        except (McapError, EOFError, ValueError, struct.error):
            raise ValueError(f"{source}: not an MCAP log (no MCAP magic and header)") from None
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata.append(record)
                elif isinstance(record, Message):
                    messages.append(record)
        except (McapError, EOFError, ValueError, struct.error):
            pass  # the cut: everything before it is kept
    with target.open("wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_BYTES)
        writer.start(profile="", library="safeteleop (repaired)")
        for record in metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        schema_ids = {
            old: writer.register_schema(s.name, s.encoding, s.data) for old, s in schemas.items()
        }
        channel_ids = {
            old: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for old, c in channels.items()
        }
        count = 0
        for message in messages:
            if message.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[message.channel_id],
                    message.log_time,
                    message.data,
                    message.publish_time,
                    message.sequence,
                )
                count += 1
        writer.finish()
    return target, count
