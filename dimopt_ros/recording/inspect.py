"""Summaries of recorded runs, and re-scoring their torques with another objective.

ROS-free: works on :func:`~dimopt_ros.recording.reader.read_bag` output, whose messages
are decoded from the schemas in the file. Lean answers hold the torques only: the joint
rates an objective needs (energy) come then from the closed-form IK of the recorded path
(the same numbers the dynamics node used).
"""
from __future__ import annotations

import glob
import os

import numpy as np

from ..core.errors import DimoptError
from ..core.evaluate import Material, evaluate
from ..core.objective import objective
from ..core.trajectory import path_from_arrays
from .errors import BagError
from .reader import Bag, read_bag


def paths_of(bag: Bag) -> dict:
    """``{path id: core Path}`` of the paths recorded with the run."""
    out = {}
    for m in bag.ending('dimopt/path'):
        p = m.decoded
        try:
            out[p.path_id] = path_from_arrays(p.times, p.positions, p.velocities,
                                              p.accelerations)
        except DimoptError:
            continue
    return out


def _task_text(task) -> str:
    if not task:
        return ''
    if len(task) > 1:
        return f'{len(task)} paths'
    p = task[0]
    fmt = ','.join
    return (f'({fmt(f"{v:g}" for v in p.get("start", []))})->'
            f'({fmt(f"{v:g}" for v in p.get("goal", []))}) {p.get("duration", 0):g} s')


def summary(bag: Bag) -> dict:
    """Best design, task, convergence history, evaluation counts and failures of a run."""
    meta = bag.run_metadata()
    results = bag.ending('dimopt/result')
    status = bag.ending('dimopt/status')
    profiles = bag.ending('dimopt/torque_profiles')
    infeasible = [p.decoded for p in profiles if not p.decoded.feasible]
    out = {'file': bag.path, 'run_id': meta.get('run_id', ''),
           'outcome': meta.get('outcome', 'unknown'), 'message': meta.get('message', ''),
           'settings': meta.get('settings', {}), 'task': meta.get('task', []),
           'seed': meta.get('seed'), 'package_version': meta.get('package_version', ''),
           'messages': {t: len(bag.on(t)) for t in bag.channels},
           'candidates': len(bag.ending('dimopt/candidates')), 'profiles': len(profiles),
           'infeasible': len(infeasible),
           'failure_reasons': sorted({p.reason for p in infeasible if p.reason})[:10],
           'history': [{'iteration': s.decoded.iteration,
                        'stage': getattr(s.decoded, 'stage', ''),
                        'evaluations': s.decoded.evaluations,
                        'best_objective': s.decoded.best_objective,
                        'best_links': list(s.decoded.best_links), 'state': s.decoded.state}
                       for s in status]}
    out['task_text'] = _task_text(out['task'])
    if results:
        r = results[-1].decoded
        out.update(success=r.success, links=list(r.links), ratio=r.ratio,
                   objective=r.objective, objective_name=r.objective_name,
                   evaluations=r.evaluations, converged=r.converged)
    else:
        out.update(success=False, links=None, objective=None, evaluations=len(profiles))
    return out


def rescore(bag: Bag, name: str) -> dict:
    """Every feasible recorded torque profile scored with objective ``name``."""
    paths = paths_of(bag)
    elbow = (bag.run_metadata().get('settings') or {}).get('material', {}).get('elbow', 'up')
    scored = []
    for m in bag.ending('dimopt/torque_profiles'):
        p = m.decoded
        path = paths.get(p.path_id)
        if not p.feasible or path is None or len(p.torques) != 3 * path.samples:
            continue
        n = path.samples
        tau = np.asarray(p.torques, dtype=float).reshape(1, n, 3)
        if len(p.velocities) == 3 * n:
            qd = np.asarray(p.velocities, dtype=float).reshape(1, n, 3)
        else:
            qd = evaluate(path, list(p.link_lengths), Material(elbow=elbow)).qd
        value, _ = objective(name, path.times, tau, qd)
        scored.append({'candidate_id': p.candidate_id, 'path_id': p.path_id,
                       'links': list(p.link_lengths), 'value': float(value[0])})
    best = min(scored, key=lambda s: s['value']) if scored else None
    return {'objective_name': name, 'designs': len(scored), 'best': best, 'scored': scored}


def list_runs(folder: str) -> list[dict]:
    """One line per MCAP file below ``folder``: run, outcome, task, design, objective."""
    rows = []
    for path in sorted(glob.glob(os.path.join(folder, '**', '*.mcap'), recursive=True)):
        try:
            s = summary(read_bag(path))
        except BagError as e:
            rows.append({'file': path, 'run_id': '', 'outcome': 'unreadable',
                         'message': str(e), 'links': None, 'objective': None})
            continue
        rows.append({k: s.get(k) for k in ('file', 'run_id', 'outcome', 'links', 'objective',
                                           'objective_name', 'evaluations', 'message',
                                           'task', 'task_text')})
    return rows
