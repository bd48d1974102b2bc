"""Benchmark of the design loop over ROS 2; prints ratios against in-process runs.

1. wall time of one optimisation through the graph (request to result) vs the same
   optimisation in-process (goal: <= 3x), for slsqp and global;
2. torque-profile round trips per second (candidate out, profile back), one at a time
   and in batches of 100.
Uses its own ROS_DOMAIN_ID (77 unless set). Run: make bench.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time

os.environ.setdefault('ROS_DOMAIN_ID', '77')

import rclpy  # noqa: E402
from dimopt_msgs.msg import (DesignCandidate, OptimizationResult, RunRequest,  # noqa: E402
                             TorqueProfile)
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from dimopt_ros.bringup import executable, ros_args  # noqa: E402
from dimopt_ros.conversions import candidate_to_msg  # noqa: E402
from dimopt_ros.core.case import Case  # noqa: E402
from dimopt_ros.core.evaluate import Material  # noqa: E402
from dimopt_ros.core.search import SearchSettings  # noqa: E402
from dimopt_ros.core.trajectory import PathSpec  # noqa: E402
from dimopt_ros.interfaces import (LATCHED_QOS, TOPIC_CANDIDATES, TOPIC_PROFILES,  # noqa
                                   TOPIC_RESULT, TOPIC_RUN_REQUEST, WORK_QOS)

PATH = dict(start=[1.5, 0.0, 1.0], goal=[1.5, 1.0, 1.0], duration=1.0, samples=100)


def spin_until(executor, cond, timeout=120.0):
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise RuntimeError('benchmark timed out')
        executor.spin_once(timeout_sec=0.01)


def main() -> None:
    procs = [subprocess.Popen([executable(exe)] + ros_args(name, params),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for exe, name, params in (('trajectory_node', 'trajectory_node', PATH),
                                       ('dynamics_node', 'dyn', {'stream_joint_states':
                                                                 False}),
                                       ('optimizer_node', 'optimizer_node', {}))]
    rclpy.init()
    node = rclpy.create_node('bench_graph')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    results, answers = {}, []
    node.create_subscription(OptimizationResult, TOPIC_RESULT,
                             lambda m: results.setdefault(m.run_id, m), LATCHED_QOS)
    node.create_subscription(TorqueProfile, TOPIC_PROFILES, answers.append, WORK_QOS)
    request = node.create_publisher(RunRequest, TOPIC_RUN_REQUEST, 10)
    cands = node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
    try:
        spin_until(ex, lambda: request.get_subscription_count() and
                   cands.get_subscription_count())
        spec = PathSpec(tuple(PATH['start']), tuple(PATH['goal']), duration=1.0,
                        samples=100)
        print('one optimisation (N = 100), through the graph vs in-process')
        for method in ('slsqp', 'global'):
            case = Case(spec, Material(), SearchSettings(method=method))
            t0 = time.perf_counter()
            local = case.solve()
            t_local = time.perf_counter() - t0
            run_id = f'bench-{method}'
            t0 = time.perf_counter()
            request.publish(RunRequest(run_id=run_id, method=method, gravity=-1.0,
                                       margin=-1.0))
            spin_until(ex, lambda: run_id in results)
            t_graph = time.perf_counter() - t0
            r = results[run_id]
            print(f'  {method:6s}: in-process {t_local * 1e3:8.1f} ms, graph '
                  f'{t_graph * 1e3:8.1f} ms, ratio {t_graph / t_local:6.1f}x (goal <= 3x); '
                  f'{r.evaluations} evaluations, same optimum: '
                  f'{max(abs(a - b) for a, b in zip(r.links, local.links)) < 1e-6}')
        mat = Material()
        for batch in (1, 100):
            answers.clear()
            total = 300
            t0 = time.perf_counter()
            for start in range(0, total, batch):
                for cid in range(start, start + batch):
                    cands.publish(candidate_to_msg('bench', cid, [1.0, 1.0, 0.9], mat))
                spin_until(ex, lambda: len(answers) >= start + batch)
            dt = time.perf_counter() - t0
            print(f'  torque-profile round trips, batches of {batch:3d}: '
                  f'{total / dt:8.0f} /s')
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(timeout=10)


if __name__ == '__main__':
    main()
