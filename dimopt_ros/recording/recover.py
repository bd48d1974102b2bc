"""``dimopt recover IN OUT``: every intact record of a cut-short or damaged MCAP file
copied into a new, finished one.

IN is read whole first (up to its first unreadable byte; chunks whose CRC does not match
are left out and named); OUT must differ from IN and not exist (unless ``force``), and is
written to a temporary file beside it, then renamed: OUT is never half written.
"""
from __future__ import annotations

import os
import tempfile
from typing import Any

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from .errors import BagError
from .reader import records


def recover(src: str, dst: str, force: bool = False) -> dict:
    """Copy what is intact of ``src`` into ``dst``; what was kept and dropped."""
    if not os.path.isfile(src):
        raise BagError(f'{src}: no such file')
    if os.path.isdir(dst):
        raise BagError(f'{dst}: is a folder')
    if os.path.exists(dst):
        if os.path.samefile(src, dst):
            raise BagError(f'{dst}: is the file to recover (choose another OUT)')
        if not force:
            raise BagError(f'{dst}: exists (add --force to replace it)')
    folder = os.path.dirname(os.path.abspath(dst))
    if not os.path.isdir(folder):
        raise BagError(f'{dst}: no folder {folder}')
    kept: dict[str, Any] = {'messages': 0, 'metadata': 0, 'stopped_at': 'end of file',
                            'dropped_chunks': []}
    damaged: list = []
    items: list = []
    header = None
    with open(src, 'rb') as f:
        head = f.read(8)
        f.seek(0)
        if head != b'\x89MCAP0\r\n':
            raise BagError(f'{src}: no MCAP header: nothing to recover')
        try:
            for record in records(src, f, skip_damaged=damaged):
                if header is None and hasattr(record, 'profile'):
                    header = record
                items.append(record)
        except BagError as e:
            kept['stopped_at'] = str(e).split(': ', 1)[-1]
    kept['dropped_chunks'] = [f'chunk {d.number} at byte {d.offset}' for d in damaged]
    fd, tmp = tempfile.mkstemp(prefix='.recover-', suffix='.mcap', dir=folder)
    try:
        with os.fdopen(fd, 'wb') as out:
            writer = Writer(out, compression=CompressionType.ZSTD)
            writer.start(profile=getattr(header, 'profile', 'ros2'), library='dimopt recover')
            schemas = {r.id: r for r in items if isinstance(r, Schema)}
            channels = {r.id: r for r in items if isinstance(r, Channel)}
            # every definition first (a chunk left out may have held one that the file's
            # summary repeats)
            schema_ids = {i: writer.register_schema(name=r.name, encoding=r.encoding,
                                                    data=r.data) for i, r in schemas.items()}
            channel_ids = {i: writer.register_channel(
                topic=r.topic, message_encoding=r.message_encoding,
                schema_id=schema_ids.get(r.schema_id, 0), metadata=dict(r.metadata))
                for i, r in channels.items()}
            for record in items:
                if isinstance(record, Message) and record.channel_id in channel_ids:
                    writer.add_message(channel_id=channel_ids[record.channel_id],
                                       log_time=record.log_time, data=record.data,
                                       publish_time=record.publish_time,
                                       sequence=record.sequence)
                    kept['messages'] += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    kept['metadata'] += 1
            writer.finish()
        os.replace(tmp, dst)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise BagError(f'{dst}: cannot be written ({e.strerror or e})') from None
    return kept
