"""Paths on the wire: dimopt_msgs/CartesianPath (ours, or any node's), nav_msgs/Path
(another planner's stamped poses; rates by :mod:`~dimopt_ros.core.fit`), the path digest
that ties a candidate to the exact path it was computed for, and the path index.
"""
from __future__ import annotations

import hashlib
from typing import Iterable

import numpy as np
from builtin_interfaces.msg import Time
from dimopt_msgs.msg import CartesianPath, PathIndex, PathInfo
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path as NavPath

from ..core.errors import DimoptError, InvalidParameterError
from ..core.fit import rates_from_positions
from ..core.trajectory import MAX_ROWS, MAX_SAMPLES, Path, PathSpec, make_path, path_from_arrays
from .names import MAX_ID, safe_id

MAX_FRAME_ID = 256


def time_to_msg(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    return Time(sec=sec, nanosec=min(int(round((seconds - sec) * 1e9)), 999_999_999))


def time_from_msg(t: Time) -> float:
    seconds: float = t.sec + t.nanosec * 1e-9
    return seconds


def path_digest(path: Path) -> str:
    """16 hex digits of the SHA-256 of the path's arrays: a candidate names the exact path
    its answer must be computed on (a path republished under the same id by another node
    does not match)."""
    h = hashlib.sha256()
    for a in (path.times, path.positions, path.velocities, path.accelerations):
        h.update(np.ascontiguousarray(a, dtype='<f8').tobytes())
    return h.hexdigest()[:16]


def path_to_msg(path: Path, path_id: str, frame_id: str = 'base_link',
                stamp: float = 0.0) -> CartesianPath:
    msg = CartesianPath(path_id=path_id)
    msg.header.frame_id = frame_id
    msg.header.stamp = time_to_msg(stamp)
    if path.spec is not None:
        T, v, A = path.spec.timing()
        msg.profile = path.spec.profile
        msg.start = Point(x=path.spec.start[0], y=path.spec.start[1], z=path.spec.start[2])
        msg.goal = Point(x=path.spec.goal[0], y=path.spec.goal[1], z=path.spec.goal[2])
        msg.duration, msg.peak_speed, msg.acceleration = T, v, A
    else:
        p0, p1 = path.positions[0], path.positions[-1]
        msg.start = Point(x=float(p0[0]), y=float(p0[1]), z=float(p0[2]))
        msg.goal = Point(x=float(p1[0]), y=float(p1[1]), z=float(p1[2]))
        msg.duration = path.duration
    msg.times = np.ascontiguousarray(path.times, dtype=float)
    msg.positions = path.positions.ravel()
    msg.velocities = path.velocities.ravel()
    msg.accelerations = path.accelerations.ravel()
    return msg


def check_path_header(msg: CartesianPath) -> str:
    """The path id of a CartesianPath, checked with its frame id: a safe id, a bounded
    frame id. Raises InvalidParameterError."""
    safe_id('path_id', msg.path_id)
    if len(msg.header.frame_id) > MAX_FRAME_ID:
        raise InvalidParameterError('header.frame_id', msg.header.frame_id[:80], 'too long')
    if len(msg.profile) > MAX_ID:
        raise InvalidParameterError('profile', msg.profile[:80], 'too long')
    path_id: str = msg.path_id
    return path_id


def path_from_msg(msg: CartesianPath) -> Path:
    """The path of a message, every field checked (ids, sizes, finiteness, times); its spec
    is rebuilt from start/goal/profile only when that spec gives exactly these arrays
    (then the search uses the exact straight line), else None."""
    check_path_header(msg)
    n = len(msg.times)
    if n > MAX_ROWS:
        raise InvalidParameterError('times', n, f'more than {MAX_ROWS} rows')
    path = path_from_arrays(msg.times, msg.positions, msg.velocities, msg.accelerations)
    spec = None
    if msg.profile in ('triangular', 'trapezoidal'):
        try:
            kw = {'duration': msg.duration}
            if msg.profile == 'trapezoidal':
                kw['acceleration'] = msg.acceleration
            instants = path.instants
            candidate = PathSpec((msg.start.x, msg.start.y, msg.start.z),
                                 (msg.goal.x, msg.goal.y, msg.goal.z), samples=instants,
                                 profile=msg.profile, **kw)
            made = make_path(candidate)
            if made.samples == path.samples and all(
                    np.allclose(a, b, rtol=1e-9, atol=1e-12) for a, b in (
                        (made.times, path.times), (made.positions, path.positions),
                        (made.velocities, path.velocities),
                        (made.accelerations, path.accelerations))):
                spec = candidate
        except DimoptError:
            spec = None
    return Path(spec, path.times, path.positions, path.velocities, path.accelerations)


def path_to_nav(path: Path, frame_id: str = 'base_link', stamp: float = 0.0,
                max_poses: int = 0) -> NavPath:
    """A nav_msgs/Path for RViz/Foxglove; pose stamps are ``stamp`` + the row's time (a
    knot's second row is left out: poses are instants); at most ``max_poses`` (evenly
    spread, both ends kept; 0: all) - a pose is a Python object each."""
    msg = NavPath()
    msg.header.frame_id = frame_id
    msg.header.stamp = time_to_msg(stamp)
    keep = np.concatenate([[True], np.diff(path.times) > 0])
    if max_poses and keep.sum() > max_poses:
        rows = np.flatnonzero(keep)
        keep = np.zeros_like(keep)
        keep[rows[np.unique(np.linspace(0, rows.size - 1, max_poses).round().astype(int))]] = True
    for t, p in zip(path.times[keep], path.positions[keep]):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = time_to_msg(stamp + float(t))
        pose.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def path_from_nav(msg: NavPath) -> Path:
    """A path from another planner's stamped poses: times from the stamps (relative to
    the first), velocities and accelerations by the local fits of
    :func:`~dimopt_ros.core.fit.rates_from_positions` (exact on phases of constant
    acceleration, knots found as two rows)."""
    n = len(msg.poses)
    if n > MAX_SAMPLES:
        raise InvalidParameterError('poses', n, f'more than {MAX_SAMPLES} poses')
    if len(msg.header.frame_id) > MAX_FRAME_ID:
        raise InvalidParameterError('header.frame_id', msg.header.frame_id[:80], 'too long')
    t = np.array([p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in msg.poses])
    pos = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                    for p in msg.poses]).reshape(-1, 3)
    times, positions, velocities, accelerations = rates_from_positions(t, pos)
    return path_from_arrays(times - times[0], positions, velocities, accelerations)


def nav_path_id(msg: NavPath, path: Path) -> str:
    """The id a nav_msgs/Path gets: ``nav-`` and the digest of its path."""
    return f'nav-{path_digest(path)}'


def path_info(path_id: str, path: Path, source: str, frame_id: str) -> PathInfo:
    p0, p1 = path.positions[0], path.positions[-1]
    return PathInfo(path_id=path_id, source=source, frame_id=frame_id, rows=path.samples,
                    duration=path.duration,
                    start=Point(x=float(p0[0]), y=float(p0[1]), z=float(p0[2])),
                    goal=Point(x=float(p1[0]), y=float(p1[1]), z=float(p1[2])))


def path_index(current: str, infos: Iterable[PathInfo], stamp: float = 0.0) -> PathIndex:
    msg = PathIndex(current_path_id=current, paths=list(infos))
    msg.header.stamp = time_to_msg(stamp)
    return msg


def read_path(data: bytes) -> CartesianPath:
    """A CartesianPath from its CDR bytes, without rclpy (the recorder process reads the
    paths it records). Raises :class:`~dimopt_ros.wire.cdr.CdrError`."""
    from .cdr import CdrReader
    r = CdrReader(data, 'CartesianPath')
    msg = CartesianPath()
    stamp, msg.header.frame_id = r.header()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10 ** 9)
    msg.path_id, msg.profile = r.string('path_id'), r.string('profile')
    for name in ('start', 'goal'):
        setattr(msg, name, Point(x=r.f64(f'{name}.x'), y=r.f64(f'{name}.y'),
                                 z=r.f64(f'{name}.z')))
    msg.duration, msg.peak_speed = r.f64('duration'), r.f64('peak_speed')
    msg.acceleration = r.f64('acceleration')
    for name in ('times', 'positions', 'velocities', 'accelerations'):
        setattr(msg, name, r.f64_sequence(name))
    r.done()
    return msg
