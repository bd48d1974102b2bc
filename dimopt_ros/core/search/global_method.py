"""The global search: a coarse grid of the box coordinates, its best basins refined
together by a trust-region quasi-Newton method on log U (see the package's docstring)."""
from __future__ import annotations

import math
from typing import Any, Optional, cast

import numpy as np
from numpy.typing import NDArray

from ..errors import InfeasibleError, InvalidParameterError
from .settings import BASINS, BOX_STEP, Floats, GRID_LOG_E, GRID_W, LocalResult
from .geometry import Box
from .problem import Point, Problem
from .local import slsqp_together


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
