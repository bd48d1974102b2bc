"""The 3R arm of Cho & Moon (1988): its geometry and the uniform-cylinder link inertias.

Frame 0 (the base frame): z0 is joint 1's axis, pointing up; joint 1 sits at the origin.
Link 1 (length a1) lies along z0, so joint 2 is at (0, 0, a1). Joints 2 and 3 are
horizontal and parallel; links 2 and 3 lie in the vertical plane chosen by theta1.
Angles: theta1 is the azimuth of that plane, theta2 the elevation of link 2 above the
horizontal, theta3 the angle of link 3 relative to link 2 (0 = stretched).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidParameterError
from .validate import non_negative, positive

ELBOWS = ('up', 'down')


@dataclass(frozen=True)
class Arm:
    """One design: link lengths [m] and the link material.

    ``mass_per_length`` [kg/m] and ``radius`` [m] are shared by every link; each link is a
    uniform solid cylinder with its centre of mass at mid-length. ``gravity`` [m/s^2] is the
    magnitude of gravity along -z0 (0 = off).
    """

    a1: float
    a2: float
    a3: float
    mass_per_length: float = 1.0
    radius: float = 0.1
    gravity: float = 0.0

    def __post_init__(self) -> None:
        for name in ('a1', 'a2', 'a3', 'mass_per_length', 'radius'):
            object.__setattr__(self, name, positive(name, getattr(self, name)))
        object.__setattr__(self, 'gravity', non_negative('gravity', self.gravity))

    @classmethod
    def from_links(cls, links: Sequence[float], **material: float) -> 'Arm':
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
        """Link masses [kg]."""
        return self.mass_per_length * self.links


def cylinder_inertia(mass, length, radius):
    """Principal inertias [kg m^2] of a solid cylinder about its centre of mass.

    Returns ``(axial, transverse)``: ``m r^2 / 2`` and ``m (3 r^2 + L^2) / 12``. Works on
    floats, arrays and dual numbers alike.
    """
    axial = mass * radius * radius * 0.5
    transverse = mass * (3.0 * radius * radius + length * length) * (1.0 / 12.0)
    return axial, transverse
