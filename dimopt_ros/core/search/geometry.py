"""The reach of a design: the paths' distances from joint 2, the clearance of the fold, and the
coordinates searched in (the free lengths, or the box of the global search)."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol, Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InfeasibleError
from ..trajectory import Path
from .settings import (BOX_STEP, E_MIN, FD_STEP_X, FD_STEP_Z, MAX_CLEARANCE, MIN_CLEARANCE,
                       W_MAX, Floats)

if TYPE_CHECKING:
    from .problem import Problem


def segment_distances(path: Path, a1: float) -> tuple[float, float, float, float]:
    """``(d_far, d_near, dd_far/da1, dd_near/da1)`` of the straight path from joint 2.

    The far distance is at an end point; the near one at the segment's closest point.
    Sampled paths (not straight lines) use their samples.
    """
    j2 = np.array([0.0, 0.0, a1])
    if path.spec is not None:
        p0, p1 = np.asarray(path.spec.start), np.asarray(path.spec.goal)
        ends = np.stack([p0, p1])
        u = p1 - p0
        s = np.clip(np.dot(j2 - p0, u) / np.dot(u, u), 0.0, 1.0)
        near_pt = p0 + s * u
    else:
        ends = path.positions
        near_pt = path.positions[np.argmin(np.linalg.norm(path.positions - j2, axis=1))]
    d_ends = np.linalg.norm(ends - j2, axis=1)
    k = int(np.argmax(d_ends))
    d_far = float(d_ends[k])
    d_near = float(np.linalg.norm(near_pt - j2))
    dfar = float((a1 - ends[k, 2]) / d_far)
    dnear = float((a1 - near_pt[2]) / d_near) if d_near > 0 else 0.0
    return d_far, d_near, dfar, dnear


def task_distances(paths: Sequence[Path], a1: float) -> tuple[float, float, float, float]:
    """:func:`segment_distances` over every path: the farthest far distance and the
    nearest near one (with their derivatives with respect to a1)."""
    ds = [segment_distances(p, a1) for p in paths]
    far = max(ds, key=lambda d: d[0])
    near = min(ds, key=lambda d: d[1])
    return far[0], near[1], far[2], near[3]


class Space(Protocol):
    """Coordinates z of the free variables a local search works in: the lengths
    themselves (:class:`_XSpace`) or a :class:`Box`."""

    def to_x(self, Z: ArrayLike) -> Floats: ...

    def jac(self, Z: ArrayLike) -> Floats: ...

    def fd_steps(self, Z: ArrayLike) -> Floats: ...


class _XSpace:
    """The identity map of the free variables (slsqp and dfp work on the lengths)."""

    def __init__(self, problem: 'Problem') -> None:
        self.problem = problem

    def to_x(self, Z: ArrayLike) -> Floats:
        return np.atleast_2d(np.asarray(Z, dtype=float))

    def jac(self, Z: ArrayLike) -> Floats:
        Z = np.atleast_2d(Z)
        return np.broadcast_to(np.eye(Z.shape[1]), (Z.shape[0], Z.shape[1], Z.shape[1]))

    def fd_steps(self, Z: ArrayLike) -> Floats:
        """Forward steps per design and variable: away from a bound or a reach limit."""
        Z = np.atleast_2d(Z)
        h = FD_STEP_X * np.maximum(1.0, np.abs(Z))
        hi = np.array([b[1] for b in self.problem.bounds()])
        out: Floats = h.copy()
        for d in range(Z.shape[0]):
            for i in range(Z.shape[1]):
                z = Z[d].copy()
                z[i] += h[d, i]
                if z[i] > hi[i] or np.any(self.problem.constraints(z)[0] < 0):
                    out[d, i] = -h[d, i]
        return out


class Box:
    """Box coordinates z of the feasible (a2, a3) region at fixed a1 (see the module):
    y = (log e, artanh t) = z * BOX_STEP, bounds ``lo``/``hi``; the whole box is feasible."""

    def __init__(self, problem: 'Problem') -> None:
        self.problem = problem
        self.s_min, self.s_max = problem.feasible_region()
        self.m = problem.margin_near
        self.dn = problem.d_near
        e_max = self.s_max / self.s_min - 1.0
        self.lo = np.array([math.log(E_MIN), -W_MAX]) / BOX_STEP
        self.hi = np.array([math.log(e_max), W_MAX]) / BOX_STEP
        if not self.hi[0] > self.lo[0]:
            raise InfeasibleError('the feasible region of the links is too thin to search '
                                  f'(a2 + a3 from {self.s_min:.9g} to {self.s_max:.9g} m)')

    def to_x(self, Z: ArrayLike) -> Floats:
        Y = np.atleast_2d(Z) * BOX_STEP
        s = self.s_min * (1.0 + np.exp(Y[:, 0]))
        d = np.tanh(Y[:, 1]) * (self.dn - self.m * s)
        return np.column_stack([0.5 * (s + d), 0.5 * (s - d)])

    def to_z(self, X: ArrayLike) -> Floats:
        X = np.atleast_2d(X)
        s = X[:, 0] + X[:, 1]
        e = np.maximum(s / self.s_min - 1.0, E_MIN)
        t = np.clip((X[:, 0] - X[:, 1]) / (self.dn - self.m * s), -math.tanh(W_MAX),
                    math.tanh(W_MAX))
        z: Floats = np.column_stack([np.log(e), np.arctanh(t)]) / BOX_STEP
        return z

    def jac(self, Z: ArrayLike) -> Floats:
        """dx / dz (D, 2, 2)."""
        Y = np.atleast_2d(Z) * BOX_STEP
        e = np.exp(Y[:, 0])
        s = self.s_min * (1.0 + e)
        ds = self.s_min * e * BOX_STEP[0]
        t = np.tanh(Y[:, 1])
        width = self.dn - self.m * s
        dd0 = -t * self.m * ds
        dd1 = width * (1.0 - t * t) * BOX_STEP[1]
        J = np.empty((Y.shape[0], 2, 2))
        J[:, 0, 0], J[:, 0, 1] = 0.5 * (ds + dd0), 0.5 * dd1
        J[:, 1, 0], J[:, 1, 1] = 0.5 * (ds - dd0), -0.5 * dd1
        return J

    def fd_steps(self, Z: ArrayLike) -> Floats:
        Z = np.atleast_2d(Z)
        return np.where(Z + FD_STEP_Z > self.hi, -FD_STEP_Z, FD_STEP_Z)


def _clearance(paths: Sequence[Path], d_near: float) -> float:
    """The fold clearance: (longest step between samples / d_near)^2, clipped."""
    ds = max(float(np.max(np.linalg.norm(np.diff(p.positions, axis=0), axis=1)))
             for p in paths)
    if not d_near > 0:
        return MAX_CLEARANCE
    return float(min(max(MIN_CLEARANCE, (ds / d_near) ** 2), MAX_CLEARANCE))
