"""``dimopt run``: start the design loop as separate processes and run one optimisation.

Starts ``trajectory_node``, N ``dynamics_node`` and ``optimizer_node`` (resolved like
``ros2 run``: the ament index prefix of dimopt_ros, then ``lib/dimopt_ros/<exe>``), waits
for the result on ``dimopt/result``, prints progress (or JSON) and stops the processes.
The nodes' logs go to ``log/dimopt_run/<run id>/``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path as FsPath

from .cli import add_path_args, add_search_args, print_result


def executable(name: str) -> str:
    """``<prefix>/lib/dimopt_ros/<name>`` as ``ros2 run dimopt_ros <name>`` finds it."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix('dimopt_ros'), 'lib', 'dimopt_ros', name)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'{path} is not an executable: run make setup')
    return path


def ros_value(v) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(ros_value(x) for x in v) + ']'
    return str(v)


def ros_args(node_name: str, params: dict) -> list[str]:
    out = ['--ros-args', '-r', f'__node:={node_name}']
    for k, v in params.items():
        out += ['-p', f'{k}:={ros_value(v)}']
    return out


def node_params(a) -> tuple[dict, dict]:
    traj = {'start': [float(x) for x in a.start], 'goal': [float(x) for x in a.goal],
            'profile': a.profile, 'duration': float(a.duration or 0.0),
            'peak_speed': float(a.peak_speed or 0.0),
            'acceleration': float(a.acceleration or 0.0), 'samples': a.samples,
            'a1': float(a.a1)}
    opt = {'method': a.method, 'objective': a.objective, 'margin': float(a.margin),
           'a1': float(a.a1), 'optimize_a1': a.optimize_a1, 'seed': a.seed,
           'mass_per_length': float(a.density), 'radius': float(a.radius),
           'gravity': float(a.gravity), 'elbow': a.elbow, 'timeout': float(a.timeout),
           'retries': a.retries, 'record': not a.no_record,
           'record_joint_states': not a.no_joint_states,
           'bag_dir': os.path.abspath(a.bag_dir)}
    return traj, opt


def stop_processes(procs, timeout: float = 10.0) -> None:
    """SIGINT every running process (a node's clean shutdown), then wait; kill
    whatever is still running after ``timeout`` seconds."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


class Graph:
    """The loop's processes; a context manager that always stops them."""

    def __init__(self, a, run_id: str, log_dir: FsPath) -> None:
        self.procs: dict = {}
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_dir = log_dir
        traj, opt = node_params(a)
        specs = [('trajectory_node', 'trajectory_node', traj)]
        specs += [('dynamics_node', f'dynamics_node_{i + 1}', {})
                  for i in range(a.dynamics_nodes)]
        specs += [('optimizer_node', 'optimizer_node', opt)]
        self.specs = specs

    def __enter__(self) -> 'Graph':
        for exe, name, params in self.specs:
            log = open(self.log_dir / f'{name}.log', 'w')
            self.procs[name] = subprocess.Popen([executable(exe)] + ros_args(name, params),
                                                stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL)
            log.close()
        return self

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def __exit__(self, *exc) -> None:
        stop_processes(self.procs.values())


def recording_finished(path: str) -> bool:
    """True once the MCAP file at ``path`` ends with its footer magic."""
    from .recording.reader import is_finished
    return is_finished(path)


def run_through_graph(a, run_id: str, log_dir: FsPath, progress) -> dict:
    """Start the graph, request run ``run_id`` once the optimiser listens, wait for its
    result; the processes are stopped whatever happens."""
    import rclpy
    from dimopt_msgs.msg import OptimizationResult, OptimizationStatus, RunRequest
    from rclpy.executors import SingleThreadedExecutor

    from .conversions import result_from_msg
    from .interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_RESULT, TOPIC_RUN_REQUEST,
                             TOPIC_STATUS)
    rclpy.init(args=[])
    node = rclpy.create_node(f'dimopt_run_{uuid.uuid4().hex[:6]}')
    box: dict = {}
    node.create_subscription(
        OptimizationResult, TOPIC_RESULT,
        lambda m: box.setdefault('result', m) if m.run_id == run_id else None, LATCHED_QOS)
    status = node.create_subscription(
        OptimizationStatus, TOPIC_STATUS,
        lambda m: progress(m) if m.run_id == run_id else None, STREAM_QOS)
    request = node.create_publisher(RunRequest, TOPIC_RUN_REQUEST, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + a.run_timeout
    try:
        with Graph(a, run_id, log_dir) as graph:
            def spin_until(done, what: str) -> None:
                while not done():
                    executor.spin_once(timeout_sec=0.05)
                    if 'optimizer_node' in graph.dead():
                        raise RuntimeError(f'optimizer_node exited; see {graph.log_dir}')
                    if time.monotonic() > deadline:
                        raise RuntimeError(f'no {what} within {a.run_timeout:g} s; see '
                                           f'{graph.log_dir}')
            spin_until(lambda: request.get_subscription_count() > 0 and
                       status.get_publisher_count() > 0, 'optimizer_node')
            request.publish(RunRequest(run_id=run_id, gravity=-1.0, margin=-1.0,
                                       seed=a.seed))
            spin_until(lambda: 'result' in box, 'result')
            out = result_from_msg(box['result'])
            if out['recording']:
                spin_until(lambda: recording_finished(out['recording']), 'finished recording')
        return out
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def cmd_run(a) -> int:
    run_id = a.run_id or f'run-{time.strftime("%Y%m%d-%H%M%S")}-{uuid.uuid4().hex[:6]}'
    log_dir = FsPath(a.log_dir) / run_id

    shown = {'at': 0.0}

    def progress(m) -> None:   # at most two lines a second, and the last one
        now = time.monotonic()
        if a.json or (m.state == 'running' and now - shown['at'] < 0.5):
            return
        shown['at'] = now
        links = ' '.join(f'{x:.6f}' for x in m.best_links)
        print(f'[{m.state}] batch {m.iteration}: {m.evaluations} evaluations, best '
              f'{m.best_objective:.8g} at a = {links}', flush=True)

    if not a.json:
        print(f'run {run_id}: starting trajectory_node, {a.dynamics_nodes} dynamics_node(s) '
              f'and optimizer_node (ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})',
              flush=True)
    try:
        out = run_through_graph(a, run_id, log_dir, progress)
    except (RuntimeError, FileNotFoundError) as e:
        print(f'dimopt: error: {e}', file=sys.stderr)
        return 1
    if a.json:
        print(json.dumps(out))
    elif out['success']:
        print_result(out)
        print(f'evaluations per dynamics node: {out["evaluations_per_node"]}')
        if out['recording']:
            print(f'recorded to {out["recording"]} (dimopt inspect / plot / report FILE)')
    if not out['success']:
        print(f'dimopt: error: {out["message"]}', file=sys.stderr)
        return 1
    return 0


def add_run_parser(sub) -> None:
    r = sub.add_parser('run', help='run one optimisation through the ROS 2 graph')
    add_path_args(r)
    add_search_args(r)
    r.add_argument('--dynamics-nodes', type=int, default=1, help='how many to start')
    r.add_argument('--timeout', type=float, default=5.0,
                   help='seconds before a missing answer is re-sent')
    r.add_argument('--retries', type=int, default=3, help='re-sends before the run fails')
    r.add_argument('--run-timeout', type=float, default=600.0,
                   help='seconds to wait for the whole run')
    r.add_argument('--log-dir', default='log/dimopt_run', help='where the nodes log')
    r.add_argument('--bag-dir', default='bags', help='where the run is recorded (MCAP)')
    r.add_argument('--no-record', action='store_true', help='do not record the run')
    r.add_argument('--no-joint-states', action='store_true',
                   help='leave the per-sample joint-state stream out of the recording')
    r.add_argument('--run-id', default='', help='id of the run (and name of its recording)')
    r.set_defaults(func=cmd_run)
