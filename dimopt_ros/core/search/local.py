"""The local methods: SLSQP with the exact gradient (alone or several in lockstep, one
round for all), and DFP with the paper's mixed penalty."""
from __future__ import annotations

import math
import threading
from typing import Any, Callable, Optional, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InfeasibleError
from .settings import Floats, LIMIT_TOLERANCE, LocalResult
from .geometry import Box, Space
from .problem import Point, Problem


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
    from scipy.optimize import minimize      # here: importing scipy.optimize takes 0.7 s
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
