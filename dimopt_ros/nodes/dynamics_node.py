"""dynamics_node: inverse dynamics of design candidates along the task path.

Subscribes to ``dimopt/path`` (dimopt_msgs/CartesianPath, latched), ``dimopt/path_input``
(nav_msgs/Path from any planner; times from the pose stamps) and ``dimopt/candidates``.
For each candidate meant for it (``evaluator`` empty or this node's name) it publishes one
``dimopt/torque_profiles`` message (whole trajectory, objective, feasibility and reason)
and, if ``stream_joint_states``, the samples as sensor_msgs/JointState on
``dimopt/joint_states`` (effort = torque). Malformed input is rejected with a logged
reason and counted per kind; the node keeps serving.
"""
from __future__ import annotations

import sys
from collections import Counter, OrderedDict

from dimopt_msgs.msg import CartesianPath, DesignCandidate, TorqueProfile
from nav_msgs.msg import Path as NavPath
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..conversions import (candidate_from_msg, infeasible_profile, joint_states,
                           path_from_msg, path_from_nav, profile_to_msg)
from ..core.errors import DimoptError
from ..core.evaluate import evaluate
from ..core.objective import objective
from ..interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_CANDIDATES, TOPIC_JOINT_STATES,
                          TOPIC_PATH, TOPIC_PATH_INPUT, TOPIC_PROFILES, WORK_QOS)
from ..params import declare
from .runner import run_node


class DynamicsNode(Node):
    def __init__(self) -> None:
        super().__init__('dynamics_node')
        self._stream = declare(self, 'stream_joint_states', True,
                               'publish every sample as sensor_msgs/JointState')
        self._keep = declare(self, 'max_paths', 8, 'paths kept for candidates to name',
                             1, 1000)
        self.name = self.get_fully_qualified_name()
        self.paths: OrderedDict = OrderedDict()
        self.latest = None
        self.rejected: Counter = Counter()
        self.served = 0
        self.create_subscription(CartesianPath, TOPIC_PATH, self._on_path, LATCHED_QOS)
        self.create_subscription(NavPath, TOPIC_PATH_INPUT, self._on_nav_path, 10)
        self.create_subscription(DesignCandidate, TOPIC_CANDIDATES, self._on_candidate,
                                 WORK_QOS)
        self._profiles = self.create_publisher(TorqueProfile, TOPIC_PROFILES, WORK_QOS)
        self._states = self.create_publisher(JointState, TOPIC_JOINT_STATES, STREAM_QOS)

    def _reject(self, kind: str, reason: str) -> None:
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

    def _on_candidate(self, msg: DesignCandidate) -> None:
        if msg.evaluator and msg.evaluator != self.name:
            return
        path_id = msg.path_id or self.latest
        path = self.paths.get(path_id) if path_id else None
        if path is None:
            self._reject('candidate', f'candidate {msg.run_id}/{msg.candidate_id}: '
                         f'unknown path {msg.path_id!r}')
            return
        try:
            links, material = candidate_from_msg(msg)
            ev = evaluate(path, links, material, gradient=msg.want_gradient)
        except DimoptError as e:
            self._reject('candidate', f'candidate {msg.run_id}/{msg.candidate_id}: {e}')
            self._profiles.publish(infeasible_profile(msg, path_id, self.name, str(e)))
            return
        value, _ = objective('effort', ev.times, ev.tau, ev.qd)
        profile = profile_to_msg(ev, 0, msg, path_id, self.name, float(value[0]))
        self._profiles.publish(profile)
        self.served += 1
        if self._stream and profile.feasible:
            stamp = self.get_clock().now().nanoseconds * 1e-9
            for js in joint_states(profile, stamp):
                self._states.publish(js)


def main(args=None) -> int:
    return run_node('dynamics_node', DynamicsNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
