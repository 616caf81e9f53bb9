"""Repairing a log: what a killed run flushed, and what a damaged file still holds.

A run killed outright (SIGKILL, power loss) leaves ``NAME.mcap.part``: every chunk it
flushed, then nothing. A file damaged on disk or in transfer holds intact chunks around
damaged ones (a run of zeros, flipped bytes). :func:`repair` walks the file record by
record itself, so that damage costs only the records it touches:

- a record whose length runs past the end of the file is the *cut* of a killed run;
- a record that does not parse, a chunk whose size is implausible, that does not
  decompress or whose CRC does not match is *damaged*: it is skipped, and reading
  resumes at the next record that parses whole (a chunk with a matching CRC, a message
  index, the data end);
- every message is decoded against its channel's schema (JSON Schema for the JSON
  channels, the Protobuf descriptors of the Foxglove ones) before it is written; one
  that does not decode is dropped.

The report counts what was kept and what was dropped: a damaged chunk's messages are
counted from the message indexes that follow it, or from the file's statistics, so that
``kept + dropped`` is the file's total wherever the file still says what it was. The
result is read back before :func:`repair` returns.
"""

from __future__ import annotations

import functools
import io
import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from safeteleop.io.recording.schemas import CHUNK_BYTES

_MAGIC = b"\x89MCAP0\r\n"
_HEADER = struct.Struct("<BQ")  # opcode, length
#: The largest chunk a safeteleop log writes is a little over CHUNK_BYTES; a declared size
#: far beyond it is damage (and would otherwise ask for that much memory).
_LARGEST_RECORD = 256 * CHUNK_BYTES
_MESSAGE_INDEX = 0x07
_CHUNK = 0x06
_DATA_END = 0x0F
_FOOTER = 0x02
_KNOWN = frozenset(range(0x01, 0x11))


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair` kept and dropped.

    Attributes
    ----------
    path : pathlib.Path
        The file written (always a complete, readable MCAP log).
    kept : int
        Messages written.
    dropped : int or None
        Messages known to be lost: in damaged chunks, or that did not decode against
        their schema. ``None`` where the file no longer says how many a damaged region
        held (its indexes and statistics damaged too).
    total : int or None
        The messages the file held (``kept + dropped``), where it is known.
    damaged : tuple of (int, int)
        The byte ranges ``(start, end)`` skipped as damaged.
    cut_at : int or None
        Where the file ends inside a record (a killed run's last, unflushed bytes).
    reasons : tuple of str
        What was wrong, one line per damaged region or dropped message kind.
    """

    path: Path
    kept: int
    dropped: int | None
    total: int | None
    damaged: tuple[tuple[int, int], ...] = ()
    cut_at: int | None = None
    reasons: tuple[str, ...] = ()

    def describe(self) -> str:
        """Return the report in words, for the command line."""
        lines = [f"kept {self.kept} messages in {self.path}"]
        if self.dropped is None:
            lines.append(
                f"dropped an unknown number of messages: {len(self.damaged)} damaged "
                "region(s) whose indexes are damaged too"
            )
        elif self.dropped:
            lines.append(f"dropped {self.dropped} of {self.total} messages")
        else:
            lines.append(f"dropped none ({self.total} in all)")
        for start, end in self.damaged:
            lines.append(f"  damaged bytes {start}–{end} skipped")
        if self.cut_at is not None:
            lines.append(
                f"  the file ends inside a record at byte {self.cut_at} (a run cut short: "
                "what it had not flushed is not in the file)"
            )
        lines.extend(f"  {reason}" for reason in self.reasons)
        return "\n".join(lines)


@dataclass
class _Scan:
    """What the walk over the file found."""

    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    metadata: list[Any] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)
    damaged: list[tuple[int, int]] = field(default_factory=list)
    #: Messages listed by the indexes of each chunk that could not be read.
    lost: list[int] = field(default_factory=list)
    #: Whether those indexes count every lost message (no damage could hide a chunk).
    counted: bool = True
    statistics: Any = None
    statistics_crc: bool = False
    cut_at: int | None = None


def _one_record(blob: bytes, start: int, end: int) -> Any:
    """Parse the one record at ``blob[start:end]`` with the mcap library (chunks whole)."""
    from mcap.stream_reader import StreamReader

    reader = StreamReader(io.BytesIO(blob[start:end]), skip_magic=True, emit_chunks=True)
    for record in reader.records:
        return record
    raise ValueError(f"no record at byte {start}")  # pragma: no cover - records raises first


def _chunk_records(chunk: Any) -> list[Any]:
    """Decompress a chunk, check its CRC and split it into records; raise where damaged."""
    from mcap.stream_reader import breakup_chunk

    if chunk.uncompressed_size > _LARGEST_RECORD:
        raise ValueError(f"implausible chunk size {chunk.uncompressed_size} bytes")
    if chunk.uncompressed_crc == 0:
        raise ValueError("a chunk without a CRC cannot be checked")
    return breakup_chunk(chunk, validate_crc=True)


def _parses_whole(blob: bytes, start: int, end: int) -> bool:
    """Whether ``blob[start:end]`` is one record whose fields use exactly its length."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import (
        AttachmentIndex,
        Channel,
        ChunkIndex,
        DataEnd,
        Footer,
        MessageIndex,
        Metadata,
        MetadataIndex,
        Schema,
        Statistics,
        SummaryOffset,
    )

    kinds = {
        0x02: Footer,
        0x03: Schema,
        0x04: Channel,
        _MESSAGE_INDEX: MessageIndex,
        0x08: ChunkIndex,
        0x0A: AttachmentIndex,
        0x0B: Statistics,
        0x0C: Metadata,
        0x0D: MetadataIndex,
        0x0E: SummaryOffset,
        _DATA_END: DataEnd,
    }
    kind: Any = kinds.get(blob[start])
    if kind is None:
        return False
    stream = ReadDataStream(io.BytesIO(blob[start + _HEADER.size : end]))
    try:
        kind.read(stream)
    except Exception:
        return False
    return stream.count == end - start - _HEADER.size


def _next_record(blob: bytes, start: int) -> int | None:
    """Return the first offset from ``start`` where a whole record parses (a chunk: its CRC)."""
    size = len(blob)
    for position in range(start, size - _HEADER.size + 1):
        opcode, length = _HEADER.unpack_from(blob, position)
        end = position + _HEADER.size + length
        if opcode not in _KNOWN or end > size or length > _LARGEST_RECORD:
            continue
        if opcode == _CHUNK:
            try:
                _chunk_records(_one_record(blob, position, end))
                return position
            except Exception:
                continue
        if _parses_whole(blob, position, end):
            return position
    return None


def _trusted_statistics(blob: bytes) -> bool:
    """Whether the summary section (where the statistics are) matches the footer's CRC."""
    footer = len(blob) - len(_MAGIC) - _HEADER.size - 20
    if footer < len(_MAGIC) or blob[-len(_MAGIC) :] != _MAGIC:
        return False
    opcode, length = _HEADER.unpack_from(blob, footer)
    summary_start, _, crc = struct.unpack_from("<QQI", blob, footer + _HEADER.size)
    if opcode != _FOOTER or length != 20 or crc == 0 or not 0 < summary_start < footer:
        return False
    return zlib.crc32(blob[summary_start : len(blob) - len(_MAGIC) - 4]) == crc


def _scan(blob: bytes) -> _Scan:
    """Walk the records of ``blob`` (after the magic), skipping damage."""
    from mcap.records import (
        Channel,
        Chunk,
        DataEnd,
        Message,
        MessageIndex,
        Metadata,
        Schema,
        Statistics,
    )

    scan = _Scan()
    position, size = len(_MAGIC), len(blob)
    reading_lost = False  # the message indexes now read belong to a chunk that was lost
    summary = False  # past the data end: damage here hides no message

    checked: set[tuple[str, int]] = set()  # schemas and channels read from a CRC-checked chunk

    def keep(record: Any, chunked: bool = False) -> None:
        # A schema or channel is written in a chunk and again in the summary; the copy a
        # CRC vouches for wins over one that merely parses.
        if isinstance(record, Schema | Channel):
            kind = ("schema", record.id) if isinstance(record, Schema) else ("channel", record.id)
            if chunked or kind not in checked:
                (scan.schemas if kind[0] == "schema" else scan.channels)[record.id] = record
                if chunked:
                    checked.add(kind)
        elif isinstance(record, Message):
            scan.messages.append(record)

    while position + _HEADER.size <= size:
        opcode, length = _HEADER.unpack_from(blob, position)
        end = position + _HEADER.size + length
        if opcode in _KNOWN and end > size and length <= _LARGEST_RECORD:
            scan.cut_at = position  # a killed run: its last record was never finished
            return scan
        try:
            if opcode not in _KNOWN or length > _LARGEST_RECORD or end > size:
                raise ValueError(f"no record at byte {position}")
            record = _one_record(blob, position, end)
        except Exception:
            resume = _next_record(blob, position + 1)
            scan.damaged.append((position, resume if resume is not None else size))
            if not summary:  # the gap may have held a chunk, or a lost chunk's indexes:
                scan.counted = False  # only the statistics can say what was lost then
                reading_lost = False
            if resume is None:
                break
            position = resume
            continue
        if isinstance(record, Chunk):
            try:
                for inner in _chunk_records(record):
                    keep(inner, chunked=True)
                reading_lost = False
            except Exception:
                scan.damaged.append((position, end))
                scan.lost.append(0)
                reading_lost = True
        elif isinstance(record, MessageIndex):
            if reading_lost:
                scan.lost[-1] += len(record.records)
        else:
            reading_lost = False
            summary = summary or opcode not in (0x01, 0x09, 0x0C)  # past the data section
            if isinstance(record, Metadata):
                scan.metadata.append(record)
            elif isinstance(record, Statistics):
                scan.statistics = record
            elif isinstance(record, DataEnd):
                summary = True
            else:
                keep(record)
        if opcode == _FOOTER:
            break
        position = end
    scan.statistics_crc = scan.statistics is not None and _trusted_statistics(blob)
    return scan


def _decoders(scan: _Scan) -> dict[int, Callable[[bytes], object]]:
    """Return a decoder per channel that raises where a message does not match its schema."""
    import fastjsonschema
    from mcap_protobuf.decoder import DecoderFactory

    protobuf = DecoderFactory()
    decoders: dict[int, Callable[[bytes], object]] = {}
    for channel_id, channel in scan.channels.items():
        schema = scan.schemas.get(channel.schema_id)
        try:
            if channel.message_encoding == "json":
                check = (
                    fastjsonschema.compile(json.loads(schema.data))
                    if schema is not None and schema.encoding == "jsonschema"
                    else None
                )
                decoders[channel_id] = functools.partial(_json, check)
            elif channel.message_encoding == "protobuf" and schema is not None:
                decoder = protobuf.decoder_for(channel.message_encoding, schema)
                if decoder is not None:
                    decoders[channel_id] = decoder
        except Exception as error:
            # be checked, so none is written
            decoders[channel_id] = functools.partial(_undecodable, error)
    return decoders


def _json(check: Callable[[Any], object] | None, data: bytes) -> object:
    """Decode a JSON message and check it against its channel's JSON Schema."""
    value = json.loads(data)
    return value if check is None else check(value)


def _undecodable(error: Exception, data: bytes) -> object:
    """Refuse every message: the decoder of a channel whose schema is damaged."""
    raise ValueError(f"its schema is damaged ({type(error).__name__})")


def repair(damaged: str | Path, output: str | Path | None = None) -> RepairReport:
    """Recover every intact message of a log cut short or damaged.

    Parameters
    ----------
    damaged : str or pathlib.Path
        The file: a ``.part`` left by a killed run, or a damaged ``.mcap``.
    output : str or pathlib.Path, optional
        Where to write (default: the name without ``.part``, or ``NAME.repaired.mcap``).

    Returns
    -------
    RepairReport
        The file written and what was kept and dropped.

    Raises
    ------
    ValueError
        If the file is not an MCAP log (no MCAP magic), or ``output`` is the file itself.
    """
    from mcap.writer import Writer

    source = Path(damaged)
    if output is None:
        name = source.name.removesuffix(".part")
        target = source.with_name(name if name != source.name else source.stem + ".repaired.mcap")
    else:
        target = Path(output)
    if target.resolve() == source.resolve():
        raise ValueError(f"output: {target} is the damaged file itself; name another")
    blob = source.read_bytes()
    if blob[: len(_MAGIC)] != _MAGIC:
        raise ValueError(f"{source}: not an MCAP log (no MCAP magic at its start)")
    scan = _scan(blob)
    decoders = _decoders(scan)
    undecoded: dict[str, int] = {}
    orphans = 0
    temporary = target.with_name(target.name + ".repairing")
    with temporary.open("wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_BYTES)
        writer.start(profile="", library="safeteleop (repaired)")
        for record in scan.metadata:
            writer.add_metadata(record.name, dict(record.metadata))
        schema_ids = {
            old: writer.register_schema(s.name, s.encoding, s.data)
            for old, s in scan.schemas.items()
        }
        channel_ids = {
            old: writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            for old, c in scan.channels.items()
        }
        kept = 0
        for message in scan.messages:
            decode = decoders.get(message.channel_id)
            if message.channel_id not in channel_ids:
                orphans += 1
                continue
            if decode is not None:
                try:
                    decode(message.data)
                except Exception as error:
                    topic = scan.channels[message.channel_id].topic
                    kind = f"{topic}: {type(error).__name__}"
                    undecoded[kind] = undecoded.get(kind, 0) + 1
                    continue
            writer.add_message(
                channel_ids[message.channel_id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
            kept += 1
        writer.finish()
    _check_readable(temporary, kept)
    temporary.replace(target)
    lost_in_chunks = sum(scan.lost)
    dropped_messages = orphans + sum(undecoded.values())
    total: int | None = _statistics_total(scan)
    if total is not None:
        dropped: int | None = total - kept
    elif scan.counted:
        dropped = lost_in_chunks + dropped_messages
        total = kept + dropped
    else:
        dropped = None
    reasons = [f"{n} message(s) of {kind} did not decode: dropped" for kind, n in undecoded.items()]
    if orphans:
        reasons.append(f"{orphans} message(s) of a channel whose record is lost: dropped")
    return RepairReport(
        target, kept, dropped, total, tuple(scan.damaged), scan.cut_at, tuple(reasons)
    )


def _statistics_total(scan: _Scan) -> int | None:
    """Return the file's message count from its statistics, where they can be believed.

    Believed when the summary section matches the footer's CRC, or else (damage
    elsewhere in the summary, or the footer gone) when the record is consistent: its
    total is the sum of its per-channel counts and no channel has more messages in the
    file than it counts.
    """
    statistics = scan.statistics
    if statistics is None:
        return None
    if scan.statistics_crc:
        return int(statistics.message_count)
    counts = statistics.channel_message_counts
    found: dict[int, int] = {}
    for message in scan.messages:
        found[message.channel_id] = found.get(message.channel_id, 0) + 1
    if sum(counts.values()) != statistics.message_count or any(
        n > counts.get(channel, 0) for channel, n in found.items()
    ):
        return None
    return int(statistics.message_count)


def _check_readable(path: Path, expected: int) -> None:
    """Read the repaired file back, strictly (CRCs checked); raise if it is not whole."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    with path.open("rb") as stream:
        count = sum(
            isinstance(record, Message)
            for record in StreamReader(stream, validate_crcs=True).records
        )
    if count != expected:  # pragma: no cover - the writer's own invariant
        raise RuntimeError(f"{path}: wrote {expected} messages but reads back {count}")
