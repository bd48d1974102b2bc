"""The one error hierarchy of dimopt_ros: every bad input is a :class:`DimoptError`."""
from __future__ import annotations


class DimoptError(ValueError):
    """Base class of every error dimopt_ros raises on purpose."""


class InvalidParameterError(DimoptError):
    """A field has a bad value; the message names the field and the value."""

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f'{field}={value!r}: {reason}')


class InfeasibleError(DimoptError):
    """A design cannot follow a path (base class of the reach errors)."""


class UnreachableError(InfeasibleError):
    """A path sample is out of reach or too close to a singular configuration."""

    def __init__(self, kind: str, index: int, time: float, distance: float,
                 limit: float) -> None:
        self.kind = kind
        self.index = index
        self.time = time
        self.distance = distance
        self.limit = limit
        super().__init__(
            f'sample {index} at t={time:.6g} s is {kind}: distance from joint 2 '
            f'{distance:.6g} m, limit {limit:.6g} m')


class PathThroughAxisError(InfeasibleError):
    """A path sample lies on the z0 axis, where theta1 is undefined."""

    def __init__(self, index: int, time: float, distance: float) -> None:
        self.index, self.time, self.distance = index, time, distance
        super().__init__(f'sample {index} at t={time:.6g} s lies on the z0 axis (distance '
                         f'{distance:.3g} m): theta1 is undefined there')


class EvaluationError(DimoptError):
    """An evaluation through an outside evaluator (e.g. the ROS graph) failed."""
