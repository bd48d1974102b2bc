"""The same 3R arm as a :class:`pinocchio.Model`, and torques by ``pinocchio.rnea``.

The independent cross-check of :mod:`dimopt_ros.core.dynamics`: joint 1 is a revolute
about z, joint 2 sits at (0, 0, a1) and turns about -y of joint 1's frame (so that
positive theta2 lifts link 2, which lies along x), joint 3 at (a2, 0, 0) about -y too.
Joint 3's frame is link 3's frame (x along the link); the payload is a second body on
joint 3, centred at (a3, 0, 0) with its inertia diagonal in that frame, and the frame
``tool`` sits there too.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .arm import Arm, cylinder_inertia


def _link_inertia(mass: float, length: float, radius: float, along_z: bool) -> pin.Inertia:
    axial, trans = cylinder_inertia(mass, length, radius)
    if along_z:
        lever, diag = np.array([0.0, 0.0, length / 2]), [trans, trans, axial]
    else:
        lever, diag = np.array([length / 2, 0.0, 0.0]), [axial, trans, trans]
    return pin.Inertia(mass, lever, np.diag(diag))


def build_model(arm: Arm) -> pin.Model:
    """A pinocchio model of ``arm`` (its payload, if any, and the frame ``tool``) with
    gravity ``arm.gravity`` along -z."""
    model = pin.Model()
    axis = np.array([0.0, -1.0, 0.0])
    placements = [pin.SE3.Identity(),
                  pin.SE3(np.eye(3), np.array([0.0, 0.0, arm.a1])),
                  pin.SE3(np.eye(3), np.array([arm.a2, 0.0, 0.0]))]
    joints = [pin.JointModelRZ(), pin.JointModelRevoluteUnaligned(axis),
              pin.JointModelRevoluteUnaligned(axis)]
    parent = 0
    for i, (joint, placement, length) in enumerate(zip(joints, placements, arm.links)):
        parent = model.addJoint(parent, joint, placement, f'joint{i + 1}')
        model.appendBodyToJoint(parent, _link_inertia(
            arm.mass_per_length * length, length, arm.radius, i == 0), pin.SE3.Identity())
    tool = pin.SE3(np.eye(3), np.array([arm.a3, 0.0, 0.0]))
    if arm.payload_mass or any(arm.payload_inertia):
        model.appendBodyToJoint(parent, pin.Inertia(arm.payload_mass, np.zeros(3),
                                                    np.diag(arm.payload_inertia)), tool)
    model.addFrame(pin.Frame('tool', parent, tool, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.array([0.0, 0.0, -arm.gravity])
    return model


def rnea_torques(arm: Arm, q: NDArray[np.float64], qd: NDArray[np.float64],
                 qdd: NDArray[np.float64]) -> NDArray[np.float64]:
    """Torques [N m] (N, 3) by ``pinocchio.rnea`` at each of N samples of (N, 3) inputs."""
    model = build_model(arm)
    data = model.createData()
    out = np.empty_like(q)
    for k in range(q.shape[0]):
        out[k] = pin.rnea(model, data, q[k], qd[k], qdd[k])
    return out
