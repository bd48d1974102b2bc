"""3-vectors as tuples of components, so that each component may be a float, an array
(one value per design and sample) or a :class:`~dimopt_ros.core.ad.Dual`."""
from __future__ import annotations


def add(*vs):
    return tuple(sum(c) for c in zip(*vs))


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(k, a):
    return (k * a[0], k * a[1], k * a[2])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0])
