"""Shared test set-up: one ROS_DOMAIN_ID per test run, loopback-only discovery, helpers
that wait on conditions (never bare sleeps) and start node processes as ``ros2 run`` does.
"""
from __future__ import annotations

import os
import random
import subprocess
import sys
import time

import pytest

# before anything imports rclpy: a domain of our own, discovery on this machine only
_rng = random.Random(os.getpid() ^ time.time_ns())
os.environ['ROS_DOMAIN_ID'] = os.environ.get('DIMOPT_TEST_DOMAIN_ID',
                                             str(_rng.randint(10, 100)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WAIT = 60.0   # generous timeout of every wait on a condition [s]


def executable(name: str) -> str:
    """Resolve like ``ros2 run dimopt_ros <name>``: ament index prefix, lib/<pkg>/<exe>."""
    from ament_index_python.packages import get_package_prefix
    return os.path.join(get_package_prefix('dimopt_ros'), 'lib', 'dimopt_ros', name)


def ros_params(params: dict) -> list[str]:
    from dimopt_ros.bringup import ros_value
    out = []
    for k, v in params.items():
        out += ['-p', f'{k}:={ros_value(v)}']
    return out


class Procs:
    """Node processes of one test; all stopped at teardown."""

    def __init__(self, tmp_path) -> None:
        self.tmp = tmp_path
        self.procs: dict = {}

    def start(self, exe: str, name: str, **params) -> subprocess.Popen:
        log = open(self.tmp / f'{name}.log', 'w')
        p = subprocess.Popen([executable(exe), '--ros-args', '-r', f'__node:={name}']
                             + ros_params(params), stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f'{name}.log').read_text()

    def stop_all(self) -> None:
        from dimopt_ros.bringup import stop_processes
        stop_processes(self.procs.values())


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.stop_all()


@pytest.fixture
def ros():
    """An rclpy context with a test node and an executor; ``ros.spin_until(cond)``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    class Ros:
        def __init__(self) -> None:
            self.context = rclpy.Context()
            rclpy.init(context=self.context)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.nodes = []

        def node(self, name: str):
            n = rclpy.create_node(name, context=self.context)
            self.executor.add_node(n)
            self.nodes.append(n)
            return n

        def spin_until(self, cond, timeout: float = WAIT, what: str = 'condition'):
            deadline = time.monotonic() + timeout
            while not cond():
                if time.monotonic() > deadline:
                    raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
                self.executor.spin_once(timeout_sec=0.05)

    r = Ros()
    yield r
    r.executor.shutdown()
    for n in r.nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=r.context)


def run_cli(*args, check=True, timeout=600):
    """Run ``dimopt`` (the venv's console script) and return the CompletedProcess."""
    exe = os.path.join(sys.prefix, 'bin', 'dimopt')
    res = subprocess.run([exe, *map(str, args)], capture_output=True, text=True,
                         timeout=timeout, stdin=subprocess.DEVNULL)
    if check and res.returncode != 0:
        raise AssertionError(f'dimopt {args} exited {res.returncode}: {res.stderr}')
    return res
