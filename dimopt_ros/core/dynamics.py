"""Recursive Newton-Euler inverse dynamics of the 3R arm, vectorised (paper section 4).

The recursion of the paper: angular velocities and accelerations and linear
accelerations propagate outward from the base; each body's inertial force F = m a_c and
moment N = I alpha + omega x (I omega) follow from Newton's and Euler's equations;
forces and moments propagate inward from the tip; tau_i is the moment about joint i's
axis. Gravity g along -z0 enters as an upward base acceleration. Here it is written out
for this arm and projected on the joint axes as it goes, so that only the components a
torque needs are ever formed.

Vectors are expressed in the basis of frame 1 (x along the arm's plane, radially out;
y = y1; z along z0), which turns with joint 1:
    omega_1 = (0, 0, p),            alpha_1 = (0, 0, P)
    omega_i = (0, -b_i, p),         alpha_i = (p b_i, -B_i, P)      (i = 2, 3)
with p, P = qd1, qdd1, b_2 = qd2, b_3 = qd2 + qd3 (B likewise); joint axes z0 for joint 1
and w = -y1 for joints 2 and 3. Link i (i = 2, 3) lies along u_i = (c_i, 0, s_i), the
cosine and sine of its absolute elevation, with n_i = (-s_i, 0, c_i) across it in the
arm's plane; c3, s3 belong to theta3 = the angle between them.

Outward. A point at distance h along link i accelerates by h e_i (plus joint i's own
acceleration), e_i = alpha_i x u_i + omega_i x (omega_i x u_i) =
(-B s - (b^2 + p^2) c, P c - 2 p b s, B c - b^2 s). Joint 2 is fixed (on the z0 axis),
joint 3 accelerates by a2 e2, link 2's centre by a2/2 e2, link 3's centre and the
payload by a2 e2 + h e3 (h = a3/2, a3).

Inward. What lies beyond joint i is summed up by its mass M, first moment S and second
moment Q along the link (link 3 and the payload for i = 3). The moment of its inertial
(and gravity) forces about joint i is u_i x G_i with
    G3 = K32 e2 + K33 e3 + S3 g z0,   G2 = K22 e2 + K23 e3 + (S2 + a2 M3) g z0,
    K22 = Q2 + a2^2 M3,   K23 = K32 = a2 S3,   K33 = Q3
(link 2's force m2 (a2/2 e2 + g z0) acts at a2/2, the force beyond joint 3,
M3 (a2 e2 + g z0) + S3 e3, at a2). Torques about w = -y1 are -(u x G).y = n . G, and
the projections of the accelerations are those of the planar two-link arm plus the
centrifugal terms of the turn about z0:
    n2 . e2 = B2 + p^2 c2 s2,              n3 . e3 = B3 + p^2 c23 s23,
    n3 . e2 = B2 c3 + b2^2 s3 + p^2 s23 c2, n2 . e3 = B3 c3 - b3^2 s3 + p^2 s2 c23.
Each body's Euler moment, with principal inertias iu (along u), iy (along y1) and iz
(along n) about its centre (Euler's equations in the basis (u, y1, n), where
omega = (p s, -b, p c) and alpha = (p b c + P s, -B, P c - p b s)), has
    N.y = -iy B + (iu - iz) p^2 c s,   N.z = iz P + (iu - iz) s (2 p b c + s P);
the payload's inertia adds to link 3's (same omega and alpha). So
    tau3 = n3 . G3 - N3.y,   tau2 = n2 . G2 - N2.y + tau3,
    tau1 = I1 P + N2.z + N3.z + c2 G2.y + c23 G3.y,   G.y = K e.y,
with e.y = P c - 2 p b s and I1 = link 1's axial inertia (it spins about z0; the forces
at joint 2's origin, on z0, have no moment about z0).

Every quantity may be a float, a (D, N) array or a complex array of
:mod:`dimopt_ros.core.ad` (then one pass gives d tau / d a exactly).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from . import ad
from .arm import cylinder_inertia
from .kinematics import JointMotion


def newton_euler(motion: JointMotion, a1: ad.Batch, a2: ad.Batch, a3: ad.Batch,
                 mass_per_length: float, radius: float, gravity: float,
                 payload_mass: float = 0.0,
                 payload_inertia: Sequence[float] = (0.0, 0.0, 0.0)
                 ) -> tuple[ad.Batch, ad.Batch, ad.Batch]:
    """Joint torques ``(tau1, tau2, tau3)`` [N m] for the joint motion and the design.

    The payload (mass [kg], principal inertias about its centre [kg m^2] in link 3's
    frame, see :mod:`dimopt_ros.core.arm`) sits at the tool point, at a3 along link 3:
    its force enters with lever a3, its inertia adds to link 3's (same omega, alpha).
    """
    if motion.planar is not None:
        c2, s2, c23, s23, c3, s3, b3, B3 = motion.planar
    else:
        _q1, q2, q3 = motion.q
        c2, s2, c23, s23 = np.cos(q2), np.sin(q2), np.cos(q2 + q3), np.sin(q2 + q3)
        c3, s3 = np.cos(q3), np.sin(q3)
        b3, B3 = motion.qd[1] + motion.qd[2], motion.qdd[1] + motion.qdd[2]
    p, b2, _ = motion.qd
    P, B2, _ = motion.qdd
    g = float(gravity)
    mp = float(payload_mass)
    ipx, ipy, ipz = (float(v) for v in payload_inertia)

    # the design: masses, moments and inertias (small (D, 1) arrays)
    m2, m3 = mass_per_length * a2, mass_per_length * a3
    axial2, trans2 = cylinder_inertia(m2, a2, radius)
    axial3, trans3 = cylinder_inertia(m3, a3, radius)
    S2, Q2 = m2 * (0.5 * a2), m2 * (0.25 * a2 * a2)
    M3, S3, Q3 = m3, m3 * (0.5 * a3), m3 * (0.25 * a3 * a3)
    iu3, iy3, iz3 = axial3, trans3, trans3
    if mp or ipx or ipy or ipz:
        M3, S3, Q3 = M3 + mp, S3 + mp * a3, Q3 + mp * (a3 * a3)
        iu3, iy3, iz3 = axial3 + ipx, trans3 + ipy, trans3 + ipz
    K22, K23, K33 = Q2 + (a2 * a2) * M3, a2 * S3, Q3
    k2, k3 = axial2 - trans2, iu3 - iz3                  # iu - iz of each body
    axial1, _ = cylinder_inertia(mass_per_length * a1, a1, radius)

    # joints 3 and 2: n . G - N.y, from the projected accelerations
    pp = p * p
    pp_cs2, pp_cs23 = pp * (c2 * s2), pp * (c23 * s23)
    n3e2 = B2 * c3 + (b2 * b2) * s3 + pp * (s23 * c2)
    n2e3 = B3 * c3 - (b3 * b3) * s3 + pp * (s2 * c23)
    tau3 = K23 * n3e2 + (K33 + iy3) * B3 + (K33 - k3) * pp_cs23
    tau2 = K23 * n2e3 + (K22 + trans2) * B2 + (K22 - k2) * pp_cs2 + tau3
    if g:
        tau3 = tau3 + (S3 * g) * c23
        tau2 = tau2 + (S3 * g) * c23 + ((S2 + a2 * M3) * g) * c2
    # joint 1: N2.z + N3.z + c2 G2.y + c23 G3.y
    p2b2, p2b3 = (2.0 * p) * b2, (2.0 * p) * b3
    e2y, e3y = P * c2 - p2b2 * s2, P * c23 - p2b3 * s23
    tau1 = ((axial1 + trans2 + iz3) * P + (k2 * s2) * (p2b2 * c2 + s2 * P)
            + (k3 * s23) * (p2b3 * c23 + s23 * P)
            + e2y * (K22 * c2 + K23 * c23) + e3y * (K23 * c2 + K33 * c23))
    return (tau1, tau2, tau3)
