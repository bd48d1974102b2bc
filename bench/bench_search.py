"""Benchmark of the search; prints counts and ratios against baselines run in this process.

1. Evaluations and rounds to reach 1e-3 and 1e-6 (relative, in U) of the reference
   optimum, on the paper's cases and on a varied set of cases not tuned for (random
   start points, heights, directions, lengths, durations, profiles, with and without
   gravity): the default ``global`` search, today's former method (a 14 x 14 grid of
   the feasible region + 16 random designs, then SLSQP from the 3 best grid basins in
   lockstep; reimplemented here on the same problem), the global search with
   finite-difference gradients (an evaluator without jacobians), and Optuna's TPE sampler
   on the same objective (if optuna is installed). The reference of a case: the best of
   a dense 80 x 81 grid of the feasible region (box coordinates) polished by SLSQP from
   its 8 best local minima, and of every method's result. Goals: global <= 60
   evaluations, finite differences <= 150, both within 1e-6 of the reference on every
   case.
2. Wall time of ``global`` on the default case (N = 100; goal <= 20 ms) against the former
   method, and of a three-path task with a payload and torque limits (goal <= 60 ms).
3. A budget: ``max_evaluations`` respected.
4. Time and peak RSS of one ``global`` optimisation (a fresh process each) against N =
   101, 1 001, 10 001, 100 000 samples (goal: peak RSS at 100 000 well under 1 GB; the
   in-process evaluation works in chunks of at most ``memory_mb`` = 256 MB).
Run: .venv/bin/python bench/bench_search.py [--all] (make bench).
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np

from dimopt_ros.core.case import Case
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.score import InProcessEvaluator
from dimopt_ros.core.search import Problem, SearchSettings, optimize, slsqp_together
from dimopt_ros.core.task import Task
from dimopt_ros.core.trajectory import PathSpec
from dimopt_ros.study.presets import paper
from dimopt_ros.study.reference import reference_optimum, varied_cases


class Trace:
    """Counts evaluations and rounds of a problem and the best value after each round."""

    def __init__(self) -> None:
        self.rows: list = []            # (evaluations, rounds, best U so far)

    def __call__(self, problem: Problem) -> None:
        best = problem.best()
        self.rows.append((problem.evaluations, problem.batches,
                          math.inf if best is None else best.objective))

    def reach(self, target: float) -> tuple:
        for e, r, b in self.rows:
            if b <= target:
                return e, r
        return None, None


def former_global(problem: Problem):
    """Today's former default: a 14 x 14 grid of the unit coordinates (denser near the
    stretch) + 16 seeded random designs in one round, then SLSQP from the 3 best grid
    basins (local minima of the grid) in lockstep."""
    G = 14
    u = (np.arange(G) + 0.5) / G
    S, T = np.meshgrid(u ** 2, 2.0 * u - 1.0, indexing='ij')
    rng = np.random.default_rng(problem.settings.seed)
    X = problem.from_unit(np.concatenate([S.ravel(), rng.random(16) ** 2]),
                          np.concatenate([T.ravel(), rng.uniform(-0.98, 0.98, 16)]))
    vals = problem.evaluate(X, False, 'grid').values
    grid = vals[:G * G].reshape(G, G)
    pad = np.pad(grid, 1, constant_values=np.inf)
    low = np.min([pad[1 + i:1 + i + G, 1 + j:1 + j + G] for i in (-1, 0, 1)
                  for j in (-1, 0, 1)], axis=0)
    keys = np.flatnonzero((np.isfinite(grid) & (grid <= low)).ravel())
    picks = [int(k) for k in keys[np.argsort(grid.ravel()[keys], kind='stable')][:3]]
    best = int(np.argmin(vals))
    if best not in picks:
        picks = [best] + picks[:2]
    out = slsqp_together(problem, X[picks])
    return min((f, x) for x, f, _ok, _msg in out)


def reference(case: Case, extra=()) -> float:
    """The brute-force optimum (study.reference: 80 x 81 grid, 8 polished minima) and of
    ``extra`` values."""
    return min([reference_optimum(case, levels=80, starts=8), *extra])


def run(case: Case, method: str, **settings):
    """(result objective, trace) of one search on ``case``."""
    trace = Trace()
    if method == 'former':
        problem = Problem(case.task, case.material, case.search, observer=trace)
        f, _x = former_global(problem)
        return f, trace
    if method == 'fd':
        problem = Problem(case.task, case.material, replace(case.search, **settings),
                          InProcessEvaluator(case.task.sampled(), case.material,
                                             gradients=False), observer=trace)
    else:
        problem = Problem(case.task, case.material, replace(case.search, **settings),
                          observer=trace)
    return optimize(problem).objective, trace


def tpe(case: Case, trials: int = 200):
    """Optuna TPE on the same objective, in the unit coordinates of the feasible region
    (every trial feasible); None if optuna is not installed."""
    try:
        import optuna
    except ImportError:
        return None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    trace = Trace()
    problem = Problem(case.task, case.material, case.search, observer=trace)

    def objective(trial):
        s = trial.suggest_float('s', 0.0, 1.0)
        t = trial.suggest_float('t', -1.0, 1.0)
        v = problem.evaluate(problem.from_unit(np.array([s * s]), np.array([t])), False,
                             'tpe').values[0]
        return float(v) if math.isfinite(v) else 1e30
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(objective, n_trials=trials)
    return study.best_value, trace


def counts(cases, label: str, with_tpe: bool) -> None:
    methods = ['global', 'former', 'fd']
    asked = with_tpe
    rows = {m: [] for m in methods + (['tpe'] if with_tpe else [])}
    worst = {m: 0.0 for m in rows}
    t0 = time.perf_counter()
    for case in cases:
        runs = {m: run(case, m) for m in methods}
        if with_tpe:
            out = tpe(case)
            if out is None:
                with_tpe = False
                rows.pop('tpe')
                worst.pop('tpe')
            else:
                runs['tpe'] = out
        ref = reference(case, [f for f, _ in runs.values()])
        for m, (f, trace) in runs.items():
            worst[m] = max(worst[m], f / ref - 1.0)
            rows[m].append((trace.rows[-1][0], trace.rows[-1][1],
                            *trace.reach(ref * (1 + 1e-3)), *trace.reach(ref * (1 + 1e-6))))
    print(f'\n{label}: {len(cases)} cases ({time.perf_counter() - t0:.0f} s with the '
          f'references)')
    print('  method             evaluations   rounds  | to 1e-3: evals rounds | to 1e-6: '
          'evals rounds | reached 1e-6 | worst rel. gap')
    names = {'global': 'global (default)', 'former': 'former global', 'fd': 'global, FD',
             'tpe': 'Optuna TPE (200)'}
    for m, r in rows.items():
        a = np.array([[np.nan if v is None else v for v in row] for row in r], dtype=float)
        ok = np.isfinite(a[:, 4]).sum()

        def cell(col, fmt='{:5.0f}'):
            v = a[:, col][np.isfinite(a[:, col])]
            return (fmt.format(v.mean()) + ' /' + fmt.format(v.max())) if v.size else \
                '    - /    -'
        print(f'  {names[m]:18s} {cell(0)} {cell(1, "{:3.0f}")} | {cell(2)} {cell(3, "{:3.0f}")}'
              f' | {cell(4)} {cell(5, "{:3.0f}")} | {ok:3d}/{len(r):3d}      | '
              f'{worst[m]:.2e}')
    print('  (mean / max over the cases; TPE is not converged: its evaluations are the '
          'trials)')
    if asked and 'tpe' not in rows:
        print('  Optuna TPE: not installed (pip install optuna into the venv to compare)')


def timings() -> None:
    spec = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=100)
    case = Case(spec)

    def best_of(fn, n=15):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return statistics.median(times), out
    t_new, r = best_of(case.solve)
    t_old, _ = best_of(lambda: former_global(case.problem()))
    print('\nwall time, in-process (median of 15)')
    print(f'  former global, default case (N = 100): {t_old * 1e3:7.1f} ms (baseline)')
    print(f'  global,        default case (N = 100): {t_new * 1e3:7.1f} ms ({t_new / t_old:4.2f}x)'
          f'  {r.evaluations} evaluations, {r.rounds} rounds; goal <= 20 ms: '
          f'{"met" if t_new <= 0.02 else "not met"}')
    task = three_path_task()
    mat = payload_material()
    tcase = Case(task, mat)
    t3, r3 = best_of(tcase.solve, 7)
    print(f'  global, 3 paths + payload + limits    : {t3 * 1e3:7.1f} ms ({t3 / t_old:4.2f}x)'
          f'  {r3.evaluations} evaluations, {r3.rounds} rounds; goal <= 60 ms: '
          f'{"met" if t3 <= 0.06 else "not met"}')
    print(f'    torque margin {np.round(r3.torque_margin, 3).tolist()} N m, '
          f'U = {r3.objective:.6g}')
    fd = Problem(case.task, case.material, case.search,
                 InProcessEvaluator(case.task.sampled(), gradients=False))
    t_fd = time.perf_counter()
    rf = optimize(fd)
    t_fd = time.perf_counter() - t_fd
    print(f'  global, no jacobians (FD), default    : {t_fd * 1e3:7.1f} ms  '
          f'{rf.evaluations} evaluations, {rf.rounds} rounds, U within '
          f'{abs(rf.objective / r.objective - 1):.1e} of the exact one')
    budget = replace(case, search=SearchSettings(max_evaluations=35)).solve()
    print(f'  budget of 35 evaluations: {budget.evaluations} used, converged '
          f'{budget.converged}: {budget.message}')


def payload_material() -> Material:
    try:
        return Material(gravity=9.81, payload_mass=0.5)
    except TypeError:                 # a kernel without the payload yet
        return Material(gravity=9.81)


def three_path_task() -> Task:
    """Three moves with weights; limits: joint 2 at 90 % of the unconstrained optimum's
    peak, joints 1 and 3 at 150 %."""
    specs = (PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=100),
             PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), peak_speed=1.5, samples=100),
             PathSpec((1.0, 0.2, 0.6), (1.5, 0, 1), duration=1.2, samples=100,
                      profile='trapezoidal', acceleration=4.0))
    free = Case(Task.from_paths(specs, (1.0, 2.0, 0.5)), payload_material()).solve()
    peak = np.max([p.peak_torque for p in free.paths], axis=0)
    limits = tuple(float(v) for v in peak * np.array([1.5, 0.9, 1.5]))
    return Task.from_paths(specs, (1.0, 2.0, 0.5), limits)


RSS_CHILD = """
import json, resource, sys, time
from dimopt_ros.core.case import Case
from dimopt_ros.core.trajectory import PathSpec
t0 = time.perf_counter()
r = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=int(sys.argv[1]))).solve()
print(json.dumps({'time': time.perf_counter() - t0, 'objective': r.objective,
                  'evaluations': r.evaluations,
                  'rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def memory() -> None:
    print('\none global optimisation per process, default case, against N (peak RSS of '
          'the whole process)')
    base = None
    for n in (101, 1001, 10001, 100000):
        out = subprocess.run([sys.executable, '-c', RSS_CHILD, str(n)], check=True,
                             capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        base = base or r
        print(f'  N = {n:6d}: {r["time"]:6.2f} s ({r["time"] / base["time"]:6.1f}x N = 101)  '
              f'peak RSS {r["rss_mb"]:5.0f} MB  {r["evaluations"]} evaluations  '
              f'U = {r["objective"]:.9g}')
    print(f'  goal: peak RSS at N = 100 000 well under 1 GB: '
          f'{"met" if r["rss_mb"] < 1000 else "not met"}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--all', action='store_true', help='every paper case and 3 varied sets')
    ap.add_argument('--no-tpe', action='store_true')
    a = ap.parse_args()
    timings()
    memory()
    cases = [c.case for c in paper()]
    if not a.all:
        cases = cases[::13]
    counts(cases, 'paper cases' + ('' if a.all else ' (every 13th)'), not a.no_tpe)
    n = 60 if a.all else 12
    counts(varied_cases(n, 7, 51), 'varied cases, N = 51 (seed 7)', False)
    counts(varied_cases(n, 99, 201, 0.05), 'varied cases, N = 201, margin 0.05 (seed 99)',
           False)
    if a.all:
        counts(varied_cases(n, 2024, 101), 'varied cases, N = 101 (seed 2024)', False)
    sys.stdout.flush()


if __name__ == '__main__':
    main()
