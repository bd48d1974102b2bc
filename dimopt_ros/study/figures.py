"""All the figures of a sweep or of a recorded run, written to one folder."""
from __future__ import annotations

import os

import numpy as np

from ..core.case import Case
from ..core.evaluate import Material, evaluate
from ..core.search import Problem, Record, SearchSettings
from ..core.trajectory import path_from_arrays
from . import plots


def _best_so_far(values):
    best, out = np.inf, []
    for v in values:
        best = min(best, v)
        out.append(best)
    return out


def sweep_figures(rows: list[dict], out: str) -> list[str]:
    files = []
    if any(r.get('study') == 'figures' for r in rows):
        files.append(plots.polar_directions(rows, os.path.join(out, 'directions.png')))
    if any(r.get('study') == 'tables' for r in rows):
        files.append(plots.table_heatmaps(rows, os.path.join(out, 'tables.png')))
    ok = [r for r in rows if not r.get('error')]
    if ok:
        r = ok[0]
        case = Case.from_dict(r['settings'])
        result = case.solve()
        problem = case.problem()
        files.append(plots.objective_map(problem, os.path.join(out, 'objective_map.png'),
                                         result.history))
        feas = [h.objective for h in result.history if h.feasible]
        files.append(plots.convergence(range(1, len(feas) + 1), _best_so_far(feas),
                                       os.path.join(out, 'convergence.png')))
        links = np.array(result.links)
        designs = {'optimum': links, 'a2 +10 %': links * [1, 1.1, 1],
                   'a3 +10 %': links * [1, 1, 1.1]}
        ev = evaluate(problem.path, np.stack(list(designs.values())), case.material)
        taus = {k: ev.tau[i] for i, k in enumerate(designs) if ev.feasible[i]}
        files.append(plots.torque_overlay(ev.times, taus, os.path.join(out, 'torques.png')))
    return files


def run_figures(bag, out: str) -> list[str]:
    """Figures of a recorded run: convergence, torques of the best designs, the
    objective map with every recorded candidate."""
    files = []
    status = [m.decoded for m in bag.messages if m.topic.endswith('dimopt/status')]
    if status:
        files.append(plots.convergence([s.evaluations for s in status],
                                       [max(s.best_objective, 1e-300) for s in status],
                                       os.path.join(out, 'convergence.png')))
    profiles = [m.decoded for m in bag.messages
                if m.topic.endswith('dimopt/torque_profiles') and m.decoded.feasible]
    if profiles:
        best = sorted(profiles, key=lambda p: p.objective)[:3]
        taus = {f'a = {np.round(list(p.link_lengths), 3)}':
                np.asarray(p.torques).reshape(-1, 3) for p in best}
        files.append(plots.torque_overlay(np.asarray(best[0].times), taus,
                                          os.path.join(out, 'torques.png')))
    paths = [m.decoded for m in bag.messages if m.topic.endswith('dimopt/path')]
    settings = bag.run_metadata().get('settings', {})
    if paths and settings:
        p = paths[0]
        path = path_from_arrays(p.times, p.positions, p.velocities, p.accelerations)
        material = Material(**{k: settings[k] for k in ('mass_per_length', 'radius',
                                                        'gravity', 'elbow')})
        search = SearchSettings(**{k: settings[k] for k in ('method', 'objective', 'margin',
                                                            'a1', 'optimize_a1', 'seed')})
        problem = Problem(path, material, search)
        history = [Record(tuple(q.link_lengths), q.objective, q.feasible, 'recorded')
                   for q in (m.decoded for m in bag.messages
                             if m.topic.endswith('dimopt/torque_profiles'))]
        files.append(plots.objective_map(problem, os.path.join(out, 'objective_map.png'),
                                         history))
    return files
