"""A ring of shared memory from the optimiser node to its recorder process: a byte stream.

The node's threads write their frames into it themselves, a copy each and no system
call; the process takes what is there when the node wakes it: for a frame that cannot
wait (a recording opened or closed), once a quarter of the ring (:data:`WAKE_EVERY`,
4 MiB) has come since the last wake-up (so that it catches up before the ring is full
and the loop waits for it), when the ring is full; and at the latest every :data:`LOOK`
seconds. It reads through :class:`RingReader`, a raw stream for
:class:`io.BufferedReader`.

Why so few wake-ups: on the 2-vCPU guest this project is measured on, whatever another
process does while the loop runs costs the loop's run: a thread of the optimiser waking
every 4 ms for 10 us made a run 4 ms slower (+10 %), and each millisecond of the
recorder's work about 0.2 ms. So a run shorter than :data:`LOOK`, with less than
:data:`WAKE_EVERY` of frames, is recorded once it is over: its opening and closing wake
the process, nothing in between (a run of the benchmark, 2.5 MB of frames in 50 ms, is
not woken for). A longer run is taken every :data:`LOOK` seconds (or 4 MiB) while it
runs. What a SIGKILL of both processes (or a crash of the machine) can lose is what came
in the last :data:`LOOK` seconds; a SIGKILL of the node alone loses nothing it wrote.

The memory is a memfd (a temporary file elsewhere) that the process inherits. Two
positions count the bytes written and read since the start, each written by one side
only; the data lies at ``position % size``. The node's pipe to the process carries
nothing but wake-ups and its end (:meth:`RingReader.readinto` returns what is left, then
0: the node has ended, even by SIGKILL, and nothing it wrote is lost).

Order: a side's position is stored after its data is copied (writer) or taken (reader),
with a fence between the two: the release and acquire of a lock, which the CPU keeps in
order with the plain loads and stores around them (x86 keeps those in order anyway; a
weakly ordered CPU such as ARM's does not).
"""
from __future__ import annotations

import io
import mmap
import os
import select
import tempfile
import threading
import time
from typing import Callable

SIZE = 16 << 20         # bytes: six runs of the loop (2.5 MB each), or a profile 600 times
WAKE_EVERY = SIZE // 4  # bytes written between two wake-ups of the reader, at most
LOOK = 0.5              # [s] at most between the reader's looks (it keeps up: priority.py)
WAIT = 0.0005           # [s] between the writer's looks while the ring is full
# The positions, through a memoryview of 8-byte items: one aligned load or store each.
# (struct.pack_into zero-fills its field before it packs the value, and '<Q' packs byte
# by byte: the other side could see a position of 0, or one half written, and take
# free space or data that is not there.)
_WRITTEN, _READ = 0, 8          # indices of 8-byte items: on cache lines of their own
_DATA = 128                     # [bytes] where the data begins


def _fence(lock: threading.Lock) -> None:
    """The loads and stores before this call are done before those after it."""
    lock.release()
    lock.acquire()


def _held_lock() -> threading.Lock:
    lock = threading.Lock()
    lock.acquire()
    return lock


def _memory(size: int) -> int:
    """A file descriptor of ``size`` bytes of memory, not inherited (a child process gets
    it through ``pass_fds``)."""
    if hasattr(os, 'memfd_create'):      # close-on-exec: only the recorder gets it
        fd = os.memfd_create('dimopt-recorder', os.MFD_CLOEXEC)
    else:       # pragma: no cover - not Linux
        f = tempfile.TemporaryFile()
        fd = os.dup(f.fileno())
        f.close()
    os.ftruncate(fd, size)
    return fd


class RingWriter:
    """The node's end; thread-safe (a :meth:`write` is never split by another's).
    ``wake()`` wakes the reader: every ``wake_every`` bytes, for an urgent write, and
    for a write that waits for room."""

    def __init__(self, size: int = SIZE, wake: Callable[[], None] = lambda: None,
                 wake_every: int = WAKE_EVERY) -> None:
        self.size, self._wake, self._wake_every = size, wake, wake_every
        self._unannounced = 0     # bytes written since the last wake-up
        self.fd = _memory(_DATA + size)
        self._map = mmap.mmap(self.fd, _DATA + size)
        self._positions = memoryview(self._map)[:_DATA].cast('Q')
        self.lock = threading.Lock()
        self._fence = _held_lock()
        self._written = 0
        self.closed = False

    def write(self, data: bytes, alive: Callable[[], bool], urgent: bool = False) -> bool:
        """Copy ``data`` into the ring; while it is full, wait for the reader (False, with
        what fitted written, if ``alive()`` says it is gone, or once this end is
        closed). ``urgent``: the reader is woken to take it at once."""
        length = len(data)
        with self.lock:
            if self.closed:
                return False
            at = self._written % self.size
            if (at + length <= self.size and
                    length <= self.size - (self._written - self._positions[_READ])):
                self._map[_DATA + at:_DATA + at + length] = data     # most writes: one copy
                self._written += length
            elif not self._write_pieces(memoryview(data).cast('B'), alive):
                return False
            self._publish()
            self._unannounced += length
            if urgent or self._unannounced >= self._wake_every:
                self._unannounced = 0
                self._wake()
        return True

    def _write_pieces(self, view: memoryview, alive: Callable[[], bool]) -> bool:
        """``view`` in pieces: to the ring's end, then from its start, each once there is
        room for it."""
        done, length, size, ring = 0, len(view), self.size, self._map
        woken = False
        while done < length:
            free = size - (self._written - self._positions[_READ])
            if not free:
                self._publish()          # the reader may take what is there
                if not alive():
                    return False
                if not woken:
                    self._unannounced = 0
                    self._wake()
                    woken = True
                time.sleep(WAIT)
                continue
            woken = False
            at = self._written % size
            n = min(free, length - done, size - at)
            ring[_DATA + at:_DATA + at + n] = view[done:done + n]
            done += n
            self._written += n
        return True

    def _publish(self) -> None:
        _fence(self._fence)
        self._positions[_WRITTEN] = self._written

    def close(self) -> None:
        """Once a write in progress is over; later writes return False."""
        with self.lock:
            if not self.closed:
                self.closed = True
                self._positions.release()
                self._map.close()
                os.close(self.fd)


class RingReader(io.RawIOBase):
    """The process's end: reads block until data comes, or the pipe ``wake_fd`` has ended
    and the ring is empty (then 0 bytes: the end)."""

    def __init__(self, fd: int, size: int, wake_fd: int) -> None:
        super().__init__()
        self.size = size
        self._map = mmap.mmap(fd, _DATA + size)
        self._view = memoryview(self._map)
        self._positions = self._view[:_DATA].cast('Q')
        os.close(fd)
        self._wake = wake_fd
        self._fence = _held_lock()
        self._read = 0
        self._ended = False

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        out = memoryview(buffer).cast('B')
        while True:
            ended = self._ended        # before the look: what the node wrote before it
            written = self._positions[_WRITTEN]
            _fence(self._fence)
            if written > self._read:
                break
            if ended:
                return 0
            self._sleep()
        at = self._read % self.size
        n = min(len(out), written - self._read, self.size - at)
        out[:n] = self._view[_DATA + at:_DATA + at + n]
        self._read += n
        _fence(self._fence)
        self._positions[_READ] = self._read
        return n

    def _sleep(self) -> None:
        """Until a wake-up on the pipe, its end, or LOOK seconds."""
        ready, _, _ = select.select([self._wake], [], [], LOOK)
        if ready:
            try:
                woken = os.read(self._wake, 4096)
            except OSError:
                woken = b''
            if not woken:
                self._ended = True

    def close(self) -> None:
        if not self.closed:
            self._positions.release()
            self._view.release()
            self._map.close()
        super().close()
