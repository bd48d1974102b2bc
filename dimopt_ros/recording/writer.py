"""The run recorder: one MCAP file per optimisation run, in the rosbag2 conventions.

Profile ``ros2``; schemas ``ros2msg`` with the full definition text; messages ``cdr``:
the bytes as a raw rclpy subscription took them from DDS (:meth:`RunRecorder.record_raw`),
or as rclpy serialises a message (:meth:`RunRecorder.record`; rmw_fastrtps may pad that
buffer past the CDR end, which strict readers such as rosbags refuse, so the optimiser
records what it hears on the wire); channel metadata ``offered_qos_profiles``
and ``topic_type_hash``; log times monotonic per channel; lz4-compressed chunks; a
``rosbag2`` metadata record and the run's own ``dimopt`` metadata records.

Messages are queued and written by the recorder's own thread (compression and file
writes stay off the loop's path), in the order they were queued, with the time they were
queued as log time. The file is flushed after every write, so each completed chunk is on
disk (in the kernel's hands) as soon as the writer emits it; :meth:`RunRecorder.close`
writes what is still queued and always finishes the file (summary, footer); it is safe
to call from any thread, more than once.
"""
from __future__ import annotations

import functools
import json
import os
import queue
import threading
import time
import types
from typing import Optional

import lz4.frame
import mcap.writer
import numpy as np
import yaml
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

from .. import __version__
from .errors import RecordingError
from .qos import qos_yaml
from .schema import message_definition, ros_type_name, type_hash

CHUNK_SIZE = 256 * 1024     # bytes; what a SIGKILL can lose at most, before compression
# lz4, not zstd: zstd's smaller files (-25 %) cost the loop about 18 % of its run time
# against lz4's 9 % (bench/bench_graph.py); every MCAP reader takes both
COMPRESSION = CompressionType.LZ4
# mcap compresses a chunk with lz4.frame.compress(data), the default level; level -3 (lz4's
# "fast acceleration") compresses the loop's chunks about twice as fast to the same size
# (joint-state stream 2.5:1, torque profiles 1.2:1 either way) and any lz4 reader reads
# them. mcap's writer has no setting for it: its module's lz4 gets one with that level.
LZ4_LEVEL = -3
mcap.writer.lz4 = types.SimpleNamespace(frame=types.SimpleNamespace(
    compress=functools.partial(lz4.frame.compress, compression_level=LZ4_LEVEL)))
QUEUE_LIMIT = 4000  # messages (profiles: 10-25 kB each) queued for the writer, at most


class RunRecorder:
    """Records messages of one run; use as a context manager or call :meth:`close`."""

    def __init__(self, path: str, run_metadata: dict, chunk_size: int = CHUNK_SIZE) -> None:
        self.path = path
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        try:
            self._file = open(path, 'xb')
        except OSError as e:
            raise RecordingError(f'cannot record to {path}: {e}') from e
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=COMPRESSION)
        self._writer.start(profile='ros2', library=f'dimopt_ros {__version__}')
        self._lock = threading.Lock()        # the writer and its tables
        self._closing = threading.Lock()
        # bounded: a writer that falls behind slows the loop down instead of filling memory
        self._queue: queue.Queue = queue.Queue(maxsize=QUEUE_LIMIT)
        self._error: Optional[Exception] = None
        self._schemas: dict = {}
        self._channels: dict = {}      # topic -> (channel id, type name, qos yaml, hash)
        self._last: dict = {}          # channel id -> last log time [ns]
        self._counts: dict = {}
        self.closed = False
        self.started_ns = time.time_ns()
        self._writer.add_metadata('dimopt.run', _strings(run_metadata))
        self._thread = threading.Thread(target=self._write_loop, daemon=True,
                                        name='recorder')
        self._thread.start()

    def _channel(self, topic: str, msg_class, qos: QoSProfile) -> int:
        if topic in self._channels:
            return self._channels[topic][0]
        name = ros_type_name(msg_class)
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding='ros2msg',
                data=message_definition(name).encode('utf-8'))
        offered, digest = qos_yaml(qos), type_hash(name)
        cid = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[name],
            metadata={'offered_qos_profiles': offered, 'topic_type_hash': digest})
        self._channels[topic] = (cid, name, offered, digest)
        self._counts[cid] = 0
        return cid

    def record(self, topic: str, msg, qos: QoSProfile, stamp_ns: Optional[int] = None) -> None:
        """Queue ``msg`` on ``topic`` (absolute topic name), serialised by the writer
        thread (so ``msg`` must not change afterwards)."""
        self.record_raw(topic, type(msg), msg, qos, stamp_ns)

    def record_raw(self, topic: str, msg_class, data: bytes, qos: QoSProfile,
                   stamp_ns: Optional[int] = None) -> None:
        """Queue CDR bytes ``data`` of a ``msg_class`` message on ``topic``, stamped now;
        the writer thread writes them (so the loop does not wait for compression)."""
        if self.closed:
            return
        self._queue.put((topic, msg_class, data, qos,
                         time.time_ns() if stamp_ns is None else stamp_ns))

    def record_stream(self, topic: str, msg_class, profile, qos: QoSProfile,
                      stamp_ns: Optional[int] = None) -> None:
        """Queue the joint-state stream of ``profile`` (one ``msg_class`` message per
        sample, :func:`~dimopt_ros.conversions.joint_state_rows`) on ``topic``; the
        writer thread builds and writes all of them at once."""
        if self.closed:
            return
        now = time.time_ns() if stamp_ns is None else stamp_ns
        self._queue.put((topic, msg_class, _Stream(profile, now), qos, now))

    def _write_loop(self) -> None:
        """The writer thread: writes what is queued, in order, until the sentinel. (It
        keeps the loop's CPU priority: at a lower one, nice 10, the loop ran faster on a
        busy machine, but the writer starved, and a SIGKILL then found nothing on disk.)"""
        while True:
            items = [self._queue.get()]
            while len(items) < 256:          # what is already waiting, in one go
                try:
                    items.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            for item in _merged(items):
                if item is None:
                    return
                with self._lock:
                    if self._error is None:
                        try:
                            self._write(*item)
                        except Exception as e:      # noqa: BLE001 - reported by close()
                            self._error = e
                time.sleep(0)   # hand the GIL over: the loop's threads wait for it
            with self._lock:
                self._file.flush()     # a completed chunk goes to the kernel at once

    def _write(self, topic: str, msg_class, data, qos: QoSProfile, now: int) -> None:
        cid = self._channel(topic, msg_class, qos)
        if isinstance(data, _Stream):
            self._write_rows(cid, data.rows(), data.log_times(
                self._last.get(cid, -1) + 1))
            return
        if not isinstance(data, (bytes, bytearray, memoryview)):
            data = serialize_message(data)
        self._write_message(cid, max(now, self._last.get(cid, -1) + 1), data)

    def _write_message(self, cid: int, now: int, data: bytes) -> None:
        self._last[cid] = now               # log times monotonic per channel
        self._writer.add_message(channel_id=cid, log_time=now, publish_time=now,
                                 data=data, sequence=self._counts[cid])
        self._counts[cid] += 1

    def _write_rows(self, cid: int, records: np.ndarray, times: np.ndarray) -> None:
        """Messages at log times ``times`` [ns, increasing]: ``records`` is K x (31 + L)
        bytes, row k message k's data after 31 bytes left for its record header. They
        are written as the records ``Writer.add_message`` would write, all at once into
        the open chunk (a Python call per message costs more than the rest of the loop:
        100 samples per evaluation)."""
        k, length = records.shape[0], records.shape[1] - 31
        start = int(times[0]) if k else 0
        chunk = getattr(self._writer, '_Writer__chunk_builder', None)
        stats = getattr(self._writer, '_Writer__statistics', None)
        if chunk is None or stats is None or k == 0:     # another mcap: one by one
            for i in range(k):
                self._write_message(cid, int(times[i]), records[i, 31:].tobytes())
            return
        header = records.view(_message_header(length))[:, 0]
        header['opcode'] = 0x05
        header['length'] = 22 + length
        header['channel'] = cid
        header['sequence'] = self._counts[cid] + np.arange(k)
        header['log_time'] = times
        header['publish_time'] = times
        base = chunk.record_writer.count
        if chunk.num_messages == 0:
            chunk.message_start_time = start
        chunk.message_start_time = min(chunk.message_start_time, start)
        chunk.message_end_time = max(chunk.message_end_time, int(times[-1]))
        index = chunk.message_indices.setdefault(cid, _BlockIndex(channel_id=cid,
                                                                  records=[]))
        index.records.extend(zip(times.tolist(),
                                 range(base, base + k * (31 + length), 31 + length)))
        chunk.num_messages += k
        chunk.record_writer.write(records.tobytes())
        stats.message_start_time = start if stats.message_count == 0 else min(
            start, stats.message_start_time)
        stats.message_end_time = max(int(times[-1]), stats.message_end_time)
        stats.channel_message_counts[cid] += k
        stats.message_count += k
        self._last[cid] = int(times[-1])
        self._counts[cid] += k
        self._writer._Writer__maybe_finalize_chunk()

    @property
    def counts(self) -> dict:
        """Messages written per topic."""
        with self._lock:
            return {t: self._counts[c[0]] for t, c in self._channels.items()}

    def close(self, outcome: Optional[dict] = None) -> None:
        """Write what is queued, then finish the file: outcome metadata, rosbag2
        metadata, summary and footer."""
        with self._closing:
            if self.closed:
                return
            self.closed = True
            self._queue.put(None)
            self._thread.join()
            with self._lock:
                try:
                    ended = time.time_ns()
                    self._writer.add_metadata('dimopt.outcome', _strings(
                        {'finished_ns': ended, **(outcome or {'outcome': 'unknown'})}))
                    self._writer.add_metadata('rosbag2', {
                        'serialized_metadata': self._rosbag2_metadata(ended),
                        'ROS_DISTRO': 'jazzy'})
                    self._writer.finish()
                    self._file.flush()
                except OSError as e:
                    self._error = self._error or e
                finally:
                    try:
                        self._file.close()
                    except OSError as e:
                        self._error = self._error or e
            if self._error is not None:
                raise RecordingError(f'recording to {self.path} failed: {self._error}')

    def _rosbag2_metadata(self, ended: int) -> str:
        start = min(self._last.values(), default=self.started_ns)
        topics = [{'topic_metadata': {'name': t, 'type': name, 'serialization_format': 'cdr',
                                      'offered_qos_profiles': offered,
                                      'type_description_hash': digest},
                   'message_count': self._counts[cid]}
                  for t, (cid, name, offered, digest) in self._channels.items()]
        info = {'rosbag2_bagfile_information': {
            'version': 9, 'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, max(self._last.values(), default=start)
                                            - self.started_ns)},
            'starting_time': {'nanoseconds_since_epoch': self.started_ns},
            'message_count': sum(self._counts.values()),
            'topics_with_message_count': topics,
            'compression_format': '', 'compression_mode': '',
            'relative_file_paths': [os.path.basename(self.path)],
            'files': [], 'custom_data': {}, 'ros_distro': 'jazzy'}}
        _ = ended
        return yaml.safe_dump(info, sort_keys=False)

    def __enter__(self) -> 'RunRecorder':
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close({'outcome': 'failed' if exc_type else 'finished'})


@functools.lru_cache(maxsize=64)
def _message_header(length: int) -> np.dtype:
    """The header of an MCAP Message record with ``length`` bytes of data after it, as a
    structured type over the whole record."""
    return np.dtype({'names': ['opcode', 'length', 'channel', 'sequence', 'log_time',
                               'publish_time'],
                     'formats': ['u1', '<u8', '<u2', '<u4', '<u8', '<u8'],
                     'offsets': [0, 1, 9, 11, 15, 23], 'itemsize': 31 + length})


class _BlockIndex(MessageIndex):
    """A message index written as one block of bytes (mcap writes an entry with two
    Python calls: 40 ms a run for the joint-state stream)."""

    def write(self, stream) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(np.array(self.records, dtype='<u8').reshape(-1).tobytes())
        stream.finish_record()


class _Stream:
    """Profiles whose joint-state streams are to be written (built by the writer), each
    with the time it was queued."""

    def __init__(self, profile, now: int) -> None:
        self.profiles, self.nows = [profile], [now]
        self.frame = len(f'{profile.run_id}/{profile.candidate_id}')

    LIMIT = 16      # profiles per block: about one chunk of rows

    def take(self, other: '_Stream') -> bool:
        """Append ``other`` if its rows have the same layout and this block is not full;
        whether it did."""
        if other.frame != self.frame or len(self.profiles) >= self.LIMIT:
            return False
        self.profiles += other.profiles
        self.nows += other.nows
        return True

    def rows(self) -> np.ndarray:
        from ..conversions import joint_state_block
        return joint_state_block(self.profiles, prefix=31)     # room for record headers

    def log_times(self, first: int) -> np.ndarray:
        """[ns] each sample's log time: a profile's from when it was queued, one ns
        apart, increasing from ``first`` on."""
        out = []
        for profile, now in zip(self.profiles, self.nows):
            n = int(np.size(profile.times))
            first = max(now, first)
            out.append(first + np.arange(n, dtype=np.uint64))
            first += n
        return np.concatenate(out) if out else np.zeros(0, dtype=np.uint64)


def _merged(items: list) -> list:
    """``items`` with each run of stream items of one topic and layout made one item."""
    out: list = []
    for item in items:
        if (item is not None and out and out[-1] is not None
                and isinstance(item[2], _Stream) and isinstance(out[-1][2], _Stream)
                and item[0] == out[-1][0] and out[-1][2].take(item[2])):
            continue
        out.append(item)
    return out


def _strings(d: dict) -> dict:
    """MCAP metadata values are strings: JSON for anything that is not one."""
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in d.items()}
