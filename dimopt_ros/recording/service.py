"""The recorder process: the optimiser node's runs written to MCAP by a process of its own.

In the node, a run's recorder (:class:`RemoteRecorder`, the interface of
:class:`~dimopt_ros.recording.writer.RunRecorder`) writes each message's frame into a
ring of shared memory (:mod:`~dimopt_ros.recording.ring`), from the thread that records
it; this process (``python -m dimopt_ros.recording.service``, out of the loop's way: see
:mod:`~dimopt_ros.recording.priority`) takes what is there when woken (for the opening
and closing of a recording; during a run only every half second: the ring's
:data:`~dimopt_ros.recording.ring.LOOK`) and records with a ``RunRecorder``. Written
by a thread of the optimiser, the recording took 15-30 % of the loop's run time with the
joint-state stream: building, compressing and writing 6 MB a run took the GIL from the
loop's threads, and a share of the two cores at the loop's priority.

Frames: a header (:data:`FRAME`: kind, recorder id, channel id, the channel whose last
message is this frame's profile (streams), stamp [ns], payload length) and the payload.
Only closing a recording is answered, on the process's stdout (``{"recorder": id,
"error": null or text}``, a JSON line), once the file is finished: errors of opening or
writing are reported then. The node does not wait for that answer between runs
(:meth:`RemoteRecorder.close` with ``on_done``): the next run starts while the process
finishes the file of the one before.

If the node ends without closing its recordings, even by SIGKILL, its end of the pipe to
the process's stdin closes: the process takes what is left in the ring and finishes every
open file (outcome ``interrupted``). The process ignores SIGINT and SIGTERM (a Ctrl-C in
a terminal reaches the whole process group): it ends when the node's end of the pipe
does.
"""
from __future__ import annotations

import io
import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import Callable, Optional

from rclpy.serialization import serialize_message

from .errors import RecordingError
from .priority import Priority
from .qos import qos_yaml
from .ring import RingReader, RingWriter
from .schema import ros_type_name
from .writer import CHUNK_SIZE, create_recording

# kind, recorder id, channel id, channel of the stream's profile, stamp [ns], length
FRAME = struct.Struct('<BHHHQI')
OPEN, CHANNEL, MESSAGE, STREAM, CLOSE = range(1, 6)
MAX_PAYLOAD = 1 << 30     # bytes: a frame's payload is far smaller (a profile: 10-25 kB)
READ_BUFFER = 4 << 20   # bytes the process reads at most at once
# glibc's malloc in the process keeps what it freed (64 MiB) instead of handing it back
# at once: each run's megabytes of chunks were fresh pages again, faulted in one by one
MALLOC = {'MALLOC_TRIM_THRESHOLD_': str(64 << 20), 'MALLOC_TOP_PAD_': str(16 << 20),
          'MALLOC_MMAP_THRESHOLD_': str(64 << 20)}


class RecorderProcess:
    """The recorder process and the pipe to it; :meth:`open` gives a run's recorder.
    Thread-safe. Started at once if ``start`` (``python -m`` takes a second or so to
    import), else by the first :meth:`open`; if it died, the next :meth:`open` starts
    another."""

    def __init__(self, start: bool = True) -> None:
        self._lock = threading.Lock()          # starting, stopping
        self._ids = itertools.count(1)
        self._pipe: Optional[_Pipe] = _Pipe() if start else None
        self._closed = False

    @property
    def pid(self) -> Optional[int]:
        return self._pipe.proc.pid if self._pipe is not None else None

    def open(self, path: str, run_metadata: dict,
             chunk_size: int = CHUNK_SIZE) -> 'RemoteRecorder':
        """A recorder writing ``path`` (created here: RecordingError at once if it
        cannot be; the process's own errors come with :meth:`RemoteRecorder.close`)."""
        with self._lock:
            if self._closed:
                raise RecordingError(f'cannot record to {path}: the recorder is closed')
            if self._pipe is None or not self._pipe.alive():
                if self._pipe is not None:
                    self._pipe.close()
                self._pipe = _Pipe()
            pipe = self._pipe
        create_recording(path)
        rid = next(self._ids) % 65536 or next(self._ids)
        pipe.send(OPEN, rid, 0, 0, 0, json.dumps(     # urgent: it may be sleeping
            {'path': path, 'metadata': run_metadata, 'chunk_size': chunk_size},
            default=str).encode('utf-8'), urgent=True)
        return RemoteRecorder(pipe, rid, path)

    def close(self) -> None:
        """Write what is queued, close the pipe and wait for the process to end (it
        finishes any recording still open). Safe to call more than once."""
        with self._lock:
            self._closed = True
            pipe, self._pipe = self._pipe, None
        if pipe is not None:
            pipe.close()


class _Pipe:
    """One recorder process: the ring its frames go through (written by the sending
    threads themselves), its stdin (wake-ups, and the node's end), the thread that reads
    its replies."""

    REPLY_TIMEOUT = 120.0   # [s] to finish a recording (the process may lag behind)

    def __init__(self) -> None:
        self.ring = RingWriter(wake=self._wake)
        self.proc = subprocess.Popen(
            [sys.executable, '-m', __name__, str(self.ring.fd), str(self.ring.size)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True,
            pass_fds=(self.ring.fd,), env={**os.environ, **MALLOC})
        os.set_blocking(self.proc.stdin.fileno(), False)     # wake-ups never wait
        self._answered = threading.Condition()
        self._replies: dict = {}
        self._callbacks: dict = {}    # recorder id -> (what, callback): not waited for
        self.dead = self._closing = False
        threading.Thread(target=self._read_replies, daemon=True,
                         name='recorder replies').start()

    def alive(self) -> bool:
        return not self.dead and self.proc.poll() is None

    def send(self, kind: int, rid: int, cid: int, ref: int, stamp: int,
             payload: bytes = b'', urgent: bool = False) -> bool:
        """Write a frame into the ring; False if the process is gone."""
        return self.send_many([(kind, rid, cid, ref, stamp, payload)], urgent)

    def send_many(self, frames: list, urgent: bool = False) -> bool:
        """Write frames ``(kind, rid, cid, ref, stamp, payload)`` into the ring, in order,
        with one copy: another thread's frames may come between two calls, never inside
        one. ``urgent``: the process is woken to take them at once (else when it looks:
        :mod:`~dimopt_ros.recording.ring`)."""
        if self.dead or self._closing:
            return False
        pack = FRAME.pack
        data = b''.join([part for kind, rid, cid, ref, stamp, payload in frames
                         for part in (pack(kind, rid, cid, ref, stamp, len(payload)),
                                      payload)])
        return self.ring.write(data, self.alive, urgent) and not self.dead

    def _wake(self) -> None:
        """Wake the process: it takes what is in the ring at once."""
        try:
            os.write(self.proc.stdin.fileno(), b'\0')
        except BlockingIOError:      # wake-ups it has not read yet: it will look
            pass
        except (OSError, ValueError):       # gone, or its pipe closed
            self.dead = True

    def _read_replies(self) -> None:
        for line in self.proc.stdout:
            try:
                reply = json.loads(line)
            except ValueError:
                continue
            with self._answered:
                waiting = self._callbacks.pop(reply['recorder'], None)
                if waiting is None:
                    self._replies[reply['recorder']] = reply.get('error')
                    self._answered.notify_all()
            if waiting is not None:
                waiting[1](reply.get('error'))
        self.dead = True
        ended = f'the recorder process ended (exit {self.proc.wait()})'
        with self._answered:
            self._replies[None] = ended
            self._answered.notify_all()
            waiting, self._callbacks = list(self._callbacks.values()), {}
        for what, callback in waiting:
            callback(f'{what}: {ended}')

    def on_reply(self, rid: int, what: str,
                 callback: Optional[Callable[[Optional[str]], None]]) -> None:
        """The answer to closing recorder ``rid`` (``what``: the recording) goes to
        ``callback`` (its error, or None), from the thread that reads the answers,
        instead of to :meth:`reply`; or to :meth:`reply` again (``callback`` None)."""
        with self._answered:
            if callback is None:
                self._callbacks.pop(rid, None)
            else:
                self._callbacks[rid] = (what, callback)

    def reply(self, rid: int, what: str) -> None:
        """Wait for the answer to closing recorder ``rid``; RecordingError if it is an
        error, or none comes."""
        replies = self._replies
        with self._answered:
            self._answered.wait_for(lambda: rid in replies or None in replies,
                                    self.REPLY_TIMEOUT)
            if rid in replies:
                error = replies.pop(rid)        # the process's own words, or None
            else:
                error = f'{what}: ' + replies.get(None, f'no answer in '
                                                        f'{self.REPLY_TIMEOUT:g} s')
        if error is not None:
            raise RecordingError(error)

    def close(self) -> None:
        self._closing = True
        self.ring.close()             # once a write in progress is over: then the end
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(timeout=self.REPLY_TIMEOUT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


class RemoteRecorder:
    """A run's recording through the recorder process: RunRecorder's interface. Sending
    never raises (the loop goes on); :meth:`close` says if the recording failed."""

    def __init__(self, process: '_Pipe', rid: int, path: str) -> None:
        self.path, self.closed = path, False
        self._process, self._rid = process, rid
        self._lock = threading.Lock()
        self._channels: dict = {}       # topic -> channel id
        self._last: dict = {}           # channel id -> the last message's bytes sent
        self._lost = False              # a frame that could not be sent
        self._error: Optional[Exception] = None      # the first message not recorded

    def _channel(self, topic: str, msg_class, qos) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            with self._lock:      # its frame goes before any of its messages
                cid = self._channels.get(topic)
                if cid is None:
                    cid = len(self._channels) + 1
                    self._sent(self._process.send(CHANNEL, self._rid, cid, 0, 0, json.dumps(
                        {'topic': topic, 'type': ros_type_name(msg_class),
                         'qos': qos_yaml(qos)}).encode('utf-8')))
                    self._channels[topic] = cid
        return cid

    def _sent(self, ok: bool) -> None:
        self._lost = self._lost or not ok

    def record(self, topic: str, msg, qos, stamp_ns: Optional[int] = None) -> None:
        try:
            data = serialize_message(msg)
        except Exception as e:      # noqa: BLE001 - the loop goes on; close() says it
            self._error = self._error or e
            return
        self.record_raw(topic, type(msg), data, qos, stamp_ns)

    def record_raw(self, topic: str, msg_class, data: bytes, qos,
                   stamp_ns: Optional[int] = None) -> None:
        if self.closed:
            return
        try:
            cid = self._channel(topic, msg_class, qos)
            self._last[cid] = data
            self._sent(self._process.send(MESSAGE, self._rid, cid, 0, time.time_ns()
                                          if stamp_ns is None else stamp_ns, data))
        except Exception as e:      # noqa: BLE001 - the loop goes on; close() says it
            self._error = self._error or e

    def record_batch(self, topic: str, msg_class, items: list, qos,
                     stream: Optional[tuple] = None) -> None:
        """:meth:`record_raw` of every ``(CDR bytes, stamp [ns], streamed)`` of ``items``,
        each followed by its joint-state stream (:meth:`record_stream`) on ``stream`` =
        (topic, class, qos) if ``streamed``: one call, one queueing, for the messages
        the loop took or sent at once."""
        if self.closed or not items:
            return
        try:
            cid = self._channel(topic, msg_class, qos)
            sid = self._channel(*stream) if stream is not None else 0
            frames = []
            for data, stamp, streamed in items:
                frames.append((MESSAGE, self._rid, cid, 0, stamp, data))
                if streamed and sid:
                    frames.append((STREAM, self._rid, sid, cid, stamp, b''))
            self._last[cid] = items[-1][0]
            self._sent(self._process.send_many(frames))
        except Exception as e:      # noqa: BLE001 - the loop goes on; close() says it
            self._error = self._error or e

    def record_stream(self, topic: str, msg_class, profile: bytes, qos,
                      stamp_ns: Optional[int] = None) -> None:
        """The joint-state stream of a profile, given as its CDR bytes: if those are the
        last message recorded on a channel, the process takes them from there."""
        if self.closed:
            return
        try:
            cid = self._channel(topic, msg_class, qos)
            # (a copy: another thread may add a channel meanwhile)
            ref = next((c for c, d in list(self._last.items()) if d is profile), 0)
            self._sent(self._process.send(STREAM, self._rid, cid, ref, time.time_ns()
                                          if stamp_ns is None else stamp_ns,
                                          b'' if ref else bytes(profile)))
        except Exception as e:      # noqa: BLE001 - the loop goes on; close() says it
            self._error = self._error or e

    def close(self, outcome: Optional[dict] = None,
              on_done: Optional[Callable[[Optional[str]], None]] = None) -> None:
        """Finish the recording: wait until the process has finished the file, raising
        RecordingError if it failed; or, with ``on_done``, return at once (the node goes
        on with the next run while the process writes this one) and call
        ``on_done(error or None)`` from another thread once the file is finished.
        RecordingError at once, either way, if the process is known to have ended."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
        what = f'recording to {self.path}'
        if on_done is not None:        # before the closing: its answer may come at once
            self._process.on_reply(self._rid, what,
                                   lambda error: on_done(error or self._failed()))
        sent = self._process.send(CLOSE, self._rid, 0, 0, 0, json.dumps(
            outcome or {'outcome': 'unknown'}, default=str).encode('utf-8'), urgent=True)
        if not sent or self._lost:
            self._process.on_reply(self._rid, what, None)
            raise RecordingError(f'{what} failed: the recorder process ended during the run')
        if on_done is None:
            self._process.reply(self._rid, what)
            if self._failed() is not None:
                raise RecordingError(self._failed())

    def _failed(self) -> Optional[str]:
        """What went wrong on this side: the first message that was not recorded."""
        if self._error is None:
            return None
        return (f'recording to {self.path}: a message was not recorded: '
                f'{type(self._error).__name__}: {self._error}')

    def __enter__(self) -> 'RemoteRecorder':
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close({'outcome': 'failed' if exc_type else 'finished'})


def serve(stream, answer, priority: Optional[Priority] = None) -> bool:
    """The process's loop: frames from ``stream`` until its end; ``answer(dict)`` replies
    to each close. At the end, every recording still open is finished as interrupted.
    False if it ended at a frame that cannot be one (the pipe out of step: the node then
    sees the process end, instead of waiting for it)."""
    from ..core.errors import DimoptError
    from .writer import RunRecorder
    recorders: dict = {}
    channels: dict = {}     # (recorder, channel) -> (topic, type name, qos text)
    last: dict = {}         # (recorder, channel) -> its last message's bytes
    errors: dict = {}
    ok = True
    while True:
        head = stream.read(FRAME.size)
        if len(head) < FRAME.size:
            break
        kind, rid, cid, ref, stamp, length = FRAME.unpack(head)
        if not OPEN <= kind <= CLOSE or length > MAX_PAYLOAD:
            print(f'recorder: not a frame (kind {kind}, {length} bytes): the pipe is out '
                  'of step; ending', file=sys.stderr)
            ok = False
            break
        payload = stream.read(length)
        if len(payload) < length:
            break
        if priority is not None:          # out of the loop's way, unless behind
            if kind == CLOSE:
                priority.urgent()
            elif stamp and kind in (MESSAGE, STREAM):
                priority.behind_by(stamp)
        try:
            if kind == OPEN:
                spec = json.loads(payload)
                recorders[rid] = RunRecorder(spec['path'], spec['metadata'],
                                             spec['chunk_size'], threaded=False,
                                             created=True)
            elif kind == CHANNEL:
                spec = json.loads(payload)
                channels[rid, cid] = (spec['topic'], spec['type'], spec['qos'])
            elif kind == MESSAGE and rid in recorders:
                topic, name, qos = channels[rid, cid]
                recorders[rid].record_raw(topic, name, payload, qos, stamp)
                last[rid, cid] = payload
            elif kind == STREAM and rid in recorders:
                topic, name, qos = channels[rid, cid]
                recorders[rid].record_stream(topic, name, last[rid, ref] if ref else payload,
                                             qos, stamp)
            elif kind == CLOSE:
                rec = recorders.pop(rid, None)
                error = errors.pop(rid, None)
                try:
                    if rec is not None:
                        rec.close(json.loads(payload))
                except DimoptError as e:
                    error = error or str(e)
                for key in [k for k in last if k[0] == rid]:
                    del last[key]
                answer({'recorder': rid, 'error': error})
        except Exception as e:     # noqa: BLE001 - a bad frame spoils its run's file only
            errors.setdefault(rid, f'recording failed: {type(e).__name__}: {e}')
    if priority is not None:
        priority.urgent()          # the node waits for the files to be finished
    for rec in recorders.values():
        try:
            rec.close({'outcome': 'interrupted',
                       'message': 'the optimiser ended before the run did'})
        except DimoptError as e:
            print(f'recorder: {e}', file=sys.stderr)
    return ok


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the node ends it: end of the pipe
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from .. import conversions  # noqa: F401 - imported now, not while a run comes in
    from . import writer  # noqa: F401
    priority = Priority()
    priority.start()         # once started: the imports (a second of CPU) at the node's
    replies = os.fdopen(os.dup(sys.stdout.fileno()), 'w', buffering=1)
    sys.stdout = sys.stderr          # nothing else may write to the replies

    def answer(reply: dict) -> None:
        replies.write(json.dumps(reply) + '\n')
    # the ring's reads take all it holds at once (up to READ_BUFFER): a frame's read is
    # then a copy out of the buffer
    fd, size = (int(a) for a in sys.argv[1:3])
    stream = io.BufferedReader(RingReader(fd, size, sys.stdin.fileno()), READ_BUFFER)
    return 0 if serve(stream, answer, priority) else 1


if __name__ == '__main__':
    sys.exit(main())
