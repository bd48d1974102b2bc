"""Shared test set-up: one ROS_DOMAIN_ID per test run, loopback-only discovery, every graph
in a namespace of its own (so that graphs of different tests never meet), helpers that
wait on conditions (never bare sleeps), node processes started as ``ros2 run`` does.
"""
from __future__ import annotations

import itertools
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

# before anything imports rclpy: a domain of our own, discovery on this machine only, and
# a short lease so that a killed participant leaves the graph soon
# (with pytest-xdist, ``make test``: one run's workers share the seed and take domains
# next to each other)
_run = os.environ.get('PYTEST_XDIST_TESTRUNUID')
_rng = random.Random(_run if _run else os.getpid() ^ time.time_ns())
_worker = int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)
os.environ['ROS_DOMAIN_ID'] = os.environ.get(
    'DIMOPT_TEST_DOMAIN_ID', str(10 + (_rng.randint(0, 90) + _worker) % 91))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WAIT = 60.0   # generous timeout of every wait on a condition [s]
CASE = dict(start=[1.5, 0.0, 1.0], goal=[1.5, 1.0, 1.0], duration=1.0)
_namespaces = itertools.count(1)


def executable(name: str) -> str:
    from dimopt_ros.graph import executable as resolve
    return os.path.join(sys.prefix, 'bin', 'dimopt') if name == 'dimopt' else resolve(name)


class Procs:
    """Node processes of one test, in the namespace ``ns``; all stopped at teardown."""

    def __init__(self, tmp_path: Path, ns: str) -> None:
        from dimopt_ros.graph import Graph
        self.tmp, self.ns = tmp_path, ns
        self.graph = Graph([], tmp_path, ns)
        self.expected_dead: set = set()     # nodes a test stops or kills itself

    @property
    def procs(self) -> dict:
        return self.graph.procs

    def start(self, exe: str, name: str, **params) -> subprocess.Popen:
        from dimopt_ros.graph import NodeSpec
        if exe == 'optimizer_node':          # recordings go to the test's folder
            params.setdefault('bag_dir', str(self.tmp / 'bags'))
        return self.graph.start(NodeSpec(exe, name, params))

    def loop(self, dynamics=('dyn',), samples: int = 101, **optimizer) -> None:
        """The paper-like case's loop: a trajectory node, the dynamics nodes named, an
        optimiser with ``optimizer`` parameters."""
        self.start('trajectory_node', 'trajectory_node', samples=samples, **CASE)
        for name in dynamics:
            self.start('dynamics_node', name)
        self.start('optimizer_node', 'optimizer_node', **optimizer)

    def log(self, name: str) -> str:
        return self.graph.log(name)

    def stop_all(self) -> None:
        self.graph.stop()

    def watch(self):
        """A node that ended and was not meant to (with its log's last line), or None."""
        for name, p in self.graph.procs.items():
            if p.poll() is not None and name not in self.expected_dead:
                lines = [ln for ln in self.log(name).splitlines() if ln.strip()]
                return f'{name} exited with code {p.returncode}: {lines[-1] if lines else ""}'
        return None


def new_namespace() -> str:
    return f'/t{os.getpid()}_{next(_namespaces)}'


@pytest.fixture
def ns() -> str:
    return new_namespace()


@pytest.fixture
def procs(tmp_path, ns):
    ps = Procs(tmp_path, ns)
    yield ps
    ps.stop_all()


class Ros:
    """An rclpy context with test nodes in one namespace and an executor;
    ``spin_until(cond)``."""

    def __init__(self, ns: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.ns = ns
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: list = []
        self.watch = lambda: None       # a node process that ended: why (fails a wait)

    def node(self, name: str):
        import rclpy
        n = rclpy.create_node(name, namespace=self.ns, context=self.context)
        self.executor.add_node(n)
        self.nodes.append(n)
        return n

    def spin_until(self, cond, timeout: float = WAIT, what='condition'):
        """Spin until ``cond()``; ``what`` (a string or a callable giving one) says what
        was awaited when it times out."""
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                text = what() if callable(what) else what
                raise AssertionError(f'timed out after {timeout:g} s waiting for {text}')
            ended = self.watch()
            if ended:
                raise AssertionError(f'{ended} while waiting for '
                                     f'{what() if callable(what) else what}')
            self.executor.spin_once(timeout_sec=0.05)

    def resend_until(self, send, cond, what: str, period: float = 0.5) -> None:
        """Spin until ``cond()``, calling ``send()`` at once and then every ``period``
        seconds: a first message may be lost while the far end is still matching."""
        sent = [-math.inf]

        def sent_and_heard() -> bool:
            if time.monotonic() - sent[0] > period:
                send()
                sent[0] = time.monotonic()
            return cond()
        self.spin_until(sent_and_heard, what=what)

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros(ns, procs):
    r = Ros(ns)
    r.watch = procs.watch
    yield r
    r.close()


class Client:
    """A test's view of the optimiser: Optimize goals (with feedback; through
    :class:`dimopt_ros.client.OptimizerClient`), run requests, the status and result
    topics, all in the namespace of ``ros``."""

    def __init__(self, ros: Ros, name: str = 'probe') -> None:
        from dimopt_msgs.action import Optimize

        from dimopt_ros.client import OptimizerClient
        from dimopt_ros.wire import topics as T
        self.ros, self.Optimize = ros, Optimize
        self.node = ros.node(name)
        self.status, self.results = [], []
        self.node.create_subscription(T.STATUS.type, T.STATUS.name, self.status.append,
                                      T.STATUS.qos)
        self.node.create_subscription(T.RESULT.type, T.RESULT.name, self.results.append,
                                      T.RESULT.qos)
        self.request_pub = self.node.create_publisher(T.RUN_REQUEST.type, T.RUN_REQUEST.name,
                                                      T.RUN_REQUEST.qos)
        self.client = OptimizerClient(self.node, ros.executor, lambda: ros.watch())
        self.action = self.client.action

    def send(self, goal=None, feedback=None, **fields):
        """Send a goal; the goal handle once accepted."""
        from dimopt_ros.wire.goals import goal as make_goal
        return self.client.send(goal if goal is not None else make_goal(**fields), feedback,
                                timeout=WAIT)

    def optimize(self, goal=None, timeout: float = 120.0, feedback=None, **fields) -> dict:
        """One run as an Optimize goal: its result (the JSON of ``dimopt optimize`` and
        the graph's), with the goal's final ``status``."""
        return self.client.result(self.send(goal, feedback, **fields), timeout)

    def set_params(self, node: str, **values) -> list:
        """Set parameters of ``node`` (in the client's namespace); the results."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        pc = AsyncParameterClient(self.node, node)
        self.ros.spin_until(pc.services_are_ready, what=f'{node} parameter services')
        future = pc.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        self.ros.spin_until(future.done, what='the parameter answer')
        return future.result().results

    def matched(self) -> None:
        """Until a request is answered on the result topic: then both topics are matched
        both ways (before, a request may be lost, and of a burst of results all but the
        last, latched, one). The request is refused at once (a bad run id)."""
        from dimopt_msgs.msg import RunRequest
        out = self.request(RunRequest(run_id='..'))
        assert not out['success'], out

    def request(self, msg, timeout: float = 120.0) -> dict:
        """A RunRequest (re-sent until the optimiser listens); its result on the topic."""
        self.ros.spin_until(lambda: self.request_pub.get_subscription_count() > 0,
                            what='optimizer_node to listen')
        before = len(self.results)
        self.request_pub.publish(msg)
        return self.result(msg.run_id, timeout, before)

    def result(self, run_id: str, timeout: float = 120.0, after: int = 0) -> dict:
        """The first result of ``run_id`` on the topic (among those after the first
        ``after`` heard)."""
        from dimopt_ros.wire.results import result_from_msg

        def found():
            return next((r for r in self.results[after:] if r.run_id == run_id), None)
        self.ros.spin_until(lambda: found() is not None, timeout=timeout,
                            what=f'the result of {run_id}')
        return result_from_msg(found())

    def finished(self, path: str) -> str:
        from dimopt_ros.recording.reader import is_finished
        self.ros.spin_until(lambda: is_finished(path), what=f'{path} to be finished')
        return path


@pytest.fixture(scope='module')
def shared(tmp_path_factory):
    """One loop for a whole module: a trajectory node, two dynamics nodes and an
    optimiser (recording to a folder of the module's), with a client."""
    procs = Procs(tmp_path_factory.mktemp('shared'), new_namespace())
    procs.loop(dynamics=('dyn_a', 'dyn_b'), min_evaluators=2)
    yield from module_client(procs)


def module_client(procs: Procs):
    """A module fixture's client of the loop ``procs`` started (as ``client.procs``); the
    loop stopped after the module."""
    ros = Ros(procs.ns)
    ros.watch = procs.watch
    client = Client(ros)
    client.procs = procs
    try:
        yield client
    finally:
        ros.close()
        procs.stop_all()


def run_cli(*args, check=True, timeout=600, env=None):
    """Run ``dimopt`` (the venv's console script) and return the CompletedProcess."""
    res = subprocess.run([executable('dimopt'), *map(str, args)], capture_output=True,
                         text=True, timeout=timeout, stdin=subprocess.DEVNULL,
                         env=env)
    if check and res.returncode != 0:
        raise AssertionError(f'dimopt {args} exited {res.returncode}: {res.stderr}')
    return res
