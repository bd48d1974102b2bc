"""Reading recorded runs back, without ROS: messages decoded from the file's own schemas.

:func:`read_bag` loads a whole (small) MCAP file: its channels, its metadata records and
its messages in log-time order, each decoded by mcap-ros2-support from the schema text in
the file and kept with its raw CDR bytes. A file that is not MCAP, truncated or corrupt
raises :class:`~dimopt_ros.recording.errors.BagError` with the reason.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from .errors import BagError


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int           # [ns]
    data: bytes             # CDR, as DDS carried it
    decoded: object         # attributes as the message's fields


@dataclass(frozen=True)
class Bag:
    path: str
    channels: dict                        # topic -> (type name, metadata dict)
    metadata: dict                        # record name -> dict of strings
    messages: list = field(repr=False)

    def on(self, topic: str) -> list:
        return [m for m in self.messages if m.topic == topic]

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


MAGIC = b'\x89MCAP0\r\n'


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


def read_bag(path: str, decode: bool = True) -> Bag:
    """Read a whole MCAP file; raise BagError if it is not a complete, valid one."""
    if not os.path.isfile(path):
        raise BagError(f'{path}: no such file')
    try:
        with open(path, 'rb') as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()] if decode else [])
            summary = reader.get_summary()
            if summary is None:
                raise BagError(f'{path}: no summary (the recording was not finished); '
                               f'recover it with: dimopt recover {path} OUT.mcap')
            channels = {c.topic: (summary.schemas[c.schema_id].name, dict(c.metadata))
                        for c in summary.channels.values()}
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            messages = []
            if decode:
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                        log_time_order=True):
                    messages.append(BagMessage(channel.topic, schema.name, message.log_time,
                                               message.data, decoded))
            else:
                for schema, channel, message in reader.iter_messages(log_time_order=True):
                    messages.append(BagMessage(channel.topic, schema.name, message.log_time,
                                               message.data, None))
    except BagError:
        raise
    except Exception as e:      # any failure to parse an untrusted file is a bad file
        raise BagError(f'{path}: not a readable MCAP file ({type(e).__name__}: {e}); if '
                       f'the recording was cut short, try: dimopt recover {path} '
                       f'OUT.mcap') from None
    return Bag(path, channels, metadata, messages)


def recover(src: str, dst: str) -> dict:
    """Copy every complete record of a cut-short MCAP file into a new, finished one.

    Reads ``src`` record by record (no index needed) up to the first damaged or missing
    byte; returns counts of what was kept.
    """
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.writer import CompressionType, Writer
    if not os.path.isfile(src):
        raise BagError(f'{src}: no such file')
    kept = {'messages': 0, 'metadata': 0, 'stopped_at': 'end of file'}
    schema_ids, channel_ids = {}, {}
    with open(src, 'rb') as f, open(dst, 'wb') as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        stream = StreamReader(f, skip_magic=False, emit_chunks=False)
        records = stream.records
        started = False
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as e:      # the first damaged byte ends the recovery
                kept['stopped_at'] = f'{type(e).__name__}: {e}'
                break
            if not started:
                writer.start(profile=getattr(record, 'profile', 'ros2'),
                             library='dimopt recover')
                started = True
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    name=record.name, encoding=record.encoding, data=record.data)
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    topic=record.topic, message_encoding=record.message_encoding,
                    schema_id=schema_ids.get(record.schema_id, 0),
                    metadata=dict(record.metadata))
            elif isinstance(record, Message) and record.channel_id in channel_ids:
                writer.add_message(channel_id=channel_ids[record.channel_id],
                                   log_time=record.log_time, data=record.data,
                                   publish_time=record.publish_time,
                                   sequence=record.sequence)
                kept['messages'] += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                kept['metadata'] += 1
        if not started:
            raise BagError(f'{src}: no MCAP header: nothing to recover')
        writer.finish()
    return kept
