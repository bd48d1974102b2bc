"""One optimisation run of the optimiser node: the search, its evaluator over the graph,
its status and result, and its recording. ROS-aware but not a node: the node hands it
publish functions and forwards what its subscriptions receive."""
from __future__ import annotations

import json
import os
import time
from typing import Callable, Optional

from . import __version__
from .conversions import path_from_msg, result_to_msg, status_to_msg
from .core.errors import DimoptError
from .core.evaluate import Material
from .core.search import Problem, SearchSettings, optimize
from .graph_evaluator import GraphEvaluator
from .interfaces import LATCHED_QOS, STREAM_QOS, WORK_QOS
from .recording.writer import RunRecorder

SEARCH = ('method', 'objective', 'margin', 'a1', 'optimize_a1', 'seed')
MATERIAL = ('mass_per_length', 'radius', 'gravity', 'elbow')


class RunSession:
    """``run()`` is called in a worker thread; the ``on_*`` methods from the executor."""

    def __init__(self, run_id: str, settings: dict, topics: dict, publish: dict,
                 evaluators: Callable[[], list], timeout: float, retries: int,
                 bag_dir: Optional[str], log) -> None:
        self.run_id, self.settings, self.topics = run_id, settings, topics
        self.publish, self.log = publish, log
        self.evaluators, self.timeout, self.retries = evaluators, timeout, retries
        self.started = time.time()
        self.evaluator: Optional[GraphEvaluator] = None
        self.recorder: Optional[RunRecorder] = None
        self.path = os.path.join(bag_dir, f'{run_id}.mcap') if bag_dir else ''
        if self.path:
            self.recorder = RunRecorder(self.path, {
                'run_id': run_id, 'settings': settings, 'seed': settings.get('seed'),
                'package_version': __version__, 'started_ns': time.time_ns(),
                'outcome': 'running'})

    def _record(self, key: str, msg, qos) -> None:
        if self.recorder is not None:
            self.recorder.record(self.topics[key], msg, qos)

    def _send(self, key: str, msg, qos) -> None:
        self.publish[key](msg)
        self._record(key, msg, qos)

    # -- from the executor ----------------------------------------------------------
    def on_profile(self, msg) -> None:
        self._record('profiles', msg, WORK_QOS)
        if self.evaluator is not None:
            self.evaluator.on_profile(msg)

    def on_joint_state(self, msg) -> None:
        self._record('joint_states', msg, STREAM_QOS)

    def cancel(self, why: str) -> None:
        """Stop the run (e.g. the node is shutting down); the recording is finished."""
        if self.evaluator is not None:
            self.evaluator.cancel()
        if self.recorder is not None:
            self.recorder.close({'outcome': 'interrupted', 'message': why})

    # -- the worker -----------------------------------------------------------------
    def _drain_joint_states(self, quiet: float = 0.1, limit: float = 2.0) -> None:
        """Let the joint-state stream of the last answers arrive: wait until no sample
        came for ``quiet`` seconds (at most ``limit``)."""
        topic = self.topics['joint_states']
        deadline = time.monotonic() + limit
        last = self.recorder.counts.get(topic, 0)
        while time.monotonic() < deadline:
            time.sleep(quiet)
            now = self.recorder.counts.get(topic, 0)
            if now == last:
                return
            last = now

    def _status(self, state: str, problem: Optional[Problem], message: str = '') -> None:
        best = problem.best() if problem is not None else None
        self._send('status', status_to_msg(
            self.run_id, state, problem.batches if problem else 0,
            problem.evaluations if problem else 0, best.links if best else None,
            best.objective if best else 0.0, message), STREAM_QOS)

    def run(self, path_msg) -> None:
        s, result, problem, message = self.settings, None, None, ''
        try:
            material = Material(**{k: s[k] for k in MATERIAL})
            search = SearchSettings(**{k: s[k] for k in SEARCH})
            if path_msg is None:
                raise DimoptError('no path received on dimopt/path within path_timeout')
            self._record('path', path_msg, LATCHED_QOS)
            path = path_from_msg(path_msg)
            self.evaluator = GraphEvaluator(
                self.run_id, path_msg.path_id, material,
                lambda m: self._send('candidates', m, WORK_QOS), self.evaluators,
                self.timeout, self.retries)
            problem = Problem(path, material, search, self.evaluator,
                              lambda pr: self._status('running', pr))
            self.log.info(f'run {self.run_id}: {search.method} on path {path_msg.path_id}')
            result = optimize(problem)
            message = result.message
        except DimoptError as e:
            message = f'run failed: {e}'
            self.log.error(f'run {self.run_id}: {message}')
        counts = dict(self.evaluator.counts) if self.evaluator else {}
        state = 'succeeded' if result is not None else 'failed'
        self._status(state, problem, message)
        result_msg = result_to_msg(
            self.run_id, result, message, counts,
            json.dumps(result.settings if result else s), self.started, time.time(),
            self.path, result.history if result is not None else ())
        if self.recorder is not None:     # finished on disk before anyone hears the end
            self._record('result', result_msg, LATCHED_QOS)
            self._drain_joint_states()
            self.recorder.close({
                'outcome': state, 'message': message,
                'evaluations': problem.evaluations if problem else 0,
                'links': list(result.links) if result else None,
                'objective': result.objective if result else None,
                'evaluations_per_node': counts,
                'ignored_profiles': dict(self.evaluator.ignored) if self.evaluator else {}})
        self.publish['result'](result_msg)
        self.log.info(f'run {self.run_id} {state}: {message}')
