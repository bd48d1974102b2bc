"""Closed-form inverse kinematics of the 3R arm, vectorised over designs and samples.

Conventions (see :mod:`dimopt_ros.core.arm`): with r = sqrt(x^2 + y^2) and z' = z - a1,
    r  = a2 cos(theta2) + a3 cos(theta2 + theta3)
    z' = a2 sin(theta2) + a3 sin(theta2 + theta3),   theta1 = atan2(y, x).
Elbow 'up' takes theta3 <= 0 (the elbow above the shoulder-wrist line), 'down' theta3 >= 0.

Everything the dynamics needs is algebraic (no trigonometric function, so the exact
derivatives with respect to the link lengths are cheap): with rho^2 = r^2 + z'^2,
    cos theta3 = (rho^2 - a2^2 - a3^2) / (2 a2 a3),   sin theta3 = -+sqrt(1 - cos^2),
    (cos theta2, sin theta2) = (r k_x + z' k_y, z' k_x - r k_y) / rho^2
with k = (a2 + a3 cos theta3, a3 sin theta3), and theta23 = theta2 + theta3. The absolute
rates of the links' elevations, b2 = theta2' and b3 = theta23', follow from the end
point's planar velocity v = (r', z') and acceleration (r'', z'') projected on the links'
directions u2 = (cos theta2, sin theta2) and u3 = (cos theta23, sin theta23), with
c3, s3 = cos, sin theta3:
    b2 = v.u3 / (a2 s3),   b3 = -v.u2 / (a3 s3),
    b2' = (acc.u3 + a2 c3 b2^2 + a3 b3^2) / (a2 s3),
    b3' = -(acc.u2 + a2 b2^2 + a3 c3 b3^2) / (a3 s3)
(differentiate (r, z') = a2 u2 + a3 u3 twice and take the dot products with u3 and u2),
and theta3' = b3 - b2. Link lengths may be floats, arrays of shape (D, 1) (D designs) or
the complex duals of :mod:`dimopt_ros.core.ad`; path arrays have N rows; every result
component has shape (D, N) (or broadcasts to it). Nothing divides by a time interval, so
a knot's two rows (same instant) are two ordinary rows.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import ad
from .errors import PathThroughAxisError, UnreachableError
from .trajectory import Path

Floats = NDArray[np.float64]      # a per-row array of the path
AXIS_TOLERANCE = 1e-9        # [m] closer than this to z0, theta1 is undefined
MIN_MARGIN = 1e-9            # fraction of reach always kept from the singularities
# why a design cannot follow the path: (kind, row, distance [m], limit [m])
Violation = tuple[str, int, float, float]


@dataclass(frozen=True)
class JointMotion:
    """Joint angles [rad], rates [rad/s] and accelerations [rad/s^2]: 3-tuples of
    components, each a (D, N) array or one that broadcasts to it (joint 1's are the
    path's (N,)), real or complex (:mod:`dimopt_ros.core.ad`). ``planar`` holds, when
    known, what the dynamics needs of links 2 and 3: (cos theta2, sin theta2,
    cos theta23, sin theta23, cos theta3, sin theta3, b3, b3') with theta23 = theta2 +
    theta3 and b3 = theta23' its rate."""

    q: tuple[ad.Batch, ad.Batch, ad.Batch]
    qd: tuple[ad.Batch, ad.Batch, ad.Batch]
    qdd: tuple[ad.Batch, ad.Batch, ad.Batch]
    planar: Optional[tuple[ad.Batch, ...]] = None


@dataclass(frozen=True)
class PathGeometry:
    """Per-row quantities that do not depend on the design: r, theta1 and their rates
    (cylindrical coordinates about z0), and z, z', z'' as contiguous arrays (real, or
    complex with zero derivatives from :func:`dual_geometry`)."""

    r: ad.Batch
    rd: ad.Batch
    rdd: ad.Batch
    q1: ad.Batch
    q1d: ad.Batch
    q1dd: ad.Batch
    z: ad.Batch
    zd: ad.Batch
    zdd: ad.Batch
    r2: ad.Batch


def path_geometry(path: Path) -> PathGeometry:
    """Cylindrical coordinates of the path about z0 (computed once per path); raise if a
    sample is on the axis."""
    if 'geometry' not in path.cache:
        path.cache['geometry'] = _path_geometry(path)
    geo: PathGeometry = path.cache['geometry']
    return geo


def dual_geometry(path: Path) -> PathGeometry:
    """:func:`path_geometry` as complex arrays (zero derivatives), for the derivative
    pass of :mod:`dimopt_ros.core.ad` (complex with complex is faster than mixed)."""
    if 'geometry_dual' not in path.cache:
        geo = path_geometry(path)
        path.cache['geometry_dual'] = PathGeometry(
            *(np.asarray(getattr(geo, f.name), dtype=complex) for f in fields(geo)))
    dual: PathGeometry = path.cache['geometry_dual']
    return dual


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
    z, zd, zdd = (np.ascontiguousarray(a[:, 2]) for a in
                  (path.positions, path.velocities, path.accelerations))
    return PathGeometry(r, rd, rdd, np.arctan2(y, x), q1d, q1dd, z, zd, zdd, r * r)


def reach_violations(path: Path, links: NDArray[np.float64], margin: float
                     ) -> tuple[NDArray[np.bool_], list[Optional[Violation]]]:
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
    first: list[tuple[np.intp, Violation]] = []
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
    details: list[Optional[Violation]] = [None] * links.shape[0]
    for i, info in first:
        details[i] = info
    return feasible, details


def raise_unreachable(path: Path, detail: Violation) -> None:
    """Raise the typed error for one ``reach_violations`` detail."""
    kind, k, distance, limit = detail
    raise UnreachableError(kind, k, float(path.times[k]), distance, limit)


def inverse_kinematics(geo: PathGeometry, z: ad.Batch, zd: ad.Batch, zdd: ad.Batch,
                       a1: ad.Batch, a2: ad.Batch, a3: ad.Batch, elbow: str) -> JointMotion:
    """Joint motion for the path (``geo`` and the z columns) and links ``a1, a2, a3``.

    Real link lengths give values; complex ones (:func:`dimopt_ros.core.ad.seed`, with
    ``geo`` from :func:`dual_geometry`) values and exact derivatives. Assumes every row
    is reachable (see :func:`reach_violations`); values of designs that are not are
    clipped to stay finite and must be discarded by the caller.
    """
    zp = z - a1
    r = geo.r
    rho2 = geo.r2 + zp * zp
    c3 = ad.clip((rho2 - (a2 * a2 + a3 * a3)) * (0.5 / (a2 * a3)), -1.0 + 1e-15, 1.0 - 1e-15)
    s3 = ad.sqrt(1.0 - c3 * c3, sign=-1.0 if elbow == 'up' else 1.0)
    kx = a2 + a3 * c3
    ky = a3 * s3
    inv_rho2 = 1.0 / rho2
    c2 = (r * kx + zp * ky) * inv_rho2
    s2 = (zp * kx - r * ky) * inv_rho2
    c23 = c2 * c3 - s2 * s3
    s23 = s2 * c3 + c2 * s3
    inv2 = 1.0 / (a2 * s3)
    minus_inv3 = inv2 * (-a2 / a3)          # -1 / (a3 s3)
    rd, rdd = geo.rd, geo.rdd
    b2 = (c23 * rd + s23 * zd) * inv2
    b3 = (c2 * rd + s2 * zd) * minus_inv3
    bb2, bb3 = b2 * b2, b3 * b3
    B2 = (c23 * rdd + s23 * zdd + a2 * c3 * bb2 + a3 * bb3) * inv2
    B3 = (c2 * rdd + s2 * zdd + a2 * bb2 + a3 * c3 * bb3) * minus_inv3
    # the angles (values only): theta2 as the difference of the directions of the end
    # point and of k, continuous along the path (k_y keeps its sign on a branch)
    q3 = np.arctan2(ad.primal(s3), ad.primal(c3))
    q2 = np.arctan2(ad.primal(zp), ad.primal(r)) - np.arctan2(ad.primal(ky), ad.primal(kx))
    return JointMotion((ad.primal(geo.q1), q2, q3), (geo.q1d, b2, b3 - b2),
                       (geo.q1dd, B2, B3 - B2),
                       (c2, s2, c23, s23, c3, s3, b3, B3))


def forward_kinematics(q: NDArray[np.float64],
                       links: Union[Sequence[float], NDArray[np.float64]]) -> NDArray[np.float64]:
    """End-point positions [m] (..., 3) for joint angles ``q`` (..., 3) and links a1..a3."""
    a1, a2, a3 = links
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    rho = a2 * np.cos(q2) + a3 * np.cos(q2 + q3)
    return np.stack([rho * np.cos(q1), rho * np.sin(q1),
                     a1 + a2 * np.sin(q2) + a3 * np.sin(q2 + q3)], axis=-1)


def joint_positions(links: Union[Sequence[float], NDArray[np.float64]],
                    q: ArrayLike) -> NDArray[np.float64]:
    """[m] base, joint 2, joint 3 (the elbow) and the tool point (..., 4, 3) of the arm at
    joint angles ``q`` (..., 3), in the base frame."""
    a1, a2, a3 = (float(v) for v in links)
    q = np.asarray(q, dtype=float)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    c1, s1 = np.cos(q1), np.sin(q1)
    base = np.zeros(q.shape[:-1] + (3,))
    j2 = base + np.array([0.0, 0.0, a1])
    j3 = j2 + a2 * np.stack([np.cos(q2) * c1, np.cos(q2) * s1, np.sin(q2)], axis=-1)
    tip = j3 + a3 * np.stack([np.cos(q2 + q3) * c1, np.cos(q2 + q3) * s1,
                              np.sin(q2 + q3)], axis=-1)
    return np.stack([base, j2, j3, tip], axis=-2)
