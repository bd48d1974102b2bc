"""dynamics_node: inverse dynamics of design candidates along the task path.

Subscribes to ``dimopt/path`` (dimopt_msgs/CartesianPath, latched), ``dimopt/path_input``
(nav_msgs/Path from any planner; times from the pose stamps) and ``dimopt/candidates``.
For each candidate meant for it (``evaluator`` empty or this node's name) it publishes one
``dimopt/torque_profiles`` message (whole trajectory, objective, feasibility and reason)
and, if ``stream_joint_states`` and someone subscribes, the samples as
sensor_msgs/JointState on ``dimopt/joint_states`` (effort = torque). Candidates that
arrive together (a batch) are evaluated together, in one vectorised call per path and
material. Malformed input is rejected with a logged reason and counted per kind; the
node keeps serving.
"""
from __future__ import annotations

import sys
import threading
from collections import Counter, OrderedDict

import numpy as np

from dimopt_msgs.msg import CartesianPath, DesignCandidate, TorqueProfile
from nav_msgs.msg import Path as NavPath
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..conversions import (candidate_groups, from_wire, infeasible_profile,
                           joint_state_cdr, path_from_msg, path_from_nav, profile_data,
                           profiles_to_cdr)
from ..core.errors import DimoptError
from ..core.evaluate import evaluate
from ..core.objective import objective
from ..interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_CANDIDATES, TOPIC_JOINT_STATES,
                          TOPIC_PATH, TOPIC_PATH_INPUT, TOPIC_PROFILES, WORK_QOS)
from ..params import declare
from .runner import Lane, run_node


class DynamicsNode(Node):
    def __init__(self) -> None:
        super().__init__('dynamics_node')
        self._stream = declare(self, 'stream_joint_states', True,
                               'publish every sample as sensor_msgs/JointState '
                               '(when someone subscribes)')
        self._keep = declare(self, 'max_paths', 8, 'paths kept for candidates to name', 1, 1000)
        self._batch = declare(self, 'max_batch_samples', 200_000, 'designs x samples '
                              'evaluated at once, at most (bounds memory)', 1, 10 ** 9)
        self.name = self.get_fully_qualified_name()
        self.paths: OrderedDict = OrderedDict()
        self.latest, self.served = None, 0
        self.rejected: Counter = Counter()
        self._lock = threading.Lock()
        self.create_subscription(CartesianPath, TOPIC_PATH, self._on_path, LATCHED_QOS)
        self.create_subscription(NavPath, TOPIC_PATH_INPUT, self._on_nav_path, 10)
        self._profiles = self.create_publisher(TorqueProfile, TOPIC_PROFILES, WORK_QOS)
        self._states = self.create_publisher(JointState, TOPIC_JOINT_STATES, STREAM_QOS) \
            if self._stream else None      # no publisher: nobody waits for a stream
        self._lane = Lane(self, DesignCandidate, TOPIC_CANDIDATES, WORK_QOS,
                          self._on_candidates)       # served by a thread of its own

    def _reject(self, kind: str, reason: str) -> None:
        with self._lock:          # from the executor's thread and the lane's
            self.rejected[kind] += 1
        self.get_logger().warning(f'rejected {kind} ({self.rejected[kind]} so far): {reason}')

    def _store(self, path_id: str, path) -> None:
        self.paths[path_id] = path
        self.latest = path_id
        while len(self.paths) > self._keep:
            self.paths.popitem(last=False)

    def _on_path(self, msg: CartesianPath) -> None:
        try:
            self._store(msg.path_id, path_from_msg(msg))
        except DimoptError as e:
            self._reject('path', f'path {msg.path_id!r}: {e}')

    def _on_nav_path(self, msg: NavPath) -> None:
        path_id = f'nav-{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}'
        try:
            self._store(path_id, path_from_nav(msg))
        except DimoptError as e:
            self._reject('path', f'nav_msgs/Path: {e}')

    def destroy_node(self) -> None:
        self._lane.close()
        super().destroy_node()

    def _on_candidates(self, batch: list) -> None:
        """From the lane's thread: every candidate waiting (CDR bytes)."""
        paths, latest = dict(self.paths), self.latest    # the executor may add a path
        by_path: dict = {}                 # path id -> candidates for this node
        for data in batch:
            try:
                m = from_wire(data, DesignCandidate)
            except DimoptError as e:
                self._reject('candidate', str(e))
                continue
            if m.evaluator and m.evaluator != self.name:
                continue
            path_id = m.path_id or latest
            if path_id not in paths:
                self._reject('candidate', f'candidate {m.run_id}/{m.candidate_id}: '
                             f'unknown path {m.path_id!r}')
                continue
            by_path.setdefault(path_id, []).append(m)
        for path_id, ms in by_path.items():
            groups, bad = candidate_groups(ms)
            for m, reason in bad:
                self._refuse(m, path_id, reason)
            step = max(1, self._batch // paths[path_id].samples)   # bounded memory
            for (material, gradient), items in groups.items():
                for k in range(0, len(items), step):
                    self._serve(paths[path_id], path_id, material, gradient,
                                items[k:k + step])

    def _refuse(self, m: DesignCandidate, path_id: str, reason: str) -> None:
        self._reject('candidate', f'candidate {m.run_id}/{m.candidate_id}: {reason}')
        self._profiles.publish(infeasible_profile(m, path_id, self.name, reason))

    def _serve(self, path, path_id: str, material, gradient: bool, items: list) -> None:
        try:
            ev = evaluate(path, np.array([links for _, links in items]),
                          material, gradient=gradient)
        except DimoptError as e:
            for m, _ in items:
                self._refuse(m, path_id, str(e))
            return
        values, _ = objective('effort', ev.times, ev.tau, ev.qd)
        stream = self._states is not None and self._states.get_subscription_count() > 0
        stamp = self.get_clock().now().nanoseconds      # the streams start from it
        candidates = [m for m, _ in items]
        for data in profiles_to_cdr(ev, candidates, path_id, self.name, values, stamp):
            self._profiles.publish(data)  # the answers first, then the (long) stream
            self.served += 1
        for profile in [profile_data(ev, i, m, path_id, self.name, float(values[i]), stamp)
                        for i, m in enumerate(candidates)] if stream else ():
            try:
                for data in joint_state_cdr(profile) if profile.feasible else ():
                    self._states.publish(data)
            except Exception as e:        # noqa: BLE001 - the stream must not stop the loop
                self._reject('stream', f'joint states of {profile.run_id}/'
                             f'{profile.candidate_id} not published: {e}')


def main(args=None) -> int:
    return run_node('dynamics_node', DynamicsNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
