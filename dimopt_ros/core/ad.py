"""Forward-mode automatic differentiation over numpy arrays (dual numbers).

A :class:`Dual` holds a value array ``v`` and its derivatives ``d`` with respect to P
parameters, stored on a trailing axis: ``d.shape == v.shape + (P,)``. Arithmetic
broadcasts like numpy, so the vectorised kinematics and dynamics run unchanged on floats,
arrays or duals; the derivatives are exact (chain rule), not finite differences.
The functions below (``sin``, ``sqrt`` ...) accept any of those.
"""
from __future__ import annotations

import numpy as np


class Dual:
    """A value and its exact derivatives with respect to P parameters."""

    __slots__ = ('v', 'd')
    __array_priority__ = 1000

    def __init__(self, v, d) -> None:
        self.v = v if type(v) is np.ndarray else np.asarray(v, dtype=float)
        self.d = d if type(d) is np.ndarray else np.asarray(d, dtype=float)

    @classmethod
    def variable(cls, v, index: int, count: int) -> 'Dual':
        """The parameter number ``index`` of ``count``, with value ``v``."""
        v = np.asarray(v, dtype=float)
        d = np.zeros(v.shape + (count,))
        d[..., index] = 1.0
        return cls(v, d)

    def __neg__(self) -> 'Dual':
        return _dual(-self.v, -self.d)

    def __add__(self, other) -> 'Dual':
        if type(other) is Dual:
            return _dual(self.v + other.v, self.d + other.d)
        v = self.v + other
        if v.shape == self.v.shape:
            return _dual(v, self.d)
        return _dual(v, np.broadcast_to(self.d, v.shape + self.d.shape[-1:]))

    __radd__ = __add__

    def __sub__(self, other) -> 'Dual':
        if type(other) is Dual:
            return _dual(self.v - other.v, self.d - other.d)
        return self + (-other)

    def __rsub__(self, other) -> 'Dual':
        return (-self) + other

    def __mul__(self, other) -> 'Dual':
        if type(other) is Dual:
            return _dual(self.v * other.v,
                         self.d * other.v[..., None] + self.v[..., None] * other.d)
        if type(other) is float or type(other) is int:
            return _dual(self.v * other, self.d * other)
        o = np.asarray(other)
        return _dual(self.v * o, self.d * o[..., None])

    __rmul__ = __mul__

    def __truediv__(self, other) -> 'Dual':
        if type(other) is Dual:
            inv = 1.0 / other.v
            v = self.v * inv
            return _dual(v, (self.d - v[..., None] * other.d) * inv[..., None])
        o = np.asarray(other)
        return _dual(self.v / o, self.d / o[..., None])

    def __rtruediv__(self, other) -> 'Dual':
        inv = 1.0 / self.v
        v = np.asarray(other) * inv
        return _dual(v, -self.d * (v * inv)[..., None])


def _dual(v, d) -> Dual:
    """A dual from arrays already of the right types (no checks: internal use)."""
    out = Dual.__new__(Dual)
    out.v = v
    out.d = d
    return out


def value(x):
    """The value part of ``x`` (``x`` itself if it is not a dual)."""
    return x.v if isinstance(x, Dual) else x


def _unary(x, f, df):
    if isinstance(x, Dual):
        return _dual(f(x.v), x.d * df(x.v)[..., None])
    return f(x)


def sin(x):
    return _unary(x, np.sin, np.cos)


def cos(x):
    return _unary(x, np.cos, lambda v: -np.sin(v))


def sqrt(x):
    if isinstance(x, Dual):
        r = np.sqrt(x.v)
        return _dual(r, x.d * (0.5 / r)[..., None])
    return np.sqrt(x)


def arctan2(y, x):
    """atan2 with derivative (x dy - y dx) / (x^2 + y^2)."""
    if not isinstance(y, Dual) and not isinstance(x, Dual):
        return np.arctan2(y, x)
    yv, xv = value(y), value(x)
    out = np.arctan2(yv, xv)
    r2 = xv * xv + yv * yv
    d = 0.0
    if isinstance(y, Dual):
        d = d + y.d * (xv / r2)[..., None]
    if isinstance(x, Dual):
        d = d - x.d * (yv / r2)[..., None]
    return Dual(out, np.broadcast_to(d, out.shape + np.shape(d)[-1:]))
