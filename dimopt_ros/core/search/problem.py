"""The optimisation problem: the task, material, settings and evaluator; every round
evaluated, counted, remembered; designs as points with values, gradients and constraints.

Over 300 lines for one class: what every method asks of a problem (a round evaluated,
its designs counted against the budget, remembered, observed, their torque constraints
and gradients in the coordinates of the method) shares its state, the history and memo.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Optional, Sequence, Union, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DimoptError, InfeasibleError, InvalidParameterError
from ..evaluate import Evaluation, Material, check_links
from ..kinematics import MIN_MARGIN
from ..score import InProcessEvaluator, PathScores, Request, scores_from_evaluation
from ..task import Task, TaskPath
from ..trajectory import Path, PathSpec
from .settings import BudgetExhausted, FAR_CLEARANCE, Floats, LIMIT_TOLERANCE, SearchSettings
from .result import Record, _triple
from .geometry import Space, _XSpace, _clearance, task_distances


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
        return float(self.objectives_at(check_links(links)[:1])[0])

    def objectives_at(self, links: ArrayLike) -> Floats:
        """The task's objective at designs ``links`` (D x 3) [m] in one round of the
        evaluator, without gradients, neither counted nor kept (inf where a design cannot
        follow a path)."""
        links = np.atleast_2d(np.asarray(links, dtype=float))
        if links.shape[0] == 0:
            return np.zeros(0)
        return self._combine(self._ask(check_links(links), False, False), False)[0]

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
