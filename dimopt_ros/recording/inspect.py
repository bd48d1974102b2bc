"""Summaries of recorded runs, and re-scoring their torques with another objective.

ROS-free: works on :func:`~dimopt_ros.recording.reader.read_bag` output, whose messages
are decoded from the schemas in the file.
"""
from __future__ import annotations

import glob
import os

import numpy as np

from ..core.objective import objective
from .errors import BagError
from .reader import Bag, read_bag


def _topic(bag: Bag, suffix: str) -> list:
    return [m for m in bag.messages if m.topic.endswith(suffix)]


def summary(bag: Bag) -> dict:
    """Best design, convergence history, evaluation counts and failures of a run."""
    meta = bag.run_metadata()
    results = _topic(bag, 'dimopt/result')
    status = _topic(bag, 'dimopt/status')
    cands = _topic(bag, 'dimopt/candidates')
    profiles = _topic(bag, 'dimopt/torque_profiles')
    infeasible = [p.decoded for p in profiles if not p.decoded.feasible]
    out = {'file': bag.path, 'run_id': meta.get('run_id', ''),
           'outcome': meta.get('outcome', 'unknown'), 'message': meta.get('message', ''),
           'settings': meta.get('settings', {}), 'seed': meta.get('seed'),
           'package_version': meta.get('package_version', ''),
           'messages': {t: len(bag.on(t)) for t in bag.channels},
           'candidates': len(cands), 'profiles': len(profiles),
           'infeasible': len(infeasible),
           'failure_reasons': sorted({p.reason for p in infeasible if p.reason})[:10],
           'history': [{'iteration': s.decoded.iteration,
                        'evaluations': s.decoded.evaluations,
                        'best_objective': s.decoded.best_objective,
                        'best_links': list(s.decoded.best_links), 'state': s.decoded.state}
                       for s in status]}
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
    scored = []
    for m in _topic(bag, 'dimopt/torque_profiles'):
        p = m.decoded
        n = len(p.times)
        if not p.feasible or n < 2:
            continue
        t = np.asarray(p.times, dtype=float)
        tau = np.asarray(p.torques, dtype=float).reshape(1, n, 3)
        qd = np.asarray(p.velocities, dtype=float).reshape(1, n, 3)
        value, _ = objective(name, t, tau, qd)
        scored.append({'candidate_id': p.candidate_id, 'links': list(p.link_lengths),
                       'value': float(value[0])})
    best = min(scored, key=lambda s: s['value']) if scored else None
    return {'objective_name': name, 'designs': len(scored), 'best': best, 'scored': scored}


def list_runs(folder: str) -> list[dict]:
    """One line per MCAP file below ``folder``: run, outcome, design, objective."""
    rows = []
    for path in sorted(glob.glob(os.path.join(folder, '**', '*.mcap'), recursive=True)):
        try:
            s = summary(read_bag(path))
        except BagError as e:
            rows.append({'file': path, 'run_id': '', 'outcome': 'unreadable',
                         'message': str(e), 'links': None, 'objective': None})
            continue
        rows.append({k: s.get(k) for k in ('file', 'run_id', 'outcome', 'links', 'objective',
                                           'objective_name', 'evaluations', 'message')})
    return rows
