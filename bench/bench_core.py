"""Benchmark of the numerical core; prints ratios against a baseline run in this process.

1. samples/s of the vectorised Newton-Euler vs a Python loop over pinocchio.rnea on the
   same arm and joint trajectory (N = 1000); goal >= 10x. Also the whole evaluation
   (reach checks + IK + dynamics) both ways, with and without the exact gradient.
2. wall time of one default (global) optimisation on a paper-like case (N = 100; goal
   <= 20 ms) and the evaluation counts and times of dfp, slsqp and global.
Run: make bench (or .venv/bin/python bench/bench_core.py).
"""
from __future__ import annotations

import statistics
import time

from dimopt_ros.core.case import Case
from dimopt_ros.core.dynamics import newton_euler
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.kinematics import inverse_kinematics, path_geometry
from dimopt_ros.core.pinocchio_backend import rnea_torques
from dimopt_ros.core.search import SearchSettings
from dimopt_ros.core.trajectory import PathSpec, make_path


def best_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    links = [1.0, 1.0, 0.9]
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=1000))
    mat = Material(gravity=9.81)
    n = path.samples
    # 1a. inverse dynamics alone, on the same joint trajectory (q, qd, qdd from the IK)
    a1, a2, a3 = links
    geo = path_geometry(path)
    motion = inverse_kinematics(geo, path.positions[:, 2], path.velocities[:, 2],
                                path.accelerations[:, 2], a1, a2, a3, mat.elbow)
    ev = evaluate(path, links, mat)
    arm = mat.arm(links)
    ne = best_time(lambda: newton_euler(motion, a1, a2, a3, mat.mass_per_length,
                                        mat.radius, mat.gravity), 50)
    loop = best_time(lambda: rnea_torques(arm, ev.q[0], ev.qd[0], ev.qdd[0]), 10)
    print(f'inverse dynamics, N = {n} samples of one joint trajectory (best of several runs)')
    print(f'  Python loop over pinocchio.rnea (baseline): {n / loop:10.0f} samples/s')
    print(f'  vectorised Newton-Euler                   : {n / ne:10.0f} samples/s   '
          f'ratio {loop / ne:6.1f}x (goal >= 10x)')
    # 1b. the whole evaluation: IK + dynamics + checks, both ways (the IK is the same
    # vectorised code in both, so this ratio is bounded by its share)
    ours = best_time(lambda: evaluate(path, links, mat), 20)
    grad = best_time(lambda: evaluate(path, links, mat, gradient=True), 10)
    base = best_time(lambda: evaluate(path, links, mat, backend='pinocchio'), 5)
    print('whole evaluation (reach checks, IK, dynamics), same arm and path')
    print(f'  IK + pinocchio.rnea loop (baseline)       : {n / base:10.0f} samples/s')
    print(f'  IK + vectorised Newton-Euler              : {n / ours:10.0f} samples/s   '
          f'ratio {base / ours:6.1f}x')
    print(f'  the same, with the exact d/da             : {n / grad:10.0f} samples/s   '
          f'ratio {base / grad:6.1f}x')

    spec = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=100)
    print('\none optimisation, paper-like case (N = 100, a1 = 1, no gravity)')
    rows = {}
    for method in ('global', 'slsqp', 'dfp'):
        case = Case(spec, Material(), SearchSettings(method=method))
        runs = []
        for _ in range(5 if method != 'dfp' else 3):
            t0 = time.perf_counter()
            result = case.solve()
            runs.append(time.perf_counter() - t0)
        rows[method] = (statistics.median(runs), result)
    base_t = rows['global'][0]
    for method, (t, r) in rows.items():
        print(f'  {method:6s}: {t * 1e3:8.1f} ms  ({t / base_t:5.2f}x global)  '
              f'{r.evaluations:4d} evaluations  U = {r.objective:.8g}')
    print(f'  default (global) goal <= 20 ms: {"met" if base_t <= 0.02 else "not met"}')


if __name__ == '__main__':
    main()
