"""Recursive Newton-Euler inverse dynamics of the 3R arm, vectorised (paper section 4).

Written in the base frame: angular velocities and accelerations and linear accelerations
propagate outward from the base, each link's inertial force F = m a_c and moment
N = I alpha + omega x (I omega) follow from Newton's and Euler's equations, and forces and
moments propagate inward from the tip; tau_i is the moment about joint i's axis.
Gravity g along -z0 enters as an upward base acceleration. Every quantity is a 3-tuple of
components that may be (D, N) arrays or duals, so one pass serves D designs at N samples
and, with duals, gives d tau / d a exactly.

Every vector is expressed in the basis of frame 1 (x along the arm's plane, radially out;
z along z0), which turns with joint 1: cross and dot products do not depend on the basis,
and in this one most components are structurally zero (see :mod:`vec`). Joint axes: z0
for joint 1; w = -y1 for joints 2 and 3.
"""
from __future__ import annotations

from . import ad
from . import vec
from .arm import cylinder_inertia
from .kinematics import JointMotion


def _cylinder_moment(mass, length, radius, axis, omega, alpha):
    """N = I alpha + omega x (I omega) for a cylinder along unit ``axis``."""
    axial, trans = cylinder_inertia(mass, length, radius)
    k = axial - trans

    def inertia_times(v):
        return vec.add(vec.scale(trans, v), vec.scale(k * vec.dot(axis, v), axis))

    return vec.add(inertia_times(alpha), vec.cross(omega, inertia_times(omega)))


def _point_acceleration(a_origin, alpha, omega, offset):
    return vec.add(a_origin, vec.cross(alpha, offset),
                   vec.cross(omega, vec.cross(omega, offset)))


def newton_euler(motion: JointMotion, a1, a2, a3, mass_per_length, radius, gravity):
    """Joint torques ``(tau1, tau2, tau3)`` [N m] for the joint motion and the design."""
    _q1, q2, q3 = motion.q
    qd1, qd2, qd3 = motion.qd
    qdd1, qdd2, qdd3 = motion.qdd
    c2, s2 = ad.cos(q2), ad.sin(q2)
    c23, s23 = ad.cos(q2 + q3), ad.sin(q2 + q3)
    z0 = (0, 0, 1)
    e_r = (1, 0, 0)
    w = (0, -1, 0)
    u2 = (c2, 0, s2)
    u3 = (c23, 0, s23)

    # outward: angular velocities and accelerations
    om1 = vec.scale(qd1, z0)
    om2 = vec.add(om1, vec.scale(qd2, w))
    om3 = vec.add(om2, vec.scale(qd3, w))
    al1 = vec.scale(qdd1, z0)
    al2 = vec.add(al1, vec.scale(qdd2, w), vec.scale(qd2 * qd1, e_r))
    al3 = vec.add(al2, vec.scale(qdd3, w), vec.scale(qd3 * qd1, e_r))

    # outward: linear accelerations (joint 2's origin is on z0: only the base's)
    a_o2 = (0, 0, gravity if gravity else 0)
    r2 = vec.scale(a2, u2)
    r3 = vec.scale(a3, u3)
    a_c2 = _point_acceleration(a_o2, al2, om2, vec.scale(0.5, r2))
    a_o3 = _point_acceleration(a_o2, al2, om2, r2)
    a_c3 = _point_acceleration(a_o3, al3, om3, vec.scale(0.5, r3))

    m1, m2, m3 = mass_per_length * a1, mass_per_length * a2, mass_per_length * a3
    f_in1 = vec.scale(m1, a_o2)
    f_in2 = vec.scale(m2, a_c2)
    f_in3 = vec.scale(m3, a_c3)
    n_in1 = _cylinder_moment(m1, a1, radius, z0, om1, al1)
    n_in2 = _cylinder_moment(m2, a2, radius, u2, om2, al2)
    n_in3 = _cylinder_moment(m3, a3, radius, u3, om3, al3)

    # inward: forces and moments at each joint's origin
    n3 = vec.add(n_in3, vec.cross(vec.scale(0.5, r3), f_in3))
    f2 = vec.add(f_in2, f_in3)
    n2 = vec.add(n_in2, n3, vec.cross(vec.scale(0.5, r2), f_in2), vec.cross(r2, f_in3))
    r1 = vec.scale(a1, z0)
    n1 = vec.add(n_in1, n2, vec.cross(vec.scale(0.5, r1), f_in1), vec.cross(r1, f2))
    tau = (vec.dot(n1, z0), vec.dot(n2, w), vec.dot(n3, w))
    return tuple(0.0 * qd2 if type(t) is int else t for t in tau)
