"""Plain CDR (XCDR1, little endian), the encoding ROS 2's DDS layers put on the wire, read
and written field by field with numpy for the loop's high-rate messages.

rclpy's generic path (a Python message object, converted field by field to C, then
serialised) costs 30-60 us a message each way, more than evaluating the design; the loop
sends one candidate and one torque profile per design. Layout rules: a 4-byte
encapsulation header (``00 01 00 00``), then each primitive aligned to its size counted
from the end of that header; a string is a uint32 length (including its NUL), the bytes
and the NUL; a sequence is a uint32 count, then its elements (aligned only if there are
any); a fixed array is its elements. Message layouts (field order) are in
:mod:`dimopt_ros.conversions`, next to their message types.
"""
from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from .core.errors import DimoptError

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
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

    def f64_array(self, values) -> None:
        """A fixed-size float64 array (its size is the type's, not on the wire)."""
        a = np.ascontiguousarray(values, dtype='<f8')
        if a.size:
            self._align(8)
            self.buf += a.tobytes()

    def f64_sequence(self, values) -> None:
        a = np.ascontiguousarray(values, dtype='<f8')
        self.u32(a.size)
        if a.size:
            self._align(8)
            self.buf += a.tobytes()

    def bytes(self) -> bytes:
        return bytes(self.buf)


class CdrReader:
    """Reads fields in order; every read checks the bytes are there and names the field
    (``what``) if not. (Each read is one method call: the loop reads two messages per
    design evaluated.)"""

    def __init__(self, data: bytes, type_name: str) -> None:
        self.data, self.type_name, self.pos, self.end = data, type_name, 4, len(data)
        if len(data) < 4 or data[:2] != ENCAPSULATION_LE[:2]:
            raise CdrError(f'{type_name}: not little-endian plain CDR '
                           f'(encapsulation {bytes(data[:4]).hex() or "missing"})')

    def _short(self, what: str, need: int) -> CdrError:
        return CdrError(f'{self.type_name}.{what}: message ends at byte {self.end}, '
                        f'field needs {need}')

    def u32(self, what: str) -> int:
        start = self.pos + (-self.pos & 3)        # 4-aligned: the origin, 4, is too
        if start + 4 > self.end:
            raise self._short(what, start + 4)
        self.pos = start + 4
        return _U32.unpack_from(self.data, start)[0]

    def i32(self, what: str) -> int:
        start = self.pos + (-self.pos & 3)
        if start + 4 > self.end:
            raise self._short(what, start + 4)
        self.pos = start + 4
        return _I32.unpack_from(self.data, start)[0]

    def f64(self, what: str) -> float:
        start = self.pos + (-(self.pos - 4) & 7)
        if start + 8 > self.end:
            raise self._short(what, start + 8)
        self.pos = start + 8
        return _F64.unpack_from(self.data, start)[0]

    def boolean(self, what: str) -> bool:
        if self.pos + 1 > self.end:
            raise self._short(what, self.pos + 1)
        self.pos += 1
        return self.data[self.pos - 1] != 0

    def string(self, what: str) -> str:
        n = self.u32(what)
        start, stop = self.pos, self.pos + n
        if stop > self.end:
            raise self._short(what, stop)
        if n == 0 or self.data[stop - 1] != 0:
            raise CdrError(f'{self.type_name}.{what}: string not NUL-terminated')
        self.pos = stop
        try:
            return str(self.data[start:stop - 1], 'utf-8')
        except UnicodeDecodeError as e:
            raise CdrError(f'{self.type_name}.{what}: not UTF-8 ({e})') from e

    def f64_array(self, n: int, what: str) -> NDArray[np.float64]:
        if n == 0:
            return np.zeros(0)
        start = self.pos + (-(self.pos - 4) & 7)
        if start + 8 * n > self.end:
            raise self._short(what, start + 8 * n)
        self.pos = start + 8 * n
        return np.frombuffer(self.data, '<f8', n, start)

    def f64_sequence(self, what: str) -> NDArray[np.float64]:
        return self.f64_array(self.u32(what), what)


class MarkingReader(CdrReader):
    """A CdrReader that notes where each primitive it reads lies: ``marks[what] =
    (start, stop)`` byte offsets (for a sequence: its elements, the count being part of
    the layout; for a string: its length)."""

    def __init__(self, data: bytes, type_name: str) -> None:
        super().__init__(data, type_name)
        self.marks: dict = {}

    def u32(self, what: str) -> int:
        value = super().u32(what)
        self.marks[what] = (self.pos - 4, self.pos)
        return value

    def i32(self, what: str) -> int:
        value = super().i32(what)
        self.marks[what] = (self.pos - 4, self.pos)
        return value

    def f64(self, what: str) -> float:
        value = super().f64(what)
        self.marks[what] = (self.pos - 8, self.pos)
        return value

    def f64_array(self, n: int, what: str) -> NDArray[np.float64]:
        value = super().f64_array(n, what)
        self.marks[what] = (self.pos - 8 * n, self.pos)
        return value


class CdrLayout:
    """Where the value fields of one message lie, from a :class:`MarkingReader` that read
    all of it. A message of the same size whose bytes outside those fields equal this
    one's (strings, sequence counts, flags, padding) has every field at the same place,
    so its values can be read there directly, or for many messages at once."""

    def __init__(self, reader: MarkingReader, values: tuple, message=None) -> None:
        """``values``: the names of the value fields (as the reader marked them);
        ``message``: what was read (the type's object), kept as :attr:`message`."""
        self.data, self.size, self.message = bytes(reader.data), reader.end, message
        self.at = {v: reader.marks[v] for v in values}      # value field -> (start, stop)
        fixed, pos = [], 0
        for start, stop in sorted(self.at.values()):
            if start > pos:
                fixed.append((pos, start))
            pos = max(pos, stop)
        if pos < self.size:
            fixed.append((pos, self.size))
        self.fixed = tuple(fixed)

    def matches(self, data: bytes) -> bool:
        mine = self.data
        return len(data) == self.size and all(data[a:b] == mine[a:b] for a, b in self.fixed)

    def rows(self, messages: list) -> NDArray[np.uint8]:
        """Messages of this layout, one row of bytes each (read-only)."""
        return np.frombuffer(b''.join(messages), dtype=np.uint8).reshape(
            len(messages), self.size)

    def column(self, rows: NDArray[np.uint8], field: str) -> NDArray[np.float64]:
        """Field ``field`` (float64 values) of every row: (rows, values), a view."""
        start, stop = self.at[field]
        return rows[:, start:stop].view('<f8') if stop > start else \
            np.zeros((rows.shape[0], 0))


class LayoutCache:
    """The few layouts last seen of one message type (several senders each have theirs);
    ``find`` the one that fits a message, or None."""

    def __init__(self, size: int = 8) -> None:
        self._layouts: tuple = ()
        self._size = size

    def find(self, data: bytes):
        for layout in self._layouts:
            if layout.matches(data):
                return layout
        return None

    def add(self, layout: CdrLayout) -> CdrLayout:
        self._layouts = (layout,) + self._layouts[:self._size - 1]   # one assignment
        return layout
