"""The optimiser node's glue to ROS, kept out of the node itself: the paths it takes in,
the worker that runs queued runs one after another, the Optimize action server, the query
of the trajectory node's current paths, and the visuals of a design.
"""
from __future__ import annotations

import queue
import threading
import time
from typing import Any, Callable, Optional

from dimopt_msgs.action import Optimize
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from rclpy.serialization import deserialize_message, serialize_message

from ..core.errors import DimoptError
from ..core.evaluate import evaluate
from ..loop.jobs import Job
from ..loop.paths import KnownPath, PathBook
from ..loop.session import RunSession
from ..wire import topics as T
from ..wire import visuals
from ..wire.paths import (nav_path_id, path_digest, path_from_msg, path_from_nav, path_index,
                          path_info, path_to_msg, read_path)
from ..wire.results import exact_cdr, feedback_msg, status_msg


def exact(msg) -> bytes:
    """A message's CDR bytes as recorded (without rmw's trailing padding)."""
    return exact_cdr(msg, serialize_message, deserialize_message)


class PathIntake:
    """Paths into the node's :class:`~dimopt_ros.loop.paths.PathBook`: any node's
    CartesianPath on ``dimopt/path`` (raw), another planner's nav_msgs/Path on
    ``dimopt/path_input`` (given an id, republished on ``dimopt/path`` for the dynamics
    nodes), an Optimize goal's paths; the index of them on ``dimopt/paths``. Whatever a
    message holds, a bad one is logged and dropped."""

    def __init__(self, node, book: PathBook, publish_path, publish_index) -> None:
        self._node, self.book = node, book
        self._publish_path, self._publish_index = publish_path, publish_index
        node.create_subscription(T.PATH.type, T.PATH.name, self.on_path, T.PATH.qos, raw=True)
        node.create_subscription(T.PATH_INPUT.type, T.PATH_INPUT.name, self.on_nav,
                                 T.PATH_INPUT.qos)

    def _reject(self, what: str, e: Exception) -> None:
        self._node.get_logger().warning(f'rejected {what}: {str(e)[:200]}')

    def on_path(self, data: bytes) -> None:
        try:
            msg = read_path(data)
            path = path_from_msg(msg)
        except Exception as e:            # noqa: BLE001 - any message: refused, not fatal
            self._reject('path', e)
            return
        self.book.add(KnownPath(msg.path_id, path, path_digest(path), bytes(data),
                                'dimopt/path', msg.header.frame_id))

    def on_nav(self, msg) -> None:
        try:
            path = path_from_nav(msg)
            pid = nav_path_id(msg, path)
            out = path_to_msg(path, pid, msg.header.frame_id or 'base_link')
        except Exception as e:            # noqa: BLE001 - refused with the reason
            self._reject('nav_msgs/Path', e)
            return
        if self.book.add(KnownPath(pid, path, path_digest(path), exact(out), 'path_input',
                                   out.header.frame_id)):
            self._publish_path(out)        # the dynamics nodes get it too

    def goal_paths(self, msgs) -> tuple:
        """An Optimize goal's paths, checked, kept and published: ``(id, Path, bytes)``."""
        out = []
        for m in msgs:
            path = path_from_msg(m)
            raw = exact(m)
            self.book.add(KnownPath(m.path_id, path, path_digest(path), raw, 'goal',
                                    m.header.frame_id))
            self._publish_path(m)
            out.append((m.path_id, path, raw))
        return tuple(out)

    def index(self) -> None:
        infos = [path_info(e.path_id, e.path, e.source, e.frame_id) for e in self.book.entries()]
        self._publish_index(path_index('', infos, self._node.get_clock().now().nanoseconds
                                       * 1e-9))


class Worker:
    """Runs jobs one after another in a thread of its own; every job is answered, a
    refused one at once (its ``on_done`` gets the failed result ``refused(job, why)``)."""

    def __init__(self, node, ports, max_queue: Callable[[], int],
                 refused: Callable[[Job, str], object]) -> None:
        """``max_queue()``: the runs that may wait now (a parameter, set at run time)."""
        self._node, self.ports, self._refused = node, ports, refused
        self._max_queue = max_queue
        self._queue: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self.current: Optional[Job] = None
        self._ids: set = set()
        self.thread = threading.Thread(target=self._serve, daemon=True, name='runs')
        self.thread.start()

    def submit(self, job: Job) -> bool:
        assert job.config is not None        # a refused request never becomes a run
        run_id = job.config.run_id
        if run_id in self._ids:
            job.on_done(self._refused(job, f'run_id={run_id!r}: already used by a run of '
                                           'this node'))
            return False
        with self._lock:          # (from the executor's thread only; and at start-up)
            limit = self._max_queue()
            full = self._queue.qsize() >= limit
            if not full:
                self._queue.put_nowait(job)
        if full:
            job.on_done(self._refused(job, f'run {run_id} refused: queue full '
                                           f'({limit} runs waiting)'))
            return False
        self._ids.add(run_id)
        self.ports.publish['status'](status_msg(run_id, 'queued', 'queued', 0, 0, None, 0.0,
                                                stamp=self.ports.now()))
        return True

    def _serve(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            self.current = job
            try:
                if job.cancelled.is_set():
                    job.on_done(self._refused(job, 'run cancelled before it started'))
                    continue
                job.session = RunSession(job, self.ports)
                job.session.run()
            except Exception as e:      # noqa: BLE001 - the worker survives any run
                if not self._node.context.ok():
                    return
                self._node.get_logger().error(f'run {job.run_id}: {type(e).__name__}: {e}')
                job.on_done(self._refused(job, f'run failed: {type(e).__name__}: {e}'))
            finally:
                self.current = None

    def cancel_all(self, why: str) -> None:
        while True:
            try:
                job = self._queue.get_nowait()
            except queue.Empty:
                break
            if job is not None:
                job.cancel(why, 'interrupted')
                job.on_done(self._refused(job, why))
        if self.current is not None:
            self.current.cancel(why, 'interrupted')
        self._queue.put(None)
        self.thread.join(timeout=10.0)       # the run's end: its result and recording


class GoalServer:
    """``dimopt/optimize``: every goal accepted and queued; one that cannot run is aborted
    at once with the reason; feedback at ``feedback_period``; cancel ends the run."""

    def __init__(self, node, name: str, make_job: Callable, worker: Worker,
                 result_timeout: float = 900.0) -> None:
        self._node, self._make_job, self._worker = node, make_job, worker
        self._jobs: dict = {}             # goal id -> its job
        self.server = ActionServer(node, Optimize, name, self._execute,
                                   result_timeout=result_timeout,
                                   goal_callback=lambda goal: GoalResponse.ACCEPT,
                                   cancel_callback=self._cancel)

    def _cancel(self, goal_handle) -> CancelResponse:
        job = self._jobs.get(bytes(goal_handle.goal_id.uuid))
        if job is not None:
            job.cancel('the action goal was cancelled')
        return CancelResponse.ACCEPT

    async def _execute(self, goal_handle):
        future = Future(executor=self._node.executor)
        future.add_done_callback(lambda _: None)       # its end wakes the executor

        def feedback(status) -> None:
            goal_handle.publish_feedback(feedback_msg(Optimize.Feedback, status))
        job = self._make_job(goal_handle.request, future.set_result, feedback)
        job.deferred_delivery = True
        key = bytes(goal_handle.goal_id.uuid)
        self._jobs[key] = job
        if job.config is not None:
            self._worker.submit(job)
        result = await future
        self._jobs.pop(key, None)
        if goal_handle.is_cancel_requested or result.outcome == 'cancelled':
            goal_handle.canceled()
        elif result.success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        # the run's thread goes on with the visuals once the result is sent: rclpy sends it
        # from a task made when this returns, and the executor runs the newest task first
        self._node.executor.create_task(job.delivered.set)
        return Optimize.Result(result=result)

    def destroy(self) -> None:
        self.server.destroy()


ASK_AGAIN = 1.0      # [s] a parameter request of the trajectory node unanswered: asked again


def trajectory_paths(node, client: AsyncParameterClient, timeout: float) -> tuple:
    """``(path ids, weights)`` the trajectory node publishes now (its parameters), asked
    from the run's thread (again every :data:`ASK_AGAIN` s: a request sent while the
    service is still matching can be lost, never answered); raises DimoptError naming
    the node if it does not answer."""
    deadline = time.monotonic() + timeout
    name = client.remote_node_name if hasattr(client, 'remote_node_name') else 'trajectory_node'
    while not client.services_are_ready():
        if time.monotonic() > deadline:
            raise DimoptError(f'no trajectory node {name!r} answered within {timeout:g} s '
                              '(a run without path ids takes its paths)')
        time.sleep(0.05)
    answered = threading.Event()
    pending: list = []                 # the requests not answered yet (any may be first)
    while True:
        future = client.get_parameters(['path_ids', 'weights'])
        future.add_done_callback(lambda _: answered.set())
        pending.append(future)
        answered.wait(max(0.0, min(ASK_AGAIN, deadline - time.monotonic())))
        answered.clear()
        done = next((f for f in pending if f.done()), None)
        pending = [f for f in pending if not f.done()][-8:]
        if done is not None:
            ids, weights = done.result().values
            ids, weights = list(ids.string_array_value), list(weights.double_array_value)
            if ids:
                return tuple(ids), tuple(weights) if len(weights) == len(ids) else ()
            time.sleep(0.1)            # no path yet: asked again shortly
        if time.monotonic() > deadline:
            raise DimoptError(f'trajectory node {name!r} published no path within '
                              f'{timeout:g} s')


def design_urdf(links: Any, material: Any) -> str:
    """The design as a URDF (what the result carries)."""
    from ..core.urdf import arm_urdf
    return arm_urdf(links, material)


def design_visuals(links: Any, entries: list, material: Any, stamp: float, frame_id: str,
                   urdf: str, motion: bool) -> dict:
    """robot_description, markers, joint trajectory and, if ``motion``, the arm's motion
    (frames to record, encoded) of design ``links`` on the task's first path, by the
    in-process model."""
    path = entries[0].path
    ev = evaluate(path, links, material)
    if not ev.feasible[0]:
        raise DimoptError(f'the design cannot follow {entries[0].path_id}: {ev.reasons[0]}')
    out: dict = {
        'robot_description': visuals.robot_description(urdf),
        'markers': visuals.arm_markers(links, material.radius, path.times, ev.q[0],
                                       path.positions, frame_id, stamp),
        'trajectory': visuals.joint_trajectory(path.times, ev.q[0], ev.qd[0], ev.qdd[0],
                                               ev.tau[0], frame_id, stamp)}
    if motion:
        out['motion'] = visuals.arm_motion(links, material.radius, path.times, ev.q[0],
                                           frame_id, exact, stamp)
    return out
