"""One MCAP file per optimisation run, in the rosbag2 conventions, through ``mcap``'s public
``Writer`` API.

Profile ``ros2``; schemas ``ros2msg`` with the full definition text; messages ``cdr``
(the bytes as published or as taken from DDS); channel metadata ``offered_qos_profiles``
and ``topic_type_hash``; log times increasing per channel; zstd-compressed chunks of
:data:`CHUNK_SIZE`, each with its CRC, and the data section's CRC (so that a damaged
record outside the chunks - the metadata - is found too); a ``dimopt.run`` metadata
record at the start, ``dimopt.outcome`` and ``rosbag2`` at the end. The file is written
unbuffered, so every finished chunk is in the kernel's hands at once;
:meth:`RunWriter.close` always finishes the file (summary, footer) and cuts the room
reserved for it to what was written.
"""
from __future__ import annotations

import json
import os
import threading
import time
from typing import Optional

import yaml
from mcap.writer import CompressionType, Writer

from .. import __version__
from .errors import RecordingError
from .schema import message_definition, type_hash

CHUNK_SIZE = 256 * 1024     # bytes: what a SIGKILL of the recorder can lose, at most


class RunWriter:
    """Writes one run's file from an open file descriptor (see
    :func:`~dimopt_ros.recording.files.create_exclusive`). Thread-safe. A write error is
    kept and raised by :meth:`close` (the file is finished as far as it can be)."""

    def __init__(self, fd: int, path: str, run_metadata: dict,
                 chunk_size: int = CHUNK_SIZE) -> None:
        self.path = path
        self._file = _Unbuffered(fd)
        self._lock = threading.Lock()
        # mcap's annotation asks for an IO, but its Writer only calls write() and tell()
        self._writer = Writer(self._file, chunk_size=chunk_size,  # type: ignore[arg-type]
                              compression=CompressionType.ZSTD, enable_data_crcs=True)
        self._schemas: dict = {}
        self._channels: dict = {}     # topic -> (channel id, type name, qos text, hash)
        self._last: dict = {}         # channel id -> last log time [ns]
        self._counts: dict = {}
        self.error: Optional[str] = None
        self.closed = False
        self.started_ns = time.time_ns()
        self._guard(lambda: (
            self._writer.start(profile='ros2', library=f'dimopt_ros {__version__}'),
            self._writer.add_metadata('dimopt.run', strings(run_metadata))))

    def _guard(self, fn) -> None:
        try:
            fn()
        except (OSError, ValueError) as e:
            self.error = self.error or f'{type(e).__name__}: {e}'

    def _channel(self, topic: str, type_name: str, qos: str) -> int:
        if topic in self._channels:
            return self._channels[topic][0]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg',
                data=message_definition(type_name).encode('utf-8'))
        digest = type_hash(type_name)
        cid = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata={'offered_qos_profiles': qos, 'topic_type_hash': digest})
        self._channels[topic] = (cid, type_name, qos, digest)
        self._counts[cid] = 0
        return cid

    def write(self, topic: str, type_name: str, qos: str, data: bytes, stamp_ns: int) -> None:
        """One message: CDR ``data`` of type ``type_name`` (``pkg/msg/Type``) on ``topic``
        (absolute name) offered with ``qos`` (rosbag2's YAML), logged at ``stamp_ns``
        (moved later if needed: log times increase per channel)."""
        with self._lock:
            if self.closed or self.error is not None:
                return
            try:
                cid = self._channel(topic, type_name, qos)
                now = max(int(stamp_ns), self._last.get(cid, -1) + 1)
                self._writer.add_message(channel_id=cid, log_time=now, publish_time=now,
                                         data=data, sequence=self._counts[cid])
                self._last[cid] = now
                self._counts[cid] += 1
            except (OSError, ValueError) as e:
                self.error = f'{type(e).__name__}: {e}'
            except Exception as e:      # noqa: BLE001 - e.g. an unknown type: its message only
                self.error = f'{topic}: {type(e).__name__}: {e}'

    @property
    def counts(self) -> dict:
        """Messages written per topic."""
        with self._lock:
            return {t: self._counts[c[0]] for t, c in self._channels.items()}

    def close(self, outcome: Optional[dict] = None) -> None:
        """Finish the file: outcome and rosbag2 metadata, summary, footer; cut the reserved
        room. Raises RecordingError if anything of the recording failed. Idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            ended = time.time_ns()
            meta = {'finished_ns': ended, **(outcome or {'outcome': 'unknown'})}
            if self.error is not None:
                meta['recording_error'] = self.error
            self._guard(lambda: self._writer.add_metadata('dimopt.outcome', strings(meta)))
            self._guard(lambda: self._writer.add_metadata('rosbag2', {
                'serialized_metadata': self._rosbag2_metadata(), 'ROS_DISTRO': 'jazzy'}))
            self._guard(self._writer.finish)
            self._guard(self._file.truncate)
            try:
                self._file.close()
            except OSError as e:
                self.error = self.error or f'{type(e).__name__}: {e}'
            if self.error is not None:
                raise RecordingError(f'recording to {self.path} failed: {self.error}')

    def _rosbag2_metadata(self) -> str:
        last = max(self._last.values(), default=self.started_ns)
        topics = [{'topic_metadata': {'name': t, 'type': name, 'serialization_format': 'cdr',
                                      'offered_qos_profiles': offered,
                                      'type_description_hash': digest},
                   'message_count': self._counts[cid]}
                  for t, (cid, name, offered, digest) in self._channels.items()]
        info = {'rosbag2_bagfile_information': {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, last - self.started_ns)},
            'starting_time': {'nanoseconds_since_epoch': self.started_ns},
            'message_count': sum(self._counts.values()),
            'topics_with_message_count': topics,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [os.path.basename(self.path)],
            'files': [], 'custom_data': {}, 'ros_distro': 'jazzy'}}
        return yaml.safe_dump(info, sort_keys=False)


class _Unbuffered:
    """A file written straight through to the kernel: what mcap's Writer writes (a
    record, a finished chunk) is in the file at once. (Given a raw file, the Writer
    would buffer it.)"""

    def __init__(self, fd: int) -> None:
        self.fd, self.pos = fd, 0

    def write(self, data) -> int:
        view = memoryview(data).cast('B')
        done = 0
        while done < len(view):
            done += os.write(self.fd, view[done:])
        self.pos += done
        return done

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def truncate(self) -> None:
        """Cut the file where the writing ended (the room reserved beyond it)."""
        os.ftruncate(self.fd, self.pos)

    def close(self) -> None:
        if self.fd >= 0:
            fd, self.fd = self.fd, -1
            os.close(fd)


def strings(d: dict) -> dict:
    """MCAP metadata values are strings: JSON for anything that is not one."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, default=str)
            for k, v in d.items()}
