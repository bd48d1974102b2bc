"""Reading recorded runs back, without ROS: every record read and checked (chunk CRCs,
record sizes), messages decoded by mcap-ros2-support from the schema text in the file.

:func:`read_bag` loads a whole MCAP file: its channels, metadata records and messages in
log-time order, each kept with its raw CDR bytes. A file that is not MCAP, truncated,
unfinished or corrupt (a chunk whose CRC does not match is named by its number and
offset) raises :class:`~dimopt_ros.recording.errors.BagError` with the reason.
"""
from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, field
from typing import Iterator, Optional

from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from .errors import BagError

MAGIC = b'\x89MCAP0\r\n'
MAX_CHUNK = 1 << 30         # bytes a chunk may claim uncompressed, at most


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int           # [ns]
    data: bytes             # CDR, as DDS carried it
    decoded: object         # attributes as the message's fields (None if not decoded)


@dataclass(frozen=True)
class Bag:
    path: str
    channels: dict                        # topic -> (type name, metadata dict)
    metadata: dict                        # record name -> dict of strings
    messages: list = field(repr=False)

    def on(self, topic: str) -> list:
        return [m for m in self.messages if m.topic == topic]

    def ending(self, suffix: str) -> list:
        """Messages on the topics whose name ends with ``suffix`` (any namespace)."""
        return [m for m in self.messages if m.topic.endswith(suffix)]

    def run_metadata(self) -> dict:
        """The ``dimopt.run`` and ``dimopt.outcome`` records, JSON values decoded."""
        out = {}
        for name in ('dimopt.run', 'dimopt.outcome'):
            for k, v in self.metadata.get(name, {}).items():
                try:
                    out[k] = json.loads(v)
                except ValueError:
                    out[k] = v
        return out


def is_finished(path: str) -> bool:
    """True if ``path`` is an MCAP file that ends with its closing magic (a finished
    recording); no other check."""
    try:
        with open(path, 'rb') as f:
            if f.read(8) != MAGIC:
                return False
            f.seek(-8, os.SEEK_END)
            return f.read(8) == MAGIC and f.tell() > 16
    except OSError:
        return False


class DamagedChunk(BagError):
    """A chunk whose contents do not match its CRC (or cannot be decompressed)."""

    def __init__(self, path: str, number: int, offset: int, reason: str) -> None:
        self.number, self.offset = number, offset
        super().__init__(f'{path}: chunk {number} at byte {offset} is corrupt ({reason})')


def _without_zeros(f):
    """The file, or if it does not end with the closing magic, its bytes up to the last
    non-zero byte: an unfinished recording ends in the room reserved for it (zeros),
    which would read as endless empty records."""
    size = f.seek(0, os.SEEK_END)
    f.seek(max(0, size - 8))
    finished = f.read(8) == MAGIC
    f.seek(0)
    if finished:
        return f
    data = f.read()
    return io.BytesIO(data[:len(data.rstrip(b'\0'))])


def records(path: str, f, skip_damaged: Optional[list] = None) -> Iterator:
    """Every record of the open file ``f``, chunks broken up with their CRCs checked (and
    the data section's CRC). A damaged chunk raises :class:`DamagedChunk`, or with
    ``skip_damaged`` (a list) is appended to it and left out (the data section's CRC then
    unchecked: it fails with any damaged chunk). The first unreadable byte raises
    BagError."""
    f = _without_zeros(f)
    size = f.seek(0, os.SEEK_END)
    f.seek(0)
    stream = StreamReader(f, skip_magic=False, emit_chunks=True, record_size_limit=size,
                          validate_crcs=skip_damaged is None)     # with the data section's
    number = 0
    it = stream.records
    while True:
        offset = f.tell()
        try:
            record = next(it)
        except StopIteration:
            return
        except Exception as e:      # noqa: BLE001 - any failure to parse is a bad file
            raise BagError(f'{path}: unreadable at byte {offset} ({type(e).__name__}: '
                           f'{e})') from None
        if not isinstance(record, Chunk):
            yield record
            continue
        number += 1
        try:
            if record.uncompressed_size > MAX_CHUNK:
                raise ValueError(f'claims {record.uncompressed_size} bytes')
            inner = breakup_chunk(record, validate_crc=True)
        except Exception as e:      # noqa: BLE001 - CRC, compression, records inside
            damaged = DamagedChunk(path, number, offset, f'{type(e).__name__}: {e}')
            if skip_damaged is None:
                raise damaged from None
            skip_damaged.append(damaged)
            continue
        yield from inner


def read_bag(path: str, decode: bool = True) -> Bag:
    """Read a whole MCAP file; raise BagError if it is not a complete, valid one."""
    if not os.path.isfile(path):
        raise BagError(f'{path}: no such file')
    from mcap_ros2.decoder import DecoderFactory
    factory = DecoderFactory()
    schemas: dict = {}
    channels: dict = {}
    decoders: dict = {}
    metadata: dict = {}
    messages: list = []
    finished = False
    hint = f'; if the recording was cut short, try: dimopt recover {path} OUT.mcap'
    try:
        with open(path, 'rb') as f:
            for record in records(path, f):
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise BagError(f'{path}: a message on unknown channel '
                                       f'{record.channel_id}')
                    schema = schemas.get(ch.schema_id)
                    decoded = None
                    if decode:
                        if ch.id not in decoders:
                            decoders[ch.id] = factory.decoder_for(ch.message_encoding, schema)
                        if decoders[ch.id] is not None:
                            decoded = decoders[ch.id](record.data)
                    messages.append(BagMessage(ch.topic, schema.name if schema else '',
                                               record.log_time, record.data, decoded))
                elif isinstance(record, Footer):
                    finished = True
    except BagError as e:
        raise BagError(str(e) + (hint if 'recover' not in str(e) else '')) from None
    except Exception as e:      # noqa: BLE001 - a message its schema cannot decode
        raise BagError(f'{path}: not a readable MCAP file ({type(e).__name__}: {e})'
                       + hint) from None
    if not finished:
        raise BagError(f'{path}: no footer (the recording was not finished); recover it '
                       f'with: dimopt recover {path} OUT.mcap')
    messages.sort(key=lambda m: m.log_time)
    return Bag(path, {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else '',
                                dict(c.metadata)) for c in channels.values()},
               metadata, messages)
