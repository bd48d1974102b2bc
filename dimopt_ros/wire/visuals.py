"""What RViz and Foxglove draw of a design: its URDF as ``robot_description``
(std_msgs/String), a visualization_msgs/MarkerArray of the arm posed along its path (links
as cylinders, joints as spheres, the path as a line strip, the reach limits as shells
about joint 2), and a trajectory_msgs/JointTrajectory of the motion (positions,
velocities, accelerations, effort = torque) that a joint_trajectory_controller could run.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Quaternion
from std_msgs.msg import ColorRGBA, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ..core.kinematics import joint_positions
from .joint_states import JOINT_NAMES
from .paths import time_to_msg

LINK_COLOURS = ((0.55, 0.55, 0.6), (0.2, 0.45, 0.8), (0.9, 0.5, 0.15))
Vector = Union[Sequence[float], NDArray[np.float64]]      # x, y, z (or a1, a2, a3)


def robot_description(urdf: str) -> String:
    return String(data=urdf)


def _z_to(d: ArrayLike) -> Quaternion:
    """The rotation of z onto direction ``d``."""
    d = np.asarray(d, dtype=float)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s, c = np.linalg.norm(axis), float(d[2])
    if s < 1e-12:
        return Quaternion(w=1.0) if c > 0 else Quaternion(x=1.0, w=0.0)
    axis = axis / s
    half = 0.5 * math.atan2(s, c)
    return Quaternion(x=float(axis[0] * math.sin(half)), y=float(axis[1] * math.sin(half)),
                      z=float(axis[2] * math.sin(half)), w=math.cos(half))


def _pt(p: Vector) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


MAX_POINTS = 1000     # points of a line strip or a trajectory at most (a long path is thinned)


def instants(times: ArrayLike, most: int = MAX_POINTS) -> NDArray[np.intp]:
    """Rows of distinct instants (a knot's second row left out), at most ``most`` of them,
    evenly spread with both ends kept."""
    t = np.asarray(times, dtype=float)
    rows = np.flatnonzero(np.concatenate([[True], np.diff(t) > 0]))
    if rows.size > most:
        rows = rows[np.unique(np.linspace(0, rows.size - 1, most).round().astype(int))]
    return rows


class _Markers:
    """Markers of one array, numbered in order, in one frame and stamp."""

    def __init__(self, frame_id: str, stamp: float) -> None:
        self.out, self.frame_id, self.stamp = MarkerArray(), frame_id, time_to_msg(stamp)

    def add(self, ns: str, kind: int, colour: Sequence[float], alpha: float = 1.0) -> Marker:
        m = Marker(ns=ns, id=len(self.out.markers) + 1, type=kind, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = self.frame_id, self.stamp
        m.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]),
                            a=float(alpha))
        m.pose.orientation.w = 1.0
        self.out.markers.append(m)
        return m

    def arm(self, points: NDArray[np.float64], radius: float, alpha: float = 1.0) -> None:
        """Links 1-3 as cylinders and the joints and tool point as spheres: ``points`` the
        base, joint 2, joint 3 and tool point (4, 3)."""
        for j in range(3):
            a, b = points[j], points[j + 1]
            m = self.add(f'link{j + 1}', Marker.CYLINDER, LINK_COLOURS[j], alpha)
            m.pose.position = _pt(0.5 * (a + b))
            m.pose.orientation = _z_to(b - a)
            m.scale.x = m.scale.y = 2.0 * radius
            m.scale.z = float(np.linalg.norm(b - a))
        for j in range(1, 4):
            m = self.add('joints', Marker.SPHERE, (0.15, 0.15, 0.15), alpha)
            m.pose.position = _pt(points[j])
            m.scale.x = m.scale.y = m.scale.z = 3.0 * radius

    def pose_arm(self, points: NDArray[np.float64], stamp: Time) -> None:
        """The markers of :meth:`arm` (the only ones) posed at ``points``, stamped anew."""
        links, joints = self.out.markers[:3], self.out.markers[3:]
        for j, m in enumerate(links):
            a, b = points[j], points[j + 1]
            m.header.stamp = stamp
            m.pose.position = _pt(0.5 * (a + b))
            m.pose.orientation = _z_to(b - a)
            m.scale.z = float(np.linalg.norm(b - a))
        for j, m in enumerate(joints, start=1):
            m.header.stamp = stamp
            m.pose.position = _pt(points[j])


def arm_markers(links: Vector, radius: float, times: ArrayLike, q: ArrayLike,
                positions: ArrayLike, frame_id: str, stamp: float = 0.0,
                poses: int = 5) -> MarkerArray:
    """The arm at ``poses`` instants of its path (rows of ``q``), the path itself
    (``positions``, at most :data:`MAX_POINTS`), and the reach limits."""
    out = _Markers(frame_id, stamp)
    rows = instants(times, poses)
    pts = joint_positions(links, np.asarray(q)[rows])
    for k, p in enumerate(pts):
        out.arm(p, radius, 0.35 + 0.65 * (k + 1) / len(pts))
    line = out.add('path', Marker.LINE_STRIP, (0.1, 0.7, 0.2))
    line.scale.x = 0.5 * radius
    line.points = [_pt(p) for p in np.asarray(positions)[instants(times)]]
    a1, a2, a3 = (float(v) for v in links)
    for ns, r, colour in (('reach_outer', a2 + a3, (0.2, 0.6, 1.0)),
                          ('reach_inner', abs(a2 - a3), (1.0, 0.3, 0.3))):
        m = out.add(ns, Marker.SPHERE, colour, 0.08)
        m.pose.position = Point(x=0.0, y=0.0, z=a1)
        m.scale.x = m.scale.y = m.scale.z = 2.0 * max(r, 1e-3)
    return out.out


def arm_motion(links: Vector, radius: float, times: ArrayLike, q: ArrayLike, frame_id: str,
               encode: Callable[[MarkerArray], bytes], stamp: float = 0.0,
               frames: int = 30) -> list[tuple[float, bytes]]:
    """The arm moving along its path: ``(time from the start [s], MarkerArray encoded by
    ``encode``)`` of at most ``frames`` instants, to be recorded at those times (a player
    animates it). One message is posed anew for each frame and encoded at once: building
    a MarkerArray costs ten times more than posing one."""
    t = np.asarray(times, dtype=float)
    rows = instants(t, frames)
    frame = _Markers(frame_id, stamp)
    out = []
    for k, p in zip(rows, joint_positions(links, np.asarray(q)[rows])):
        if frame.out.markers:
            frame.pose_arm(p, time_to_msg(stamp + float(t[k])))
        else:
            frame.stamp = time_to_msg(stamp + float(t[k]))
            frame.arm(p, radius)
        out.append((float(t[k]), encode(frame.out)))
    return out


def joint_trajectory(times: ArrayLike, q: NDArray[np.float64], qd: NDArray[np.float64],
                     qdd: NDArray[np.float64], tau: NDArray[np.float64], frame_id: str,
                     stamp: float = 0.0) -> JointTrajectory:
    """One point per instant (a knot's second row left out: a controller takes instants
    in increasing time), at most :data:`MAX_POINTS` (a controller interpolates)."""
    msg = JointTrajectory(joint_names=list(JOINT_NAMES))
    msg.header.frame_id, msg.header.stamp = frame_id, time_to_msg(stamp)
    t = np.asarray(times, dtype=float)
    for k in instants(t):
        sec = int(math.floor(t[k]))
        msg.points.append(JointTrajectoryPoint(
            positions=np.asarray(q[k], dtype=float), velocities=np.asarray(qd[k], dtype=float),
            accelerations=np.asarray(qdd[k], dtype=float), effort=np.asarray(tau[k], dtype=float),
            time_from_start=Duration(sec=sec, nanosec=min(int(round((t[k] - sec) * 1e9)),
                                                          999_999_999))))
    return msg
