"""optimizer_node: drives the link-length search through the ROS graph.

Serves the action ``dimopt/optimize`` (dimopt_msgs/action/Optimize: a task and settings
as the goal, feedback, cancel) and takes ``dimopt/run_request`` (the same without
feedback); runs are queued and go one after another, every request answered on
``dimopt/result`` (latched) and ``dimopt/status``. Paths: any CartesianPath on
``dimopt/path``, nav_msgs/Path on ``dimopt/path_input`` (given an id, republished on
``dimopt/path``, listed on ``dimopt/paths``). Each run sends design candidates on
``dimopt/candidates`` or ``dimopt/candidate_batches`` (rounds shared by the dynamics
nodes), takes the answers on ``dimopt/torque_profiles`` and ``dimopt/profile_batches``,
checks the optimum against the in-process model, publishes
the design's ``dimopt/robot_description``, ``dimopt/arm_markers`` and
``dimopt/joint_trajectory``, and is recorded to ``<bag_dir>/<run id>.mcap``.
"""
from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient

from ..core.errors import DimoptError
from ..core.evaluate import Material
from ..core.search import SearchSettings
from ..loop.config import LoopSettings
from ..loop.handshake import Handshake, dynamics_nodes
from ..loop.jobs import Job, make_config, new_run_id, overrides_from_msg
from ..loop.paths import PathBook
from ..loop.session import Ports
from ..recording.process import RecorderProcess, Recorders
from ..recording.qos import qos_yaml
from ..recording.schema import ros_type_name
from ..wire import topics as T
from ..wire.batches import read_profile_batch
from ..wire.codec import codec
from ..wire.results import result_msg
from .lane import Lane
from .main import run_node
from .optimizer_io import (GoalServer, PathIntake, Worker, design_urdf, design_visuals, exact,
                           trajectory_paths)
from .params import accept, declare_settings, refuse, refuse_start_only, values

CLASSES = (SearchSettings, Material, LoopSettings)
RECORDED = {'path': T.PATH, 'candidates': T.CANDIDATES, 'profiles': T.PROFILES,
            'joint_states': T.JOINT_STATES, 'status': T.STATUS, 'result': T.RESULT,
            'robot_description': T.ROBOT_DESCRIPTION, 'markers': T.MARKERS,
            'trajectory': T.TRAJECTORY, 'motion': T.ARM_MOTION}


# settings the node's lanes, path book, recorders, action server and clients are made with,
# or that act at start-up only: refused when set at run time
START_ONLY = ('recorder', 'hot_path_thread', 'max_paths', 'trajectory_node', 'result_timeout',
              'autostart', 'run_id')


class OptimizerNode(Node):
    def __init__(self) -> None:
        super().__init__('optimizer_node')
        self._names = {c: declare_settings(self, c) for c in CLASSES}
        self.params = self._params()                  # raises (exit 2) if one is bad
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(lambda _: setattr(self, 'params', self._params()))
        loop = self.params[LoopSettings]
        self._handshake = Handshake()
        self.pubs = {k: self.create_publisher(t.type, t.name, t.qos) for k, t in (
            *RECORDED.items(), ('paths', T.PATHS), ('candidate_batches', T.CANDIDATE_BATCHES))}
        self.intake = PathIntake(self, PathBook(loop['max_paths'], lambda: self.intake.index()),
                                 self.pubs['path'].publish, self.pubs['paths'].publish)
        self._recorders = RecorderProcess() if loop['recorder'] == 'process' else Recorders()
        self._client = AsyncParameterClient(self, loop['trajectory_node'])
        ports = Ports(
            {k: p.publish for k, p in self.pubs.items()},
            {k: (self.resolve_topic_name(t.name), ros_type_name(t.type), qos_yaml(t.qos))
             for k, t in RECORDED.items()},
            lambda: dynamics_nodes(self, self.resolve_topic_name(T.CANDIDATES.name),
                                   self.resolve_topic_name(T.PROFILES.name)),
            self._ping, lambda: set(self._handshake.batched), self.intake.book,
            lambda timeout: trajectory_paths(self, self._client, timeout), self._recorders,
            self.get_logger(), lambda: self.get_clock().now().nanoseconds * 1e-9,
            exact, design_urdf, design_visuals)
        self.worker = Worker(self, ports, lambda: self.params[LoopSettings]['max_queue'],
                             self._refused)
        self._lanes = [Lane(self, t.type, t.name, T.RECORD_QOS, serve, loop['hot_path_thread'])
                       for t, serve in ((T.PROFILES, self._on_profiles),
                                        (T.PROFILE_BATCHES, self._on_batches))]
        self.create_subscription(T.RUN_REQUEST.type, T.RUN_REQUEST.name, self._on_request,
                                 T.RUN_REQUEST.qos)
        self._goals = GoalServer(self, T.ACTION, self._goal_job, self.worker,
                                 loop['result_timeout'])
        self.intake.index()
        if loop['autostart']:
            self.worker.submit(self._job(loop['run_id'], (), (), {}))

    def _params(self, changes=()) -> dict:
        out = {c: values(self, c, self._names[c], changes) for c in CLASSES}
        for c in CLASSES:
            c(**out[c])                   # raises naming the bad one
        return out

    def _validate(self, params):
        fixed = refuse_start_only(params, START_ONLY)
        if fixed is not None:
            return fixed
        try:
            self._params(params)
        except Exception as e:            # noqa: BLE001 - refused with the reason
            return refuse(str(e))
        return accept()

    def _ping(self, run_id: str, cancelled, paths=()):
        loop = self.params[LoopSettings]
        return self._handshake.wait(
            run_id, loop['timeout'], self.worker.ports.evaluators,
            lambda: self._lanes[0].sub.get_publisher_count() > 0,
            self.pubs['candidates'].publish, cancelled, loop['min_evaluators'], paths,
            lambda: dynamics_nodes(self, self.resolve_topic_name(T.CANDIDATE_BATCHES.name),
                                   self.resolve_topic_name(T.PROFILE_BATCHES.name)),
            self.pubs['candidate_batches'].publish if loop['batches'] else None)

    def _on_profiles(self, batch: list) -> None:
        read = codec(self.params[LoopSettings]['wire_codec']).read_profile
        self._take(batch, lambda data: [read(data)], False)

    def _on_batches(self, batch: list) -> None:
        self._take(batch, read_profile_batch, True)

    def _take(self, batch: list, read, batched: bool) -> None:
        """Answers (CDR bytes; ``read``: to a list of ProfileData, what cannot be read is
        not taken): a ping's to the handshake, others to the run."""
        job = self.worker.current
        session = job.session if job is not None else None
        taken = []
        for data in batch:
            try:
                answers = read(data)
            except DimoptError:
                continue
            taken += [p for p in answers if not self._handshake.on_profile(
                p.run_id, p.evaluator, p.candidate_id, p.reason, batched)]
        if session is not None and taken:
            session.on_profiles(taken)

    def _job(self, run_id: str, ids, weights, overrides: dict, goal_paths=(),
             on_done=None, feedback=None) -> Job:
        config = make_config(run_id, ids, weights, overrides, self.params, goal_paths)
        return Job(config, on_done or (lambda msg: None), feedback)

    def _refused(self, job, why: str):
        run_id = job.run_id[:1024]        # a huge id is not echoed whole
        msg = result_msg(run_id, None, 'failed', why, {}, '', '', '', 0.0, 0.0,
                         self.get_clock().now().nanoseconds * 1e-9, '')
        self.pubs['result'].publish(msg)
        self.get_logger().warning(f'run {run_id or "-"} refused: {why}')
        return msg

    def _on_request(self, msg) -> None:
        try:
            job = self._job(msg.run_id or new_run_id(), msg.path_ids, msg.weights,
                            overrides_from_msg(msg.settings))
        except DimoptError as e:
            self._refused(Job.failed(msg.run_id), str(e))
            return
        self.worker.submit(job)

    def _goal_job(self, goal, on_done, feedback) -> Job:
        try:
            return self._job(goal.run_id or new_run_id(), goal.path_ids, goal.weights,
                             overrides_from_msg(goal.settings),
                             self.intake.goal_paths(goal.paths), on_done, feedback)
        except DimoptError as e:
            job = Job.failed(goal.run_id)
            on_done(self._refused(job, str(e)))
            return job

    def destroy_node(self) -> None:
        self.worker.cancel_all('the optimiser node shut down')
        self._goals.destroy()
        self._recorders.close()
        for lane in self._lanes:
            lane.close()
        super().destroy_node()


def main(args=None) -> int:
    return run_node('optimizer_node', OptimizerNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
