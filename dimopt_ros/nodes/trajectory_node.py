"""trajectory_node: publishes the task path (a triangular or trapezoidal straight line).

Publishes ``dimopt/path`` (dimopt_msgs/CartesianPath, latched) and ``dimopt/path_viz``
(nav_msgs/Path, latched). A parameter change at run time is validated first (a bad value
is refused with a reason and the old path stays); an accepted one republishes the path
with a new path id.
"""
from __future__ import annotations

import math
import sys
import uuid

from dimopt_msgs.msg import CartesianPath
from nav_msgs.msg import Path as NavPath
from rclpy.node import Node

from ..conversions import path_to_msg, path_to_nav
from ..core.errors import DimoptError, InvalidParameterError
from ..core.kinematics import path_geometry
from ..core.trajectory import MAX_SAMPLES, PathSpec, make_path
from ..interfaces import LATCHED_QOS, TOPIC_PATH, TOPIC_PATH_VIZ
from ..params import accept, declare, refuse, values
from .runner import run_node

PARAMS = ('start', 'goal', 'profile', 'duration', 'peak_speed', 'acceleration', 'samples',
          'frame_id', 'a1', 'max_reach')


def spec_from_params(p: dict) -> PathSpec:
    """The path spec of the parameters (0 means 'not given' for the timing values)."""
    def opt(name):
        return None if p[name] == 0.0 else p[name]
    spec = PathSpec(tuple(p['start']), tuple(p['goal']), duration=opt('duration'),
                    peak_speed=opt('peak_speed'), acceleration=opt('acceleration'),
                    samples=p['samples'], profile=p['profile'])
    j2 = (0.0, 0.0, p['a1'])
    for name in ('start', 'goal'):
        d = math.dist(getattr(spec, name), j2)
        if d > p['max_reach']:
            raise InvalidParameterError(name, list(getattr(spec, name)),
                                        f'{d:.6g} m from joint 2, beyond max_reach '
                                        f'{p["max_reach"]:g} m of the design bounds')
    return spec


class TrajectoryNode(Node):
    def __init__(self) -> None:
        super().__init__('trajectory_node')
        declare(self, 'start', [1.5, 0.0, 1.0], 'start point [m] (x, y, z), base frame')
        declare(self, 'goal', [1.5, 1.0, 1.0], 'goal point [m] (x, y, z), base frame')
        declare(self, 'profile', 'triangular', 'speed profile: triangular or trapezoidal')
        declare(self, 'duration', 1.0, 'task time T [s]; 0 = not given', 0.0, 1e6)
        declare(self, 'peak_speed', 0.0, 'peak speed [m/s]; 0 = not given', 0.0, 1e6)
        declare(self, 'acceleration', 0.0, 'acceleration limit [m/s^2]; 0 = not given',
                0.0, 1e6)
        declare(self, 'samples', 101, 'number of instants N', 2, MAX_SAMPLES)
        declare(self, 'frame_id', 'base_link', 'frame of the published paths')
        declare(self, 'a1', 1.0, 'length of link 1 [m]: joint 2 is at (0, 0, a1)', 1e-6, 1e3)
        declare(self, 'max_reach', 10.0, 'largest distance from joint 2 a design may reach '
                '[m] (the design bounds)', 1e-6, 1e6)
        self._token = uuid.uuid4().hex[:8]
        self._count = 0
        self._pub = self.create_publisher(CartesianPath, TOPIC_PATH, LATCHED_QOS)
        self._viz = self.create_publisher(NavPath, TOPIC_PATH_VIZ, LATCHED_QOS)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(lambda _params: self._publish())
        self._publish()

    def _check(self, p: dict) -> PathSpec:
        spec = spec_from_params(p)
        path_geometry(make_path(spec))   # refuses a path through the z0 axis
        return spec

    def _validate(self, params):
        try:
            self._check(values(self, PARAMS, params))
        except (DimoptError, TypeError, ValueError) as e:
            self.get_logger().warning(f'parameter change refused: {e}')
            return refuse(str(e))
        return accept()

    def _publish(self) -> None:
        p = values(self, PARAMS)
        try:
            spec = self._check(p)
        except DimoptError as e:
            self.get_logger().error(f'no path published: {e}')
            return
        self._count += 1
        path_id = f'{self._token}-{self._count}'
        path = make_path(spec)
        now = self.get_clock().now().nanoseconds * 1e-9
        self._pub.publish(path_to_msg(path, path_id, p['frame_id'], now))
        self._viz.publish(path_to_nav(path, p['frame_id'], now))
        self.get_logger().info(f'published path {path_id}: {spec.start} -> {spec.goal}, '
                               f'{path.samples} samples over {path.duration:.6g} s')


def main(args=None) -> int:
    return run_node('trajectory_node', TrajectoryNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
