"""What the search is checked against: a varied set of cases it was not tuned for, and
the reference optimum of a case by brute force (a dense grid of the feasible region
polished by SLSQP from its best local minima). Used by the tests and ``bench/``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from ..core.case import Case
from ..core.errors import DimoptError
from ..core.evaluate import Material
from ..core.search import BOX_STEP, Box, SearchSettings
from ..core.task import Task
from ..core.trajectory import PathSpec


def varied_cases(n: int, seed: int, samples: int = 101, margin: float = 0.0) -> list:
    """``n`` seeded random straight-line cases: start radius 0.6-3 m, height 0-2 m, any
    direction, length 0.3-1.8 m, T in {0.5, 1, 2} s, a quarter trapezoidal, half with
    gravity; each one a design can follow."""
    rng = np.random.default_rng(seed)
    out: list = []
    while len(out) < n:
        r, phi, z = rng.uniform(0.6, 3.0), rng.uniform(-math.pi, math.pi), rng.uniform(0, 2)
        start = np.array([r * math.cos(phi), r * math.sin(phi), z])
        d = rng.normal(size=3)
        length = rng.uniform(0.3, 1.8)
        goal = start + length * d / np.linalg.norm(d)
        u = goal - start
        s = np.clip(-np.dot(start[:2], u[:2]) / max(np.dot(u[:2], u[:2]), 1e-12), 0, 1)
        if goal[2] < -0.5 or np.linalg.norm((start + s * u)[:2]) < 0.3:
            continue
        gravity = 9.81 if rng.random() < 0.5 else 0.0
        T = float(rng.choice([0.5, 1.0, 2.0]))
        try:
            if rng.random() < 0.25:
                spec = PathSpec(tuple(start), tuple(goal), duration=T, samples=samples,
                                acceleration=6.0 * length / T ** 2, profile='trapezoidal')
            else:
                spec = PathSpec(tuple(start), tuple(goal), duration=T, samples=samples)
            case = Case(Task.of(spec), Material(gravity=gravity), SearchSettings(margin=margin))
            Box(case.problem())
        except DimoptError:
            continue
        out.append(case)
    return out


def reference_optimum(case: Case, levels: int = 60, starts: int = 5) -> float:
    """The best objective of a dense grid of the box coordinates (``levels`` x
    ``levels`` + 1, reaching the fold limits) polished by SLSQP (exact gradient) from its
    ``starts`` best local minima."""
    problem = case.problem()
    box = Box(problem)
    le = np.linspace(box.lo[0], box.hi[0], levels)
    half = levels // 2
    w = np.concatenate([-np.geomspace(14.1, 0.02, half), [0.0], np.geomspace(0.02, 14.1, half)])
    E, W = np.meshgrid(le, w / BOX_STEP[1], indexing='ij')
    Z = np.column_stack([E.ravel(), W.ravel()])
    V = np.array([p.value for p in problem.points(Z, False, 'dense', space=box)])
    grid = V.reshape(le.size, w.size)
    pad = np.pad(grid, 1, constant_values=np.inf)
    low = np.min([pad[1 + i:1 + i + grid.shape[0], 1 + j:1 + j + grid.shape[1]]
                  for i in (-1, 0, 1) for j in (-1, 0, 1)], axis=0)
    keys = np.flatnonzero((np.isfinite(grid) & (grid <= low)).ravel())
    best = float(np.min(V))
    for k in keys[np.argsort(grid.ravel()[keys])][:starts]:
        def fun(z, f0=V[k]):
            p = problem.points(z[None, :], True, 'polish', space=box)[0]
            return (p.value / f0, p.grad / f0) if p.ok else (1e6, np.zeros(2))
        res = minimize(fun, Z[k], jac=True, method='SLSQP', bounds=list(zip(box.lo, box.hi)),
                       options={'maxiter': 500, 'ftol': 1e-15})
        p = problem.points(res.x[None, :], False, 'polish', space=box)[0]
        if p.ok:
            best = min(best, p.value)
    return best
