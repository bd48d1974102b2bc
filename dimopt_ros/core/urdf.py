"""The design as a URDF: what RViz, MoveIt, Gazebo and Pinocchio load.

:func:`arm_urdf` writes the arm of :mod:`dimopt_ros.core.arm` with our joint conventions,
so that its joint positions are the kernel's q (the same zero and sign):

- ``base_link`` (no mass), then ``joint1`` (revolute about z of base_link, at its
  origin) -> ``link1``; ``joint2`` (revolute about -y, at (0, 0, a1) in link1) ->
  ``link2``; ``joint3`` (revolute about -y, at (a2, 0, 0) in link2) -> ``link3``. At
  q = 0 links 2 and 3 lie along x (stretched, horizontal): theta2 is the elevation of
  link 2 above the horizontal, theta3 the angle of link 3 relative to link 2.
- Each link is a uniform solid cylinder along its link (link 1 along z, links 2 and 3
  along x; the visual and collision cylinders are rotated so that their axis, z in
  URDF, lies along the link), centre of mass at mid-link, mass ``mass_per_length * a``
  and inertia m r^2 / 2 about the link, m (3 r^2 + a^2) / 12 across it.
- ``tool``: a frame (massless link on a fixed joint ``tool_joint``) at the end of link 3,
  (a3, 0, 0) in link3, with link 3's orientation (x along the link).
- ``payload``: when the material has one, a link on a fixed joint ``payload_joint`` at
  the tool point with the payload's mass and its principal inertias (x along link 3).

URDF requires limits on revolute joints; they are generous, not a motor's: positions
+-2 pi (every branch of the inverse kinematics stays inside), ``velocity`` 1000 rad/s and
``effort`` 1e6 N m unless per-joint ``effort`` limits (e.g. a task's torque limits) are
given. Gravity is not part of a URDF (a loader's world sets it; along -z of base_link).
"""
from __future__ import annotations

import math
import os
import re
from typing import Optional, Sequence

from .arm import cylinder_inertia
from .errors import InvalidParameterError
from .evaluate import Material, check_links
from .validate import positive

POSITION_LIMIT = 2.0 * math.pi    # [rad]
VELOCITY_LIMIT = 1000.0           # [rad/s]
EFFORT_LIMIT = 1e6                # [N m]
_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_.-]*$')


def _f(x: float) -> str:
    """A float written so that it reads back to the same double."""
    return repr(float(x))


def _vec(*xs: float) -> str:
    return ' '.join(_f(x) for x in xs)


def _inertial(mass: float, xyz: Sequence[float], diag: Sequence[float]) -> list[str]:
    ixx, iyy, izz = diag
    return ['    <inertial>',
            f'      <origin xyz="{_vec(*xyz)}" rpy="0 0 0"/>',
            f'      <mass value="{_f(mass)}"/>',
            f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" '
            f'izz="{_f(izz)}"/>',
            '    </inertial>']


def _cylinder(kind: str, length: float, radius: float, xyz: Sequence[float],
              rpy: Sequence[float]) -> list[str]:
    lines = [f'    <{kind}>',
             f'      <origin xyz="{_vec(*xyz)}" rpy="{_vec(*rpy)}"/>',
             f'      <geometry><cylinder radius="{_f(radius)}" length="{_f(length)}"/>'
             '</geometry>']
    if kind == 'visual':
        lines.append('      <material name="dimopt_link"/>')
    return lines + [f'    </{kind}>']


def arm_urdf(links: Sequence[float], material: Material = Material(),
             name: str = 'dimopt_arm', effort: Optional[Sequence[float]] = None) -> str:
    """The URDF text of the arm with link lengths ``links`` = (a1, a2, a3) [m] and
    ``material`` (link mass per length and radius, payload; gravity and elbow are not
    part of a URDF). ``effort``: per-joint torque limits [N m] for the joints' ``limit``
    tags (default ``EFFORT_LIMIT``)."""
    a1, a2, a3 = (float(a) for a in check_links(links)[0])
    if not isinstance(name, str) or not _NAME.match(name):
        raise InvalidParameterError('name', name, 'must be a name of letters, digits, _ . -')
    if effort is None:
        effort = (EFFORT_LIMIT,) * 3
    if len(effort) != 3:
        raise InvalidParameterError('effort', list(effort), 'must be 3 torque limits')
    effort = [positive(f'effort[{i}]', e) for i, e in enumerate(effort)]
    rho, radius = material.mass_per_length, material.radius
    half_pi = 0.5 * math.pi
    out = ['<?xml version="1.0"?>',
           f'<!-- dimopt_ros design: a1 a2 a3 = {_vec(a1, a2, a3)} m, mass per length '
           f'{_f(rho)} kg/m, radius {_f(radius)} m, payload {_f(material.payload_mass)} kg '
           f'(inertia {_vec(*material.payload_inertia)} kg m^2) -->',
           f'<robot name="{name}">',
           '  <material name="dimopt_link"><color rgba="0.70 0.72 0.76 1"/></material>',
           '  <link name="base_link"/>']
    # (parent, origin of the joint in the parent, length, along z?)
    chain = (('base_link', (0.0, 0.0, 0.0), a1, True),
             ('link1', (0.0, 0.0, a1), a2, False),
             ('link2', (a2, 0.0, 0.0), a3, False))
    for i, (parent, origin, length, along_z) in enumerate(chain):
        axis = '0 0 1' if along_z else '0 -1 0'
        out += [f'  <joint name="joint{i + 1}" type="revolute">',
                f'    <parent link="{parent}"/>',
                f'    <child link="link{i + 1}"/>',
                f'    <origin xyz="{_vec(*origin)}" rpy="0 0 0"/>',
                f'    <axis xyz="{axis}"/>',
                f'    <limit lower="{_f(-POSITION_LIMIT)}" upper="{_f(POSITION_LIMIT)}" '
                f'effort="{_f(effort[i])}" velocity="{_f(VELOCITY_LIMIT)}"/>',
                '  </joint>']
        mass = rho * length
        axial, trans = cylinder_inertia(mass, length, radius)
        centre = (0.0, 0.0, 0.5 * length) if along_z else (0.5 * length, 0.0, 0.0)
        diag = (trans, trans, axial) if along_z else (axial, trans, trans)
        rpy = (0.0, 0.0, 0.0) if along_z else (0.0, half_pi, 0.0)
        out += ([f'  <link name="link{i + 1}">'] + _inertial(mass, centre, diag)
                + _cylinder('visual', length, radius, centre, rpy)
                + _cylinder('collision', length, radius, centre, rpy) + ['  </link>'])
    out += ['  <joint name="tool_joint" type="fixed">',
            '    <parent link="link3"/>',
            '    <child link="tool"/>',
            f'    <origin xyz="{_vec(a3, 0.0, 0.0)}" rpy="0 0 0"/>',
            '  </joint>',
            '  <link name="tool"/>']
    if material.payload_mass or any(material.payload_inertia):
        out += ['  <joint name="payload_joint" type="fixed">',
                '    <parent link="tool"/>',
                '    <child link="payload"/>',
                '    <origin xyz="0 0 0" rpy="0 0 0"/>',
                '  </joint>',
                '  <link name="payload">']
        out += _inertial(material.payload_mass, (0.0, 0.0, 0.0), material.payload_inertia)
        out += ['  </link>']
    out += ['</robot>', '']
    return '\n'.join(out)


def write_urdf(path: str, links: Sequence[float], material: Material = Material(),
               name: str = 'dimopt_arm', effort: Optional[Sequence[float]] = None) -> str:
    """Write :func:`arm_urdf` to ``path`` (through a temporary file renamed into place);
    returns ``path``."""
    text = arm_urdf(links, material, name, effort)
    tmp = f'{path}.tmp{os.getpid()}'
    try:
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
