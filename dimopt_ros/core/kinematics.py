"""Closed-form inverse kinematics of the 3R arm, vectorised over designs and samples.

Conventions (see :mod:`dimopt_ros.core.arm`): with r = sqrt(x^2 + y^2) and z' = z - a1,
    r  = a2 cos(theta2) + a3 cos(theta2 + theta3)
    z' = a2 sin(theta2) + a3 sin(theta2 + theta3),   theta1 = atan2(y, x).
Elbow 'up' takes theta3 <= 0 (the elbow above the shoulder-wrist line), 'down' theta3 >= 0.
Joint rates follow from the planar Jacobian J (det = a2 a3 sin theta3) and its derivative:
    qd = J^-1 [rd, zd],   qdd = J^-1 ([rdd, zdd] - Jdot qd).
Link lengths may be floats, arrays of shape (D, 1) (D designs) or duals; path arrays have
N samples; every result component has shape (D, N) (or broadcasts to it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from . import ad
from .errors import PathThroughAxisError, UnreachableError
from .trajectory import Path

AXIS_TOLERANCE = 1e-9        # [m] closer than this to z0, theta1 is undefined
MIN_MARGIN = 1e-9            # fraction of reach always kept from the singularities


@dataclass(frozen=True)
class JointMotion:
    """Joint angles [rad], rates [rad/s] and accelerations [rad/s^2]: 3-tuples of
    components, each (D, N) arrays or duals."""

    q: tuple
    qd: tuple
    qdd: tuple
    trig: Optional[tuple] = None     # (cos q2, sin q2, cos q23, sin q23) when known


@dataclass(frozen=True)
class PathGeometry:
    """Per-sample quantities that do not depend on the design: r, theta1 and their rates."""

    r: NDArray[np.float64]
    rd: NDArray[np.float64]
    rdd: NDArray[np.float64]
    q1: NDArray[np.float64]
    q1d: NDArray[np.float64]
    q1dd: NDArray[np.float64]


def path_geometry(path: Path) -> PathGeometry:
    """Cylindrical coordinates of the path about z0 (computed once per path); raise if a
    sample is on the axis."""
    if 'geometry' not in path.cache:
        path.cache['geometry'] = _path_geometry(path)
    return path.cache['geometry']


def _path_geometry(path: Path) -> PathGeometry:
    x, y = path.positions[:, 0], path.positions[:, 1]
    xd, yd = path.velocities[:, 0], path.velocities[:, 1]
    xdd, ydd = path.accelerations[:, 0], path.accelerations[:, 1]
    r = np.hypot(x, y)
    scale = max(1.0, float(np.max(np.abs(path.positions))))
    bad = np.flatnonzero(r <= AXIS_TOLERANCE * scale)
    if bad.size:
        k = int(bad[0])
        raise PathThroughAxisError(k, float(path.times[k]), float(r[k]))
    rd = (x * xd + y * yd) / r
    q1d = (x * yd - y * xd) / (r * r)
    rdd = (xd * xd + yd * yd + x * xdd + y * ydd) / r - rd * rd / r
    q1dd = (x * ydd - y * xdd) / (r * r) - 2.0 * rd * q1d / r
    return PathGeometry(r, rd, rdd, np.arctan2(y, x), q1d, q1dd)


def reach_violations(path: Path, links: NDArray[np.float64], margin: float):
    """Check every sample against the reach limits for D designs ``links`` (D x 3).

    Returns ``(feasible (D,), first_violation)`` where ``first_violation[i]`` is None or
    ``(kind, sample, distance, limit)`` for design i. A sample is infeasible when its
    distance from joint 2 exceeds ``(1 - m)(a2 + a3)`` ('too close to fully stretched' or
    out of reach) or falls below ``|a2 - a3| + m (a2 + a3)`` ('too close to fully folded').
    """
    m = max(float(margin), MIN_MARGIN)
    links = np.atleast_2d(links)
    a1, a2, a3 = links[:, 0:1], links[:, 1:2], links[:, 2:3]
    x, y, z = path.positions.T
    dist = np.sqrt(x * x + y * y + (z - a1) ** 2)                       # (D, N)
    far = (1.0 - m) * (a2 + a3)
    near = np.abs(a2 - a3) + m * (a2 + a3)
    over = dist > far
    under = dist < near
    feasible = ~(over.any(axis=1) | under.any(axis=1))
    first = []
    for i in np.flatnonzero(~feasible):
        k_over = np.flatnonzero(over[i])
        k_under = np.flatnonzero(under[i])
        if k_over.size and (not k_under.size or k_over[0] <= k_under[0]):
            k = int(k_over[0])
            stretch = a2[i, 0] + a3[i, 0]
            kind = 'out of reach' if dist[i, k] > stretch else 'too close to fully stretched'
            first.append((i, (kind, k, float(dist[i, k]), float(far[i, 0]))))
        else:
            k = int(k_under[0])
            fold = abs(a2[i, 0] - a3[i, 0])
            kind = 'inside the inner reach limit' if dist[i, k] < fold else \
                'too close to fully folded'
            first.append((i, (kind, k, float(dist[i, k]), float(near[i, 0]))))
    details = [None] * links.shape[0]
    for i, info in first:
        details[i] = info
    return feasible, details


def raise_unreachable(path: Path, detail) -> None:
    """Raise the typed error for one ``reach_violations`` detail."""
    kind, k, distance, limit = detail
    raise UnreachableError(kind, k, float(path.times[k]), distance, limit)


def inverse_kinematics(geo: PathGeometry, z, zd, zdd, a1, a2, a3, elbow: str) -> JointMotion:
    """Joint motion for the path (``geo`` and the z columns) and links ``a1, a2, a3``.

    Assumes every sample is reachable (see :func:`reach_violations`); values of designs
    that are not are clipped to stay finite and must be discarded by the caller.
    """
    zp = z - a1
    r = geo.r
    c3 = (r * r + zp * zp - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
    c3v = np.clip(ad.value(c3), -1.0 + 1e-15, 1.0 - 1e-15)
    if isinstance(c3, ad.Dual):
        c3 = ad.Dual(c3v, c3.d)
    else:
        c3 = c3v
    s3 = ad.sqrt(1.0 - c3 * c3)
    if elbow == 'up':
        s3 = -s3
    q3 = ad.arctan2(s3, c3)
    q2 = ad.arctan2(zp, r) - ad.arctan2(a3 * s3, a2 + a3 * c3)
    c2, s2 = ad.cos(q2), ad.sin(q2)
    c23, s23 = ad.cos(q2 + q3), ad.sin(q2 + q3)
    j11 = -a2 * s2 - a3 * s23
    j12 = -a3 * s23
    j21 = a2 * c2 + a3 * c23
    j22 = a3 * c23
    inv_det = 1.0 / (a2 * a3 * s3)
    rd, rdd = geo.rd, geo.rdd
    q2d = (j22 * rd - j12 * zd) * inv_det
    q3d = (j11 * zd - j21 * rd) * inv_det
    w23 = q2d + q3d
    br = rdd + a2 * c2 * q2d * q2d + a3 * c23 * w23 * w23
    bz = zdd + a2 * s2 * q2d * q2d + a3 * s23 * w23 * w23
    q2dd = (j22 * br - j12 * bz) * inv_det
    q3dd = (j11 * bz - j21 * br) * inv_det
    shape = np.broadcast_shapes(np.shape(ad.value(q2)), geo.q1.shape)
    q1 = np.broadcast_to(geo.q1, shape)
    return JointMotion((q1, q2, q3),
                       (np.broadcast_to(geo.q1d, shape), q2d, q3d),
                       (np.broadcast_to(geo.q1dd, shape), q2dd, q3dd), (c2, s2, c23, s23))


def forward_kinematics(q: NDArray[np.float64], links) -> NDArray[np.float64]:
    """End-point positions [m] (..., 3) for joint angles ``q`` (..., 3) and links a1..a3."""
    a1, a2, a3 = links
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    rho = a2 * np.cos(q2) + a3 * np.cos(q2 + q3)
    return np.stack([rho * np.cos(q1), rho * np.sin(q1),
                     a1 + a2 * np.sin(q2) + a3 * np.sin(q2 + q3)], axis=-1)
