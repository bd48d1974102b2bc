"""A sweep through the ROS graph: N dynamics nodes and one optimiser; each case is an
Optimize goal carrying its paths, weights, torque limits and settings, so the dynamics
nodes share its evaluations. Rows are the same as
:func:`~dimopt_ros.study.sweep.solve_case`'s; every run is recorded to ``<out>/bags``.

The nodes run in a namespace of the sweep's own (``/dimopt_sweep_<hex>`` unless given),
so that they never meet another graph of the same ROS domain; they end with the sweep,
even when it is killed (Linux's parent-death signal). A case interrupted by a kill is
run again under a fresh run id when the sweep resumes.
"""
from __future__ import annotations

import dataclasses
import os
import uuid
from pathlib import Path as FsPath
from typing import Optional

from ..core.errors import DimoptError
from ..core.search import SearchSettings
from ..graph import Graph, NodeSpec
from .presets import StudyCase

# the search settings a goal carries (wire/goals.run_settings); the others are the
# optimiser's parameters, set once for the whole sweep
CARRIED = ('method', 'objective', 'a1', 'optimize_a1', 'margin', 'seed', 'max_evaluations')


def node_settings(cases: list[StudyCase]) -> dict:
    """The optimiser's parameters for the search settings a goal cannot carry (those
    differing from the defaults); all cases must agree on them."""
    default = SearchSettings()
    out: dict = {}
    first = None
    for sc in cases:
        s = sc.case.search
        fixed = {f.name: getattr(s, f.name) for f in dataclasses.fields(s)
                 if f.name not in CARRIED}
        if first is None:
            first = fixed
        elif fixed != first:
            diff = sorted(k for k in fixed if fixed[k] != first[k])
            raise DimoptError(f'graph sweep: the cases differ in {", ".join(diff)}, which a '
                              'goal cannot carry: run them in-process (--graph 0)')
    for k, v in (first or {}).items():
        if v != getattr(default, k) and v is not None:
            out[k] = list(v) if isinstance(v, tuple) else v
    return out


def graph_rows(cases: list[StudyCase], out: str, dynamics_nodes: int, keep, done: dict,
               timeout: float = 300.0, namespace: Optional[str] = None) -> None:
    """Solve the cases not in ``done`` through a graph it starts and stops; ``keep(row)``
    is called for each finished case."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from ..client import OptimizerClient
    from ..core.errors import DimoptError
    from ..wire.goals import goal, run_settings
    from .sweep import result_row
    todo = [c for c in cases if c.case_id not in done]
    if not todo:
        return
    namespace = namespace or f'/dimopt_sweep_{uuid.uuid4().hex[:8]}'
    specs = [NodeSpec('dynamics_node', f'dynamics_node_{i + 1}', {'stream_joint_states': False})
             for i in range(dynamics_nodes)]
    specs.append(NodeSpec('optimizer_node', 'optimizer_node',
                          {'bag_dir': os.path.abspath(os.path.join(out, 'bags')),
                           'record_joint_states': 'off',
                           'min_evaluators': dynamics_nodes, **node_settings(todo)}))
    context = rclpy.Context()      # SIGINT stays the sweep's: it stops between cases
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'dimopt_sweep_{uuid.uuid4().hex[:6]}', namespace=namespace,
                             context=context)
    logs = FsPath(out) / 'logs'
    client = None
    try:
        with Graph(specs, logs, namespace) as graph:
            client = OptimizerClient(node, watch=graph.failed)
            for sc in todo:
                case = sc.case
                run_id = f'{sc.case_id}-{uuid.uuid4().hex[:6]}'    # fresh: a resume
                task = case.task
                try:
                    r = client.optimize(goal(
                        run_id, task.sampled(), weights=task.weights,
                        settings=run_settings(case.search, case.material,
                                              task.torque_limits)), timeout=timeout)
                except DimoptError as e:
                    raise RuntimeError(f'graph sweep: {e}; see {logs}') from None
                keep(result_row(sc, r, run_id))
    finally:
        if client is not None:
            client.executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
