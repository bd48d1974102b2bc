"""The search over link lengths: the default global search, SLSQP with the exact gradient,
and DFP with a mixed penalty (the paper).

Variables are (a2, a3) with a1 fixed, or (a1, a2, a3) with ``optimize_a1`` (slsqp, dfp).
The reach constraints over every path of the task, with margin m (the fraction of reach
kept clear of the singularities), are
    g_far  = (1 - m_far)(a2 + a3) - d_far(a1)           >= 0
    g_near = d_near(a1) - |a2 - a3| - m_near (a2 + a3)   >= 0   (as two smooth constraints)
where d_far / d_near are the farthest / nearest distances of the paths from joint 2,
m_far = max(m, 1e-8) and m_near = max(m, clearance). The clearance keeps the fold
singularity resolved by the samples: a design folded at the path's nearest point has
torques that blow up between two samples, where the sampled objective cannot see them
(it drops to a spurious minimum on the limit itself), so the search keeps
|a2 - a3| + m (a2 + a3) at least (ds / d_near)^2 of reach below d_near, ds the longest
step between samples (clipped to [1e-6, 0.01]). The far point of a straight path is an
end point, at rest: there the objective is continuous up to the limit.

With ``torque_limits`` (a :class:`~dimopt_ros.core.task.Task`'s) every method also keeps
|tau_i(t)| <= tau_max,i on every row of every path: SLSQP (and the global search's
refinement) as smooth constraints per row and joint with their exact jacobians, DFP as
an exterior penalty. When no design meets them the search raises
:class:`~dimopt_ros.core.errors.InfeasibleError` saying which joint and by how much.

Every evaluation goes through an evaluator ``(links (D, 3), Request) -> [PathScores]``
(:mod:`dimopt_ros.core.score`): in-process by default, or the ROS graph. Each call is one
round. An evaluator that answers without gradients (although asked) switches the search
to forward finite differences (each gradient: the design and one step per variable, in
the same round).

The global search (``method='global'``) works in box coordinates z of the feasible region
(:class:`Box`): y0 = log(e), e = (a2 + a3) / s_min - 1 the stretch beyond the far limit,
and y1 = artanh(t), t = (a2 - a3) / (d_near - m_near (a2 + a3)) in (-1, 1) across the fold
limits; both are logarithmic near their limits, where the optima often sit. It evaluates a
coarse 4 x 8 grid (values only, one round), takes the best local minima of the grid
(3 basins) and refines them together with a trust-region quasi-Newton method on log U
(exact or finite-difference gradients, damped BFGS, box constraints): each round one
batch with one design per basin still running; a basin stops when its model predicts less
than ``tolerance`` (relative) of decrease, when it meets a better one, or when its model's
minimum over the whole box is worse than the best basin's value (by 0.1 %). Deep in a
logarithmic end a basin may try the box's limit itself in one step. With torque limits
the grid's best basins (penalised by their excess torque) are refined by SLSQP in box
coordinates, in lockstep, with the constraints instead. Measured (bench/bench_search.py):
39-44 evaluations and 8-12 rounds on average (at most 49 and 17) on the paper's 195 cases
and 180 varied ones, within 1e-6 of a polished dense grid on every one; 56-70 with
finite differences (at most 86).

``max_evaluations`` (0 = none) is a budget: the search stops there with the best feasible
design so far, ``converged`` False and a message saying so.
"""
from __future__ import annotations

import math
import threading
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Iterator, Optional, Protocol, Sequence, Union, \
    cast

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize, nnls

from .errors import DimoptError, InfeasibleError, InvalidParameterError
from .evaluate import Evaluation, Material, check_links
from .kinematics import MIN_MARGIN
from .objective import OBJECTIVES
from .score import DEFAULT_MEMORY, InProcessEvaluator, PathScores, Request, \
    scores_from_evaluation
from .settings import check_settings, setting
from .task import Task, TaskPath
from .trajectory import Path, PathSpec

METHODS = ('global', 'slsqp', 'dfp')
Evaluator = Callable[[NDArray[np.float64], Request], list[PathScores]]
Floats = NDArray[np.float64]
# what a local search returns: (free lengths x, objective, converged, message)
LocalResult = tuple[Floats, float, Union[bool, np.bool_], str]

FAR_CLEARANCE = 1e-8          # fraction of reach kept from the stretch limit, at least
MIN_CLEARANCE = 1e-6          # ... and from the fold limit (see the module's docstring)
MAX_CLEARANCE = 0.01
LIMIT_TOLERANCE = 1e-9        # relative: a design within tau_max (1 + this) meets it
E_MIN = 1e-12                 # smallest stretch e of the box coordinates
W_MAX = math.atanh(1.0 - 1e-12)
BOX_STEP = np.array([2.0, 1.0])          # z = y / BOX_STEP
GRID_LOG_E = (-8.0, -6.0, -4.0, -2.0)    # the coarse grid: log e levels ...
GRID_W = (0.4, 1.3, 2.5, 4.0)            # ... and +-artanh(t) levels
BASINS = 3
FD_STEP_Z = 1e-6              # forward-difference step in box coordinates
FD_STEP_X = 1e-7              # ... and in link lengths (relative to max(1, |x|)) [m]


@dataclass(frozen=True)
class SearchSettings:
    """How to search."""

    method: str = setting('global', 'search method', choices=METHODS)
    objective: str = setting('effort', 'objective to minimise', choices=OBJECTIVES)
    margin: float = setting(0.0, 'fraction of reach kept clear of the stretched and folded '
                            'singularities', lo=0.0, hi=0.5, hi_open=True)
    a1: float = setting(1.0, 'length of link 1 (fixed unless optimize_a1)', unit='m',
                        lo=0.0, lo_open=True, hi=100.0)
    optimize_a1: bool = setting(False, 'optimise a1 too (slsqp and dfp only)')
    a1_bounds: tuple[float, ...] = setting((0.1, 3.0), 'bounds of a1 when optimised',
                                           unit='m', lo=0.0, lo_open=True, hi=100.0)
    min_length: float = setting(0.01, 'lower bound of a2 and a3', unit='m', lo=0.0,
                                lo_open=True, hi=10.0)
    max_reach_factor: float = setting(3.0, 'a2 + a3 at most this times the farthest '
                                      'distance', lo=1.0, lo_open=True, hi=100.0)
    initial: Optional[tuple[float, ...]] = setting(
        None, 'start design of slsqp and dfp: (a2, a3), or (a1, a2, a3) with optimize_a1',
        unit='m', lo=0.0, lo_open=True, optional=True, kind=tuple)
    seed: int = setting(0, 'seed of the search (recorded; every method is deterministic)',
                        lo=0, hi=2 ** 63 - 1)
    max_iterations: int = setting(300, 'iterations of a local search', lo=1, hi=100_000)
    max_evaluations: int = setting(0, 'budget of designs evaluated (0 = none): the search '
                                   'stops there with the best feasible design so far',
                                   lo=0, hi=10 ** 9)
    tolerance: float = setting(1e-9, 'relative decrease of the objective below which a '
                               'local search has converged', lo=1e-15, hi=0.1)
    memory_mb: float = setting(DEFAULT_MEMORY / 1e6, 'working arrays of the in-process '
                               'evaluation at most', unit='MB', lo=1.0, hi=1e6)

    def __post_init__(self) -> None:
        check_settings(self)
        lo, hi = self.a1_bounds if len(self.a1_bounds) == 2 else (0.0, 0.0)
        if len(self.a1_bounds) != 2 or not lo < hi:
            raise InvalidParameterError('a1_bounds', self.a1_bounds, 'must be (lo, hi), lo < hi')
        if self.initial is not None:
            n = 3 if self.optimize_a1 else 2
            if len(self.initial) != n:
                raise InvalidParameterError('initial', self.initial, f'must hold {n} lengths')


class BudgetExhausted(DimoptError):
    """The search reached ``max_evaluations`` (caught by :func:`optimize`)."""


@dataclass(frozen=True)
class Record:
    """One evaluated design of the history: ``objective`` is None when the design cannot
    follow a path; ``feasible`` also needs the torque limits met."""

    links: tuple[float, float, float]
    objective: Optional[float]
    feasible: bool
    stage: str


@dataclass(frozen=True)
class PathResult:
    """One path's share of the optimum: its objective value, weight and peak torques."""

    objective: float
    weight: float
    peak_torque: tuple[float, float, float]     # [N m], max |tau_i| over the path
    # limit - peak per joint [N m] (inf: none)
    torque_margin: Optional[tuple[float, ...]] = None


@dataclass(frozen=True)
class SearchResult:
    """The optimum and how it was found."""

    links: tuple[float, float, float]
    ratio: float
    objective: float                 # the task's objective (weighted over its paths)
    evaluations: int                 # designs evaluated
    rounds: int                      # evaluator calls (batches)
    gradient_norm: Optional[float]   # |d objective / d free lengths| at the optimum
    converged: bool
    message: str
    method: str
    objective_name: str
    far_distance: float
    near_distance: float
    margin: float
    clearance: float                 # the fold clearance kept (see the module)
    seed: int
    settings: dict[str, Any]
    paths: tuple[PathResult, ...] = ()    # PathResult per path
    torque_limits: Optional[tuple[float, ...]] = None
    # limit - peak over the paths, per joint [N m]
    torque_margin: Optional[tuple[float, ...]] = None
    gradient: str = 'exact'          # or 'finite differences'
    history: tuple[Record, ...] = field(default=(), repr=False)

    def to_json(self, with_history: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            'links': list(self.links), 'ratio': self.ratio, 'objective': self.objective,
            'objective_name': self.objective_name, 'evaluations': self.evaluations,
            'rounds': self.rounds, 'converged': self.converged,
            'gradient_norm': self.gradient_norm, 'gradient': self.gradient,
            'message': self.message, 'method': self.method,
            'far_distance': self.far_distance, 'near_distance': self.near_distance,
            'margin': self.margin, 'clearance': self.clearance, 'seed': self.seed,
            'settings': self.settings, 'paths': []}
        for p in self.paths:
            row: dict[str, Any] = {'objective': p.objective, 'weight': p.weight,
                                   'peak_torque': list(p.peak_torque)}
            if p.torque_margin is not None:
                row['torque_margin'] = _finite(p.torque_margin)
            out['paths'].append(row)
        if self.torque_limits is not None:      # a joint without a limit: null
            out['torque_limits'] = _finite(self.torque_limits)
            assert self.torque_margin is not None   # set with the limits
            out['torque_margin'] = _finite(self.torque_margin)
        if with_history:
            out['history'] = [asdict(r) for r in self.history]
        return out


def _finite(values: Iterable[float]) -> list[Optional[float]]:
    return [float(v) if math.isfinite(v) else None for v in values]


def _triple(values: Iterable[Any]) -> tuple[float, float, float]:
    """Three values (a design's lengths, a joint triple) as a tuple of floats."""
    return cast('tuple[float, float, float]', tuple(map(float, values)))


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


@dataclass
class Batch:
    """What one round gave for D designs (rows of free variables)."""

    values: NDArray[np.float64]           # (D,) the task's objective, inf where infeasible
    gradients: Optional[NDArray[np.float64]]   # (D, nvar) or None
    feasible: NDArray[np.bool_]           # (D,) every path reachable, value finite
    excess: NDArray[np.float64]           # (D,) max_i peak_i / limit_i - 1 (-inf: no limits)
    path_values: NDArray[np.float64]      # (P, D)
    path_peaks: NDArray[np.float64]       # (P, D, 3)
    cons: Optional[NDArray[np.float64]] = None    # (D, m) torque constraints (>= 0)
    cjac: Optional[NDArray[np.float64]] = None    # (D, m, nvar)

    def __iter__(self) -> Iterator[Any]:  # values, gradients, feasible = batch
        return iter((self.values, self.gradients, self.feasible))

    def take(self, idx: Any) -> 'Batch':
        return Batch(self.values[idx], None if self.gradients is None else
                     self.gradients[idx], self.feasible[idx], self.excess[idx],
                     self.path_values[:, idx], self.path_peaks[:, idx],
                     None if self.cons is None else self.cons[idx],
                     None if self.cjac is None else self.cjac[idx])


@dataclass
class Point:
    """One design as the local searches see it (objective value and gradient with
    respect to the search's own variables)."""

    z: NDArray[np.float64]
    x: NDArray[np.float64]
    value: float
    grad: Optional[NDArray[np.float64]]
    ok: bool
    excess: float
    cons: Optional[NDArray[np.float64]] = None
    cjac: Optional[NDArray[np.float64]] = None
    gx: Optional[NDArray[np.float64]] = None     # gradient w.r.t. the free lengths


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


class Problem:
    """The optimisation problem: the task, material, settings and the evaluator behind
    them. Counts every design evaluated (``evaluations``) and every round (``batches``),
    keeps the ``history``, calls ``observer(problem)`` after every round.

    ``task``: a :class:`~dimopt_ros.core.task.Task`, or one PathSpec or Path.
    ``evaluator``: ``(links (D, 3), Request) -> list[PathScores]`` (one per path); an
    evaluator of the former kind, ``(links, gradient) -> Evaluation`` on a one-path task,
    is accepted too.
    """

    def __init__(self, task: Union[Task, TaskPath, PathSpec, Path],
                 material: Material = Material(),
                 settings: SearchSettings = SearchSettings(),
                 evaluator: Optional[Callable[..., Any]] = None,
                 observer: Optional[Callable[['Problem'], None]] = None) -> None:
        if not isinstance(material, Material):
            raise InvalidParameterError('material', type(material).__name__,
                                        'must be a Material')
        if not isinstance(settings, SearchSettings):
            raise InvalidParameterError('settings', type(settings).__name__,
                                        'must be SearchSettings')
        if not isinstance(task, (Task, TaskPath, PathSpec, Path)):
            raise InvalidParameterError('task', type(task).__name__,
                                        'must be a Task, a PathSpec or a Path')
        self.task = Task.of(task)
        self.paths = self.task.sampled()
        self.path = self.paths[0]
        self.weights = np.asarray(self.task.weights, dtype=float)
        self.limits = (None if self.task.torque_limits is None
                       else np.asarray(self.task.torque_limits, dtype=float))
        self.material = material
        self.settings = settings
        self.evaluator: Callable[..., Any] = evaluator or InProcessEvaluator(
            self.paths, material, settings.memory_mb * 1e6)
        self.observer = observer
        self.history: list[Record] = []
        self.evaluations = 0
        self.batches = 0
        self.gradient_free = False          # the evaluator gave no gradient when asked
        self.nvar = 3 if settings.optimize_a1 else 2
        self._distances = task_distances(self.paths, settings.a1)
        self.d_far, self.d_near = self._distances[:2]
        self.clearance = _clearance(self.paths, self.d_near)
        self.margin = max(settings.margin, FAR_CLEARANCE, MIN_MARGIN)
        self.margin_near = max(settings.margin, self.clearance)
        self._scale: Optional[float] = None
        # (x, value, gradient) of the last design
        self._last: Optional[tuple[Floats, float, Floats]] = None
        self._best: Optional[Record] = None
        # links bytes -> (path values, peaks)
        self._memo: dict[bytes, tuple[Floats, Floats]] = {}
        self._xspace = _XSpace(self)
        self._lock = threading.Lock()

    @property
    def rounds(self) -> int:
        return self.batches

    # -- geometry -------------------------------------------------------------------
    def links(self, x: ArrayLike) -> NDArray[np.float64]:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.nvar == 3:
            return x.copy()
        return np.column_stack([np.full(x.shape[0], self.settings.a1), x])

    def constraints(self, x: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``g (3,) >= 0`` and its jacobian (3, nvar), in units of d_far."""
        x = np.asarray(x, dtype=float)
        a1, a2, a3 = self.links(x)[0]
        d_far, d_near, dfar, dnear = (self._distances if self.nvar == 2 else
                                      task_distances(self.paths, a1))
        m, mn = self.margin, self.margin_near
        g = np.array([(1 - m) * (a2 + a3) - d_far,
                      d_near - (a2 - a3) - mn * (a2 + a3),
                      d_near - (a3 - a2) - mn * (a2 + a3)])
        jac = np.array([[-dfar, 1 - m, 1 - m],
                        [dnear, -1 - mn, 1 - mn],
                        [dnear, 1 - mn, -1 - mn]])
        if self.nvar == 2:
            jac = jac[:, 1:]
        return g / self.d_far, jac / self.d_far

    def bounds(self) -> list[tuple[float, ...]]:
        hi = self.settings.max_reach_factor * self.d_far
        b = [(self.settings.min_length, hi)] * 2
        return ([tuple(self.settings.a1_bounds)] if self.nvar == 3 else []) + b

    def feasible_region(self) -> tuple[float, float]:
        """``(s_min, s_max)`` of a2 + a3 such that a design with a2 = a3 is feasible."""
        s_min = self.d_far / (1 - self.margin)
        s_max = min(self.settings.max_reach_factor * self.d_far,
                    self.d_near / self.margin_near)
        if not s_max > s_min * (1 + 1e-9):
            raise InfeasibleError(
                f'no design can follow this path with margin {self.settings.margin:g}: '
                f'farthest distance from joint 2 {self.d_far:.6g} m, nearest '
                f'{self.d_near:.6g} m (the path passes too close to joint 2)')
        return s_min, s_max

    def from_unit(self, s_frac: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
        """Designs (a2, a3) from unit coordinates: s_frac in [0, 1] along a2 + a3,
        t in (-1, 1) across |a2 - a3| (both arrays)."""
        s_min, s_max = self.feasible_region()
        s = s_min + (s_max - s_min) * np.asarray(s_frac)
        diff = np.asarray(t) * (self.d_near - self.margin_near * s)
        return np.column_stack([0.5 * (s + diff), 0.5 * (s - diff)])

    def default_start(self) -> NDArray[np.float64]:
        if self.settings.initial is not None:
            return np.asarray(self.settings.initial, dtype=float)
        x = self.from_unit(np.array([0.1]), np.array([0.0]))[0]
        return np.concatenate([[self.settings.a1], x]) if self.nvar == 3 else x

    # -- evaluation -----------------------------------------------------------------
    def _ask(self, links: Floats, gradient: bool, jacobians: bool) -> list[PathScores]:
        request = Request(gradient, jacobians, self.settings.objective)
        out = self.evaluator(links, request)
        if isinstance(out, Evaluation):     # an evaluator of the former protocol
            out = [scores_from_evaluation(out, self.settings.objective, gradient, jacobians)]
        if not isinstance(out, (list, tuple)) or len(out) != len(self.paths) or \
                not all(isinstance(s, PathScores) for s in out):
            raise DimoptError(f'the evaluator must answer one PathScores per path '
                              f'({len(self.paths)}), not {type(out).__name__}')
        D = links.shape[0]
        for s in out:
            if s.value.shape != (D,) or s.peak.shape != (D, 3):
                raise DimoptError('the evaluator answered scores of the wrong size')
        return list(out)

    def evaluate(self, X: ArrayLike, gradient: bool, stage: str,
                 jacobians: bool = False) -> Batch:
        """Evaluate designs X (D x nvar) in one round: the task's objective, gradients
        (if asked and the evaluator gives them), feasibility, torque excess."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        budget = self.settings.max_evaluations
        exhausted = False
        if budget:
            left = budget - self.evaluations
            if left <= 0:
                raise BudgetExhausted(f'the budget of {budget} evaluations is spent')
            if X.shape[0] > left:
                X, exhausted = X[:left], True
        links = self.links(X)
        scores = self._ask(links, gradient, jacobians and self.limits is not None)
        D = links.shape[0]
        values, grads, feasible, path_values, path_peaks = self._combine(scores, gradient)
        have = grads is not None
        if gradient and not have:
            self.gradient_free = True
        if grads is not None and self.nvar == 2:
            grads = grads[:, 1:]
        if self.limits is not None:
            excess = np.max(np.where(feasible[None, :, None], path_peaks, np.inf)
                            / self.limits, axis=(0, 2)) - 1.0
        else:
            excess = np.full(D, -np.inf)
        cons = cjac = None
        if jacobians and self.limits is not None:
            cons, cjac = self._torque_constraints(scores, feasible, have)
        with self._lock:
            self.evaluations += D
            for i in range(D):
                ok = bool(feasible[i])
                within = bool(ok and excess[i] <= LIMIT_TOLERANCE)
                rec = Record(_triple(links[i]), float(values[i]) if ok else None,
                             within, stage)
                self.history.append(rec)
                if ok:
                    self._memo[links[i].tobytes()] = (path_values[:, i].copy(),
                                                      path_peaks[:, i].copy())
                if within and (self._best is None or values[i] < self._best.objective):
                    self._best = rec
            self.batches += 1
        if self.observer is not None:
            self.observer(self)
        batch = Batch(values, grads, feasible, excess, path_values, path_peaks, cons, cjac)
        if exhausted:
            raise BudgetExhausted(f'the budget of {budget} evaluations is spent')
        return batch

    def _combine(self, scores: Sequence[PathScores], gradient: bool
                 ) -> tuple[Floats, Optional[Floats], NDArray[np.bool_], Floats, Floats]:
        """The task's objective (D,) from the paths' scores (sum_k w_k f_k; peak: the
        largest), its gradient (D, 3) (None unless every path has one), feasibility, the
        paths' values (P, D) and peaks (P, D, 3)."""
        D = scores[0].value.shape[0]
        path_values = np.stack([s.value for s in scores])
        path_peaks = np.stack([s.peak for s in scores])
        feasible = np.all([s.feasible for s in scores], axis=0) & \
            np.all(np.isfinite(path_values), axis=0)
        have = gradient and all(s.gradient is not None for s in scores)
        grads: Optional[Floats] = None
        if self.settings.objective == 'peak':
            k = np.argmax(np.where(np.isfinite(path_values), path_values, np.inf), axis=0)
            values = path_values[k, np.arange(D)]
            if have:
                grads = np.stack([cast(Floats, s.gradient) for s in scores])[k, np.arange(D)]
        else:
            values = np.einsum('p,pd->d', self.weights, np.where(feasible, path_values, 0.0))
            if have:
                grads = np.einsum('p,pdj->dj', self.weights,
                                  np.stack([cast(Floats, s.gradient) for s in scores]))
        values = np.where(feasible, values, np.inf)
        if grads is not None:
            grads = np.where(feasible[:, None], grads, 0.0)
        return values, grads, feasible, path_values, path_peaks

    def objective_at(self, links: ArrayLike) -> float:
        """The task's objective at one design (a1, a2, a3) [m] through the evaluator,
        neither counted nor kept in the history (inf if it cannot follow a path)."""
        links = check_links(links)[:1]
        return float(self._combine(self._ask(links, False, False), False)[0][0])

    def _torque_constraints(self, scores: Sequence[PathScores], feasible: NDArray[np.bool_],
                            have: bool) -> tuple[Floats, Optional[Floats]]:
        """c = 1 - LIMIT_TOLERANCE -+ tau / tau_max >= 0 for every row, joint and path
        (D, m), and with gradients their jacobians (D, m, nvar)."""
        cols = slice(1, 3) if self.nvar == 2 else slice(0, 3)
        limits = self.limits
        assert limits is not None               # asked for only with torque limits
        parts: list[Floats] = []
        jparts: list[Floats] = []
        for s in scores:
            if s.tau is None:
                raise DimoptError('the evaluator answered without the per-row torques '
                                  'that the torque limits need (Request.jacobians)')
            r = s.tau / limits                                   # (D, R, 3)
            parts += [(1 - LIMIT_TOLERANCE) - r, (1 - LIMIT_TOLERANCE) + r]
            if have and s.dtau is not None:
                dr = s.dtau[..., cols] / limits[:, None]         # (D, R, 3, nvar)
                jparts += [-dr, dr]
        D = feasible.shape[0]
        cons = np.concatenate([p.reshape(D, -1) for p in parts], axis=1)
        cons[~feasible] = -1.0
        cjac: Optional[Floats] = None
        if jparts and len(jparts) == len(parts):
            cjac = np.concatenate([p.reshape(D, -1, p.shape[-1]) for p in jparts], axis=1)
        return cons, cjac

    def points(self, Z: ArrayLike, gradient: bool, stage: str, jacobians: bool = False,
               space: Optional[Space] = None) -> list[Point]:
        """Designs Z (in the coordinates of ``space``: a :class:`Box`, or the free lengths
        by default) as :class:`Point`: values and, if asked, gradients with respect to Z
        — exact when the evaluator gives them, forward differences otherwise (the design
        and its steps in the same round)."""
        space = space or self._xspace
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        X = space.to_x(Z)
        D, n = Z.shape
        jac_t = jacobians and self.limits is not None
        if gradient and not self.gradient_free:
            b = self.evaluate(X, True, stage, jacobians)
            if b.gradients is not None:
                J = space.jac(Z)
                g = np.einsum('di,dij->dj', b.gradients, J)
                cj = None if b.cjac is None else np.einsum('dmi,dij->dmj', b.cjac, J)
                return self._as_points(Z, X, b, g, b.cons, cj, b.gradients)
            base, steps = b, space.fd_steps(Z)            # no gradient after all: FD
            Zn = np.concatenate([Z + np.eye(n)[i] * steps[:, i:i + 1] for i in range(n)])
            nb = self.evaluate(space.to_x(Zn), False, stage, jacobians)
        elif gradient:
            steps = space.fd_steps(Z)
            Zn = np.concatenate([Z + np.eye(n)[i] * steps[:, i:i + 1] for i in range(n)])
            both = self.evaluate(np.concatenate([X, space.to_x(Zn)]), False, stage,
                                 jacobians)
            base, nb = both.take(slice(0, D)), both.take(slice(D, None))
        else:
            b = self.evaluate(X, False, stage, jacobians)
            return self._as_points(Z, X, b, None, b.cons, None)
        g = np.zeros((D, n))
        cj = None if not jac_t else np.zeros(cast(Floats, base.cons).shape + (n,))
        okn = np.ones(D, dtype=bool)
        for i in range(n):
            nbi = nb.take(slice(i * D, (i + 1) * D))
            okn &= nbi.feasible
            with np.errstate(invalid='ignore'):
                g[:, i] = (nbi.values - base.values) / steps[:, i]
            if cj is not None:
                assert nbi.cons is not None and base.cons is not None   # as cj
                cj[:, :, i] = (nbi.cons - base.cons) / steps[:, i:i + 1]
        feasible = base.feasible & okn
        g[~feasible] = 0.0
        base = Batch(np.where(feasible, base.values, np.inf), None, feasible, base.excess,
                     base.path_values, base.path_peaks, base.cons, base.cjac)
        return self._as_points(Z, X, base, g, base.cons, cj,
                               g if space is self._xspace else None)

    @staticmethod
    def _as_points(Z: Floats, X: Floats, b: Batch, g: Optional[Floats],
                   cons: Optional[Floats], cjac: Optional[Floats],
                   gx: Optional[Floats] = None) -> list[Point]:
        return [Point(Z[i].copy(), X[i].copy(), float(b.values[i]),
                      None if g is None else g[i].copy(), bool(b.feasible[i]),
                      float(b.excess[i]), None if cons is None else cons[i],
                      None if cjac is None else cjac[i],
                      None if gx is None else gx[i].copy()) for i in range(Z.shape[0])]

    def best(self) -> Optional[Record]:
        """The best feasible design evaluated so far (the first of equals)."""
        return self._best

    def value_and_grad(self, x: ArrayLike, stage: str) -> tuple[float, Floats]:
        """Objective and gradient at one design; the last one is remembered, so asking
        again for the same design (a method's first or last point) costs nothing."""
        x = np.array(x, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2].copy()
        p = self.points(x[None, :], True, stage)[0]
        assert p.grad is not None           # asked for: exact or finite differences
        self.remember(x, p.value, p.grad)
        return p.value, p.grad.copy()

    def remember(self, x: ArrayLike, value: float, grad: ArrayLike) -> None:
        """Make (x, value, grad) the last design :meth:`value_and_grad` knows."""
        self._last = (np.array(x, dtype=float), float(value), np.array(grad, dtype=float))

    def scale(self, x: ArrayLike) -> float:
        """A fixed objective scale (its value at the first start) so that tolerances are
        relative."""
        if self._scale is None:
            self.set_scale(self.value_and_grad(x, 'scale')[0])
        assert self._scale is not None
        return self._scale

    def set_scale(self, value: float) -> float:
        """Fix the objective scale from the value at the first start (if not yet fixed)."""
        if self._scale is None:
            self._scale = abs(value) if math.isfinite(value) and value != 0 else 1.0
        return self._scale


# -- local methods ----------------------------------------------------------------------
def _screen(cons: Optional[NDArray[np.float64]], keep_below: float = 0.75
            ) -> Optional[NDArray[np.intp]]:
    """Indices of the torque constraints a local search carries: those within 75 % of
    their limit at its start (all with ``keep_below`` >= 2)."""
    if cons is None:
        return None
    return np.flatnonzero(cons < keep_below)


def slsqp(problem: Problem, x0: ArrayLike, stage: str = 'slsqp',
          point: Optional[Callable[[Floats], Point]] = None, ftol: float = 1e-14,
          rows: Optional[NDArray[np.intp]] = None, space: Optional[Box] = None
          ) -> LocalResult:
    """SLSQP with the gradient, the reach constraints and, with torque limits, the
    per-row torque constraints; returns (x, f, ok, msg) with x the free lengths.
    ``point(z) -> Point`` defaults to the problem's (one design at a time); ``rows``: the
    torque constraints carried (indices; default: those near their limit at the start,
    all if the end breaks one); ``space``: a :class:`Box` to search in its coordinates
    (``x0`` in them too; the box is the reach constraints)."""
    limits = problem.limits is not None
    x0 = np.asarray(x0, dtype=float)
    memo: list[Optional[Point]] = [None]

    def at(z: ArrayLike) -> Point:
        z = np.asarray(z, dtype=float)
        if memo[0] is None or not np.array_equal(memo[0].z, z):
            memo[0] = (point(z) if point is not None else
                       problem.points(z[None, :], True, stage, limits, space)[0])
            assert memo[0] is not None
            if memo[0].ok and memo[0].gx is not None:
                problem.remember(memo[0].x, memo[0].value, memo[0].gx)
        return memo[0]

    p0 = at(x0)
    f0 = problem.set_scale(p0.value) if problem._scale is None else problem._scale
    big = 1e6

    def fun(x: Floats) -> tuple[float, Floats]:
        p = at(x)
        if not p.ok or not math.isfinite(p.value):
            return big, np.zeros_like(x)
        assert p.grad is not None           # points with gradients
        return p.value / f0, p.grad / f0

    cons = [] if space is not None else [
        {'type': 'ineq', 'fun': lambda x: problem.constraints(x)[0],
         'jac': lambda x: problem.constraints(x)[1]}]
    if limits:
        screened = _screen(p0.cons) if rows is None else rows
        assert screened is not None         # the start has its torque constraints
        keep = screened

        def tfun(x: Floats) -> Floats:
            p = at(x)
            return p.cons[keep] if p.cons is not None else -np.ones(keep.size)

        def tjac(x: Floats) -> Floats:
            p = at(x)
            if p.cjac is None:
                return np.zeros((keep.size, x.size))
            return p.cjac[keep]
        if keep.size:
            cons.append({'type': 'ineq', 'fun': tfun, 'jac': tjac})
    bounds = problem.bounds() if space is None else list(zip(space.lo, space.hi))
    res = minimize(fun, x0, jac=True, method='SLSQP', bounds=bounds, constraints=cons,
                   options={'maxiter': problem.settings.max_iterations, 'ftol': ftol})
    z = np.asarray(res.x)
    p = at(z)
    if limits and rows is None and p.ok and p.cons is not None and \
            np.min(p.cons) < -LIMIT_TOLERANCE and keep.size < p.cons.size:
        return slsqp(problem, z, stage, point, ftol, np.arange(p.cons.size), space)
    return p.x, (p.value if p.ok else math.inf), bool(res.success), str(res.message)


def dfp(problem: Problem, x0: ArrayLike, stage: str = 'dfp') -> LocalResult:
    """Davidon-Fletcher-Powell on a mixed interior-exterior penalty (SUMT), as the paper.

    phi(x; r) = f(x)/f0 + r sum 1/g_j(x) + (1/r) [sum min(0, x - lo)^2
    + sum_rows min(0, c_k(x))^2], with g_j the reach constraints (interior) and c_k the
    torque-limit constraints (exterior); r shrunk ten times per outer stage; each stage
    minimised by DFP with a backtracking line search that stays inside the reach.
    """
    limits = problem.limits is not None
    lo = np.array([b[0] for b in problem.bounds()])
    x = np.asarray(x0, dtype=float)
    g0, _ = problem.constraints(x)
    if np.any(g0 <= 0):
        raise InfeasibleError(f'dfp start {list(x)} violates the reach constraints')
    f0 = problem.scale(x) if not limits else None
    r = 1e-2 * float(np.min(g0))
    memo: dict[bytes, Point] = {}

    def at(x: Floats) -> Point:
        key = x.tobytes()
        if key not in memo:
            memo.clear()
            memo[key] = problem.points(x[None, :], True, stage, limits)[0]
        return memo[key]

    if f0 is None:
        f0 = problem.set_scale(at(x).value) if problem._scale is None else problem._scale

    def phi(x: Floats, r: float) -> tuple[float, Optional[Floats]]:
        g, jac = problem.constraints(x)
        if np.any(g <= 0) or np.any(x <= 0):
            return math.inf, None
        p = at(x)
        if not p.ok or not math.isfinite(p.value):
            return math.inf, None
        low = np.minimum(0.0, x - lo)
        assert p.grad is not None           # points with gradients
        val = p.value / f0 + r * np.sum(1.0 / g) + np.sum(low ** 2) / r
        dval = p.grad / f0 - r * (jac.T @ (1.0 / g ** 2)) + 2.0 * low / r
        if limits and p.cons is not None:
            over = np.minimum(0.0, p.cons)
            val += np.sum(over ** 2) / r
            if p.cjac is not None:
                dval = dval + 2.0 * (p.cjac.T @ over) / r
        return val, dval

    def steepest(grad: Floats) -> Floats:
        return np.eye(x.size) * (0.05 * problem.d_far
                                 / max(float(np.linalg.norm(grad)), 1e-300))

    for _outer in range(8):
        val, grad = phi(x, r)
        assert grad is not None             # finite at the start and at accepted points
        H = steepest(grad)
        for _it in range(problem.settings.max_iterations):
            d = -H @ grad
            if grad @ d >= 0:            # lost descent: restart from steepest descent
                H = steepest(grad)
                d = -H @ grad
            alpha, accepted = 1.0, False
            for _ls in range(60):
                xn = x + alpha * d
                vn, gn = phi(xn, r)
                if math.isfinite(vn) and vn <= val + 1e-4 * alpha * (grad @ d):
                    accepted = True
                    break
                alpha *= 0.5
            if not accepted:
                break
            assert gn is not None               # accepted: finite
            s, y = xn - x, gn - grad
            x, val, grad = xn, vn, gn
            sy = s @ y
            if sy > 1e-300:
                Hy = H @ y
                H = H + np.outer(s, s) / sy - np.outer(Hy, Hy) / (y @ Hy)
            if np.linalg.norm(s) <= 1e-12 * (1 + np.linalg.norm(x)):
                break
        r *= 0.1
        if r < 1e-14:
            break
    p = at(x)
    assert p.grad is not None               # points with gradients
    v, grad = p.value, p.grad
    problem.remember(x, v, grad)
    gnorm = np.linalg.norm(grad) / f0
    ok = math.isfinite(v) and (gnorm < 1e-4 or np.any(problem.constraints(x)[0] < 1e-6)
                               or (limits and p.cons is not None
                                   and np.min(p.cons) < 1e-6))
    msg = 'penalty sequence converged' if ok else f'stopped with |grad U|/U0 = {gnorm:.3g}'
    return x, v, ok, msg


# -- several local searches at once ----------------------------------------------------
class _Lockstep:
    """Local searches in threads whose evaluations go out together: once every search
    still running has asked for a design, the designs are evaluated as one batch (in the
    order of the searches, so the batches do not depend on thread timing)."""

    def __init__(self, problem: Problem, count: int, stage: str,
                 space: Optional[Space] = None) -> None:
        self.problem, self.stage, self.active, self.space = problem, stage, count, space
        self.cond = threading.Condition()
        self.asked: dict[int, Floats] = {}          # search index -> design
        # search index -> Point or an error
        self.answers: dict[int, Union[Point, BaseException]] = {}

    def point(self, i: int, x: ArrayLike) -> Point:
        with self.cond:
            self.asked[i] = np.array(x, dtype=float)
            self._evaluate_when_all_asked()
            while i not in self.answers:
                self.cond.wait()
            answer = self.answers.pop(i)
        if isinstance(answer, BaseException):
            raise answer
        return answer

    def done(self) -> None:
        with self.cond:
            self.active -= 1
            self._evaluate_when_all_asked()

    def _evaluate_when_all_asked(self) -> None:
        if not self.asked or len(self.asked) < self.active:
            return
        order = sorted(self.asked)
        X = np.array([self.asked.pop(i) for i in order])
        try:
            pts = self.problem.points(X, True, self.stage, self.problem.limits is not None,
                                      self.space)
            self.answers.update({i: pts[k] for k, i in enumerate(order)})
        except BaseException as e:      # noqa: BLE001 - raised in every search it hits
            self.answers.update({i: e for i in order})
        self.cond.notify_all()


def slsqp_together(problem: Problem, starts: ArrayLike, stage: str = 'refine',
                   ftol: float = 1e-14, space: Optional[Box] = None) -> list[LocalResult]:
    """SLSQP from every start at once: the starts go out as one batch, then every round
    of the searches' evaluations does (so several dynamics nodes share them); each search
    sees exactly what it would see alone. Returns one (x, f, ok, msg) per start. With
    ``space`` (a :class:`Box`) the starts and searches are in its coordinates."""
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    first = problem.points(starts, True, stage, problem.limits is not None, space)
    problem.set_scale(first[0].value)
    together = _Lockstep(problem, len(starts), stage, space)
    out: list[Any] = [None] * len(starts)     # LocalResult or an error

    def search(i: int) -> None:
        known = [first[i]]

        def point(z: ArrayLike) -> Point:
            z = np.array(z, dtype=float)
            if known and np.array_equal(known[0].z, z):
                return known.pop()
            return together.point(i, z)
        try:
            out[i] = slsqp(problem, starts[i], stage, point, ftol, space=space)
        except BaseException as e:      # noqa: BLE001 - re-raised by the caller's thread
            out[i] = e
        finally:
            together.done()

    if len(starts) == 1:
        search(0)                       # nothing to wait for: no thread
    else:
        threads = [threading.Thread(target=search, args=(i,), daemon=True,
                                    name=f'{stage}-{i}') for i in range(len(starts))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    for r in out:
        if isinstance(r, BaseException):
            raise r
    return out


# -- the global search ------------------------------------------------------------------
def _box_qp(g: Floats, H: Floats, lo: Floats, hi: Floats) -> NDArray[np.floating[Any]]:
    """argmin g.d + d.H.d / 2 over lo <= d <= hi, exactly (2 variables): the unconstrained
    minimum if inside, else the best of the edges' minima and the corners."""
    try:
        if np.all(np.linalg.eigvalsh(H) > 0):
            d = -np.linalg.solve(H, g)
            if np.all(d >= lo) and np.all(d <= hi):
                return d
    except np.linalg.LinAlgError:
        pass
    best: Optional[NDArray[np.floating[Any]]] = None
    best_q = math.inf
    for i in range(2):
        j = 1 - i
        for b in (lo[i], hi[i]):
            cands = [lo[j], hi[j]]
            if H[j, j] > 0:
                cands.append(min(max(-(g[j] + H[j, i] * b) / H[j, j], lo[j]), hi[j]))
            for c in cands:
                d = np.zeros(2)
                d[i], d[j] = b, c
                q = float(g @ d + 0.5 * d @ H @ d)
                if q < best_q:
                    best, best_q = d, q
    assert best is not None                 # a corner always beats inf
    return best


def _pd(H: Floats, floor: float = 1e-3) -> Floats:
    """H made positive definite: |eigenvalues|, at least ``floor`` times the largest."""
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    top = max(float(np.max(np.abs(w))), 1e-6)
    pd: Floats = (V * np.maximum(np.abs(w), floor * top)) @ V.T
    return pd


def _local_minima(F: Floats, n0: int, n1: int) -> list[int]:
    """Indices of grid points no worse than their (8) neighbours, best first."""
    grid = F.reshape(n0, n1)
    pad = np.pad(grid, 1, constant_values=np.inf)
    low = np.min([pad[1 + i:1 + i + n0, 1 + j:1 + j + n1]
                  for i in (-1, 0, 1) for j in (-1, 0, 1)], axis=0)
    keys = np.flatnonzero((np.isfinite(grid) & (grid <= low)).ravel())
    return [int(k) for k in keys[np.argsort(grid.ravel()[keys], kind='stable')]]


def _fit_block(Z: Floats, L: Floats, i: int, j: int, n0: int, n1: int
               ) -> tuple[Floats, Floats]:
    """Gradient and (positive definite) Hessian at grid node (i, j) of a quadratic fitted
    to the values of the 3 x 3 block of nodes around it."""
    i0, j0 = min(max(i - 1, 0), n0 - 3), min(max(j - 1, 0), n1 - 3)
    zc = Z[i * n1 + j]
    rows: list[list[float]] = []
    rhs: list[float] = []
    for a in range(i0, i0 + 3):
        for b in range(j0, j0 + 3):
            k = a * n1 + b
            if np.isfinite(L[k]):
                d = Z[k] - zc
                rows.append([1.0, d[0], d[1], 0.5 * d[0] ** 2, d[0] * d[1], 0.5 * d[1] ** 2])
                rhs.append(L[k])
    if len(rows) < 6:
        return np.zeros(2), np.eye(2)
    sol = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    return sol[1:3], _pd(np.array([[sol[3], sol[4]], [sol[4], sol[5]]]))


def coarse_grid(box: Box) -> tuple[NDArray[np.float64], int, int]:
    """The global search's first round: a 4 x 8 grid in box coordinates (log e levels
    below the box's top, +-artanh t levels)."""
    top = min(GRID_LOG_E[-1], box.hi[0] * BOX_STEP[0] - 0.1)
    le = np.array(GRID_LOG_E) - GRID_LOG_E[-1] + top
    le = le[le > box.lo[0] * BOX_STEP[0]]
    w = np.array(sorted([-v for v in GRID_W] + list(GRID_W)))
    E, W = np.meshgrid(le, w, indexing='ij')
    return np.column_stack([E.ravel(), W.ravel()]) / BOX_STEP, le.size, w.size


class _Basin:
    """One local search of the global stage (trust region on log U in box coordinates)."""

    def __init__(self, point: Point, f: float, g: Floats, H: Floats) -> None:
        self.z, self.f, self.g, self.H, self.U = point.z.copy(), f, g, H, point.value
        self.point = point
        self.radius = 1.0
        self.exact = False          # g is a real gradient (not the grid's fit)
        self.done = False
        self.converged = False
        self.need_base = False
        self.nojump = [False, False]
        self.last = np.zeros(2)     # last accepted step
        self.jumped = 0             # the coordinate of the last jump
        self.trial: Optional[Floats] = None
        self.kind = ''
        self.pred = 0.0


def _jump(b: _Basin, d: NDArray[np.floating[Any]], box: Box
          ) -> Optional[tuple[NDArray[np.floating[Any]], int]]:
    """A step onto the box's limit along a coordinate the basin keeps moving towards
    deep in its logarithmic end (e < 5e-5, or |t| > 0.9999), where the objective flattens
    out exponentially and trust-region steps would only creep: ``(step, coordinate)``."""
    y = b.z * BOX_STEP
    for i, deep in ((0, y[0] < -10.0), (1, abs(y[1]) > 5.0)):
        if not deep or b.nojump[i]:
            continue
        toward = -1.0 if i == 0 else math.copysign(1.0, y[1])
        if d[i] * toward > 0 and b.last[i] * toward > 0:
            out = d.copy()
            out[i] = (box.lo[i] if toward < 0 else box.hi[i]) - b.z[i]
            return out, i
    return None


def global_search(problem: Problem) -> LocalResult:
    """The default search (see the module's docstring); returns (x, f, ok, msg)."""
    if problem.nvar == 3:
        raise InvalidParameterError('optimize_a1', True,
                                    'the global search optimises (a2, a3); use slsqp or dfp')
    box = Box(problem)
    Z, n0, n1 = coarse_grid(box)
    grid = problem.points(Z, False, 'coarse', space=box)
    V = np.array([p.value for p in grid])
    ok = np.array([p.ok for p in grid]) & (V > 0)
    if not ok.any():
        raise InfeasibleError('no design of the global search\'s grid can follow the path')
    L = np.where(ok, np.log(np.where(ok, V, 1.0)), np.inf)
    if problem.limits is not None:
        excess = np.array([p.excess for p in grid])
        Lp = L + 20.0 * np.maximum(excess, 0.0)
        picks = _local_minima(Lp, n0, n1)[:BASINS]
        results = slsqp_together(problem, Z[picks], 'refine', ftol=1e-12, space=box)
        best_run: Optional[LocalResult] = None
        for x, f, conv, msg in results:
            if best_run is None or f < best_run[1]:
                best_run = (x, f, conv, msg)
        assert best_run is not None         # at least one start
        return best_run
    basins: list[_Basin] = []
    for k in _local_minima(L, n0, n1)[:BASINS]:
        i, j = divmod(k, n1)
        g_fit, H_fit = _fit_block(Z, L, i, j, n0, n1)
        basins.append(_Basin(grid[k], L[k], g_fit, H_fit))
    tol = problem.settings.tolerance
    for _it in range(problem.settings.max_iterations):
        trials: list[_Basin] = []
        for b in basins:
            if b.done:
                continue
            if b.need_base:
                b.trial, b.kind = b.z.copy(), 'base'
                trials.append(b)
                continue
            lo = np.maximum(box.lo - b.z, -b.radius)
            hi = np.minimum(box.hi - b.z, b.radius)
            d = _box_qp(b.g, b.H, lo, hi)
            b.pred = -float(b.g @ d + 0.5 * d @ b.H @ d)
            b.kind = 'step'
            if b.pred <= tol:
                if b.exact:
                    b.done = True
                    # converged, unless only a trust region shrunk to nothing says so
                    full = _box_qp(b.g, b.H, box.lo - b.z, box.hi - b.z)
                    b.converged = (b.radius > 1e-9 or
                                   -float(b.g @ full + 0.5 * full @ b.H @ full) <= 10 * tol)
                    continue
                d, b.kind = np.zeros(2), 'base'      # the grid's fit is flat: look here
            elif b.exact:
                jump = _jump(b, d, box)
                if jump is not None:
                    (d, b.jumped), b.kind = jump, 'jump'
            b.trial = b.z + d
            trials.append(b)
        if not trials:
            break
        pts = problem.points(np.array([b.trial for b in trials]), True, 'refine',
                             space=box)
        for b, p in zip(trials, pts):
            assert b.trial is not None              # set for every trial
            d = b.trial - b.z
            f = math.log(p.value) if p.ok and p.value > 0 else math.inf
            g = cast(Floats, p.grad) / p.value if math.isfinite(f) else None
            if b.kind == 'base':
                b.need_base = False
                if math.isfinite(f):
                    assert g is not None
                    b.f, b.g, b.U, b.exact, b.point = f, g, p.value, True, p
                else:
                    b.done = True
                continue
            if not math.isfinite(f):
                b.radius = 0.25 * float(np.max(np.abs(d)))
                b.need_base = not b.exact
                continue
            assert g is not None                    # f is finite
            if b.kind == 'jump':
                if f < b.f:
                    b.z, b.f, b.g, b.U, b.point = b.trial, f, g, p.value, p
                else:
                    b.nojump[b.jumped] = True
                continue
            rho = (b.f - f) / b.pred if b.pred > 0 else -1.0
            if b.exact:                           # damped BFGS (Powell)
                y = g - b.g
                Hs = b.H @ d
                sHs, sy = d @ Hs, d @ y
                if sHs > 0:
                    theta = 1.0 if sy >= 0.2 * sHs else 0.8 * sHs / (sHs - sy)
                    r = theta * y + (1 - theta) * Hs
                    b.H = b.H - np.outer(Hs, Hs) / sHs + np.outer(r, r) / (d @ r)
            if rho > 1e-4 or (not b.exact and f < b.f):
                b.z, b.f, b.g, b.U, b.point = b.trial, f, g, p.value, p
                b.exact, b.last = True, d
            elif not b.exact:
                b.need_base = True
            step = float(np.max(np.abs(d)))
            if rho < 0.25:
                b.radius = 0.5 * step
            elif rho > 0.75 and step >= 0.99 * b.radius:
                b.radius *= 2.0
        best_f = min(b.f for b in basins)
        for b in basins:
            if b.done:
                continue
            for o in basins:                      # met a better basin: stop
                if o is not b and o.f <= b.f and np.max(np.abs(o.z - b.z)) < 1e-2:
                    b.done = True
            if b.exact and b.f > best_f + math.log1p(1e-3):
                d = _box_qp(b.g, b.H, box.lo - b.z, box.hi - b.z)
                if b.f + b.g @ d + 0.5 * d @ b.H @ d > best_f + math.log1p(1e-3):
                    b.done = True                 # cannot catch up with the best
    best = min(basins, key=lambda b: b.f)
    x = best.point.x
    if best.point.gx is not None:
        problem.remember(x, best.point.value, best.point.gx)
    msg = ('converged: the basins agree' if best.converged else
           'stopped after max_iterations rounds of refinement')
    return x, best.U, best.converged, msg


# -- the whole search -------------------------------------------------------------------
def _final(problem: Problem, x: Floats) -> tuple[float, Optional[Floats]]:
    """Objective and gradient at the optimum: remembered, or one more evaluation (none
    if the budget has no room for it: then the gradient is None)."""
    last = problem._last
    if last is not None and np.array_equal(last[0], x):
        return last[1], last[2]
    budget = problem.settings.max_evaluations
    need = 1 + (problem.nvar if problem.gradient_free else 0)
    if budget and problem.evaluations + need > budget:
        memo = problem._memo[problem.links(x)[0].tobytes()]
        values = memo[0]
        v = (float(np.max(values)) if problem.settings.objective == 'peak'
             else float(problem.weights @ values))
        return v, None
    return problem.value_and_grad(x, 'final')


CHECK_ACTIVE = 1e-7           # a reach constraint (units of d_far) or bound this close is active
CHECK_STEP = 1e-3             # the check's probe: this fraction of |x| along its direction


def descent_gap(problem: Problem, x: ArrayLike) -> tuple[float, float]:
    """(objective, decrease a step could still make) at the free lengths ``x``, from two
    designs evaluated by ``problem``: the gradient there, projected on the reach
    constraints and bounds active there (the steepest feasible descent d, by
    non-negative least squares of the gradient on their normals), and the objective at
    one probe along d, which gives the curvature along it. At a first-order optimum d = 0
    and the gap is 0; a design where a search stopped that is none has a gap of the
    order of what a local search from it would gain. For smooth objectives and the reach
    constraints (not for torque limits or ``peak``: there a local search must tell)."""
    x = np.asarray(x, dtype=float)
    p = problem.points(x[None, :], True, 'check')[0]
    if not p.ok or p.grad is None or not math.isfinite(p.value):
        return p.value, math.inf
    g = np.asarray(p.grad, dtype=float)
    cons, jac = problem.constraints(x)
    lo, hi = np.array(problem.bounds(), dtype=float).T
    scale = np.maximum(1.0, np.abs(x))
    normals = [jac[i] for i in np.flatnonzero(cons <= CHECK_ACTIVE)]
    normals += [np.eye(x.size)[i] for i in np.flatnonzero(x - lo <= CHECK_ACTIVE * scale)]
    normals += [-np.eye(x.size)[i] for i in np.flatnonzero(hi - x <= CHECK_ACTIVE * scale)]
    d = -g
    if normals:
        A = np.array(normals)                     # rows: inward normals of the active set
        lam = nnls(A.T, g)[0]
        d = A.T @ lam - g                         # in the tangent cone; g . d = -|d|^2
    slope = -float(d @ d)
    if slope == 0.0:
        return p.value, 0.0
    # the longest step along d that keeps the inactive constraints and bounds
    steps = [math.inf]
    rate = jac @ d
    steps += [-cons[i] / rate[i] for i in range(cons.size)
              if rate[i] < 0 and cons[i] > CHECK_ACTIVE]
    steps += [(lo[i] - x[i]) / d[i] for i in range(x.size) if d[i] < 0]
    steps += [(hi[i] - x[i]) / d[i] for i in range(x.size) if d[i] > 0]
    longest = max(0.0, min(steps))
    probe = min(0.5 * longest, CHECK_STEP * float(np.linalg.norm(x)) / math.sqrt(-slope))
    if not probe > 0:
        return p.value, 0.0
    f1 = problem.points((x + probe * d)[None, :], False, 'check')[0].value
    if not math.isfinite(f1):
        return p.value, math.inf
    curvature = 2.0 * (f1 - p.value - probe * slope) / probe ** 2
    if curvature <= 0:                            # no minimum along d before the probe
        return p.value, max(p.value - f1, -slope * probe)
    best = min(-slope / curvature, longest)
    return p.value, max(p.value - f1, -slope * best - 0.5 * curvature * best ** 2)


def _limit_message(problem: Problem) -> str:
    """Which joint cannot meet its limit, by how much, at the least-violating design."""
    assert problem.limits is not None
    best: Optional[tuple[tuple[float, float, float], Floats, Floats]] = None
    for rec in problem.history:
        if rec.objective is None:
            continue
        memo = problem._memo.get(np.asarray(rec.links).tobytes())
        if memo is None:
            continue
        peaks = np.max(memo[1], axis=0)
        over = peaks / problem.limits - 1.0
        if best is None or np.max(over) < np.max(best[1]):
            best = (rec.links, over, peaks)
    if best is None:
        return 'no design evaluated could follow the paths'
    links, over, peaks = best
    parts = [f'joint {i + 1} needs {peaks[i]:.6g} N m, {peaks[i] - problem.limits[i]:.4g} '
             f'N m ({100 * over[i]:.3g} %) over its limit of {problem.limits[i]:.6g} N m'
             for i in np.flatnonzero(over > LIMIT_TOLERANCE)]
    return (f'no design found meets the torque limits: at the least-violating design '
            f'(a1, a2, a3) = ({", ".join(f"{v:.6g}" for v in links)}) m, '
            + '; '.join(parts))


def optimize(problem: Problem) -> SearchResult:
    """Run the search the settings ask for and return its result."""
    st = problem.settings
    converged: Union[bool, np.bool_] = False
    msg = ''
    try:
        if st.method == 'global':
            x, f, converged, msg = global_search(problem)
        else:
            x0 = problem.default_start()
            x, f, converged, msg = (slsqp if st.method == 'slsqp' else dfp)(problem, x0)
        x = np.asarray(x, dtype=float)
        links = problem.links(x)[0]
        rec = problem.best()
        key = links.tobytes()
        memo = problem._memo.get(key)
        within = memo is not None and (problem.limits is None or np.max(
            np.max(memo[1], axis=0) / problem.limits - 1.0) <= LIMIT_TOLERANCE)
        if not within and rec is not None:        # the search ended off the feasible set
            x = np.asarray(rec.links[1:] if problem.nvar == 2 else rec.links)
            converged = False
            msg = (f'{msg}; it ended at an infeasible design, the best feasible one '
                   'evaluated is returned')
        elif not within:
            if problem.limits is not None:
                raise InfeasibleError(_limit_message(problem))
            raise InfeasibleError(f'the search ended at an infeasible design {list(x)}: '
                                  f'{msg}')
        v, grad = _final(problem, x)
    except BudgetExhausted:
        rec = problem.best()
        if rec is None:
            if problem.limits is not None and problem.history:
                raise InfeasibleError(f'{_limit_message(problem)} (within the budget of '
                                      f'{st.max_evaluations} evaluations)') from None
            raise InfeasibleError(f'no feasible design within the budget of '
                                  f'{st.max_evaluations} evaluations') from None
        x = np.asarray(rec.links[1:] if problem.nvar == 2 else rec.links)
        assert rec.objective is not None    # the best is feasible
        v, grad = float(rec.objective), None
        converged = False
        msg = f'stopped at the budget of {st.max_evaluations} evaluations (not converged)'
    if not math.isfinite(v):
        raise InfeasibleError(f'the search ended at an infeasible design {list(x)}: {msg}')
    links = problem.links(x)[0]
    path_values, path_peaks = problem._memo[links.tobytes()]
    peak = np.max(path_peaks, axis=0)
    paths = tuple(PathResult(float(pv), float(w), _triple(pk),
                             None if problem.limits is None else
                             tuple(map(float, problem.limits - pk)))
                  for pv, w, pk in zip(path_values, problem.weights, path_peaks))
    return SearchResult(
        links=_triple(links), ratio=float(links[2] / links[1]), objective=float(v),
        evaluations=problem.evaluations, rounds=problem.batches,
        gradient_norm=None if grad is None else float(np.linalg.norm(grad)),
        converged=bool(converged), message=msg, method=st.method,
        objective_name=st.objective, far_distance=problem.d_far,
        near_distance=problem.d_near, margin=st.margin, clearance=problem.clearance,
        seed=st.seed, settings=asdict(st), paths=paths,
        torque_limits=None if problem.limits is None else tuple(map(float, problem.limits)),
        torque_margin=None if problem.limits is None else
        tuple(map(float, problem.limits - peak)),
        gradient='finite differences' if problem.gradient_free else 'exact',
        history=tuple(problem.history))
