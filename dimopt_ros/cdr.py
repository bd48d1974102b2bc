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
    (``what``) if not."""

    def __init__(self, data: bytes, type_name: str) -> None:
        self.data, self.type_name, self.pos = data, type_name, 4
        if len(data) < 4 or data[:2] != ENCAPSULATION_LE[:2]:
            raise CdrError(f'{type_name}: not little-endian plain CDR '
                           f'(encapsulation {bytes(data[:4]).hex() or "missing"})')

    def _take(self, n: int, align: int, what: str) -> int:
        start = self.pos + (-(self.pos - 4) % align)
        if start + n > len(self.data):
            raise CdrError(f'{self.type_name}.{what}: message ends at byte '
                           f'{len(self.data)}, field needs {start + n}')
        self.pos = start + n
        return start

    def u32(self, what: str) -> int:
        return _U32.unpack_from(self.data, self._take(4, 4, what))[0]

    def i32(self, what: str) -> int:
        return _I32.unpack_from(self.data, self._take(4, 4, what))[0]

    def f64(self, what: str) -> float:
        return _F64.unpack_from(self.data, self._take(8, 8, what))[0]

    def boolean(self, what: str) -> bool:
        return self.data[self._take(1, 1, what)] != 0

    def string(self, what: str) -> str:
        n = self.u32(what)
        start = self._take(n, 1, what)
        if n == 0 or self.data[start + n - 1] != 0:
            raise CdrError(f'{self.type_name}.{what}: string not NUL-terminated')
        try:
            return bytes(self.data[start:start + n - 1]).decode('utf-8')
        except UnicodeDecodeError as e:
            raise CdrError(f'{self.type_name}.{what}: not UTF-8 ({e})') from e

    def f64_array(self, n: int, what: str) -> NDArray[np.float64]:
        if n == 0:
            return np.zeros(0)
        return np.frombuffer(self.data, '<f8', n, self._take(8 * n, 8, what))

    def f64_sequence(self, what: str) -> NDArray[np.float64]:
        return self.f64_array(self.u32(what), what)
