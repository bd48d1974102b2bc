"""Recursive Newton-Euler inverse dynamics of the 3R arm, vectorised (paper section 4).

The recursion of the paper, written out component by component: angular velocities and
accelerations and linear accelerations propagate outward from the base; each link's
inertial force F = m a_c and moment N = I alpha + omega x (I omega) follow from Newton's
and Euler's equations; forces and moments propagate inward from the tip; tau_i is the
moment about joint i's axis. Gravity g along -z0 enters as an upward base acceleration.

Every vector is expressed in the basis of frame 1 (x along the arm's plane, radially out;
y = y1; z along z0), which turns with joint 1. Cross and dot products do not depend on
the basis, and in this one most components are structurally zero:
    omega_1 = (0, 0, p),            alpha_1 = (0, 0, P)
    omega_i = (0, -b_i, p),         alpha_i = (p b_i, -B_i, P)      (i = 2, 3)
with p, P = qd1, qdd1, b_2 = qd2, b_3 = qd2 + qd3 (B likewise); joint axes z0 for joint 1
and w = -y1 for joints 2 and 3; link i (i = 2, 3) lies along u_i = (cos, 0, sin) of its
absolute elevation. So each step below keeps only the components that are not zero and
that the inward pass needs (tau needs the y and z moments only); the terms are the
textbook ones, e.g. alpha x u + omega x (omega x u) for the acceleration per unit length
along a link. Every quantity may be a float, a (D, N) array or a dual, so one pass
serves D designs at N samples and, with duals, gives d tau / d a exactly.
"""
from __future__ import annotations

from . import ad
from .arm import cylinder_inertia
from .kinematics import JointMotion


def _along(c, s, p, pp, b, B, P):
    """alpha x u + omega x (omega x u) for unit u = (c, 0, s) on a link with
    omega = (0, -b, p), alpha = (p b, -B, P): the acceleration per unit length."""
    bb = b * b
    return (-(B * s) - (bb + pp) * c, P * c - 2.0 * (p * b) * s, B * c - bb * s)


def _moment_yz(trans, k, c, s, pp, pb, B, P):
    """y and z of N = I alpha + omega x (I omega), I = trans 1 + k u u^T, for the link
    above (pb = p b): I alpha gives trans alpha + k (u . alpha) u, and
    omega x (I omega) = k (u . omega) (omega x u)."""
    return (k * (c * s) * pp - trans * B,
            trans * P + k * s * (2.0 * c * pb + s * P))


def newton_euler(motion: JointMotion, a1, a2, a3, mass_per_length, radius, gravity):
    """Joint torques ``(tau1, tau2, tau3)`` [N m] for the joint motion and the design."""
    _q1, q2, q3 = motion.q
    p, b2, qd3 = motion.qd
    P, B2, qdd3 = motion.qdd
    if motion.trig is not None:
        c2, s2, c23, s23 = motion.trig
    else:
        c2, s2 = ad.cos(q2), ad.sin(q2)
        c23, s23 = ad.cos(q2 + q3), ad.sin(q2 + q3)
    b3, B3 = b2 + qd3, B2 + qdd3
    pp = p * p
    m2, m3 = mass_per_length * a2, mass_per_length * a3

    # outward: accelerations of link 2's centre, joint 3 and link 3's centre
    e2 = _along(c2, s2, p, pp, b2, B2, P)
    e3 = _along(c23, s23, p, pp, b3, B3, P)
    h2, h3 = 0.5 * a2, 0.5 * a3
    g = gravity if gravity else 0.0
    f3 = tuple(m3 * (a2 * x + h3 * y) for x, y in zip(e2, e3))     # F3 = m3 a_c3
    if g:
        f3 = (f3[0], f3[1], f3[2] + m3 * g)
    m2h = m2 * h2                                                     # F2 = m2 a_c2
    f2x, f2y, f2z = m2h * e2[0], m2h * e2[1], m2h * e2[2] + m2 * g if g else m2h * e2[2]

    # inward: moments about joint 3, then joint 2 (x components are not needed)
    axial2, trans2 = cylinder_inertia(m2, a2, radius)
    axial3, trans3 = cylinder_inertia(m3, a3, radius)
    n3y, n3z = _moment_yz(trans3, axial3 - trans3, c23, s23, pp, p * b3, B3, P)
    n3y = n3y + h3 * (s23 * f3[0] - c23 * f3[2])
    n3z = n3z + h3 * (c23 * f3[1])
    n2y, n2z = _moment_yz(trans2, axial2 - trans2, c2, s2, pp, p * b2, B2, P)
    gx, gy, gz = h2 * f2x + a2 * f3[0], h2 * f2y + a2 * f3[1], h2 * f2z + a2 * f3[2]
    n2y = n2y + n3y + (s2 * gx - c2 * gz)
    n2z = n2z + n3z + c2 * gy
    # joint 1: link 1 spins about its own axis (I alpha = axial P z0); the moment of the
    # forces at joint 2's origin, a1 z0 x F, has no z component
    axial1, _ = cylinder_inertia(mass_per_length * a1, a1, radius)
    return (axial1 * P + n2z, -n2y, -n3y)
