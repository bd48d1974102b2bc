"""Straight-line task paths with triangular or trapezoidal speed profiles.

All positions are in the base frame [m]; times [s]; speeds [m/s]; accelerations [m/s^2].
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidParameterError
from .validate import choice, integer, positive, vector3

PROFILES = ('triangular', 'trapezoidal')
MAX_SAMPLES = 100_000


@dataclass(frozen=True)
class PathSpec:
    """What defines a path: end points, profile and its timing, number of samples.

    Give ``duration`` or ``peak_speed`` (triangular: one of them, or ``acceleration``);
    trapezoidal needs ``acceleration`` and one of ``duration`` / ``peak_speed``.
    ``samples`` is the number of instants N (N - 1 equal intervals, ends included).
    """

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    duration: Optional[float] = None
    peak_speed: Optional[float] = None
    acceleration: Optional[float] = None
    samples: int = 101
    profile: str = 'triangular'

    def __post_init__(self) -> None:
        start = vector3('start', self.start)
        goal = vector3('goal', self.goal)
        object.__setattr__(self, 'start', start)
        object.__setattr__(self, 'goal', goal)
        if math.dist(start, goal) <= 1e-9:
            raise InvalidParameterError('goal', list(goal), 'must differ from start')
        choice('profile', self.profile, PROFILES)
        integer('samples', self.samples, 2, MAX_SAMPLES)
        for name in ('duration', 'peak_speed', 'acceleration'):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, positive(name, value))
        given = [n for n in ('duration', 'peak_speed') if getattr(self, n) is not None]
        if self.profile == 'triangular':
            if len(given) + (self.acceleration is not None) != 1:
                raise InvalidParameterError(
                    'duration', self.duration,
                    'a triangular profile takes exactly one of duration, peak_speed, '
                    'acceleration')
        else:
            if self.acceleration is None or len(given) != 1:
                raise InvalidParameterError(
                    'acceleration', self.acceleration,
                    'a trapezoidal profile takes acceleration and one of duration, '
                    'peak_speed')
        self.timing()   # raises if the timing values cannot all hold

    @property
    def length(self) -> float:
        """Path length [m]."""
        return math.dist(self.start, self.goal)

    def timing(self) -> tuple[float, float, float]:
        """``(duration, peak_speed, acceleration)`` of the profile."""
        L = self.length
        if self.profile == 'triangular':
            if self.duration is not None:
                T = self.duration
            elif self.peak_speed is not None:
                T = 2.0 * L / self.peak_speed
            else:
                T = 2.0 * math.sqrt(L / self.acceleration)
            return T, 2.0 * L / T, 4.0 * L / (T * T)
        A = self.acceleration
        if self.peak_speed is not None:
            v = min(self.peak_speed, math.sqrt(A * L))  # cannot reach it: triangular
            return L / v + v / A, v, A
        T = self.duration
        disc = A * A * T * T - 4.0 * A * L
        if disc < 0.0:
            raise InvalidParameterError(
                'duration', T, f'too short for acceleration {A:g} m/s^2 over {L:g} m '
                f'(needs >= {2.0 * math.sqrt(L / A):.6g} s)')
        v = 0.5 * (A * T - math.sqrt(disc))
        return T, v, A


@dataclass(frozen=True)
class Path:
    """A sampled path: N times and N x 3 positions, velocities, accelerations.

    ``spec`` is the spec it was made from, or None for a path given as arrays.
    """

    spec: Optional[PathSpec]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    accelerations: NDArray[np.float64]
    cache: dict = field(default_factory=dict, compare=False, repr=False)  # derived data

    @property
    def samples(self) -> int:
        return int(self.times.shape[0])

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def sample_profile(spec: PathSpec) -> tuple[NDArray[np.float64], ...]:
    """Arc length s(t) [m], speed [m/s] and tangential acceleration [m/s^2] at N times."""
    T, v, A = spec.timing()
    L = spec.length
    t = np.linspace(0.0, T, spec.samples)
    ta = v / A                      # end of the acceleration phase
    tc = T - ta                     # start of the deceleration phase
    acc_phase = t < ta
    dec_phase = t > tc
    s = np.where(acc_phase, 0.5 * A * t * t, v * (t - 0.5 * ta))
    s = np.where(dec_phase, L - 0.5 * A * (T - t) ** 2, s)
    sd = np.where(acc_phase, A * t, np.where(dec_phase, A * (T - t), v))
    sdd = np.where(acc_phase, A, np.where(dec_phase, -A, 0.0))
    if spec.profile == 'triangular':   # no cruise phase: the midpoint decelerates
        sdd = np.where(acc_phase, A, -A)
    s[-1] = L
    sd[0] = sd[-1] = 0.0
    return t, s, sd, sdd


def make_path(spec: PathSpec) -> Path:
    """Sample the straight line ``start -> goal`` under the spec's speed profile."""
    t, s, sd, sdd = sample_profile(spec)
    p0 = np.asarray(spec.start)
    u = (np.asarray(spec.goal) - p0) / spec.length
    return Path(spec, t, p0 + s[:, None] * u, sd[:, None] * u, sdd[:, None] * u)


def path_from_arrays(times: Sequence[float], positions, velocities, accelerations,
                     spec: Optional[PathSpec] = None) -> Path:
    """Build a :class:`Path` from arrays (e.g. a received message), validating them."""
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise InvalidParameterError('times', t.shape, 'must hold at least 2 samples')
    if t.shape[0] > MAX_SAMPLES:
        raise InvalidParameterError('times', t.shape[0], f'more than {MAX_SAMPLES} samples')
    out = []
    for name, arr in (('positions', positions), ('velocities', velocities),
                      ('accelerations', accelerations)):
        a = np.asarray(arr, dtype=float)
        if a.size != 3 * t.shape[0]:
            raise InvalidParameterError(
                name, a.size, f'must hold 3 values per sample ({3 * t.shape[0]})')
        a = a.reshape(-1, 3)
        if not np.all(np.isfinite(a)):
            raise InvalidParameterError(name, 'non-finite', 'must be finite')
        out.append(a)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise InvalidParameterError('times', 'non-increasing or non-finite',
                                    'must increase strictly')
    return Path(spec, t - t[0], out[0], out[1], out[2])
