"""optimizer_node: drives the link-length search through the ROS graph.

Publishes design candidates on ``dimopt/candidates`` (in batches that several dynamics
nodes share), collects ``dimopt/torque_profiles``, computes the objective from the torques
it received and steps the core's search. Publishes ``dimopt/status`` while running and
``dimopt/result`` (latched) at the end. A run starts on start-up (``autostart``) or on a
``dimopt/run_request`` message; the path comes from ``dimopt/path``.
"""
from __future__ import annotations

import json
import sys
import threading
import time
import uuid
from collections import Counter
from typing import Optional

from dimopt_msgs.msg import (CartesianPath, DesignCandidate, OptimizationResult,
                             OptimizationStatus, RunRequest, TorqueProfile)
from rclpy.node import Node

from ..conversions import path_from_msg, result_to_msg, status_to_msg
from ..core.errors import DimoptError
from ..core.evaluate import Material
from ..core.search import Problem, SearchSettings, optimize
from ..graph_evaluator import GraphEvaluator
from ..interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_CANDIDATES, TOPIC_PATH,
                          TOPIC_PROFILES, TOPIC_RESULT, TOPIC_RUN_REQUEST, TOPIC_STATUS,
                          WORK_QOS)
from ..params import declare, values
from .runner import run_node

SEARCH = ('method', 'objective', 'margin', 'a1', 'optimize_a1', 'seed')
MATERIAL = ('mass_per_length', 'radius', 'gravity', 'elbow')


class OptimizerNode(Node):
    def __init__(self) -> None:
        super().__init__('optimizer_node')
        for name, default, text, lo, hi in (
                ('method', 'global', 'search: global, slsqp or dfp', None, None),
                ('objective', 'effort', 'effort, peak, rms or energy', None, None),
                ('margin', 0.0, 'fraction of reach kept clear of singularities', 0.0, 0.5),
                ('a1', 1.0, 'length of link 1 [m]', 1e-6, 1e3),
                ('optimize_a1', False, 'optimise a1 too (slsqp, dfp)', None, None),
                ('seed', 0, 'seed of the search', -2 ** 63, 2 ** 63 - 1),
                ('mass_per_length', 1.0, 'link mass per length [kg/m]', 1e-9, 1e9),
                ('radius', 0.1, 'link radius [m]', 1e-9, 1e3),
                ('gravity', 0.0, 'gravity along -z0 [m/s^2]; 0 = off', 0.0, 1e3),
                ('elbow', 'up', 'inverse-kinematics branch: up or down', None, None),
                ('timeout', 5.0, 'seconds to wait for an answer before re-sending', 1e-3, 1e4),
                ('retries', 3, 're-sends of a missing answer before the run fails', 0, 1000),
                ('path_timeout', 30.0, 'seconds to wait for the path', 0.0, 1e5),
                ('autostart', False, 'start one run as soon as the path is in', None, None),
                ('run_id', '', 'id of the autostarted run; empty = generated', None, None)):
            declare(self, name, default, text, lo, hi)
        self.path_msg: Optional[CartesianPath] = None
        self.path_ready = threading.Event()
        self.evaluator: Optional[GraphEvaluator] = None
        self.ignored: Counter = Counter()
        self._worker: Optional[threading.Thread] = None
        self._candidates = self.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
        self._status = self.create_publisher(OptimizationStatus, TOPIC_STATUS, STREAM_QOS)
        self._result = self.create_publisher(OptimizationResult, TOPIC_RESULT, LATCHED_QOS)
        self.create_subscription(CartesianPath, TOPIC_PATH, self._on_path, LATCHED_QOS)
        self._profiles = self.create_subscription(TorqueProfile, TOPIC_PROFILES,
                                                  self._on_profile, WORK_QOS)
        self.create_subscription(RunRequest, TOPIC_RUN_REQUEST, self._on_request, 10)
        if self.get_parameter('autostart').value:
            self.start_run(self.get_parameter('run_id').value)

    def _on_path(self, msg: CartesianPath) -> None:
        self.path_msg = msg
        self.path_ready.set()

    def _on_profile(self, msg: TorqueProfile) -> None:
        ev = self.evaluator
        if ev is None:
            self.ignored['no run'] += 1
        else:
            ev.on_profile(msg)

    def _on_request(self, msg: RunRequest) -> None:
        over = {k: v for k, v in (('method', msg.method), ('objective', msg.objective_name),
                                  ('elbow', msg.elbow)) if v}
        over.update({k: v for k, v in (('a1', msg.a1), ('gravity', msg.gravity),
                                       ('margin', msg.margin)) if v >= 0.0 and
                     not (k == 'a1' and v == 0.0)})
        over['seed'] = msg.seed
        if not self.start_run(msg.run_id, over):
            self.get_logger().warning(f'run request {msg.run_id!r} refused: a run is active')

    def start_run(self, run_id: str = '', overrides: Optional[dict] = None) -> bool:
        if self._worker is not None and self._worker.is_alive():
            return False
        run_id = run_id or f'run-{time.strftime("%Y%m%d-%H%M%S")}-{uuid.uuid4().hex[:6]}'
        settings = {**values(self, SEARCH + MATERIAL), **(overrides or {})}
        self._worker = threading.Thread(target=self._run, args=(run_id, settings),
                                        daemon=True)
        self._worker.start()
        return True

    def _evaluators(self) -> list:
        topic = self.resolve_topic_name(TOPIC_CANDIDATES)
        return [f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                for i in self.get_subscriptions_info_by_topic(topic)]

    def _publish_status(self, run_id, state, problem=None, message=''):
        best = problem.best() if problem is not None else None
        self._status.publish(status_to_msg(
            run_id, state, problem.batches if problem else 0,
            problem.evaluations if problem else 0,
            best.links if best else None, best.objective if best else 0.0, message))

    def _run(self, run_id: str, s: dict) -> None:
        started = time.time()
        log = self.get_logger()
        p = self.get_parameter
        result, problem, counts, message = None, None, {}, ''
        try:
            material = Material(**{k: s[k] for k in MATERIAL})
            settings = SearchSettings(**{k: s[k] for k in SEARCH})
            if not self.path_ready.wait(p('path_timeout').value):
                raise DimoptError(f'no path on {TOPIC_PATH} within '
                                  f'{p("path_timeout").value:g} s')
            msg = self.path_msg
            path = path_from_msg(msg)
            self._wait_for_graph(p('timeout').value)
            self.evaluator = GraphEvaluator(
                run_id, msg.path_id, material, self._candidates.publish, self._evaluators,
                p('timeout').value, p('retries').value)
            problem = Problem(path, material, settings, self.evaluator,
                              lambda pr: self._publish_status(run_id, 'running', pr))
            log.info(f'run {run_id}: {settings.method} on path {msg.path_id}')
            result = optimize(problem)
            counts = dict(self.evaluator.counts)
            message = result.message
        except DimoptError as e:
            message = f'run failed: {e}'
            log.error(f'run {run_id}: {message}')
            if self.evaluator is not None:
                counts = dict(self.evaluator.counts)
        state = 'succeeded' if result is not None else 'failed'
        self._publish_status(run_id, state, problem, message)
        self._result.publish(result_to_msg(
            run_id, result, message, counts, json.dumps(result.settings if result else s),
            started, time.time(),
            history=result.history if result is not None else ()))
        log.info(f'run {run_id} {state}: {message}')
        self.evaluator = None

    def _wait_for_graph(self, timeout: float) -> None:
        """Until a dynamics node listens and answers can reach us (or ``timeout``)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self._candidates.get_subscription_count() > 0 and \
                    self._profiles.get_publisher_count() > 0:
                return
            time.sleep(0.05)   # polling the graph; no event exists for matching


def main(args=None) -> int:
    return run_node('optimizer_node', OptimizerNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
