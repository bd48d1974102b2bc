"""The search over link lengths: DFP with a mixed penalty (the paper), SLSQP with the exact
gradient, and the default global stage (batched grid, then SLSQP from the best basins, all
at once: their evaluations go out in batches).

Variables are (a2, a3) with a1 fixed, or (a1, a2, a3) with ``optimize_a1``. The reach
constraints, with margin m (the fraction of reach kept clear of the singularities), are
    g_far  = (1 - m)(a2 + a3) - d_far(a1)           >= 0
    g_near = d_near(a1) - |a2 - a3| - m (a2 + a3)    >= 0   (as two smooth constraints)
where d_far / d_near are the farthest / nearest distances of the path from joint 2.
Every evaluation goes through an evaluator ``(links (D, 3), gradient) -> Evaluation``:
in-process by default, or the ROS graph (the optimiser node passes its own).
"""
from __future__ import annotations

import math
import threading
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from .errors import InfeasibleError, InvalidParameterError
from .evaluate import Evaluation, Material, evaluate
from .kinematics import MIN_MARGIN
from .objective import OBJECTIVES, objective
from .trajectory import Path
from .validate import choice, finite, integer, positive

METHODS = ('global', 'slsqp', 'dfp')
Evaluator = Callable[[NDArray[np.float64], bool], Evaluation]


@dataclass(frozen=True)
class SearchSettings:
    """How to search. Lengths [m]; ``margin`` is a fraction of reach (0 <= m < 0.5)."""

    method: str = 'global'
    objective: str = 'effort'
    margin: float = 0.0
    a1: float = 1.0
    optimize_a1: bool = False
    a1_bounds: tuple[float, float] = (0.1, 3.0)
    min_length: float = 0.01          # [m] lower bound of a2, a3
    max_reach_factor: float = 3.0     # a2 + a3 <= factor * d_far
    initial: Optional[tuple[float, ...]] = None   # start design of dfp/slsqp (a2, a3)
    seed: int = 0
    grid: int = 14                    # grid points per axis of the global stage
    random_points: int = 16           # seeded random designs added to the grid
    refine: int = 3                   # basins refined by the global stage
    max_iterations: int = 300

    def __post_init__(self) -> None:
        choice('method', self.method, METHODS)
        choice('objective', self.objective, OBJECTIVES)
        m = finite('margin', self.margin)
        if not 0.0 <= m < 0.5:
            raise InvalidParameterError('margin', self.margin, 'must be in [0, 0.5)')
        positive('a1', self.a1)
        positive('min_length', self.min_length)
        positive('max_reach_factor', self.max_reach_factor)
        integer('grid', self.grid, 3, 200)
        integer('random_points', self.random_points, 0, 10_000)
        integer('refine', self.refine, 1, 50)
        integer('max_iterations', self.max_iterations, 1, 100_000)
        integer('seed', self.seed, -2 ** 63, 2 ** 63 - 1)
        lo, hi = (finite('a1_bounds', b) for b in self.a1_bounds)
        if not 0.0 < lo < hi:
            raise InvalidParameterError('a1_bounds', self.a1_bounds, 'must be 0 < lo < hi')
        if self.initial is not None:
            n = 3 if self.optimize_a1 else 2
            if len(self.initial) != n:
                raise InvalidParameterError('initial', self.initial, f'must hold {n} lengths')
            for v in self.initial:
                positive('initial', v)


@dataclass(frozen=True)
class Record:
    """One evaluated design of the history."""

    links: tuple[float, float, float]
    objective: Optional[float]         # None when infeasible
    feasible: bool
    stage: str


@dataclass(frozen=True)
class SearchResult:
    """The optimum and how it was found."""

    links: tuple[float, float, float]
    ratio: float
    objective: float
    evaluations: int
    gradient_norm: float
    converged: bool
    message: str
    method: str
    objective_name: str
    far_distance: float
    near_distance: float
    margin: float
    seed: int
    settings: dict
    history: tuple = field(repr=False)

    def to_json(self, with_history: bool = True) -> dict:
        out = {'links': list(self.links), 'ratio': self.ratio, 'objective': self.objective,
               'objective_name': self.objective_name, 'evaluations': self.evaluations,
               'converged': self.converged, 'gradient_norm': self.gradient_norm,
               'message': self.message, 'method': self.method,
               'far_distance': self.far_distance, 'near_distance': self.near_distance,
               'margin': self.margin, 'seed': self.seed, 'settings': self.settings}
        if with_history:
            out['history'] = [asdict(r) for r in self.history]
        return out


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


class Problem:
    """The optimisation problem: path, material, settings and the evaluator behind them.

    Counts every design evaluated and keeps the history.
    """

    def __init__(self, path: Path, material: Material, settings: SearchSettings,
                 evaluator: Optional[Evaluator] = None,
                 observer: Optional[Callable[['Problem'], None]] = None) -> None:
        self.path = path
        self.material = material
        self.settings = settings
        self.evaluator = evaluator or (
            lambda links, gradient: evaluate(path, links, material, gradient=gradient))
        self.margin = max(settings.margin, MIN_MARGIN)
        self.observer = observer           # called after every batch
        self.history: list[Record] = []
        self.evaluations = 0
        self.batches = 0
        self.nvar = 3 if settings.optimize_a1 else 2
        self._distances = segment_distances(path, settings.a1)
        self.d_far, self.d_near = self._distances[:2]
        self._cons: Optional[tuple] = None     # (x, g, jacobian) of the last design
        self._scale: Optional[float] = None
        self._last: Optional[tuple] = None     # (x, value, gradient) of the last design
        self._best: Optional[Record] = None

    # -- geometry -------------------------------------------------------------------
    def links(self, x) -> NDArray[np.float64]:
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.nvar == 3:
            return x.copy()
        return np.column_stack([np.full(x.shape[0], self.settings.a1), x])

    def constraints(self, x) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``g (3,) >= 0`` and its jacobian (3, nvar), in units of d_far."""
        x = np.asarray(x, dtype=float)
        last = self._cons               # one read: searches in threads share this memo
        if last is not None and np.array_equal(last[0], x):
            return last[1], last[2]
        a1, a2, a3 = self.links(x)[0]
        d_far, d_near, dfar, dnear = (self._distances if self.nvar == 2 else
                                      segment_distances(self.path, a1))
        m = self.margin
        g = np.array([(1 - m) * (a2 + a3) - d_far,
                      d_near - (a2 - a3) - m * (a2 + a3),
                      d_near - (a3 - a2) - m * (a2 + a3)])
        jac = np.array([[-dfar, 1 - m, 1 - m],
                        [dnear, -1 - m, 1 - m],
                        [dnear, 1 - m, -1 - m]])
        if self.nvar == 2:
            jac = jac[:, 1:]
        last = (x.copy(), g / self.d_far, jac / self.d_far)
        self._cons = last
        return last[1], last[2]

    def bounds(self) -> list[tuple[float, float]]:
        hi = self.settings.max_reach_factor * self.d_far
        b = [(self.settings.min_length, hi)] * 2
        return ([tuple(self.settings.a1_bounds)] if self.nvar == 3 else []) + b

    # -- evaluation -----------------------------------------------------------------
    def evaluate(self, X, gradient: bool, stage: str):
        """Objective values (D,), gradients (D, nvar) or None, and feasibility (D,)."""
        links = self.links(X)
        ev = self.evaluator(links, gradient)
        vals, grads = objective(self.settings.objective, ev.times, ev.tau, ev.qd,
                                ev.dtau, ev.dqd)
        feasible = ev.feasible & np.isfinite(vals)
        vals = np.where(feasible, vals, np.inf)
        self.evaluations += links.shape[0]
        for L, v, ok in zip(links, vals, feasible):
            self.history.append(Record(tuple(map(float, L)), float(v) if ok else None,
                                       bool(ok), stage))
            if ok and (self._best is None or v < self._best.objective):
                self._best = self.history[-1]
        self.batches += 1
        if self.observer is not None:
            self.observer(self)
        if grads is not None and self.nvar == 2:
            grads = grads[:, 1:]
        return vals, grads, feasible

    def best(self) -> Optional[Record]:
        """The best feasible design evaluated so far (the first of equals)."""
        return self._best

    def value_and_grad(self, x, stage: str):
        """Objective and gradient at one design; the last one is remembered, so asking
        again for the same design (a method's first or last point) costs nothing."""
        x = np.array(x, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], x):
            return self._last[1], self._last[2].copy()
        vals, grads, _ = self.evaluate(x[None, :], True, stage)
        self._last = (x, float(vals[0]), grads[0].copy())
        return float(vals[0]), grads[0]

    def remember(self, x, value: float, grad) -> None:
        """Make (x, value, grad) the last design :meth:`value_and_grad` knows."""
        self._last = (np.array(x, dtype=float), float(value), np.array(grad, dtype=float))

    def scale(self, x) -> float:
        """A fixed objective scale (its value at the first start) so that tolerances are
        relative."""
        if self._scale is None:
            self.set_scale(self.value_and_grad(x, 'scale')[0])
        return self._scale

    def set_scale(self, value: float) -> float:
        """Fix the objective scale from the value at the first start (if not yet fixed)."""
        if self._scale is None:
            self._scale = abs(value) if math.isfinite(value) and value != 0 else 1.0
        return self._scale

    # -- start designs --------------------------------------------------------------
    def feasible_region(self):
        """``(s_min, s_max)`` of a2 + a3 such that a design with a2 = a3 is feasible."""
        m = self.margin
        s_min = self.d_far / (1 - m)
        s_max = min(self.settings.max_reach_factor * self.d_far,
                    self.d_near / m if m > 0 else math.inf)
        if not s_max > s_min * (1 + 1e-9):
            raise InfeasibleError(
                f'no design can follow this path with margin {self.settings.margin:g}: '
                f'farthest distance from joint 2 {self.d_far:.6g} m, nearest '
                f'{self.d_near:.6g} m (the path passes too close to joint 2)')
        return s_min, s_max

    def from_unit(self, s_frac, t) -> NDArray[np.float64]:
        """Designs (a2, a3) from unit coordinates: s_frac in [0, 1] along a2 + a3,
        t in (-1, 1) across |a2 - a3| (both arrays)."""
        s_min, s_max = self.feasible_region()
        s = s_min + (s_max - s_min) * np.asarray(s_frac)
        half = 0.5 * (self.d_near - self.margin * s)
        diff = np.asarray(t) * half * 2.0
        return np.column_stack([0.5 * (s + diff), 0.5 * (s - diff)])

    def default_start(self) -> NDArray[np.float64]:
        if self.settings.initial is not None:
            return np.asarray(self.settings.initial, dtype=float)
        x = self.from_unit(np.array([0.1]), np.array([0.0]))[0]
        return np.concatenate([[self.settings.a1], x]) if self.nvar == 3 else x


# -- local methods ----------------------------------------------------------------------
def slsqp(problem: Problem, x0, stage: str = 'slsqp',
          value_and_grad: Optional[Callable] = None):
    """SLSQP with the exact gradient and the reach constraints; returns (x, f, ok, msg).
    ``value_and_grad(x)`` defaults to the problem's (evaluated one design at a time)."""
    f0 = problem.scale(x0)
    big = 1e6
    value_and_grad = value_and_grad or (lambda x: problem.value_and_grad(x, stage))

    def fun(x):
        v, g = value_and_grad(x)
        if not math.isfinite(v):
            return big, np.zeros_like(x)
        return v / f0, g / f0

    cons = [{'type': 'ineq', 'fun': (lambda x, i=i: problem.constraints(x)[0][i]),
             'jac': (lambda x, i=i: problem.constraints(x)[1][i])} for i in range(3)]
    res = minimize(fun, np.asarray(x0, dtype=float), jac=True, method='SLSQP',
                   bounds=problem.bounds(), constraints=cons,
                   options={'maxiter': problem.settings.max_iterations, 'ftol': 1e-14})
    return np.asarray(res.x), float(res.fun) * f0, bool(res.success), str(res.message)


def dfp(problem: Problem, x0, stage: str = 'dfp'):
    """Davidon-Fletcher-Powell on a mixed interior-exterior penalty (SUMT), as the paper.

    phi(x; r) = f(x)/f0 + r sum 1/g_j(x) + (1/r) sum min(0, x - lo)^2, with r shrunk ten
    times per outer stage; each stage minimised by DFP with a backtracking line search
    that stays strictly inside the reach constraints.
    """
    f0 = problem.scale(x0)
    lo = np.array([b[0] for b in problem.bounds()])
    x = np.asarray(x0, dtype=float)
    g0, _ = problem.constraints(x)
    if np.any(g0 <= 0):
        raise InfeasibleError(f'dfp start {list(x)} violates the reach constraints')
    r = 1e-2 * float(np.min(g0))
    ok, msg = False, 'not converged'

    def phi(x, r):
        g, jac = problem.constraints(x)
        if np.any(g <= 0) or np.any(x <= 0):
            return math.inf, None
        v, grad = problem.value_and_grad(x, stage)
        if not math.isfinite(v):
            return math.inf, None
        low = np.minimum(0.0, x - lo)
        val = v / f0 + r * np.sum(1.0 / g) + np.sum(low ** 2) / r
        dval = grad / f0 - r * (jac.T @ (1.0 / g ** 2)) + 2.0 * low / r
        return val, dval

    def steepest(grad):
        return np.eye(x.size) * (0.05 * problem.d_far / max(np.linalg.norm(grad), 1e-300))

    for _outer in range(8):
        val, grad = phi(x, r)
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
    v, grad = problem.value_and_grad(x, stage)
    gnorm = np.linalg.norm(grad) / f0
    ok = math.isfinite(v) and (gnorm < 1e-4 or np.any(problem.constraints(x)[0] < 1e-6))
    msg = 'penalty sequence converged' if ok else f'stopped with |grad U|/U0 = {gnorm:.3g}'
    return x, v, ok, msg


# -- several local searches at once ----------------------------------------------------
class _Lockstep:
    """Local searches in threads whose evaluations go out together: once every search
    still running has asked for a design, the designs are evaluated as one batch (in the
    order of the searches, so the batches do not depend on thread timing)."""

    def __init__(self, problem: Problem, count: int, stage: str) -> None:
        self.problem, self.stage, self.active = problem, stage, count
        self.cond = threading.Condition()
        self.asked: dict = {}          # search index -> design
        self.answers: dict = {}        # search index -> (value, gradient) or an error

    def value_and_grad(self, i: int, x):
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
            vals, grads, _ = self.problem.evaluate(X, True, self.stage)
            self.answers.update({i: (float(vals[k]), grads[k].copy())
                                 for k, i in enumerate(order)})
        except Exception as e:          # noqa: BLE001 - raised in every search it hits
            self.answers.update({i: e for i in order})
        self.cond.notify_all()


def slsqp_together(problem: Problem, starts, stage: str = 'refine') -> list:
    """SLSQP from every start at once: the starts go out as one batch, then every round
    of the searches' evaluations does (so several dynamics nodes share them); each search
    sees exactly what it would see alone. Returns one (x, f, ok, msg) per start."""
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    vals, grads, _ = problem.evaluate(starts, True, stage)
    problem.set_scale(float(vals[0]))
    together = _Lockstep(problem, len(starts), stage)
    out: list = [None] * len(starts)
    lasts: list = [None] * len(starts)

    def search(i: int) -> None:
        last = lasts[i] = [(starts[i], float(vals[i]), grads[i].copy())]   # start known

        def value_and_grad(x):
            x = np.array(x, dtype=float)
            if not np.array_equal(last[0][0], x):
                last[0] = (x,) + together.value_and_grad(i, x)
            return last[0][1], last[0][2].copy()
        try:
            out[i] = slsqp(problem, starts[i], stage, value_and_grad)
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
    best = min(range(len(out)), key=lambda i: out[i][1])
    if np.array_equal(lasts[best][0][0], out[best][0]):
        problem.remember(*lasts[best][0])   # the final look at the optimum costs nothing
    return out


# -- global stage -----------------------------------------------------------------------
def grid_candidates(problem: Problem) -> NDArray[np.float64]:
    """The global stage's batch: a grid over the feasible region plus seeded random
    designs (rows of free variables)."""
    if problem.nvar == 3:
        raise InvalidParameterError('optimize_a1', True,
                                    'the global stage optimises (a2, a3); use slsqp or dfp')
    G = problem.settings.grid
    u = (np.arange(G) + 0.5) / G
    S, T = np.meshgrid(u ** 2, 2.0 * u - 1.0, indexing='ij')   # denser near the stretch
    rng = np.random.default_rng(problem.settings.seed)
    extra = problem.settings.random_points
    s_frac = np.concatenate([S.ravel(), rng.random(extra) ** 2])
    t = np.concatenate([T.ravel(), rng.uniform(-0.98, 0.98, extra)])
    return problem.from_unit(s_frac, t)


def _basins(X, vals, G, count) -> list[int]:
    """Indices of the best grid points that are no worse than their grid neighbours."""
    grid = vals[:G * G].reshape(G, G)
    padded = np.pad(grid, 1, constant_values=np.inf)
    lowest = np.min([padded[1 + di:1 + di + G, 1 + dj:1 + dj + G]
                     for di in (-1, 0, 1) for dj in (-1, 0, 1)], axis=0)
    keys = np.flatnonzero((np.isfinite(grid) & (grid <= lowest)).ravel())
    picks = [int(k) for k in keys[np.argsort(grid.ravel()[keys], kind='stable')][:count]]
    best = int(np.argmin(vals))
    if best not in picks:
        picks = [best] + picks[:count - 1]
    return picks


def optimize(problem: Problem) -> SearchResult:
    """Run the search the settings ask for and return its result."""
    st = problem.settings
    if st.method == 'global':
        X = grid_candidates(problem)
        vals, _, _ = problem.evaluate(X, False, 'grid')
        if not np.any(np.isfinite(vals)):
            raise InfeasibleError('no design of the global grid can follow the path')
        best = None
        picks = _basins(X, vals, st.grid, st.refine)
        for k, (x, f, ok, msg) in zip(picks, slsqp_together(problem, X[picks], 'refine')):
            if not math.isfinite(f) or np.any(problem.constraints(x)[0] < -1e-9):
                x, f, ok, msg = X[k], float(vals[k]), False, 'refinement left the region'
            if best is None or f < best[1]:
                best = (x, f, ok, msg)
        x, f, ok, msg = best
    else:
        x0 = problem.default_start()
        x, f, ok, msg = (slsqp if st.method == 'slsqp' else dfp)(problem, x0)
    v, grad = problem.value_and_grad(x, 'final')
    if not math.isfinite(v):
        raise InfeasibleError(f'the search ended at an infeasible design {list(x)}: {msg}')
    links = problem.links(x)[0]
    return SearchResult(
        links=tuple(map(float, links)), ratio=float(links[2] / links[1]), objective=v,
        evaluations=problem.evaluations, gradient_norm=float(np.linalg.norm(grad)),
        converged=ok, message=msg, method=st.method, objective_name=st.objective,
        far_distance=problem.d_far, near_distance=problem.d_near, margin=st.margin,
        seed=st.seed, settings=asdict(st), history=tuple(problem.history))
