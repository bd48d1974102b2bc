"""3-vectors as tuples of components, so that each component may be a float, an array
(one value per design and sample) or a :class:`~dimopt_ros.core.ad.Dual`.

Components that are the exact integers 0 or 1 are structural: the operations below skip
the work they would cost, so a vector written in a well-chosen frame (most components 0)
costs only what its non-zero components need.
"""
from __future__ import annotations


def _zero(x) -> bool:
    return type(x) is int and x == 0


def _one(x) -> bool:
    return type(x) is int and x == 1


def mul(a, b):
    if _zero(a) or _zero(b):
        return 0
    if _one(a):
        return b
    if _one(b):
        return a
    return a * b


def plus(a, b):
    if _zero(a):
        return b
    if _zero(b):
        return a
    return a + b


def minus(a, b):
    if _zero(b):
        return a
    if _zero(a):
        return -b
    return a - b


def add(*vs):
    out = vs[0]
    for v in vs[1:]:
        out = (plus(out[0], v[0]), plus(out[1], v[1]), plus(out[2], v[2]))
    return out


def sub(a, b):
    return (minus(a[0], b[0]), minus(a[1], b[1]), minus(a[2], b[2]))


def scale(k, a):
    return (mul(k, a[0]), mul(k, a[1]), mul(k, a[2]))


def dot(a, b):
    return plus(plus(mul(a[0], b[0]), mul(a[1], b[1])), mul(a[2], b[2]))


def cross(a, b):
    return (minus(mul(a[1], b[2]), mul(a[2], b[1])),
            minus(mul(a[2], b[0]), mul(a[0], b[2])),
            minus(mul(a[0], b[1]), mul(a[1], b[0])))
