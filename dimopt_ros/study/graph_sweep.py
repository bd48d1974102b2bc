"""A sweep through the ROS graph: one trajectory node, N dynamics nodes, one optimiser.

For each case the trajectory node's parameters are set to the case's path (it publishes
it with a new path id), then a run is requested on that path id; the dynamics nodes share
its evaluations. Rows are the same as :func:`~dimopt_ros.study.sweep.solve_case`'s, and
the optimiser records every run to ``<out>/bags``.
"""
from __future__ import annotations

import os
import time
import uuid

from ..bringup import executable, ros_args, stop_processes
from .presets import StudyCase


def graph_rows(cases: list[StudyCase], out: str, dynamics_nodes: int, keep, done: dict,
               timeout: float = 300.0) -> None:
    """Solve the cases not in ``done`` through a graph it starts and stops; ``keep(row)``
    is called for each finished case."""
    import subprocess

    import rclpy
    from dimopt_msgs.msg import CartesianPath, OptimizationResult, RunRequest
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from ..conversions import result_from_msg
    from ..interfaces import LATCHED_QOS, TOPIC_PATH, TOPIC_RESULT, TOPIC_RUN_REQUEST
    todo = [c for c in cases if c.case_id not in done]
    if not todo:
        return
    logs = os.path.join(out, 'logs')
    os.makedirs(logs, exist_ok=True)
    first = todo[0].case
    specs = [('trajectory_node', 'trajectory_node', {'samples': first.path.samples})]
    specs += [('dynamics_node', f'dynamics_node_{i + 1}', {'stream_joint_states': False})
              for i in range(dynamics_nodes)]
    specs += [('optimizer_node', 'optimizer_node',
               {'bag_dir': os.path.abspath(os.path.join(out, 'bags'))})]
    procs = []
    for exe, name, params in specs:
        with open(os.path.join(logs, f'{name}.log'), 'w') as log:
            procs.append(subprocess.Popen([executable(exe)] + ros_args(name, params),
                                          stdout=log, stderr=subprocess.STDOUT))
    from rclpy.signals import SignalHandlerOptions
    context = rclpy.Context()      # SIGINT stays the sweep's: it stops between cases
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'dimopt_sweep_{uuid.uuid4().hex[:6]}', context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    paths, results = {}, {}
    node.create_subscription(CartesianPath, TOPIC_PATH,
                             lambda m: paths.__setitem__('latest', m), LATCHED_QOS)
    node.create_subscription(OptimizationResult, TOPIC_RESULT,
                             lambda m: results.__setitem__(m.run_id, m), LATCHED_QOS)
    request = node.create_publisher(RunRequest, TOPIC_RUN_REQUEST, 10)
    client = AsyncParameterClient(node, 'trajectory_node')

    def spin_until(cond, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise RuntimeError(f'graph sweep: no {what} within {timeout:g} s; see {logs}')
            ex.spin_once(timeout_sec=0.05)

    try:
        spin_until(lambda: client.services_are_ready() and request.get_subscription_count()
                   and 'latest' in paths, 'trajectory and optimiser nodes')
        for sc in todo:
            spec = sc.case.path
            old = paths['latest'].path_id
            future = client.set_parameters([
                Parameter('start', value=list(spec.start)),
                Parameter('goal', value=list(spec.goal)),
                Parameter('duration', value=float(spec.timing()[0])),
                Parameter('samples', value=spec.samples)])
            spin_until(future.done, 'parameter answer')

            refused = [r.reason for r in future.result().results if not r.successful]
            if refused:
                keep({'case_id': sc.case_id, **sc.labels, 'settings': sc.case.to_dict(),
                      'error': '; '.join(refused)})
                continue

            def is_new() -> bool:
                p = paths['latest']
                return p.path_id != old and (p.goal.x, p.goal.y, p.goal.z) == spec.goal \
                    and len(p.times) == spec.samples

            spin_until(is_new, 'new path')
            m = sc.case.material
            request.publish(RunRequest(run_id=sc.case_id, path_id=paths['latest'].path_id,
                                       gravity=m.gravity, margin=sc.case.search.margin,
                                       a1=sc.case.search.a1, seed=sc.case.search.seed,
                                       method=sc.case.search.method))
            spin_until(lambda: sc.case_id in results, f'result of {sc.case_id}')
            r = result_from_msg(results[sc.case_id])
            row = {'case_id': sc.case_id, **sc.labels, 'settings': sc.case.to_dict()}
            if r['success']:
                links = r['links']
                row.update(a1=links[0], a2=links[1], a3=links[2], ratio=r['ratio'],
                           objective=r['objective'], evaluations=r['evaluations'],
                           converged=r['converged'], far_distance=r['far_distance'],
                           near_distance=r['near_distance'],
                           stretch=(links[1] + links[2]) / r['far_distance'], error='',
                           evaluations_per_node=r['evaluations_per_node'])
            else:
                row['error'] = r['message']
            keep(row)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_processes(procs)
