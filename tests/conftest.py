"""Shared test set-up: one ROS_DOMAIN_ID per test run, loopback-only discovery, helpers
that wait on conditions (never bare sleeps) and start node processes as ``ros2 run`` does.
"""
from __future__ import annotations

import math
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
        if exe == 'optimizer_node':          # recordings go to the test's folder
            params.setdefault('bag_dir', str(self.tmp / 'bags'))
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

        def spin_until(self, cond, timeout: float = WAIT, what='condition'):
            """Spin until ``cond()``; ``what`` (a string or a callable giving one) says
            what was awaited when it times out."""
            deadline = time.monotonic() + timeout
            while not cond():
                if time.monotonic() > deadline:
                    text = what() if callable(what) else what
                    raise AssertionError(f'timed out after {timeout:g} s waiting for {text}')
                self.executor.spin_once(timeout_sec=0.05)

        def resend_until(self, send, cond, what: str, period: float = 0.5) -> None:
            """Spin until ``cond()``, calling ``send()`` at once and then every ``period``
            seconds: a first message may be lost while the far end is still matching
            our reader, or still taking a latched message from another topic."""
            sent = [-math.inf]

            def sent_and_heard() -> bool:
                if time.monotonic() - sent[0] > period:
                    send()
                    sent[0] = time.monotonic()
                return cond()
            self.spin_until(sent_and_heard, what=what)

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


class Loop:
    """A test's view of the loop: requests runs and collects status and results."""

    def __init__(self, ros) -> None:
        from dimopt_msgs.msg import OptimizationResult, OptimizationStatus, RunRequest

        from dimopt_ros.interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_RESULT,
                                           TOPIC_RUN_REQUEST, TOPIC_STATUS)
        self.RunRequest = RunRequest
        self.ros = ros
        self.node = ros.node('loop_probe')
        self.status, self.results = [], []
        self.node.create_subscription(OptimizationStatus, TOPIC_STATUS, self.status.append,
                                      STREAM_QOS)
        self.node.create_subscription(OptimizationResult, TOPIC_RESULT, self.results.append,
                                      LATCHED_QOS)
        self.request = self.node.create_publisher(RunRequest, TOPIC_RUN_REQUEST, 10)

    def start(self, run_id: str, **fields) -> None:
        self.ros.spin_until(lambda: self.request.get_subscription_count() > 0,
                            what='optimizer_node to listen')
        self.request.publish(self.RunRequest(run_id=run_id, gravity=-1.0, margin=-1.0,
                                             **fields))

    def result(self, run_id: str, timeout: float = 120.0) -> dict:
        from dimopt_ros.conversions import result_from_msg
        self.ros.spin_until(lambda: any(r.run_id == run_id for r in self.results),
                            timeout=timeout, what=f'the result of {run_id}')
        return result_from_msg(next(r for r in self.results if r.run_id == run_id))

    def recording(self, run_id: str) -> str:
        """The recording of a finished run, once its file is closed."""
        from dimopt_ros.recording.reader import is_finished
        path = self.result(run_id)['recording']
        self.ros.spin_until(lambda: is_finished(path), what=f'{path} to be finished')
        return path

    def evaluations(self, run_id: str) -> int:
        return max([s.evaluations for s in self.status if s.run_id == run_id], default=0)


def start_path(procs, samples: int = 101, **params):
    """A trajectory_node publishing the paper-like case (a 1 m circumferential path)."""
    procs.start('trajectory_node', 'trajectory_node', start=[1.5, 0.0, 1.0],
                goal=[1.5, 1.0, 1.0], duration=1.0, samples=samples, **params)
