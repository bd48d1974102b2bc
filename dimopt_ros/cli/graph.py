"""``dimopt run``: start the design loop as separate processes (:mod:`dimopt_ros.graph`),
run one optimisation through it as an Optimize action goal, print its progress and result,
stop the processes. Every argument is checked before any node starts; a node that ends
early is reported at once with its reason.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path as FsPath

from ..core.errors import InvalidParameterError
from ..loop.jobs import new_run_id
from ..wire.names import safe_id
from .args import (add_path_args, add_setting_args, case_from_args, given, real, whole,
                   writable_folder)
from .compute import print_result


def node_params(a, task, material, settings) -> tuple[dict, dict]:
    """The trajectory and optimiser nodes' parameters for the command line."""
    if a.task:
        traj = {'task_file': os.path.abspath(a.task)}
    else:
        spec = task.paths[0].spec
        traj = {'start': list(spec.start), 'goal': list(spec.goal), 'profile': spec.profile,
                'duration': float(spec.duration or 0.0),
                'peak_speed': float(spec.peak_speed or 0.0),
                'acceleration': float(spec.acceleration or 0.0), 'samples': spec.samples}
    traj['a1'] = float(settings.a1)
    from dataclasses import asdict
    opt = {k: v for k, v in asdict(material).items()}
    opt.update({k: v for k, v in asdict(settings).items()
                if k in ('method', 'objective', 'margin', 'a1', 'optimize_a1', 'seed',
                         'max_evaluations')})
    opt.update({'timeout': float(a.timeout), 'retries': a.retries,
                'min_evaluators': a.dynamics_nodes,
                'record': not a.no_record,
                'record_joint_states': 'off' if a.no_joint_states else 'all',
                'bag_dir': os.path.abspath(a.bag_dir),
                'torque_limits': [0.0 if v == float('inf') else float(v)
                                  for v in (task.torque_limits or (0.0, 0.0, 0.0))]})
    opt['payload_inertia'] = [float(v) for v in opt['payload_inertia']]
    return traj, opt


def check_run_args(a) -> None:
    if a.dynamics_nodes < 1 or a.dynamics_nodes > 64:
        raise InvalidParameterError('--dynamics-nodes', a.dynamics_nodes, 'must be 1 to 64')
    for flag, v in (('--timeout', a.timeout), ('--run-timeout', a.run_timeout)):
        if not (v == v and 0 < v < 1e7):
            raise InvalidParameterError(flag, v, 'must be > 0 and finite')
    if not 0 <= a.retries <= 1000:
        raise InvalidParameterError('--retries', a.retries, 'must be 0 to 1000')
    if a.run_id:
        safe_id('--run-id', a.run_id)
    for flag, folder in (('--bag-dir', a.bag_dir), ('--log-dir', a.log_dir)):
        if not (flag == '--bag-dir' and a.no_record):
            writable_folder(flag, folder)


def run_through_graph(a, run_id: str, traj: dict, opt: dict, progress) -> dict:
    """Start the graph, send run ``run_id`` as an Optimize goal once the optimiser
    serves it, wait for its result; the processes are stopped whatever happens."""
    import rclpy

    from ..client import OptimizerClient
    from ..core.errors import DimoptError
    from ..graph import Graph, loop_specs
    from ..wire.goals import goal
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(f'dimopt_run_{run_id.replace("-", "_").replace(".", "_")[:40]}',
                             context=context)
    log_dir = FsPath(a.log_dir) / run_id
    try:
        with Graph(loop_specs(traj, opt, a.dynamics_nodes), log_dir) as graph:
            client = OptimizerClient(node, watch=lambda: graph.failed())
            try:
                return client.optimize(goal(run_id), lambda f: progress(f.feedback),
                                       a.run_timeout)
            except DimoptError as e:
                raise RuntimeError(f'{e} (logs in {log_dir})') from None
            finally:
                client.executor.shutdown()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def cmd_run(a) -> int:
    check_run_args(a)
    task, material, settings = case_from_args(a)
    traj, opt = node_params(a, task, material, settings)
    run_id = a.run_id or new_run_id()
    shown = {'at': 0.0}

    def progress(f) -> None:   # at most two lines a second
        now = time.monotonic()
        if a.json or now - shown['at'] < 0.5:
            return
        shown['at'] = now
        print(f'[{f.stage}] round {f.rounds}: {f.evaluations} evaluations, best '
              f'{f.best_objective:.8g} at a = {" ".join(f"{x:.6f}" for x in f.best_links)}',
              flush=True)

    if not a.json:
        print(f'run {run_id}: starting trajectory_node, {a.dynamics_nodes} dynamics_node(s) '
              f'and optimizer_node (ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})',
              flush=True)
    try:
        out = run_through_graph(a, run_id, traj, opt, progress)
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


def add_parsers(sub) -> None:
    r = sub.add_parser('run', help='run one optimisation through the ROS 2 graph')
    add_path_args(r)
    add_setting_args(r)
    r.add_argument('--dynamics-nodes', type=whole, default=1, help='how many to start')
    r.add_argument('--timeout', type=real, default=5.0,
                   help='seconds before a missing answer is re-sent')
    r.add_argument('--retries', type=whole, default=3, help='re-sends before the run fails')
    r.add_argument('--run-timeout', type=real, default=600.0,
                   help='seconds to wait for the whole run')
    r.add_argument('--log-dir', default='log/dimopt_run', help='where the nodes log')
    r.add_argument('--bag-dir', default='bags', help='where the run is recorded (MCAP)')
    r.add_argument('--no-record', action='store_true', help='do not record the run')
    r.add_argument('--no-joint-states', action='store_true',
                   help='leave the joint-state streams out of the recording')
    r.add_argument('--run-id', default='', help='id of the run (and name of its recording)')
    r.set_defaults(func=cmd_run)
    _ = given
