"""What RViz and Foxglove draw of a design: its URDF as ``robot_description``
(std_msgs/String), a visualization_msgs/MarkerArray of the arm posed along its path (links
as cylinders, joints as spheres, the path as a line strip, the reach limits as shells
about joint 2), and a trajectory_msgs/JointTrajectory of the motion (positions,
velocities, accelerations, effort = torque) that a joint_trajectory_controller could run.
"""
from __future__ import annotations

import math
from typing import Sequence, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray
from builtin_interfaces.msg import Duration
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


def arm_markers(links: Vector, radius: float, times: ArrayLike, q: ArrayLike,
                positions: ArrayLike, frame_id: str, stamp: float = 0.0,
                poses: int = 5) -> MarkerArray:
    """The arm at ``poses`` instants of its path (rows of ``q``), the path itself
    (``positions`` rows), and the reach limits."""
    out = MarkerArray()
    header_stamp = time_to_msg(stamp)
    n = np.asarray(q).shape[0]
    picks = sorted({int(round(k)) for k in np.linspace(0, n - 1, max(1, poses))})
    pts = joint_positions(links, np.asarray(q)[picks])
    mid = 0

    def marker(ns: str, kind: int, colour: Sequence[float], alpha: float = 1.0) -> Marker:
        nonlocal mid
        mid += 1
        m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame_id, header_stamp
        m.color = ColorRGBA(r=float(colour[0]), g=float(colour[1]), b=float(colour[2]),
                            a=float(alpha))
        m.pose.orientation.w = 1.0
        return m

    for k, p in enumerate(pts):
        alpha = 0.35 + 0.65 * (k + 1) / len(pts)
        for j in range(3):
            a, b = p[j], p[j + 1]
            m = marker(f'link{j + 1}', Marker.CYLINDER, LINK_COLOURS[j], alpha)
            m.pose.position = _pt(0.5 * (a + b))
            m.pose.orientation = _z_to(b - a)
            m.scale.x = m.scale.y = 2.0 * radius
            m.scale.z = float(np.linalg.norm(b - a))
            out.markers.append(m)
        for j in range(1, 4):
            m = marker('joints', Marker.SPHERE, (0.15, 0.15, 0.15), alpha)
            m.pose.position = _pt(p[j])
            m.scale.x = m.scale.y = m.scale.z = 3.0 * radius
            out.markers.append(m)
    line = marker('path', Marker.LINE_STRIP, (0.1, 0.7, 0.2))
    line.scale.x = 0.5 * radius
    line.points = [_pt(p) for p in np.asarray(positions)]
    out.markers.append(line)
    a1, a2, a3 = (float(v) for v in links)
    for ns, r, colour in (('reach_outer', a2 + a3, (0.2, 0.6, 1.0)),
                          ('reach_inner', abs(a2 - a3), (1.0, 0.3, 0.3))):
        m = marker(ns, Marker.SPHERE, colour, 0.08)
        m.pose.position = Point(x=0.0, y=0.0, z=a1)
        m.scale.x = m.scale.y = m.scale.z = 2.0 * max(r, 1e-3)
        out.markers.append(m)
    return out


def joint_trajectory(times: ArrayLike, q: NDArray[np.float64], qd: NDArray[np.float64],
                     qdd: NDArray[np.float64], tau: NDArray[np.float64], frame_id: str,
                     stamp: float = 0.0) -> JointTrajectory:
    """One point per instant (a knot's second row left out: a controller takes instants
    in increasing time)."""
    msg = JointTrajectory(joint_names=list(JOINT_NAMES))
    msg.header.frame_id, msg.header.stamp = frame_id, time_to_msg(stamp)
    t = np.asarray(times, dtype=float)
    keep = np.concatenate([[True], np.diff(t) > 0])
    for k in np.flatnonzero(keep):
        sec = int(math.floor(t[k]))
        msg.points.append(JointTrajectoryPoint(
            positions=np.asarray(q[k], dtype=float), velocities=np.asarray(qd[k], dtype=float),
            accelerations=np.asarray(qdd[k], dtype=float), effort=np.asarray(tau[k], dtype=float),
            time_from_start=Duration(sec=sec, nanosec=min(int(round((t[k] - sec) * 1e9)),
                                                          999_999_999))))
    return msg
