"""dimopt_msgs OptimizationStatus and OptimizationResult (and the Optimize action's
feedback) from a run's values, and a result as the JSON of ``dimopt optimize``.
"""
from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any, Callable, Iterable, Optional

import numpy as np
from numpy.typing import ArrayLike
from dimopt_msgs.msg import (EvaluatedDesign, OptimizationResult, OptimizationStatus,
                             PathResult)

from .paths import time_to_msg

if TYPE_CHECKING:
    from ..core.search import SearchResult


def status_msg(run_id: str, state: str, stage: str, iteration: int, evaluations: int,
               best_links: Optional[ArrayLike], best_objective: Optional[float],
               message: str = '', stamp: float = 0.0,
               frame_id: str = '') -> OptimizationStatus:
    msg = OptimizationStatus(run_id=run_id, state=state, stage=stage, iteration=int(iteration),
                             evaluations=int(evaluations),
                             best_links=np.zeros(3) if best_links is None else
                             np.asarray(best_links, dtype=float),
                             best_objective=float(best_objective or 0.0), message=message)
    msg.header.stamp, msg.header.frame_id = time_to_msg(stamp), frame_id
    return msg


def feedback_msg(feedback_type: Any, status: tuple[Any, ...]) -> Any:
    """The Optimize action's feedback from a status tuple (state, stage, rounds,
    evaluations, best links, best objective, message)."""
    _, stage, rounds, evaluations, links, value, _ = status
    return feedback_type(stage=stage, rounds=int(rounds), evaluations=int(evaluations),
                         best_links=np.zeros(3) if links is None else
                         np.asarray(links, dtype=float), best_objective=float(value or 0.0))


def result_msg(run_id: str, result: Optional[SearchResult], outcome: str, message: str,
               counts: dict[str, int],
               settings_json: str, task_json: str, urdf: str, started: float,
               finished: float, stamp: float, frame_id: str,
               recording: str = '') -> OptimizationResult:
    """``result``: the core's SearchResult, or None if the run failed."""
    msg = OptimizationResult(run_id=run_id, outcome=outcome, message=message,
                             settings_json=settings_json, task_json=task_json,
                             evaluators=list(counts), recording=recording,
                             evaluator_counts=[int(c) for c in counts.values()],
                             started=time_to_msg(started), finished=time_to_msg(finished))
    msg.header.stamp, msg.header.frame_id = time_to_msg(stamp), frame_id
    if result is None:
        return msg
    j = result.to_json()
    msg.success, msg.urdf = True, urdf
    msg.method, msg.objective_name = j['method'], j['objective_name']
    msg.links = np.asarray(j['links'], dtype=float)
    msg.ratio, msg.objective = float(j['ratio']), float(j['objective'])
    msg.evaluations, msg.rounds = int(j['evaluations']), int(j.get('rounds', 0))
    msg.converged = bool(j['converged'])
    msg.gradient_norm = float('nan') if j['gradient_norm'] is None else float(j['gradient_norm'])
    msg.far_distance, msg.near_distance = float(j['far_distance']), float(j['near_distance'])
    msg.gradient, msg.clearance = str(j.get('gradient', '')), float(j.get('clearance', 0.0))
    for key in ('torque_limits', 'torque_margin'):
        if j.get(key) is not None:
            setattr(msg, key, [math.inf if v is None else float(v) for v in j[key]])
    msg.margin, msg.seed = float(j['margin']), int(j['seed'])
    task = json.loads(task_json) if task_json else []
    for k, p in enumerate(j.get('paths', [])):
        msg.paths.append(PathResult(
            path_id=task[k]['path_id'] if k < len(task) else str(k),
            weight=float(p['weight']), objective=float(p['objective']),
            peak_torque=np.asarray(p['peak_torque'], dtype=float),
            torque_margin=[math.inf if v is None else float(v)
                           for v in p.get('torque_margin') or []]))
    msg.history = [EvaluatedDesign(links=np.asarray(h['links'], dtype=float),
                                   feasible=bool(h['feasible']),
                                   objective=float(h['objective'] or 0.0), stage=h['stage'])
                   for h in j.get('history', [])]
    return msg


def result_from_msg(msg: OptimizationResult) -> dict[str, Any]:
    """The JSON fields of ``dimopt optimize`` (plus the graph's) from a result message."""
    def floats(a: Iterable[float]) -> list[float]:
        return [float(v) for v in a]
    return {'run_id': msg.run_id, 'success': msg.success, 'outcome': msg.outcome,
            'message': msg.message, 'links': floats(msg.links), 'ratio': msg.ratio,
            'objective': msg.objective, 'objective_name': msg.objective_name,
            'evaluations': msg.evaluations, 'rounds': msg.rounds, 'converged': msg.converged,
            'gradient_norm': msg.gradient_norm if msg.gradient_norm == msg.gradient_norm
            else None, 'method': msg.method,
            'far_distance': msg.far_distance, 'near_distance': msg.near_distance,
            'margin': msg.margin, 'seed': msg.seed, 'gradient': msg.gradient,
            'clearance': msg.clearance,
            **({'torque_limits': _finite(msg.torque_limits),
                'torque_margin': _finite(msg.torque_margin)} if len(msg.torque_limits) else {}),
            'paths': [{'path_id': p.path_id, 'weight': p.weight, 'objective': p.objective,
                       'peak_torque': floats(p.peak_torque),
                       **({'torque_margin': [v if math.isfinite(v) else None
                                             for v in floats(p.torque_margin)]}
                          if len(p.torque_margin) else {})} for p in msg.paths],
            'settings': json.loads(msg.settings_json) if msg.settings_json else {},
            'task': json.loads(msg.task_json) if msg.task_json else [],
            'evaluations_per_node': dict(zip(msg.evaluators,
                                             (int(c) for c in msg.evaluator_counts))),
            'recording': msg.recording, 'urdf': msg.urdf,
            'stamp': msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
            'frame_id': msg.header.frame_id,
            'history': [{'links': floats(h.links),
                         'objective': h.objective if h.feasible else None,
                         'feasible': h.feasible, 'stage': h.stage} for h in msg.history]}


def _finite(values: Iterable[float]) -> list[Optional[float]]:
    return [float(v) if math.isfinite(v) else None for v in values]


def exact_cdr(msg: Any, serialize: Callable[[Any], bytes],
              deserialize: Callable[[bytes, type], Any]) -> bytes:
    """The CDR bytes of ``msg`` without the padding rmw's serialisation may leave after its
    end (strict readers such as rosbags refuse more than 3 bytes of it; seen: 16): the
    shortest of the buffer less 4, 8, ... bytes that reads back as the same message."""
    data = serialize(msg)
    end = len(data)
    while end - 4 > 4:              # padding comes off 4 bytes at a time, up to the end
        try:
            if not same_message(deserialize(data[:end - 4], type(msg)), msg):
                break
        except Exception:           # noqa: BLE001 - a cut into the message: not padding
            break
        end -= 4
    return data[:end]


def same_message(a: Any, b: Any) -> bool:
    """Field-for-field equality of two messages, NaN equal to NaN (rclpy's == is not)."""
    if hasattr(a, 'get_fields_and_field_types'):
        return type(a) is type(b) and all(same_message(getattr(a, f), getattr(b, f))
                                          for f in a.get_fields_and_field_types())
    if isinstance(a, (list, tuple)) and a and hasattr(a[0], 'get_fields_and_field_types'):
        return len(a) == len(b) and all(same_message(x, y) for x, y in zip(a, b))
    if isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, np.ndarray):
        x, y = np.asarray(a), np.asarray(b)
        return x.shape == y.shape and (np.array_equal(x, y, equal_nan=True)
                                       if x.dtype.kind == 'f' else np.array_equal(x, y))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (a != a and b != b)
    equal: bool = a == b
    return equal


def first_line(text: Optional[str]) -> str:
    return (text or '').strip().splitlines()[0] if (text or '').strip() else ''
