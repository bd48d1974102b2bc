"""All the figures of a sweep or of a recorded run, written to one folder."""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Optional

import numpy as np

from ..core.case import Case
from ..core.evaluate import Material, evaluate
from ..core.search import Problem, Record, SearchSettings
from ..core.task import Task
from ..core.trajectory import Path
from . import plots

SNAPSHOTS = 5                 # instants of the arm drawn by ``dimopt plot``


def _best_so_far(values):
    best, out = np.inf, []
    for v in values:
        best = min(best, v)
        out.append(best)
    return out


def sweep_figures(rows: list[dict], out: str, swept: Optional[dict] = None) -> list[str]:
    """Figures of a sweep's rows: the paper's fans and tables (presets), the optimum
    against each swept value (task studies: ``swept`` = {key: unit}), and the objective
    map, convergence and torques of the first solved case."""
    files = []
    if any(r.get('study') == 'figures' for r in rows):
        files.append(plots.polar_directions(rows, os.path.join(out, 'directions.png')))
    if any(r.get('study') == 'tables' for r in rows):
        files.append(plots.table_heatmaps(rows, os.path.join(out, 'tables.png')))
    ok = [r for r in rows if not r.get('error')]
    if any(r.get('study') == 'task' for r in ok):
        files.append(task_figure(rows, out, swept))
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


def task_figure(rows: list[dict], out: str, swept: Optional[dict] = None) -> str:
    """``optimum_vs_grid.png``: a2, a3 and the objective against each swept value."""
    from .sweep import FIELDS
    from .tasks import unit_of
    if not swept:
        fixed = {'study', 'case_id', 'settings', 'run_id', 'evaluations_per_node', *FIELDS}
        keys = [k for k in rows[0] if k not in fixed]
        swept = {k: unit_of(k) for k in keys}
    ok = [r for r in rows if not r.get('error')]
    name = ok[0]['settings'].get('search', {}).get('objective', 'effort') if ok else 'effort'
    return plots.task_sweep(rows, list(swept), swept, name,
                            os.path.join(out, 'optimum_vs_grid.png'))


# -- a recorded run ----------------------------------------------------------------------
def _fields(cls, d: dict) -> dict:
    names = {f.name for f in dataclasses.fields(cls)}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}


def run_model(meta: dict) -> tuple[Material, SearchSettings, Optional[tuple[float, ...]]]:
    """Material, search settings and torque limits (None: none) of a run's metadata
    (the nested form ``{search, material, torque_limits}``, or a former flat one)."""
    settings = meta.get('settings') or {}
    nested = isinstance(settings.get('material'), dict)
    material = Material(**_fields(Material, settings['material'] if nested else settings))
    search = SearchSettings(**_fields(SearchSettings, settings.get('search', {}) if nested
                                      else settings))
    raw = settings.get('torque_limits') or ()
    lim = tuple(math.inf if not v else float(v) for v in raw) if len(raw) == 3 else None
    if lim is not None and not any(math.isfinite(v) for v in lim):
        lim = None
    return material, search, lim


def run_paths(bag) -> list[tuple[str, Path, float]]:
    """``(path id, core Path, weight)`` of the run's task, in the task's order (every
    recorded path with weight 1 when the metadata has no task)."""
    from ..recording.inspect import paths_of
    paths = paths_of(bag)
    task = bag.run_metadata().get('task') or []
    out = [(t['path_id'], paths[t['path_id']], float(t.get('weight', 1.0)))
           for t in task if isinstance(t, dict) and t.get('path_id') in paths]
    return out or [(k, p, 1.0) for k, p in paths.items()]


def _result(bag):
    results = bag.ending('dimopt/result')
    return results[-1].decoded if results else None


def arm_poses(bag, instants: int = SNAPSHOTS) -> Optional[dict]:
    """The best design of a run on its first path at ``instants`` instants spread over
    the path: ``{links, times, q (K, 3), positions (K, 3) of the path, source}``; q from
    the recorded ``dimopt/joint_trajectory`` when it is that design's (its tool points
    on the path), else from the inverse kinematics of the recorded path. None without a
    design or a path."""
    paths = run_paths(bag)
    result = _result(bag)
    links = list(result.links) if result is not None and result.success else None
    if links is None:
        status = [m.decoded for m in bag.ending('dimopt/status')
                  if math.isfinite(m.decoded.best_objective) and m.decoded.best_objective > 0]
        links = list(status[-1].best_links) if status else None
    if not paths or links is None or not all(v > 0 for v in links):
        return None
    _, path, _ = paths[0]
    want = np.linspace(path.times[0], path.times[-1], instants)
    rows = np.unique(np.searchsorted(path.times, want - 1e-12).clip(0, len(path.times) - 1))
    times, positions = path.times[rows], path.positions[rows]
    trajs = bag.ending('dimopt/joint_trajectory')
    if trajs:
        msg = trajs[-1].decoded
        t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                      for p in msg.points])
        qs = np.array([list(p.positions) for p in msg.points], dtype=float)
        if len(t) and qs.shape[1:] == (3,):
            k = np.abs(t[None, :] - times[:, None]).argmin(axis=1)
            q = qs[k]
            tips = plots.arm_points(links, q)[:, 3]
            if np.allclose(t[k], times, atol=1e-6) and \
                    np.max(np.linalg.norm(tips - positions, axis=1)) < 1e-6:
                return {'links': links, 'times': times, 'q': q, 'positions': positions,
                        'path': path, 'source': 'dimopt/joint_trajectory'}
    material = run_model(bag.run_metadata())[0]
    ev = evaluate(path, links, material)
    if not ev.feasible[0]:
        return None
    return {'links': links, 'times': times, 'q': ev.q[0][rows], 'positions': positions,
            'path': path, 'source': 'inverse kinematics of the recorded path'}


def run_figures(bag, out: str) -> list[str]:
    """Figures of a recorded run: convergence, torques of the best designs, the
    objective map with every evaluated design, the arm at a few instants of its path."""
    files = []
    status = [m.decoded for m in bag.ending('dimopt/status')
              if math.isfinite(m.decoded.best_objective) and m.decoded.best_objective > 0]
    if status:
        files.append(plots.convergence([s.evaluations for s in status],
                                       [s.best_objective for s in status],
                                       os.path.join(out, 'convergence.png')))
    paths = run_paths(bag)
    if paths:
        first_id, first, _ = paths[0]
        rows = len(first.times)
        profiles = [m.decoded for m in bag.ending('dimopt/torque_profiles')
                    if m.decoded.feasible and m.decoded.path_id == first_id
                    and len(m.decoded.torques) == 3 * rows]
        best: list[Any] = []    # the best design and the best ones 5 % away from those picked
        for p in sorted(profiles, key=lambda p: p.objective):
            a = np.asarray(p.link_lengths, dtype=float)
            if all(np.linalg.norm(a - np.asarray(b.link_lengths)) > 0.05 * np.linalg.norm(a)
                   for b in best):
                best.append(p)
            if len(best) == 3:
                break
        if best:
            taus = {f'{k + 1}: a2 = {p.link_lengths[1]:.4f}, a3 = {p.link_lengths[2]:.4f} m, '
                    f'objective {p.objective:.6g}':
                    np.asarray(p.torques, dtype=float).reshape(rows, 3)
                    for k, p in enumerate(best)}
            files.append(plots.torque_overlay(first.times, taus,
                                              os.path.join(out, 'torques.png')))
        material, search, limits = run_model(bag.run_metadata())
        task = Task.from_paths([p for _, p, _ in paths], [w for _, _, w in paths],
                               torque_limits=limits)
        result = _result(bag)
        if search.optimize_a1:          # the map is over (a2, a3) at the run's a1
            a1 = result.links[0] if result is not None and result.success else search.a1
            search = dataclasses.replace(search, optimize_a1=False, a1=float(a1))
        problem = Problem(task, material, search)
        if result is not None and len(result.history):
            history = [Record(tuple(h.links), h.objective, h.feasible, h.stage)
                       for h in result.history]
        else:
            history = [Record(tuple(p.link_lengths), p.objective, True, 'recorded')
                       for p in profiles]
        files.append(plots.objective_map(problem, os.path.join(out, 'objective_map.png'),
                                         history))
    poses = arm_poses(bag)
    if poses is not None:
        a = poses['links']
        files.append(plots.arm_snapshots(
            a, poses['times'], poses['q'], poses['path'].positions,
            os.path.join(out, 'arm.png'),
            f'design a = ({a[0]:.4g}, {a[1]:.4g}, {a[2]:.4g}) m at {len(poses["times"])} '
            f'instants ({poses["source"]})'))
    return files
