"""Plain CDR (XCDR1, little endian), the encoding ROS 2's DDS layers put on the wire, read
and written field by field for the loop's high-rate messages (candidates, torque
profiles, joint states).

Why not rclpy's serialisation: it goes through a Python message object, converted field
by field to C, 30-60 us a message each way, more than evaluating a design
(``bench/bench_graph.py`` prints the ablation). Layout rules: a 4-byte encapsulation
header (``00 01 00 00``), then each primitive aligned to its size counted from the end of
that header; a string is a uint32 length (including its NUL), the bytes and the NUL; a
sequence is a uint32 count, then its elements; a fixed array is its elements.

Reading is bounded: every length is checked against the bytes that are there (a count
cannot make the reader allocate more than the message holds) and strings against
``max_string``.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.errors import DimoptError

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
MAX_STRING = 4096           # bytes: no string of the loop's messages is longer
_U32 = struct.Struct('<I')
_I32 = struct.Struct('<i')
_F64 = struct.Struct('<d')


class CdrError(DimoptError):
    """Bytes that are not the expected message in little-endian plain CDR."""


class CdrWriter:
    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION_LE)

    def _align(self, n: int) -> None:
        self.buf += bytes(-(len(self.buf) - 4) % n)

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += _U32.pack(value)

    def i32(self, value: int) -> None:
        self._align(4)
        self.buf += _I32.pack(value)

    def f64(self, value: float) -> None:
        self._align(8)
        self.buf += _F64.pack(value)

    def boolean(self, value: bool) -> None:
        self.buf.append(1 if value else 0)

    def string(self, text: str) -> None:
        data = text.encode('utf-8')
        self.u32(len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def f64_array(self, values: ArrayLike, sized: bool = False) -> None:
        """A fixed-size float64 array (its size is the type's, not on the wire), or with
        ``sized`` a sequence (its size first)."""
        a = np.ascontiguousarray(values, dtype='<f8')
        if sized:
            self.u32(a.size)
        if a.size:
            self._align(8)
            self.buf += a.tobytes()

    def f64_sequence(self, values: ArrayLike) -> None:
        self.f64_array(values, sized=True)

    def u32_sequence(self, values: ArrayLike) -> None:
        a = np.ascontiguousarray(values, dtype='<u4')
        self.u32(a.size)
        self.buf += a.tobytes()

    def bool_sequence(self, values: ArrayLike) -> None:
        a = np.ascontiguousarray(values, dtype=bool)
        self.u32(a.size)
        self.buf += a.astype(np.uint8).tobytes()

    def string_sequence(self, texts: Sequence[str]) -> None:
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def header(self, stamp_ns: int = 0, frame_id: str = '') -> None:
        """A std_msgs/Header."""
        self.i32(stamp_ns // 10 ** 9)
        self.u32(stamp_ns % 10 ** 9)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


class CdrReader:
    """Reads fields in order; every read checks that the bytes are there and names the
    field (``what``) if not."""

    def __init__(self, data: bytes, type_name: str, max_string: int = MAX_STRING) -> None:
        self.data, self.type_name, self.pos, self.end = data, type_name, 4, len(data)
        self.max_string = max_string
        if len(data) < 4 or bytes(data[:2]) != ENCAPSULATION_LE[:2]:
            raise CdrError(f'{type_name}: not little-endian plain CDR '
                           f'(encapsulation {bytes(data[:4]).hex() or "missing"})')

    def _short(self, what: str, need: int) -> CdrError:
        return CdrError(f'{self.type_name}.{what}: message ends at byte {self.end}, '
                        f'field needs {need}')

    def _take(self, what: str, size: int) -> int:
        """The offset of the next ``size``-byte field (aligned to its size from the origin,
        4 bytes in: after the encapsulation), checked to be there; moves past it."""
        start = self.pos + (-(self.pos - 4) & (size - 1))
        if start + size > self.end:
            raise self._short(what, start + size)
        self.pos = start + size
        return start

    def u32(self, what: str) -> int:
        value: int = _U32.unpack_from(self.data, self._take(what, 4))[0]
        return value

    def i32(self, what: str) -> int:
        value: int = _I32.unpack_from(self.data, self._take(what, 4))[0]
        return value

    def f64(self, what: str) -> float:
        value: float = _F64.unpack_from(self.data, self._take(what, 8))[0]
        return value

    def boolean(self, what: str) -> bool:
        if self.pos + 1 > self.end:
            raise self._short(what, self.pos + 1)
        self.pos += 1
        return self.data[self.pos - 1] != 0

    def string(self, what: str) -> str:
        n = self.u32(what)
        if n > self.max_string + 1:
            raise CdrError(f'{self.type_name}.{what}: a string of {n - 1} bytes, more than '
                           f'{self.max_string}')
        start, stop = self.pos, self.pos + n
        if stop > self.end:
            raise self._short(what, stop)
        if n == 0 or self.data[stop - 1] != 0:
            raise CdrError(f'{self.type_name}.{what}: string not NUL-terminated')
        self.pos = stop
        try:
            text = str(self.data[start:stop - 1], 'utf-8')
        except UnicodeDecodeError as e:
            raise CdrError(f'{self.type_name}.{what}: not UTF-8 ({e})') from e
        if '\x00' in text:
            raise CdrError(f'{self.type_name}.{what}: a NUL inside the string')
        return text

    def f64_array(self, n: int, what: str) -> NDArray[np.float64]:
        """``n`` float64 values, a read-only view of the message's bytes."""
        if n == 0:
            return np.zeros(0)
        start = self.pos + (-(self.pos - 4) & 7)
        if start + 8 * n > self.end:
            raise self._short(what, start + 8 * n)
        self.pos = start + 8 * n
        return np.frombuffer(self.data, '<f8', n, start)

    def f64_sequence(self, what: str) -> NDArray[np.float64]:
        return self.f64_array(self.u32(what), what)

    def u32_sequence(self, what: str) -> NDArray[np.uint32]:
        n = self.u32(what)
        start = self.pos
        if start + 4 * n > self.end:
            raise self._short(what, start + 4 * n)
        self.pos = start + 4 * n
        return np.frombuffer(self.data, '<u4', n, start)

    def bool_sequence(self, what: str) -> NDArray[np.bool_]:
        n = self.u32(what)
        start = self.pos
        if start + n > self.end:
            raise self._short(what, start + n)
        self.pos = start + n
        out: NDArray[np.bool_] = np.frombuffer(self.data, np.uint8, n, start) != 0
        return out

    def string_sequence(self, what: str) -> list[str]:
        n = self.u32(what)
        if n > self.end - self.pos:        # each string takes 5 bytes at least
            raise self._short(what, self.pos + 5 * n)
        return [self.string(f'{what}[{i}]') for i in range(n)]

    def header(self) -> tuple[int, str]:
        """A std_msgs/Header: ``(stamp [ns], frame id)``."""
        stamp = self.i32('header.stamp.sec') * 10 ** 9 + self.u32('header.stamp.nanosec')
        return stamp, self.string('header.frame_id')

    def done(self) -> None:
        """Only padding may follow the last field (rmw pads a buffer to 4 or 8 bytes)."""
        if self.end - self.pos > 8:
            raise CdrError(f'{self.type_name}: {self.end - self.pos} bytes after the last '
                           'field')
