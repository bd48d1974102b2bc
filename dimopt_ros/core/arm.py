"""The 3R arm of Cho & Moon (1988): its geometry and the uniform-cylinder link inertias.

Frame 0 (the base frame): z0 is joint 1's axis, pointing up; joint 1 sits at the origin.
Link 1 (length a1) lies along z0, so joint 2 is at (0, 0, a1). Joints 2 and 3 are
horizontal and parallel; links 2 and 3 lie in the vertical plane chosen by theta1.
Angles: theta1 is the azimuth of that plane, theta2 the elevation of link 2 above the
horizontal, theta3 the angle of link 3 relative to link 2 (0 = stretched).

Link 3's frame (where a payload's inertia is given): x along link 3 (from joint 3 to the
tool point), y along y1 (parallel to joints 2 and 3, whose axes are -y), z = x cross y
(in the arm's plane, perpendicular to link 3; z0 when the link is horizontal).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidParameterError
from .settings import check_settings, setting
from .validate import positive

ELBOWS = ('up', 'down')

# the material settings shared by Arm and Material (evaluate.py): declared once here
MASS_PER_LENGTH: dict[str, Any] = dict(doc='mass per unit length of every link', unit='kg/m',
                                       lo=1e-9, hi=1e9)
RADIUS: dict[str, Any] = dict(doc='radius of every link (solid cylinders)', unit='m', lo=1e-6,
                              hi=1e3)
GRAVITY: dict[str, Any] = dict(doc='gravity along -z0 (0 = off)', unit='m/s^2', lo=0.0, hi=1e3)
PAYLOAD_MASS: dict[str, Any] = dict(doc='mass of the payload at the tool point (end of link 3)',
                                    unit='kg', lo=0.0, hi=1e6)
PAYLOAD_INERTIA: dict[str, Any] = dict(
    doc="principal moments of inertia of the payload about its centre, "
        "along link 3's frame axes x (along link 3), y (joint axes), z",
    unit='kg m^2', lo=0.0, hi=1e6)


def check_payload_inertia(value: Sequence[float]) -> None:
    """Three moments (check_settings has checked each entry)."""
    if len(value) != 3:
        raise InvalidParameterError('payload_inertia', list(value),
                                    'must be 3 moments Ixx Iyy Izz')


@dataclass(frozen=True)
class Arm:
    """One design: link lengths [m], the link material and the payload.

    Each link is a uniform solid cylinder with its centre of mass at mid-length; the
    payload is a rigid body centred on the tool point (the end of link 3), its inertia
    about its centre diagonal in link 3's frame (see the module's docstring).
    """

    a1: float
    a2: float
    a3: float
    mass_per_length: float = setting(1.0, **MASS_PER_LENGTH)
    radius: float = setting(0.1, **RADIUS)
    gravity: float = setting(0.0, **GRAVITY)
    payload_mass: float = setting(0.0, **PAYLOAD_MASS)
    payload_inertia: tuple[float, float, float] = setting((0.0, 0.0, 0.0), **PAYLOAD_INERTIA)

    def __post_init__(self) -> None:
        for name in ('a1', 'a2', 'a3'):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        check_settings(self)
        check_payload_inertia(self.payload_inertia)

    @classmethod
    def from_links(cls, links: Sequence[float], **material: Any) -> 'Arm':
        """Build from ``[a1, a2, a3]``."""
        if len(links) != 3:
            raise InvalidParameterError('links', list(links), 'must be 3 lengths a1 a2 a3')
        return cls(links[0], links[1], links[2], **material)

    @property
    def links(self) -> NDArray[np.float64]:
        """``[a1, a2, a3]`` [m]."""
        return np.array([self.a1, self.a2, self.a3])

    @property
    def masses(self) -> NDArray[np.float64]:
        """Link masses [kg] (without the payload)."""
        return self.mass_per_length * self.links


def cylinder_inertia(mass: Any, length: Any, radius: Any) -> tuple[Any, Any]:
    """Principal inertias [kg m^2] of a solid cylinder about its centre of mass.

    Returns ``(axial, transverse)``: ``m r^2 / 2`` and ``m (3 r^2 + L^2) / 12``. Works on
    floats, arrays and dual numbers alike.
    """
    axial = mass * radius * radius * 0.5
    transverse = mass * (3.0 * radius * radius + length * length) * (1.0 / 12.0)
    return axial, transverse
