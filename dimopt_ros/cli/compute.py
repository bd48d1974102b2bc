"""``dimopt torques``, ``dimopt optimize`` and ``dimopt urdf``: the numerical core from the
command line, no ROS graph needed."""
from __future__ import annotations

import json

import numpy as np

from ..core.evaluate import BACKENDS, evaluate
from ..core.objective import objective
from ..core.search import Problem, optimize
from ..core.trajectory import make_path
from .args import add_path_args, add_setting_args, case_from_args, real


def _path(p):
    return make_path(p.spec) if getattr(p, 'spec', None) is not None and \
        not hasattr(p, 'times') else getattr(p, 'path', p)


def cmd_torques(a) -> int:
    task, material, _ = case_from_args(a, search=False)
    paths = []
    for tp in task.paths:
        path = tp.path
        ev = evaluate(path, a.links, material, backend=a.backend, margin=a.margin, strict=True)
        U, _ = objective('effort', ev.times, ev.tau, ev.qd)
        paths.append({'t': ev.times.tolist(), 'q': ev.q[0].tolist(), 'qd': ev.qd[0].tolist(),
                      'qdd': ev.qdd[0].tolist(), 'tau': ev.tau[0].tolist(),
                      'objective': float(U[0]), 'weight': tp.weight,
                      'peak_torque': np.abs(ev.tau[0]).max(axis=0).tolist()})
    total = float(sum(p['objective'] * p['weight'] for p in paths))
    out = {'objective': total, 'links': list(map(float, a.links)), 'backend': a.backend,
           'paths': paths}
    if not a.task:
        out.update({k: paths[0][k] for k in ('t', 'q', 'qd', 'qdd', 'tau')})
    if a.json:
        print(json.dumps(out))
        return 0
    print(f'links a1 a2 a3 = {a.links} m ({a.backend})')
    for k, p in enumerate(paths):
        peak = p['peak_torque']
        print(f'path {k + 1}: {len(p["t"])} rows over {p["t"][-1]:.6g} s, U = '
              f'{p["objective"]:.8g} N^2 m^2 s (weight {p["weight"]:g}); peak |tau| = '
              f'{peak[0]:.6g}, {peak[1]:.6g}, {peak[2]:.6g} N m')
    print(f'weighted U = {total:.8g}')
    return 0


def print_result(out: dict) -> None:
    a1, a2, a3 = out['links']
    print(f'optimum a1 a2 a3 = {a1:.6f} {a2:.6f} {a3:.6f} m  (a3/a2 = {out["ratio"]:.4f})')
    print(f'{out["objective_name"]} = {out["objective"]:.8g} after {out["evaluations"]} '
          f'evaluations in {out.get("rounds", "?")} rounds ({out["method"]}; converged: '
          f'{out["converged"]}: {out["message"]})')
    print(f'far distance {out["far_distance"]:.6g} m, near {out["near_distance"]:.6g} m, '
          f'(a2+a3)/far = {(a2 + a3) / out["far_distance"]:.4f}')
    for k, p in enumerate(out.get('paths') or []):
        margin = p.get('torque_margin')
        print(f'  path {k + 1}: {p["objective"]:.8g} (weight {p["weight"]:g}), peak |tau| '
              + ', '.join(f'{v:.4g}' for v in p['peak_torque']) + ' N m'
              + (', margin to the limits ' + ', '.join(f'{v:.4g}' for v in margin)
                 if margin else ''))


def cmd_optimize(a) -> int:
    task, material, settings = case_from_args(a)
    result = optimize(Problem(task, material, settings))
    out = result.to_json()
    if a.urdf:
        from ..core.urdf import write_urdf
        write_urdf(a.urdf, result.links, material)
        out['urdf'] = a.urdf
    if a.json:
        print(json.dumps(out))
    else:
        print_result(out)
        if a.urdf:
            print(f'URDF of the optimum: {a.urdf}')
    return 0


def cmd_urdf(a) -> int:
    from ..core.evaluate import Material
    from ..core.urdf import arm_urdf, write_urdf
    from .args import given
    material = Material(**given(a, Material))
    if a.out:
        write_urdf(a.out, a.links, material)
        print(a.out)
    else:
        print(arm_urdf(a.links, material), end='')
    return 0


def add_parsers(sub) -> None:
    t = sub.add_parser('torques', help='joint motion and torques of one design along a path '
                       'or a task')
    t.add_argument('--links', nargs=3, type=real, required=True, metavar=('A1', 'A2', 'A3'))
    add_path_args(t)
    add_setting_args(t, search=False)
    t.add_argument('--backend', choices=BACKENDS, default='numpy')
    t.add_argument('--margin', type=real, default=0.0)
    t.set_defaults(func=cmd_torques)
    o = sub.add_parser('optimize', help='optimal link lengths for a path or a task '
                       '(in-process)')
    add_path_args(o)
    add_setting_args(o)
    o.add_argument('--urdf', metavar='FILE', help='write the optimum as a URDF')
    o.set_defaults(func=cmd_optimize)
    u = sub.add_parser('urdf', help='a design as a URDF (RViz, MoveIt, Gazebo, Pinocchio)')
    u.add_argument('--links', nargs=3, type=real, required=True, metavar=('A1', 'A2', 'A3'))
    add_setting_args(u, search=False)
    u.add_argument('-o', '--out', help='the file (default: standard output)')
    u.set_defaults(func=cmd_urdf)
