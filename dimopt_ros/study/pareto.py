"""The designer's trade-off: the front of the objective U against the mass of links 2 and
3, m = mass_per_length (a2 + a3) [kg] (a proxy for the arm's cost).

The epsilon-constraint method: minimise U subject to a2 + a3 <= s_k for a series of s_k
from just above the reach limit s_min = d_far / (1 - margin) to the unconstrained
optimum's a2 + a3 = s*. The constraint is the global search's own: its box coordinates
span a2 + a3 in [s_min, max_reach_factor d_far] exactly (every design of the box is
feasible), so setting ``SearchSettings.max_reach_factor = s_k / d_far`` makes the global
search minimise over a2 + a3 <= s_k (with torque limits too: its SLSQP refinement works
in the same box). slsqp and dfp only bound each length by max_reach_factor d_far, so the
front needs the global search.

The s_k = s_min + (s* - s_min) u_k with u_k = (k / (K - 1))^2, closer together near the
limit, where U rises steeply; the first is 0.1 % of the way in (the limit itself is the
fully stretched, singular arm). Each point is a converged optimum of its
own search (``converged`` says so, per point); ``active`` says whether the optimum sits
on its constraint (a2 + a3 = s_k; an optimum inside it means a lighter design is as
good), ``dominated`` whether another point of the front is both lighter and no worse.
ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Optional

from ..core.errors import DimoptError, InvalidParameterError
from ..core.evaluate import Material
from ..core.search import Problem, SearchSettings, optimize
from ..core.task import Task

FIRST_STEP = 1e-3          # the first s_k: this fraction of the way from s_min to s*
ACTIVE_TOLERANCE = 1e-7    # relative: a2 + a3 within this of s_k is on the constraint
MAX_POINTS = 200


def _point(k: int, limit: Optional[float], result, material: Material) -> dict:
    a1, a2, a3 = result.links
    s = a2 + a3
    return {'k': k, 'limit': limit, 'links': list(result.links), 'a2': a2, 'a3': a3,
            'ratio': result.ratio, 'sum': s, 'mass': material.mass_per_length * s,
            'objective': result.objective, 'converged': result.converged,
            'active': limit is not None and s >= limit * (1 - ACTIVE_TOLERANCE),
            'evaluations': result.evaluations, 'rounds': result.rounds,
            'message': result.message, 'error': ''}


def pareto_front(task: Task, material: Material = Material(),
                 search: SearchSettings = SearchSettings(), points: int = 8) -> dict:
    """The front (see the module): ``points`` optima, the last the unconstrained one.

    Returns ``{'points': [...], 'unconstrained': {...}, 'reach_limit', 'far_distance',
    'mass_per_length', 'objective_name', 'all_converged', 'notes': [...]}``; each point:
    ``k, limit (s_k [m]; None for the unconstrained optimum), links, a2, a3, ratio, sum
    (a2 + a3 [m]), mass [kg], objective, converged, active, dominated, evaluations,
    rounds, message, error`` (a point whose search failed, e.g. no design meets the
    torque limits that light, has ``error`` and no design)."""
    if search.method != 'global':
        raise InvalidParameterError('method', search.method, 'the front needs the global '
                                    'search: only it keeps a2 + a3 <= s_k (slsqp and dfp '
                                    'bound each length alone)')
    if isinstance(points, bool) or not isinstance(points, int) or \
            not 2 <= points <= MAX_POINTS:
        raise InvalidParameterError('points', points, f'must be an integer, 2 to {MAX_POINTS}')
    problem = Problem(task, material, search)
    s_min = problem.feasible_region()[0]
    d_far = problem.d_far
    free = optimize(problem)
    s_star = free.links[1] + free.links[2]
    notes = []
    top = search.max_reach_factor * d_far
    if s_star >= top * (1 - ACTIVE_TOLERANCE):
        notes.append(f'the unconstrained optimum sits on the search\'s bound a2 + a3 <= '
                     f'max_reach_factor x d_far = {top:.6g} m: raise max_reach_factor to '
                     'see beyond it')
    span = s_star - s_min
    out: list[dict[str, Any]] = []
    if span <= 1e-9 * s_min:
        notes.append('the unconstrained optimum is at the reach limit: no trade-off')
    else:
        for k in range(points - 1):
            u = FIRST_STEP if k == 0 else (k / (points - 1)) ** 2
            s_k = s_min + span * u
            settings = replace(search, max_reach_factor=s_k / d_far)
            try:
                r = optimize(Problem(task, material, settings))
            except DimoptError as e:      # e.g. no design meets the limits that light
                out.append({'k': k, 'limit': s_k, 'links': None, 'ratio': None, 'sum': None,
                            'mass': material.mass_per_length * s_k, 'objective': None,
                            'converged': False, 'active': False, 'evaluations': 0,
                            'rounds': 0, 'message': '', 'error': str(e)})
                continue
            out.append(_point(k, s_k, r, material))
    out.append(_point(len(out), None, free, material))
    ok = [p for p in out if not p['error']]
    for p in out:
        p['dominated'] = bool(not p['error'] and any(
            q is not p and q['mass'] <= p['mass'] and q['objective'] <= p['objective']
            and (q['mass'] < p['mass'] or q['objective'] < p['objective']) for q in ok))
    unconverged = [p['k'] for p in out if not p['error'] and not p['converged']]
    failed = [p['k'] for p in out if p['error']]
    if unconverged:
        notes.append(f'not converged: point(s) {", ".join(map(str, unconverged))}')
    if failed:
        notes.append(f'no optimum: point(s) {", ".join(map(str, failed))} (see their error)')
    return {'points': out, 'unconstrained': out[-1], 'reach_limit': s_min,
            'far_distance': d_far, 'near_distance': problem.d_near,
            'mass_per_length': material.mass_per_length,
            'objective_name': search.objective,
            'all_converged': not unconverged and not failed, 'notes': notes,
            'evaluations': sum(p['evaluations'] for p in out)}


def format_front(front: dict) -> str:
    """The front as a table (one line per point)."""
    name = front['objective_name']
    lines = [f'{"k":>3} {"a2+a3 <= [m]":>13} {"a2 [m]":>9} {"a3 [m]":>9} {"a3/a2":>7} '
             f'{"mass [kg]":>10} {name:>14} {"converged":>9}  note']
    for p in front['points']:
        limit = 'free' if p['limit'] is None else f'{p["limit"]:.6f}'
        if p['error']:
            lines.append(f'{p["k"]:>3} {limit:>13} {"-":>9} {"-":>9} {"-":>7} '
                         f'{p["mass"]:>10.5f} {"-":>14} {"no":>9}  {p["error"]}')
            continue
        note = []
        if p['limit'] is not None and not p['active']:
            note.append('inside its constraint')
        if p['dominated']:
            note.append('dominated')
        lines.append((f'{p["k"]:>3} {limit:>13} {p["a2"]:>9.5f} {p["a3"]:>9.5f} '
                      f'{p["ratio"]:>7.4f} {p["mass"]:>10.5f} {p["objective"]:>14.8g} '
                      f'{"yes" if p["converged"] else "NO":>9}  {", ".join(note)}').rstrip())
    return '\n'.join(lines)


def finite_json(front: dict) -> dict:
    """The front with every non-finite number as None (for JSON)."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    return clean(front)
