"""Straight-line task paths with triangular or trapezoidal speed profiles.

All positions are in the base frame [m]; times [s]; speeds [m/s]; accelerations [m/s^2].

Knots. The speed profiles are piecewise constant in acceleration: a triangular profile
has two phases (accelerate, decelerate) and one interior knot at T/2, a trapezoidal one
three phases (accelerate, cruise, decelerate) and two knots, at the end of the
acceleration phase and at the start of the deceleration phase (a trapezoidal spec that
cannot reach its speed is triangular, with one knot). The acceleration jumps at a knot,
so a sampled :class:`Path` carries every interior knot twice: two rows at the same
instant with the same position and velocity, the first with the acceleration of the
phase that ends there, the second with that of the phase that starts there. So a spec of
``samples`` = N instants gives N + K rows (K = number of interior knots), and
``Path.times`` is non-decreasing: a repeated instant is a knot. The trapezoidal rule over
such rows integrates each smooth phase on its own (the zero-length interval between the
two rows of a knot carries no weight), which keeps its O(dt^2) error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Hashable, Optional, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidParameterError
from .validate import choice, integer, positive, vector3

PROFILES = ('triangular', 'trapezoidal')
MAX_SAMPLES = 100_000          # instants N of a spec
# the timing values a profile may take (and derive): beyond them the path is not a robot's
TIMING_BOUNDS = {'duration': (1e-6, 1e7), 'peak_speed': (1e-9, 1e6),
                 'acceleration': (1e-9, 1e9)}
TIMING_UNITS = {'duration': 's', 'peak_speed': 'm/s', 'acceleration': 'm/s^2'}
MAX_ROWS = MAX_SAMPLES + 2     # rows of any path: N instants and at most 2 knots of a spec
CRUISE_TOLERANCE = 1e-9        # a cruise shorter than this fraction of T is no phase


@dataclass(frozen=True)
class PathSpec:
    """What defines a path: end points, profile and its timing, number of instants.

    Give ``duration`` or ``peak_speed`` (triangular: one of them, or ``acceleration``);
    trapezoidal needs ``acceleration`` and one of ``duration`` / ``peak_speed``.
    ``samples`` is the number of distinct instants N, ends and the profile's knots
    included (so at least one more than the profile has phases: 3 triangular, 4
    trapezoidal with a cruise). The N - 1 intervals are shared out over the phases in
    proportion to their durations (each at least one; largest remainder), with equal
    intervals within a phase; the path then has N + K rows (K interior knots, each
    carried twice, see the module's docstring).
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
                v = positive(name, value)
                lo, hi = TIMING_BOUNDS[name]
                if not lo <= v <= hi:
                    raise InvalidParameterError(name, value, f'must be in [{lo:g}, {hi:g}] '
                                                f'{TIMING_UNITS[name]}')
                object.__setattr__(self, name, v)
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
        T, v, A = self.timing()     # raises if the timing values cannot all hold
        for name, value in (('duration', T), ('peak_speed', v), ('acceleration', A)):
            lo, hi = TIMING_BOUNDS[name]
            if not (math.isfinite(value) and lo <= value <= hi):
                raise InvalidParameterError(
                    name, value, f'the profile over {self.length:g} m would need {name} '
                    f'{value:.6g} {TIMING_UNITS[name]}, outside [{lo:g}, {hi:g}]')
        phases = self.phases()
        if self.samples < len(phases) + 1:
            raise InvalidParameterError(
                'samples', self.samples,
                f'must be >= {len(phases) + 1}: the {self.profile} profile has '
                f'{len(phases)} phases, each needs an interval between its knots')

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
                assert self.acceleration is not None      # checked in __post_init__
                T = 2.0 * math.sqrt(L / self.acceleration)
            return T, 2.0 * L / T, 4.0 * L / (T * T)
        A = self.acceleration
        assert A is not None                    # trapezoidal: checked in __post_init__
        if self.peak_speed is not None:
            v = min(self.peak_speed, math.sqrt(A * L))  # cannot reach it: triangular
            return L / v + v / A, v, A
        assert self.duration is not None        # one of duration, peak_speed
        T = self.duration
        disc = A * A * T * T - 4.0 * A * L
        if disc < 0.0:
            raise InvalidParameterError(
                'duration', T, f'too short for acceleration {A:g} m/s^2 over {L:g} m '
                f'(needs >= {2.0 * math.sqrt(L / A):.6g} s)')
        v = 0.5 * (A * T - math.sqrt(disc))
        return T, v, A

    def phases(self) -> tuple[tuple[float, float, float], ...]:
        """The profile's phases of constant tangential acceleration, in time order:
        ``(t_start [s], t_end [s], acceleration [m/s^2])``; the interior phase
        boundaries are the knots. A trapezoid whose cruise would last less than
        ``CRUISE_TOLERANCE`` T is the triangle of the same duration."""
        T, v, A = self.timing()
        ta = v / A
        if self.profile == 'triangular' or T - 2.0 * ta <= CRUISE_TOLERANCE * T:
            A = 4.0 * self.length / (T * T)
            return ((0.0, 0.5 * T, A), (0.5 * T, T, -A))
        return ((0.0, ta, A), (ta, T - ta, 0.0), (T - ta, T, -A))

    def knots(self) -> tuple[float, ...]:
        """Interior knot instants [s] (where the acceleration jumps)."""
        return tuple(p[1] for p in self.phases()[:-1])


def split_intervals(intervals: int, durations: Sequence[float]) -> list[int]:
    """``intervals`` shared out in proportion to ``durations``, each share at least 1
    (largest remainder; ties to the earlier phase). Needs intervals >= len(durations)."""
    total = float(sum(durations))
    ideal = [intervals * d / total for d in durations]
    share = [max(1, math.floor(x)) for x in ideal]
    while sum(share) < intervals:           # the largest remainders get one more
        k = max(range(len(share)), key=lambda i: (ideal[i] - share[i], -i))
        share[k] += 1
    while sum(share) > intervals:           # the minimum of one took too many
        k = min((i for i in range(len(share)) if share[i] > 1),
                key=lambda i: (ideal[i] - share[i], i))
        share[k] -= 1
    return share


@dataclass(frozen=True)
class Path:
    """A sampled path: R rows of times, positions, velocities and accelerations
    (R x 3 arrays). ``times`` is non-decreasing; an instant given twice is a knot of the
    profile (both rows share position and velocity, the first has the acceleration of
    the phase before it, the second of the phase after). So R = N instants + K knots.

    ``spec`` is the spec it was made from, or None for a path given as arrays.
    """

    spec: Optional[PathSpec]
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    accelerations: NDArray[np.float64]
    # derived data
    cache: dict[Hashable, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def samples(self) -> int:
        """Number of rows R of the arrays (knots counted twice; see ``instants``)."""
        return int(self.times.shape[0])

    @property
    def knots(self) -> NDArray[np.intp]:
        """Row indices k of the knots: rows k and k + 1 share their instant."""
        return np.flatnonzero(self.times[1:] == self.times[:-1])

    @property
    def instants(self) -> int:
        """Number of distinct instants N (rows minus knots)."""
        return self.samples - int(self.knots.size)

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def sample_profile(spec: PathSpec) -> tuple[NDArray[np.float64], ...]:
    """Times t, arc length s(t) [m], speed [m/s] and tangential acceleration [m/s^2] at
    the N instants of the spec, each interior knot given twice (N + K rows): each phase is
    sampled from its start, so the two rows of a knot share s and speed exactly."""
    L = spec.length
    phases = spec.phases()
    share = split_intervals(spec.samples - 1, [t1 - t0 for t0, t1, _ in phases])
    ts, ss, sds, sdds = [], [], [], []
    s0 = v0 = 0.0
    for (t0, t1, acc), n in zip(phases, share):
        t = np.linspace(t0, t1, n + 1)
        tau = t - t0
        s = s0 + v0 * tau + 0.5 * acc * tau * tau
        sd = v0 + acc * tau
        ts.append(t)
        ss.append(s)
        sds.append(sd)
        sdds.append(np.full_like(t, acc))
        s0, v0 = float(s[-1]), float(sd[-1])
    t, s, sd, sdd = (np.concatenate(x) for x in (ts, ss, sds, sdds))
    s[-1] = L
    sd[0] = sd[-1] = 0.0
    return t, s, sd, sdd


def make_path(spec: PathSpec) -> Path:
    """Sample the straight line ``start -> goal`` under the spec's speed profile
    (N instants, N + K rows)."""
    t, s, sd, sdd = sample_profile(spec)
    p0 = np.asarray(spec.start)
    u = (np.asarray(spec.goal) - p0) / spec.length
    return Path(spec, t, p0 + s[:, None] * u, sd[:, None] * u, sdd[:, None] * u)


def path_from_arrays(times: Sequence[float], positions: ArrayLike, velocities: ArrayLike,
                     accelerations: ArrayLike,
                     spec: Optional[PathSpec] = None) -> Path:
    """Build a :class:`Path` from arrays (e.g. a received message), validating them.

    ``times`` (R,) must be finite and non-decreasing, with at most two rows at one
    instant (a knot), never at the first or the last instant, and at most ``MAX_ROWS``
    rows; the two rows of a knot must share position and velocity (to 1e-9 of the
    largest value). The others are R x 3 (or 3 R flat). Times are shifted to start at 0.
    """
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise InvalidParameterError('times', t.shape, 'must hold at least 2 samples')
    if t.shape[0] > MAX_ROWS:
        raise InvalidParameterError('times', t.shape[0], f'more than {MAX_ROWS} samples')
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
    if not np.all(np.isfinite(t)):
        raise InvalidParameterError('times', 'non-finite', 'must be finite')
    dt = np.diff(t)
    if np.any(dt < 0.0):
        k = int(np.flatnonzero(dt < 0.0)[0])
        raise InvalidParameterError('times', f'{t[k]:.9g} then {t[k + 1]:.9g} at row {k}',
                                    'must not decrease')
    same = dt == 0.0
    if same[0] or same[-1]:
        raise InvalidParameterError('times', 'repeated first or last instant',
                                    'a knot (repeated instant) must be interior')
    if np.any(same[1:] & same[:-1]):
        k = int(np.flatnonzero(same[1:] & same[:-1])[0])
        raise InvalidParameterError('times', f'{t[k]:.9g} at rows {k}..{k + 2}',
                                    'at most two rows (a knot) may share an instant')
    knots = np.flatnonzero(same)
    for name, a in zip(('positions', 'velocities'), out[:2]):
        gap = np.abs(a[knots + 1] - a[knots])
        if gap.size and gap.max() > 1e-9 * max(1.0, float(np.max(np.abs(a)))):
            k = int(knots[np.argmax(gap.max(axis=1))])
            raise InvalidParameterError(name, f'rows {k} and {k + 1}',
                                        'the two rows of a knot must be equal')
    return Path(spec, t - t[0], out[0], out[1], out[2])
