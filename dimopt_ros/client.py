"""A client of the optimiser, for programs of one's own (and ``dimopt run``, graph sweeps,
the benchmarks and the tests): Optimize goals with feedback and cancel, results as the
JSON of ``dimopt optimize``.

    import rclpy
    from dimopt_ros.client import OptimizerClient
    from dimopt_ros.wire.goals import goal, run_settings

    rclpy.init()
    node = rclpy.create_node('my_client')
    client = OptimizerClient(node)
    out = client.optimize(goal('run-1', settings=run_settings(gravity=9.81)))
    print(out['links'], out['objective'])

A goal's answer can be lost: Fast DDS drops a service response when the server has not yet
matched the client's response reader (rmw_fastrtps: "failed to send response (timeout)"),
which happens after ``server_is_ready()`` on a loaded machine, and the goal then runs
without the client knowing. So :meth:`OptimizerClient.send` sends the goal again under the
same goal id when no answer comes within :data:`ANSWER_WAIT` seconds; the server answers a
goal id it already has as rejected (rclpy's ActionServer), and since the optimiser accepts
every goal, that answer means accepted: the client goes on with a goal handle of that id
(feedback was registered under it at the first send).
"""
from __future__ import annotations

import time
import uuid
from typing import Callable, Optional

from dimopt_msgs.action import Optimize
from rclpy.action import ActionClient
from rclpy.action.client import ClientGoalHandle
from rclpy.executors import SingleThreadedExecutor
from unique_identifier_msgs.msg import UUID

from .core.errors import DimoptError
from .wire.results import result_from_msg
from .wire.topics import ACTION

ANSWER_WAIT = 2.0        # [s] before a goal is sent again under its id


class _Accepted:
    """The answer to a goal re-sent under its id: it was accepted the first time."""

    accepted = True

    def __init__(self, stamp) -> None:
        self.stamp = stamp


class OptimizerClient:
    """Optimize goals through ``node`` (in its namespace): the executor given, or one of
    the client's own, is spun while waiting; ``watch()`` may say why to stop waiting (a
    process that ended)."""

    def __init__(self, node, executor=None, watch: Callable[[], Optional[str]] = lambda: None,
                 action: str = ACTION) -> None:
        self.node = node
        self.action = ActionClient(node, Optimize, action)
        if executor is None:
            executor = SingleThreadedExecutor(context=node.context)
            executor.add_node(node)
        self.executor, self.watch = executor, watch

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise DimoptError(f'no {what} within {timeout:g} s')
            why = self.watch()
            if why:
                raise DimoptError(f'{why} (while waiting for {what})')
            self.executor.spin_once(timeout_sec=0.05)

    def send(self, goal, feedback: Optional[Callable] = None,
             timeout: float = 60.0) -> ClientGoalHandle:
        """Send ``goal`` once the action server is there; its goal handle (accepted)."""
        self.spin_until(self.action.server_is_ready, timeout, 'Optimize action server')
        goal_id = UUID(uuid=list(uuid.uuid4().bytes))
        deadline = time.monotonic() + timeout
        first = True
        while True:
            future = self.action.send_goal_async(goal, feedback_callback=feedback,
                                                 goal_uuid=goal_id)
            wait = min(ANSWER_WAIT, max(0.1, deadline - time.monotonic()))
            try:
                self.spin_until(future.done, wait, 'answer to the goal')
            except DimoptError:
                if self.watch() or time.monotonic() > deadline:
                    raise
                first = False
                continue
            handle = future.result()
            if handle.accepted:
                return handle
            if first:
                raise DimoptError('the optimiser rejected the goal')
            return ClientGoalHandle(self.action, goal_id, _Accepted(handle.stamp))

    def result(self, handle: ClientGoalHandle, timeout: float = 600.0) -> dict:
        """The goal's result (the JSON of ``dimopt optimize`` and the graph's) with the
        goal's final ``status``."""
        future = handle.get_result_async()
        self.spin_until(future.done, timeout, 'result')
        response = future.result()
        out = result_from_msg(response.result.result)
        out['status'] = response.status
        return out

    def optimize(self, goal, feedback: Optional[Callable] = None,
                 timeout: float = 600.0) -> dict:
        return self.result(self.send(goal, feedback, min(timeout, 60.0)), timeout)

    def destroy(self) -> None:
        self.action.destroy()
