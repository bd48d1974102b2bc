"""The recorder process: the optimiser node's runs written to MCAP by a process of its own.

Why a process: written by a thread of the optimiser, building and compressing a run's
file took the GIL and a share of the two cores from the loop (``bench/bench_graph.py``
prints the ablation). The node's threads hand each message to the process as a frame
on a pipe (a system call, no copy into Python objects of the process's); the process
is woken only to open or close a recording, when the pipe is full, and otherwise looks
every :data:`LOOK` seconds, so a short run is written once it is over and a long one
while it runs, out of the loop's way (nice 10).

Frames (node -> process, on the data pipe): a header (:data:`FRAME`: kind, recorder id,
channel id, stamp [ns], payload length) and the payload. The process answers on its
stdout, one JSON line per event: ``{"recorder": id, "error": text or null, "final":
bool}`` - a first error as soon as it happens (``final`` false), and once the file is
finished (``final`` true).

Over 300 lines: both ends of the pipe (the node's side and the process's main loop) are
here, so that the frame format has one owner.

If the node ends without closing a recording, even by SIGKILL, its ends of the pipes
close: the process takes what is left on the data pipe and finishes every open file as
``interrupted``. The process ignores SIGINT and SIGTERM (a Ctrl-C reaches the whole
process group): it ends when the node's pipes do.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
from typing import TYPE_CHECKING, Callable, Optional

from .errors import RecordingError

if TYPE_CHECKING:
    from .service import Service

FRAME = struct.Struct('<BIIQI')   # kind, recorder id, channel id, stamp [ns], length
OPEN, CHANNEL, MESSAGE, STREAM, CLOSE = range(1, 6)
LOOK = 0.5              # [s] at most between the process's looks at the data pipe
PIPE_SIZE = 1 << 20     # bytes the data pipe holds (Linux's default maximum)


class Recorders:
    """Opens runs' recorders (:meth:`open`) and carries their frames to a
    :class:`~dimopt_ros.recording.service.Service`: here, in the caller's thread
    (:class:`Recorders` itself: tests, the benchmark's ablation), or in a process of
    its own (:class:`RecorderProcess`). Thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.RLock()    # an answer's callback may open the next run
        self._ids = 0
        self._waiting: dict = {}          # recorder id -> callback(error or None)
        self._errors: dict = {}           # recorder id -> first error
        self._closed = False
        self._service: Optional[Service] = None

    def open(self, path: str, run_metadata: dict, max_stream_rows: int = 0) -> 'RemoteRecorder':
        """A recorder of the file ``path`` (created by the caller)."""
        with self._lock:
            if self._closed:
                raise RecordingError(f'cannot record to {path}: the recorder is closed')
            self._ready()
            self._ids += 1
            rid = self._ids
        rec = RemoteRecorder(self, rid, path)
        rec.send(OPEN, 0, 0, pickle.dumps({'path': path, 'metadata': run_metadata,
                                           'max_stream_rows': max_stream_rows}), urgent=True)
        return rec

    def _ready(self) -> None:
        if self._service is None:
            from .service import Service
            self._service = Service(self.answer)

    def send(self, frames: bytes, urgent: bool) -> bool:
        with self._lock:
            assert self._service is not None     # started by open()
            self._service.frames(frames)
        return True

    def answer(self, rid: int, error: Optional[str], final: bool) -> None:
        if error is not None:
            self._errors.setdefault(rid, error)
        if final:
            callback = self._waiting.pop(rid, None)
            if callback is not None:
                callback(self._errors.pop(rid, error))

    def error(self, rid: int) -> Optional[str]:
        return self._errors.get(rid)

    def on_final(self, rid: int, callback: Callable[[Optional[str]], None]) -> None:
        self._waiting[rid] = callback

    def close(self) -> None:
        """Finish every file still open (as interrupted). Idempotent."""
        with self._lock:
            self._closed = True
            if self._service is not None:
                self._service.finish_all()


class RecorderProcess(Recorders):
    """The recorder process and its pipes. Started by the first :meth:`open` (or at once);
    a new one if it died."""

    REPLY_TIMEOUT = 120.0    # [s] to finish a file (the process may be behind)

    def __init__(self, start: bool = False) -> None:
        super().__init__()
        self._proc: Optional[subprocess.Popen] = None
        if start:
            with self._lock:
                self._start()

    def _ready(self) -> None:
        if self._proc is None or self.dead or self._proc.poll() is not None:
            self._stop()
            self._start()

    def _start(self) -> None:
        data_r, self._data = os.pipe2(os.O_CLOEXEC)
        wake_r, self._wake = os.pipe2(os.O_CLOEXEC)
        try:
            fcntl.fcntl(self._data, getattr(fcntl, 'F_SETPIPE_SZ', 1031), PIPE_SIZE)
        except OSError:
            pass                          # the default size: woken more often
        os.set_blocking(self._data, False)
        os.set_blocking(self._wake, False)
        self._proc = subprocess.Popen(
            [sys.executable, '-m', __name__, str(data_r), str(wake_r)],
            pass_fds=(data_r, wake_r), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
        os.close(data_r)
        os.close(wake_r)
        self.dead = False
        threading.Thread(target=self._replies, args=(self._proc,), daemon=True,
                         name='recorder replies').start()

    @property
    def pid(self) -> Optional[int]:
        return self._proc.pid if self._proc is not None else None

    def send(self, frames: bytes, urgent: bool) -> bool:
        """Write whole frames to the data pipe (waiting while it is full, the process woken);
        False if the process is gone."""
        with self._lock:
            if self._proc is None or self.dead:
                return False
            view, woken = memoryview(frames), False
            try:
                while view:
                    try:
                        view = view[os.write(self._data, view):]
                    except BlockingIOError:
                        if not woken:
                            self._poke()
                            woken = True
                        select.select([], [self._data], [], LOOK)
                        if self._proc.poll() is not None:
                            self.dead = True
                            return False
                if urgent:
                    self._poke()
            except OSError:       # EPIPE: the process is gone
                self.dead = True
                return False
        return True

    def _poke(self) -> None:
        try:
            os.write(self._wake, b'\0')
        except BlockingIOError:
            pass                  # wake-ups it has not read yet: it will look

    def _replies(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None           # a pipe
        for line in proc.stdout:
            try:
                reply = json.loads(line)
                rid = int(reply['recorder'])
            except (ValueError, KeyError, TypeError):
                continue
            self.answer(rid, reply.get('error'), bool(reply.get('final')))
        self.dead = True
        ended = f'the recorder process ended (exit {proc.wait()})'
        for rid in list(self._waiting):
            self.answer(rid, ended, True)

    def _stop(self) -> None:
        if self._proc is None:
            return
        for fd in (self._data, self._wake):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self._proc.wait(timeout=self.REPLY_TIMEOUT)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc = None

    def close(self) -> None:
        """Close the pipes and wait for the process to end (it finishes the files still
        open). Idempotent."""
        with self._lock:
            self._closed = True
            self._stop()


class RemoteRecorder:
    """A run's recording through the recorder process. Recording never raises (the loop
    goes on); :attr:`error` is the first failure known, :meth:`close` reports the end."""

    def __init__(self, process: Recorders, rid: int, path: str) -> None:
        self.path, self.closed = path, False
        self._process, self._rid = process, rid
        self._channels: dict = {}         # topic -> channel id
        self._lost = False
        self._lock = threading.Lock()

    def send(self, kind: int, cid: int, stamp: int, payload: bytes,
             urgent: bool = False) -> None:
        ok = self._process.send(FRAME.pack(kind, self._rid, cid, stamp, len(payload))
                                + payload, urgent)
        self._lost = self._lost or not ok

    def _channel(self, topic: str, type_name: str, qos: str) -> int:
        """The channel id of ``topic``, announced to the process before any message of it
        (under the lock: another thread's message on it waits for the announcement)."""
        cid = self._channels.get(topic)
        if cid is None:
            with self._lock:
                cid = self._channels.get(topic)
                if cid is None:
                    cid = len(self._channels) + 1
                    self.send(CHANNEL, cid, 0, pickle.dumps((topic, type_name, qos)))
                    self._channels[topic] = cid
        return cid

    def record(self, topic: str, type_name: str, qos: str, data: bytes, stamp_ns: int) -> None:
        """One message (CDR bytes) on ``topic``, logged at ``stamp_ns``."""
        if not self.closed:
            self.send(MESSAGE, self._channel(topic, type_name, qos), stamp_ns, bytes(data))

    def record_stream(self, topic: str, type_name: str, qos: str, profile_topic: str,
                      path_id: str, elbow: str, stamp_ns: int) -> None:
        """The joint-state stream of the profile last recorded on ``profile_topic`` (on
        ``path_id``, IK branch ``elbow``), built by the process."""
        if not self.closed:
            cid = self._channel(topic, type_name, qos)
            ref = self._channels.get(profile_topic, 0)
            self.send(STREAM, cid, stamp_ns, pickle.dumps((ref, path_id, elbow)))

    @property
    def error(self) -> Optional[str]:
        if self._lost:
            return 'the recorder process ended during the run'
        return self._process.error(self._rid)

    def close(self, outcome: dict, on_done: Callable[[Optional[str]], None]) -> None:
        """Finish the file; ``on_done(error or None)`` is called (from another thread) once
        it is finished. Returns at once."""
        if self.closed:
            return
        self.closed = True
        self._process.on_final(self._rid, on_done)
        self.send(CLOSE, 0, 0, pickle.dumps(outcome), urgent=True)
        if self._lost:
            self._process.answer(self._rid, self.error, True)


def main() -> int:
    """The process: ``python -m dimopt_ros.recording.process DATA_FD WAKE_FD``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # the node ends it: its pipes
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.nice(10)
    from .service import Service
    data_fd, wake_fd = (int(a) for a in sys.argv[1:3])
    os.set_blocking(data_fd, False)
    replies = os.fdopen(os.dup(sys.stdout.fileno()), 'w', buffering=1)
    sys.stdout = sys.stderr          # nothing else may write to the replies

    def reply(rid: int, error: Optional[str], final: bool) -> None:
        replies.write(json.dumps({'recorder': rid, 'error': error, 'final': final}) + '\n')
    service = Service(reply)
    buf = bytearray()
    ended = False
    while not ended:
        ready, _, _ = select.select([wake_fd], [], [], LOOK)
        if ready:
            try:
                ended = not os.read(wake_fd, 4096)
            except OSError:
                ended = True
        while True:                       # what the pipe holds
            try:
                chunk = os.read(data_fd, PIPE_SIZE)
            except BlockingIOError:
                break
            except OSError as e:
                if e.errno == errno.EINTR:
                    continue
                chunk = b''
            if not chunk:
                ended = True
                break
            buf += chunk
            used = service.frames(buf)
            del buf[:used]
    service.frames(buf)
    service.finish_all()
    return 0


if __name__ == '__main__':
    sys.exit(main())
