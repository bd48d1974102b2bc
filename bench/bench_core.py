"""Benchmark of the numerical core; prints ratios against a baseline run in this process.

1. samples/s of the vectorised Newton-Euler vs a Python loop over pinocchio.rnea on the
   same arm and joint trajectory (N = 1000, with a payload); goal >= 10x. Also the whole
   evaluation (reach checks + IK + dynamics) both ways, without (goal >= 5x) and with the
   exact gradient (goal >= 2x); then the same in a fresh process with the C allocator's
   defaults (DIMOPT_MALLOC_TUNING=0, see dimopt_ros.core.memory.tune_allocator).
2. wall time of one default (global) optimisation on a paper-like case (N = 100; goal
   <= 20 ms) and the evaluation counts and times of dfp, slsqp and global.
3. ablation of the kernel's call size (CALL_BYTES: a call's working arrays at most 16 MB,
   within the memory bound) against one call of everything the bound allows (256 MB), in
   turn: a coarse round of 32 designs at N = 10 001 and 100 000 (values), one design with
   its gradient at N = 100 000; kept only if it buys >= 5 %.
Run: make bench (or .venv/bin/python bench/bench_core.py; --kernel for part 1 only).
"""
from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time

from dimopt_ros.core.case import Case
from dimopt_ros.core.dynamics import newton_euler
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.memory import ALLOCATOR_ENV, tune_allocator_unless_disabled
from dimopt_ros.core.kinematics import inverse_kinematics, path_geometry
from dimopt_ros.core.pinocchio_backend import rnea_torques
from dimopt_ros.core.search import SearchSettings
from dimopt_ros.core.trajectory import PathSpec, make_path

ALLOCATOR_TUNED = tune_allocator_unless_disabled()     # as the programs of dimopt_ros do


def best_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def kernel() -> None:
    links = [1.0, 1.0, 0.9]
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=999))
    mat = Material(gravity=9.81, payload_mass=0.5, payload_inertia=(1e-3, 2e-3, 2e-3))
    n = path.samples      # 999 instants and the knot at T/2 twice: 1000 rows
    # 1a. inverse dynamics alone, on the same joint trajectory (q, qd, qdd from the IK)
    a1, a2, a3 = links
    geo = path_geometry(path)
    motion = inverse_kinematics(geo, geo.z, geo.zd, geo.zdd, a1, a2, a3, mat.elbow)
    ev = evaluate(path, links, mat)
    arm = mat.arm(links)
    ne = best_time(lambda: newton_euler(motion, a1, a2, a3, mat.mass_per_length, mat.radius,
                                        mat.gravity, mat.payload_mass, mat.payload_inertia),
                   50)
    loop = best_time(lambda: rnea_torques(arm, ev.q[0], ev.qd[0], ev.qdd[0]), 10)
    print(f'inverse dynamics, N = {n} rows of one joint trajectory (best of several runs; '
          f'allocator tuned: {ALLOCATOR_TUNED})')
    print(f'  Python loop over pinocchio.rnea (baseline): {n / loop:10.0f} samples/s')
    print(f'  vectorised Newton-Euler                   : {n / ne:10.0f} samples/s   '
          f'ratio {loop / ne:6.1f}x (goal >= 10x)')
    # 1b. the whole evaluation: IK + dynamics + checks, both ways (the IK is the same
    # vectorised code in both, so this ratio is bounded by its share)
    ours = best_time(lambda: evaluate(path, links, mat), 50)
    grad = best_time(lambda: evaluate(path, links, mat, gradient=True), 50)
    base = best_time(lambda: evaluate(path, links, mat, backend='pinocchio'), 10)
    print('whole evaluation (reach checks, IK, dynamics), same arm and path')
    print(f'  IK + pinocchio.rnea loop (baseline)       : {n / base:10.0f} samples/s')
    print(f'  IK + vectorised Newton-Euler              : {n / ours:10.0f} samples/s   '
          f'ratio {base / ours:6.1f}x (goal >= 5x)')
    print(f'  the same, with the exact d/da             : {n / grad:10.0f} samples/s   '
          f'ratio {base / grad:6.1f}x (goal >= 2x)')


def main() -> None:
    kernel()
    if ALLOCATOR_TUNED:
        print(f'\nthe same with the C allocator\'s defaults ({ALLOCATOR_ENV}=0, fresh process):',
              flush=True)
        subprocess.run([sys.executable, __file__, '--kernel'], check=True,
                       env={**os.environ, ALLOCATOR_ENV: '0'})
    if '--kernel' in sys.argv:
        return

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
    call_size()


def call_size() -> None:
    import math

    import numpy as np

    from dimopt_ros.core.score import CALL_BYTES, score_path
    print(f'\nkernel calls of at most {CALL_BYTES / 1e6:.0f} MB of working arrays vs one call '
          'of all the 256 MB bound allows (medians of 3, in turn)')
    for n, designs, gradient in ((10001, 32, False), (100000, 32, False), (100000, 1, True)):
        path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=n))
        links = np.array([[1.0, 0.25 + 0.04 * k, 1.66 - 0.03 * k] for k in range(designs)])
        times: dict = {CALL_BYTES: [], math.inf: []}
        for _ in range(3):
            for call in times:
                t0 = time.perf_counter()
                score_path(path, links, gradient=gradient, call=call)
                times[call].append(time.perf_counter() - t0)
        small, whole = (statistics.median(times[c]) for c in (CALL_BYTES, math.inf))
        print(f'  N = {n:6d}, {designs:2d} design(s){", gradient" if gradient else ""}: '
              f'{small * 1e3:7.1f} ms vs {whole * 1e3:7.1f} ms: {(1 - small / whole) * 100:4.1f} '
              f'% less (keep if >= 5 %)')


if __name__ == '__main__':
    main()
