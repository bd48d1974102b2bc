"""trajectory_node: publishes the task's paths (triangular or trapezoidal straight lines).

Publishes ``dimopt/path`` (dimopt_msgs/CartesianPath, latched: the last 32 paths) and
``dimopt/path_viz`` (nav_msgs/Path, latched). One path from its parameters, or with
``task_file`` the paths of a task file (several moves, side by side). Its parameters
``path_ids`` and ``weights`` say which paths it publishes now (a run that names no path
takes them). A parameter change is validated first (refused with the reason, the old
paths stay); an accepted one republishes under new path ids. Bad parameters at start-up
end the node with the reason (exit code 2).
"""
from __future__ import annotations

import sys
import uuid

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.errors import DimoptError
from ..core.kinematics import path_geometry
from ..core.trajectory import make_path
from ..loop.config import TrajectorySettings
from ..wire import topics
from ..wire.paths import path_to_msg, path_to_nav
from .main import run_node
from .params import accept, declare_settings, refuse, values

OWN = ('path_ids', 'weights')     # set by the node itself
VIZ_POSES = 2000                  # poses of dimopt/path_viz at most (for viewers)


def task_paths(settings: TrajectorySettings, task_file: str) -> list:
    """``[(path, weight)]`` of the parameters, or of the task file."""
    if task_file:
        from ..core.task import load_task
        return [(p.path, p.weight) for p in load_task(task_file).task.paths]
    return [(make_path(settings.spec()), 1.0)]


class TrajectoryNode(Node):
    def __init__(self) -> None:
        super().__init__('trajectory_node')
        self._names = declare_settings(self, TrajectorySettings)
        self.declare_parameter('task_file', '', ParameterDescriptor(
            description='a task file (YAML) whose paths to publish instead; empty = one '
                        'path from the parameters'))
        for name, kind in (('path_ids', Parameter.Type.STRING_ARRAY),
                           ('weights', Parameter.Type.DOUBLE_ARRAY)):
            self.declare_parameter(name, kind, ParameterDescriptor(
                description=f'the {name[:-1]} of every path published now (set by the '
                            'node; read only)'))
        self._token, self._count, self._own = uuid.uuid4().hex[:8], 0, False
        self._pub = self.create_publisher(topics.PATH.type, topics.PATH.name, topics.PATH.qos)
        self._viz = self.create_publisher(topics.PATH_VIZ.type, topics.PATH_VIZ.name,
                                          topics.PATH_VIZ.qos)
        self._paths = self._check(values(self, TrajectorySettings, self._names),
                                  self.get_parameter('task_file').value)   # raises: exit 2
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._changed)
        self._publish()

    def _check(self, p: dict, task_file: str) -> list:
        paths = task_paths(TrajectorySettings(**p), task_file)
        for path, _ in paths:
            path_geometry(path)          # refuses a path through the z0 axis
        return paths

    def _validate(self, params):
        if self._own:
            return accept()
        if any(p.name in OWN for p in params):
            return refuse('path_ids and weights are set by the node (read only)')
        task_file = next((p.value for p in params if p.name == 'task_file'),
                         self.get_parameter('task_file').value)
        try:
            self._pending = self._check(values(self, TrajectorySettings, self._names, params),
                                        task_file)
        except (DimoptError, OSError, TypeError, ValueError) as e:
            self.get_logger().warning(f'parameter change refused: {e}')
            return refuse(str(e))
        return accept()

    def _changed(self, params) -> None:
        if not self._own:
            self._paths = self._pending
            self._publish()

    def _publish(self) -> None:
        self._count += 1
        frame = self.get_parameter('frame_id').value
        now = self.get_clock().now().nanoseconds * 1e-9
        ids = []
        for k, (path, weight) in enumerate(self._paths):
            suffix = f'-{k + 1}' if len(self._paths) > 1 else ''
            path_id = f'{self._token}-{self._count}{suffix}'
            self._pub.publish(path_to_msg(path, path_id, frame, now))
            ids.append(path_id)
        self._viz.publish(path_to_nav(self._paths[0][0], frame, now, VIZ_POSES))
        self._own = True
        try:
            self.set_parameters([Parameter('path_ids', value=ids),
                                 Parameter('weights', value=[float(w) for _, w in
                                                             self._paths])])
        finally:
            self._own = False
        first = self._paths[0][0]
        self.get_logger().info(f'published {len(ids)} path(s) {", ".join(ids)}: '
                               f'{first.positions[0].tolist()} -> '
                               f'{first.positions[-1].tolist()}, {first.samples} rows over '
                               f'{first.duration:.6g} s')


def main(args=None) -> int:
    return run_node('trajectory_node', TrajectoryNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
