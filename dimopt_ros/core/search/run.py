"""The whole search (:func:`optimize`) and the check of an optimum (:func:`descent_gap`)."""
from __future__ import annotations

import math
from dataclasses import asdict
from typing import Optional, Union

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import nnls

from ..errors import InfeasibleError
from .settings import BudgetExhausted, Floats, LIMIT_TOLERANCE
from .result import PathResult, SearchResult, _triple
from .problem import Problem
from .local import dfp, slsqp
from .global_method import global_search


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
