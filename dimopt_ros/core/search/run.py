"""The whole search (:func:`optimize`) and the check of an optimum (:func:`descent_gap`)."""
from __future__ import annotations

import math
from dataclasses import asdict
from typing import Optional, Union

import numpy as np
from numpy.typing import ArrayLike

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


CHECK_ACTIVE = 1e-7   # a reach constraint (units of d_far) or bound this close is active
CHECK_STEP = 1e-5     # the Hessian's difference step, relative to max(1, |x_i|)


def descent_gap(problem: Problem, x: ArrayLike) -> tuple[float, float]:
    """(objective, decrease a local search could still make) at the free lengths ``x``,
    from one round of 1 + n designs evaluated by ``problem`` with their gradients: ``x``
    and one step along each variable (to the feasible side), whose gradients' differences
    give the Hessian H. The decrease is the quadratic model's, g_Z . H_Z^-1 g_Z / 2, in the
    tangent space Z of the reach constraints and bounds that bind at ``x`` (active ones
    with a positive multiplier: non-negative least squares of the gradient g on their
    normals), plus what moving onto those limits gains (multiplier x slack: a design may
    stop just short of one); 0 at a first-order optimum; infinite where the model has no
    minimum (H_Z not positive definite, not finite) or a design cannot follow the paths:
    there a local search must tell (also with a1 free and a reach constraint binding: it
    is curved in a1, which the model leaves out).
    The model sees the whole valley, so an ill-conditioned one (a2 against a3) is not
    underestimated as a steepest-descent step would. For smooth objectives and the reach
    constraints (not for torque limits or ``peak``)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    cons, jac = problem.constraints(x)
    lo, hi = np.array(problem.bounds(), dtype=float).T
    scale = np.maximum(1.0, np.abs(x))
    steps = CHECK_STEP * scale
    for i in range(n):           # a step that keeps the reach constraints and bounds
        if x[i] + steps[i] > hi[i] or np.any(cons + jac[:, i] * steps[i] < 0):
            steps[i] = -steps[i]
    points = problem.points(np.vstack([x, x + np.diag(steps)]), True, 'check')
    p = points[0]
    if any(not q.ok or q.grad is None or not math.isfinite(q.value) for q in points):
        return p.value, math.inf
    g = np.asarray(p.grad, dtype=float)
    H = np.column_stack([(np.asarray(q.grad) - g) / steps[i] for i, q in
                         enumerate(points[1:])])
    H = 0.5 * (H + H.T)
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(H))):
        return p.value, math.inf
    # the active set: (inward normal, slack) of the reach constraints and bounds near x
    active = [(jac[i], cons[i]) for i in np.flatnonzero(cons <= CHECK_ACTIVE)]
    active += [(np.eye(n)[i], x[i] - lo[i])
               for i in np.flatnonzero(x - lo <= CHECK_ACTIVE * scale)]
    active += [(-np.eye(n)[i], hi[i] - x[i])
               for i in np.flatnonzero(hi - x <= CHECK_ACTIVE * scale)]
    Z, onto = np.eye(n), 0.0
    if active:
        A = np.array([a for a, _ in active])       # rows: inward normals
        from scipy.optimize import nnls      # here: importing scipy.optimize takes 0.7 s
        lam = nnls(A.T, g)[0]
        bind = lam > 1e-12 * max(float(np.linalg.norm(g)), 1e-300)
        # what moving onto a binding limit still gains (the design may be short of it)
        onto = float(np.sum(lam[bind] * np.maximum([c for _, c in active], 0.0)[bind]))
        reach = np.arange(len(active)) < int(np.sum(cons <= CHECK_ACTIVE))
        if n == 3 and np.any(bind & reach):      # curved in a1: the model is not exact
            return p.value, math.inf
        if np.any(bind):
            _, sv, vt = np.linalg.svd(A[bind])
            Z = vt[int(np.sum(sv > 1e-12 * sv[0])):].T
    if Z.shape[1] == 0:                           # a vertex: nothing to move along
        return p.value, onto
    gz, Hz = Z.T @ g, Z.T @ H @ Z
    if not np.linalg.eigvalsh(Hz)[0] > 0:         # (NaN too)
        return p.value, math.inf
    gap = onto + 0.5 * float(gz @ np.linalg.solve(Hz, gz))
    return p.value, gap if gap >= 0 else math.inf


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
