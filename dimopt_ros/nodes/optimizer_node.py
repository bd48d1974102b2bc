"""optimizer_node: drives the link-length search through the ROS graph.

Publishes design candidates on ``dimopt/candidates`` (in batches that several dynamics
nodes share), collects ``dimopt/torque_profiles``, computes the objective from their
torques and steps the core's search; publishes ``dimopt/status`` while running and
``dimopt/result`` (latched) at the end. A run starts on start-up (``autostart``) or on a
``dimopt/run_request`` (path: ``dimopt/path``), recorded to ``<bag_dir>/<run id>.mcap``.
"""
from __future__ import annotations

import queue
import sys
import time
import uuid
from collections import Counter
from typing import Optional

from dimopt_msgs.msg import RunRequest
from rclpy.node import Node

from ..conversions import from_wire, run_request_overrides, run_tag_from_cdr
from ..core.errors import DimoptError
from ..graph_evaluator import Handshake, dynamics_nodes
from ..interfaces import LOOP_TOPICS as TOPICS
from ..interfaces import RECORD_QOS, TOPIC_RUN_REQUEST
from ..params import declare, values
from ..recording.service import RecorderProcess
from ..run_session import MATERIAL, PARAMETERS, SEARCH, RunSession
from .runner import Lane, run_node, serve_jobs, take_queued


class OptimizerNode(Node):
    def __init__(self) -> None:
        super().__init__('optimizer_node')
        for name, default, text, lo, hi in PARAMETERS:
            declare(self, name, default, text, lo, hi)
        self.path: Optional[tuple] = None     # (CartesianPath, its CDR bytes): the latest
        self.session: Optional[RunSession] = None
        self.ignored: Counter = Counter()
        self.received: Counter = Counter()   # raw messages taken, per topic key
        self._handshake = Handshake()      # pings the dynamics nodes before each run
        self._recorders = RecorderProcess(start=self.get_parameter('record').value)
        self._queue: queue.Queue = queue.Queue(maxsize=100)   # runs, one after another
        serve_jobs(self, self._queue, self._run)
        self._pubs = {k: self.create_publisher(*TOPICS[k])
                      for k in ('candidates', 'status', 'result')}
        self.topics = {k: self.resolve_topic_name(v[1]) for k, v in TOPICS.items()}
        record = {'path', 'profiles'} | (   # what the optimiser does not send itself
            {'result'} if self.get_parameter('record').value else set())
        self._subs = {k: self.create_subscription(
            cls, topic, lambda data, k=k: self._on_raw(k, data),
            qos if k == 'path' else RECORD_QOS, raw=True)
            for k, (cls, topic, qos) in TOPICS.items() if k in record - {'profiles'}}
        self._lane = Lane(self, *TOPICS['profiles'][:2], RECORD_QOS,    # the hot path
                          lambda batch: self._on_raw('profiles', None, batch))
        self._subs['profiles'] = self._lane.sub
        self.create_subscription(RunRequest, TOPIC_RUN_REQUEST, self._on_request, 10)
        if self.get_parameter('autostart').value:
            self.start_run(self.get_parameter('run_id').value)

    def _on_raw(self, key: str, data: Optional[bytes], batch: Optional[list] = None) -> None:
        """Every subscription is raw: the bytes are recorded as DDS delivered them."""
        items = [(d, m) for d in batch or [data] + take_queued(self._subs[key])
                 for m in [self._take(key, d)] if m is not None]
        session = self.session      # one read: the worker may end the run meanwhile
        if session is not None:
            session.on_messages(key, TOPICS[key], items)
        elif key == 'profiles':
            self.ignored['no run'] += len(items)

    def _take(self, key: str, data: bytes):
        """The message of ``data``; None if malformed (counted) or a ping's answer."""
        self.received[key] += 1
        try:
            msg = run_tag_from_cdr(data) if key == 'result' else from_wire(data, TOPICS[key][0])
        except DimoptError:
            self.ignored['malformed'] += 1
            return None
        if key == 'path':
            self.path = (msg, data)
        return None if key == 'profiles' and self._handshake.on_profile(msg) else msg

    def _on_request(self, msg: RunRequest) -> None:
        if not self.start_run(msg.run_id, run_request_overrides(msg), msg.path_id):
            self.get_logger().warning(f'run request {msg.run_id!r} refused: 100 queued')

    def start_run(self, run_id: str = '', overrides: Optional[dict] = None,
                  path_id: str = '') -> bool:
        """Queue a run (runs go one after another); False if the queue is full."""
        run_id = run_id or f'run-{time.strftime("%Y%m%d-%H%M%S")}-{uuid.uuid4().hex[:6]}'
        try:
            self._queue.put_nowait((run_id, {**values(self, SEARCH + MATERIAL),
                                             **(overrides or {})}, path_id))
        except queue.Full:
            return False
        return True

    def _evaluators(self) -> list:
        return dynamics_nodes(self, self.topics['candidates'], self.topics['profiles'])

    def _run(self, run_id: str, settings: dict, path_id: str) -> None:
        p = self.get_parameter
        try:
            session = RunSession(
                run_id, settings, self.topics, {k: v.publish for k, v in self._pubs.items()},
                self._evaluators, p('timeout').value, p('retries').value,
                p('bag_dir').value if p('record').value else None, self.get_logger(),
                p('record_joint_states').value,
                self._recorders.open)
        except DimoptError as e:
            self.get_logger().error(f'run {run_id} not started: {e}')
            return
        self.session = session

        def wanted():
            path = self.path
            return path if path is not None and path_id in ('', path[0].path_id) else None
        deadline = time.monotonic() + p('path_timeout').value
        while wanted() is None and time.monotonic() < deadline:
            time.sleep(0.05)      # polling for the path this run asks for
        t0 = time.monotonic()
        nodes = self._handshake.wait(
            run_id, p('timeout').value, self._evaluators,
            lambda: all(self._subs[k].get_publisher_count() for k in ('path', 'profiles')),
            self._pubs['candidates'].publish)
        self.get_logger().debug(f'run {run_id}: graph ready after {time.monotonic() - t0:.3f} s')
        path = wanted() or (None, b'')
        session.run(path[0], TOPICS['path'], path[1], nodes)
        self.session = None
        self.get_logger().debug(f'messages taken so far: {dict(self.received)}')

    def destroy_node(self) -> None:
        if self.session is not None:
            self.session.cancel('the optimiser node shut down')
        self._recorders.close()
        self._lane.close()
        super().destroy_node()


def main(args=None) -> int:
    return run_node('optimizer_node', OptimizerNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
