"""Benchmark of the numerical core; prints ratios against a baseline run in this process.

1. samples/s of the vectorised inverse kinematics + Newton-Euler vs the same IK and a
   Python loop over pinocchio.rnea, on one arm and path (N = 1000); goal >= 10x.
2. wall time of one default (global) optimisation on a paper-like case (N = 100; goal
   <= 20 ms) and the evaluation counts and times of dfp, slsqp and global.
Run: make bench (or .venv/bin/python bench/bench_core.py).
"""
from __future__ import annotations

import statistics
import time

from dimopt_ros.core.case import Case
from dimopt_ros.core.evaluate import Material, evaluate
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
    ours = best_time(lambda: evaluate(path, links, mat), 20)
    grad = best_time(lambda: evaluate(path, links, mat, gradient=True), 10)
    base = best_time(lambda: evaluate(path, links, mat, backend='pinocchio'), 5)
    n = path.samples
    print(f'torques, N = {n} samples (IK + inverse dynamics, best of several runs)')
    print(f'  pinocchio.rnea loop (baseline): {n / base:12.0f} samples/s')
    print(f'  vectorised Newton-Euler       : {n / ours:12.0f} samples/s   '
          f'ratio {base / ours:6.1f}x (goal >= 10x)')
    print(f'  vectorised, with exact d/da   : {n / grad:12.0f} samples/s   '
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
