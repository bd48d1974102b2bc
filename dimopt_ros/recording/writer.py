"""The run recorder: one MCAP file per optimisation run, in the rosbag2 conventions.

Profile ``ros2``; schemas ``ros2msg`` with the full definition text; messages ``cdr``:
the bytes as a raw rclpy subscription took them from DDS (:meth:`RunRecorder.record_raw`),
or as rclpy serialises a message (:meth:`RunRecorder.record`; rmw_fastrtps may pad that
buffer past the CDR end, which strict readers such as rosbags refuse, so the optimiser
records what it hears on the wire); channel metadata ``offered_qos_profiles``
and ``topic_type_hash``; log times monotonic per channel; zstd-compressed chunks; a
``rosbag2`` metadata record and the run's own ``dimopt`` metadata records.

Messages are queued and written by the recorder's own thread (compression and file
writes stay off the loop's path), in the order they were queued (a profile's joint-state
stream may come after later profiles: streams are written in blocks), with the time they
were queued as log time. The file is flushed after every batch of writes, so each
completed chunk is on disk (in the kernel's hands) as soon as the writer emits it;
:meth:`RunRecorder.close` writes what is still queued and always finishes the file
(summary, footer); it is safe to call from any thread, more than once.
"""
from __future__ import annotations

import collections
import functools
import json
import os
import struct
import threading
import time
import types
import zlib
from typing import Optional

import mcap.writer
import numpy as np
import yaml
import zstandard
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
# zstd at level -3 (its fast levels): for the loop's chunks as fast as lz4 at its fastest
# (level -3), files a quarter smaller (the joint-state stream 2.8:1, torque profiles
# 1.3:1); level 1 is 4 % smaller again but takes twice the CPU. Every MCAP reader takes
# both. mcap's writer compresses with zstandard.compress(data), level 3, and has no
# setting for the level: its module's zstandard gets a compress of our level.
COMPRESSION = CompressionType.ZSTD
ZSTD_LEVEL = -3
_COMPRESSORS = threading.local()     # a ZstdCompressor is not for two threads at once


def _compress(data) -> bytes:
    """zstd at ZSTD_LEVEL, with this thread's compressor (zstandard.compress makes one
    per call: a tenth of its time on a chunk)."""
    compressor = getattr(_COMPRESSORS, 'zstd', None)
    if compressor is None:
        compressor = _COMPRESSORS.zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    return compressor.compress(data)


# A chunk's CRC-32 (MCAP's, zlib's) by ISA-L: zlib's took 3 ms a run, 12 % of the
# recording, at 2 GB/s; ISA-L's runs at tens of GB/s. zlib's where ISA-L is not installed.
try:
    from isal.isal_zlib import crc32 as _crc32
except ImportError:         # pragma: no cover - a platform without isal's wheels
    _crc32 = zlib.crc32
mcap.writer.zstandard = types.SimpleNamespace(compress=_compress)
mcap.writer.zlib = types.SimpleNamespace(crc32=_crc32)
_YAML_DUMPER = getattr(yaml, 'CSafeDumper', yaml.SafeDumper)    # libyaml's: 10x faster
QUEUE_LIMIT = 4000  # messages (profiles: 10-25 kB each) queued for the writer, at most


def create_recording(path: str, keep: bool = False):
    """Create the empty file ``path`` (and its folder); it must not exist. The file
    open for writing if ``keep``. Raises RecordingError."""
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        f = open(path, 'xb')
    except OSError as e:
        raise RecordingError(f'cannot record to {path}: {e}') from e
    if not keep:
        f.close()
    return f


class RunRecorder:
    """Records messages of one run; use as a context manager or call :meth:`close`."""

    def __init__(self, path: str, run_metadata: dict, chunk_size: int = CHUNK_SIZE,
                 threaded: bool = True, created: bool = False) -> None:
        """``threaded``: written by a thread of the recorder's (the caller does not wait
        for compression and file writes); else by the caller's record calls (a process
        that only records). ``created``: ``path`` is the empty file
        :func:`create_recording` made, else it must not exist."""
        self.path = path
        try:
            self._file = open(path, 'r+b') if created else create_recording(path, keep=True)
        except OSError as e:
            raise RecordingError(f'cannot record to {path}: {e}') from e
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=COMPRESSION)
        self._writer.start(profile='ros2', library=f'dimopt_ros {__version__}')
        self._lock = threading.Lock()        # the writer and its tables
        self._closing = threading.Lock()
        self._inbox = _Inbox(QUEUE_LIMIT)
        self._error: Optional[Exception] = None
        self._schemas: dict = {}
        self._channels: dict = {}      # topic -> (channel id, type name, qos yaml, hash)
        self._last: dict = {}          # channel id -> last log time [ns]
        self._counts: dict = {}
        self._chunks = 0          # chunks completed when the file was last flushed
        self.closed = False
        self.started_ns = time.time_ns()
        self._writer.add_metadata('dimopt.run', _strings(run_metadata))
        self._held = None          # a stream item gathering the next profiles' streams
        self._thread = threading.Thread(target=self._write_loop, daemon=True,
                                        name='recorder') if threaded else None
        if self._thread is not None:
            self._thread.start()

    def _channel(self, topic: str, msg_class, qos) -> int:
        """The channel of ``topic``: ``msg_class`` a message class or its type name
        (``pkg/msg/Type``), ``qos`` a QoSProfile or its ``offered_qos_profiles`` text."""
        if topic in self._channels:
            return self._channels[topic][0]
        name = msg_class if isinstance(msg_class, str) else ros_type_name(msg_class)
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding='ros2msg',
                data=message_definition(name).encode('utf-8'))
        offered, digest = qos if isinstance(qos, str) else qos_yaml(qos), type_hash(name)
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
        self._put((topic, msg_class, data, qos,
                   time.time_ns() if stamp_ns is None else stamp_ns))

    def _put(self, item) -> None:
        if self._thread is not None:
            self._inbox.put(item)
        elif item is not None and not isinstance(item[2], _Stream) and self._error is None:
            try:            # a message passes the held stream: written at once
                self._write(*item)
                self._hand_over()
            except Exception as e:      # noqa: BLE001 - reported by close()
                self._error = e
        else:
            self._consume([item])

    def record_batch(self, topic: str, msg_class, items: list, qos: QoSProfile,
                     stream: Optional[tuple] = None) -> None:
        """:meth:`record_raw` of every ``(CDR bytes, stamp [ns], streamed)`` of ``items``,
        each followed by its joint-state stream (:meth:`record_stream`) on ``stream`` =
        (topic, class, qos) if ``streamed``."""
        for data, stamp, streamed in items:
            self.record_raw(topic, msg_class, data, qos, stamp)
            if streamed and stream is not None:
                self.record_stream(stream[0], stream[1], data, stream[2], stamp)

    def record_stream(self, topic: str, msg_class, profile, qos: QoSProfile,
                      stamp_ns: Optional[int] = None) -> None:
        """Queue the joint-state stream of ``profile`` (a TorqueProfile, ProfileData or
        its CDR bytes; one ``msg_class`` message per sample,
        :func:`~dimopt_ros.conversions.joint_state_rows`) on ``topic``; the writer
        thread builds and writes all of them at once."""
        if self.closed:
            return
        if isinstance(profile, (bytes, bytearray, memoryview)):
            from ..conversions import profile_from_cdr
            profile = profile_from_cdr(bytes(profile))
        now = time.time_ns() if stamp_ns is None else stamp_ns
        self._put((topic, msg_class, _Stream(profile, now), qos, now))

    def _write_loop(self) -> None:
        """The writer thread: writes what is queued, in order, until the sentinel; the
        joint-state streams of consecutive profiles are held back and written as one
        block of up to ``_Stream.LIMIT`` profiles (one call builds the rows of all of
        them), or when nothing came for ``HOLD`` seconds. (It keeps the loop's CPU
        priority: at a lower one, nice 10, the loop ran faster on a busy machine, but the
        writer starved, and a SIGKILL then found nothing on disk.)"""
        heard = time.perf_counter()
        while True:
            items = self._inbox.take()
            if items:
                heard = time.perf_counter()
            elif self._held is None or time.perf_counter() - heard < self.HOLD:
                continue
            if not self._consume(items):
                return

    def _consume(self, items: list) -> bool:
        """Write ``items`` (streams gathered); False once the sentinel is written."""
        ready, self._held = _gathered(items, self._held)
        worked = time.perf_counter()
        for item in ready:
            if item is None:
                return False
            with self._lock:
                if self._error is None:
                    try:
                        self._write(*item)
                    except Exception as e:      # noqa: BLE001 - reported by close()
                        self._error = e
            if self._thread is not None and time.perf_counter() - worked > self.YIELD:
                time.sleep(0)       # hand the GIL over: the loop's threads wait for it
                worked = time.perf_counter()
        with self._lock:
            self._hand_over()
        return True

    def _hand_over(self) -> None:
        """A chunk completed since the last call goes to the kernel at once (what a
        SIGKILL must find on disk); nothing else to do if none was (a flush of this file
        costs a seek, a system call, even with nothing to write)."""
        stats = getattr(self._writer, '_Writer__statistics', None)
        chunks = stats.chunk_count if stats is not None else -1
        if chunks != self._chunks or chunks < 0:
            self._chunks = chunks
            self._file.flush()

    HOLD = 0.2      # [s] longest a stream waits for the next profile's to join its block
    # [s] longest the writer keeps the GIL from the loop's threads, as far as it can tell:
    # it gives it up between items once it has worked this long (a give-up costs 25 us
    # of CPU when the loop wants the GIL too, half the cost of recording if per item)
    YIELD = 0.0005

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
        """One message at log time ``now`` [ns]: its record written into the open chunk
        as ``Writer.add_message`` writes it, with a tenth of its Python calls."""
        chunk = self._chunk_builder()
        if chunk is None:      # another mcap: its own way
            self._writer.add_message(channel_id=cid, log_time=now, publish_time=now,
                                     data=data, sequence=self._counts[cid])
        else:
            base = chunk.record_writer.count
            chunk.record_writer.write(_MESSAGE_RECORD.pack(0x05, 22 + len(data), cid,
                                                           self._counts[cid], now, now))
            chunk.record_writer.write(data)
            self._added(chunk, cid, now, now, 1).records.append((now, base))
            self._writer._Writer__maybe_finalize_chunk()
        self._last[cid] = now               # log times monotonic per channel
        self._counts[cid] += 1

    def _write_rows(self, cid: int, records: np.ndarray, times: np.ndarray) -> None:
        """Messages at log times ``times`` [ns, increasing]: ``records`` is K x (31 + L)
        bytes, row k message k's data after 31 bytes left for its record header. They
        are written as the records ``Writer.add_message`` would write, all at once into
        the open chunk (a Python call per message costs more than the rest of the loop:
        100 samples per evaluation)."""
        k, length = records.shape[0], records.shape[1] - 31
        chunk = self._chunk_builder()
        if chunk is None or k == 0:     # another mcap: one by one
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
        entries = np.empty((k, 2), dtype='<u8')
        entries[:, 0] = times
        entries[:, 1] = chunk.record_writer.count + (31 + length) * np.arange(k)
        chunk.record_writer.write(np.ascontiguousarray(records).data)    # no copy
        self._added(chunk, cid, int(times[0]), int(times[-1]), k).blocks.append(entries)
        self._last[cid] = int(times[-1])
        self._counts[cid] += k
        self._writer._Writer__maybe_finalize_chunk()

    def _chunk_builder(self):
        """mcap 1.6's open chunk, or None if this mcap has none where 1.6 has it."""
        writer = self._writer
        if getattr(writer, '_Writer__statistics', None) is None:
            return None
        return getattr(writer, '_Writer__chunk_builder', None)

    def _added(self, chunk, cid: int, first: int, last: int, k: int) -> '_BlockIndex':
        """Count ``k`` messages of channel ``cid`` at log times ``first``..``last`` [ns]
        just written into ``chunk``, in the chunk's times and the file's statistics;
        the chunk's message index of the channel, for the caller to add their entries
        to before the chunk may be finished."""
        if chunk.num_messages == 0:
            chunk.message_start_time = first
        chunk.message_start_time = min(chunk.message_start_time, first)
        chunk.message_end_time = max(chunk.message_end_time, last)
        chunk.num_messages += k
        stats = self._writer._Writer__statistics
        stats.message_start_time = first if stats.message_count == 0 else min(
            first, stats.message_start_time)
        stats.message_end_time = max(last, stats.message_end_time)
        stats.channel_message_counts[cid] += k
        stats.message_count += k
        index = chunk.message_indices.get(cid)
        if not isinstance(index, _BlockIndex):
            index = chunk.message_indices[cid] = _BlockIndex.of(index, cid)
        return index

    @property
    def counts(self) -> dict:
        """Messages written per topic."""
        with self._lock:
            return {t: self._counts[c[0]] for t, c in self._channels.items()}

    def close(self, outcome: Optional[dict] = None, on_done=None) -> None:
        """Write what is queued, then finish the file: outcome metadata, rosbag2
        metadata, summary and footer; RecordingError if the recording failed, or, with
        ``on_done``, ``on_done(error or None)`` (the interface of
        :meth:`~dimopt_ros.recording.service.RemoteRecorder.close`; here it waits)."""
        if on_done is not None:
            try:
                self.close(outcome)
            except RecordingError as e:
                on_done(str(e))
            else:
                on_done(None)
            return
        with self._closing:
            if self.closed:
                return
            self.closed = True
            self._put(None)
            if self._thread is not None:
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
        return yaml.dump(info, Dumper=_YAML_DUMPER, sort_keys=False)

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


class _Inbox:
    """The items for the writer thread, in order. Putting one is an append, without a
    lock or a wake-up: the writer takes all that wait every ``PERIOD`` seconds (woken
    for each message, it took the GIL from the loop 700 times a run: 5-10 % of the
    loop's time). At most ``limit`` wait: a writer that falls behind slows the loop
    down instead of filling memory. The sentinel (None) wakes the writer at once."""

    PERIOD = 0.005      # [s]

    def __init__(self, limit: int) -> None:
        self._items: collections.deque = collections.deque()
        self._limit = limit
        self._taken = threading.Event()
        self._ended = threading.Event()

    def put(self, item) -> None:
        while len(self._items) >= self._limit:
            self._taken.clear()
            self._taken.wait(self.PERIOD)
        self._items.append(item)
        if item is None:
            self._ended.set()

    def take(self) -> list:
        """All items waiting, after a wait of up to ``PERIOD`` seconds if none did."""
        if not self._items:
            self._ended.wait(self.PERIOD)
        items, pop = self._items, self._items.popleft
        out = [pop() for _ in range(len(items))]
        self._taken.set()
        return out


# an MCAP Message record's header: opcode, record length, channel id, sequence, log time
# and publish time
_MESSAGE_RECORD = struct.Struct('<BQHIQQ')


class _BlockIndex(MessageIndex):
    """A chunk's message index of one channel: entries (log time, offset) one by one in
    ``records`` and as K x 2 arrays in ``blocks``, written as one block of bytes in log
    time order (mcap writes an entry with two Python calls: 40 ms a run for the
    joint-state stream)."""

    blocks: list

    @classmethod
    def of(cls, index: Optional[MessageIndex], channel_id: int) -> '_BlockIndex':
        """A block index with the entries of ``index`` (None: no entries yet)."""
        out = cls(channel_id=channel_id, records=list(index.records) if index else [])
        out.blocks = []
        return out

    def write(self, stream) -> None:
        parts = self.blocks + ([np.array(self.records, dtype='<u8').reshape(-1, 2)]
                               if self.records else [])
        table = np.concatenate(parts) if parts else np.zeros((0, 2), dtype='<u8')
        if len(parts) > 1:
            table = table[np.lexsort((table[:, 1], table[:, 0]))]   # by time, then offset
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(table.shape[0] * 16)
        stream.write(table.tobytes())
        stream.finish_record()


class _Stream:
    """Profiles whose joint-state streams are to be written (built by the writer), each
    with the time it was queued."""

    def __init__(self, profile, now: int) -> None:
        self.profiles, self.nows = [profile], [now]
        self.frame = len(f'{profile.run_id}/{profile.candidate_id}')

    LIMIT = 16      # profiles per block: about one chunk of rows

    @property
    def full(self) -> bool:
        return len(self.profiles) >= self.LIMIT

    def take(self, other: '_Stream') -> bool:
        """Append ``other`` if its rows have the same layout and this block is not full;
        whether it did."""
        if other.frame != self.frame or self.full:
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


def _gathered(items: list, held: Optional[tuple]) -> tuple:
    """``items`` to write now, in order, and the stream item still held: each stream item
    joins the one held (of its topic and layout, until it is full) and others pass it,
    so the streams of interleaved profiles become one block. Nothing new (no items), or
    the sentinel (None), lets the held item go."""
    out: list = []
    for item in items:
        if item is not None and isinstance(item[2], _Stream):
            if held is not None and held[0] == item[0] and held[2].take(item[2]):
                continue
            if held is not None:
                out.append(held)
            held = item
            continue
        if item is None and held is not None:
            out.append(held)
            held = None
        out.append(item)
    if held is not None and (not items or held[2].full):
        out.append(held)
        held = None
    return out, held


def _strings(d: dict) -> dict:
    """MCAP metadata values are strings: JSON for anything that is not one."""
    return {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in d.items()}
