"""Benchmark of the paper study (dimopt sweep --preset paper); prints ratios against the
baseline run in this process.

Wall time of the whole study (the figures' direction fans and the tables, 195 cases,
solved with ``Case.solve()``): the former global search (reimplemented in
bench_search.py) serially as the baseline, the default search serially, and the default
search through ``run_sweep`` serially and on all local cores (goal: <= 3 s on 2 cores).
Then the reduced figures study (5 cases) through the ROS graph with 1 and 2 dynamics
nodes, against the same cases in-process: the whole sweep, the start-up with its first
case, and the time per case after it.
Run: make bench (or .venv/bin/python bench/bench_study.py [--no-graph]).
"""
from __future__ import annotations

import os

os.environ.setdefault('ROS_DOMAIN_ID', '78')

import argparse  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from bench_search import former_global  # noqa: E402
from dimopt_ros.study.presets import paper, paper_figures  # noqa: E402
from dimopt_ros.study.sweep import run_sweep  # noqa: E402


def timed(cases, jobs: int = 1, graph_nodes: int = 0, steps: bool = False):
    """Seconds of ``run_sweep`` over the cases (into a fresh folder); with ``steps`` also
    the seconds until the first case was done (the graph's start-up and one case) and
    per case after it."""
    out = tempfile.mkdtemp(prefix='dimopt-study-')
    done = []
    try:
        t0 = time.perf_counter()
        rows = run_sweep(cases, out, jobs=jobs, graph_nodes=graph_nodes,
                         progress=lambda n, _label: done.append(time.perf_counter()))
        total = time.perf_counter() - t0
        assert len(rows) == len(cases) and not any(r.get('error') for r in rows)
        if not steps:
            return total
        return total, done[0] - t0, (done[-1] - done[0]) / max(len(done) - 1, 1)
    finally:
        shutil.rmtree(out)


def in_process(cases, former: bool = False) -> tuple[float, int, int]:
    """Seconds, evaluations and rounds of solving every case in this process."""
    t0 = time.perf_counter()
    evaluations = rounds = 0
    for sc in cases:
        if former:
            problem = sc.case.problem()
            former_global(problem)
        else:
            r = sc.case.solve()
            problem = r
        evaluations += problem.evaluations
        rounds += problem.rounds
    return time.perf_counter() - t0, evaluations, rounds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--no-graph', action='store_true', help='skip the ROS graph part')
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    cases = paper()
    n = len(cases)
    old, old_e, old_r = in_process(cases, former=True)
    new, new_e, new_r = in_process(cases)
    serial = timed(cases, 1)
    parallel = timed(cases, cores)
    print(f'paper study ({n} cases, N = 101)')
    print(f'  former global, serial, in-process : {old:6.2f} s (baseline)  '
          f'{old_e / n:5.0f} evaluations, {old_r / n:4.1f} rounds a case')
    print(f'  global, serial, in-process        : {new:6.2f} s  ({old / new:4.1f}x faster)  '
          f'{new_e / n:5.0f} evaluations, {new_r / n:4.1f} rounds a case')
    print(f'  global, run_sweep, 1 process      : {serial:6.2f} s  ({old / serial:4.1f}x)')
    print(f'  global, run_sweep, {cores} processes    : {parallel:6.2f} s  '
          f'({old / parallel:4.1f}x; {serial / parallel:4.2f}x the serial sweep)  goal <= 3 s'
          f' on 2 cores: {"met" if parallel <= 3 else "not met"}')
    if a.no_graph:
        return
    small = paper_figures(reduced=True)
    try:
        local = timed(small, 1, steps=True)
        one = timed(small, graph_nodes=1, steps=True)
        two = timed(small, graph_nodes=2, steps=True)
    except Exception as e:      # noqa: BLE001 - the graph part is optional here
        print(f'reduced figures study through the ROS graph: failed ({e})')
        return
    print(f'reduced figures study ({len(small)} cases, N = 51) through the ROS graph: the '
          f'whole sweep (start-up and stop of the nodes included), the first case (with '
          f'the start-up) and each case after it')
    print(f'  in-process, 1 process  : {local[0]:6.2f} s (baseline)  first {local[1]:5.2f} s,'
          f' then {1e3 * local[2]:6.1f} ms a case')
    for name, (total, first, each) in (('graph, 1 dynamics node ', one),
                                       ('graph, 2 dynamics nodes', two)):
        print(f'  {name}: {total:6.2f} s  ({total / local[0]:5.1f}x)  first {first:5.2f} s, '
              f'then {1e3 * each:6.1f} ms a case ({each / local[2]:4.1f}x in-process)')
    print(f'  2 nodes against 1: {one[2] / two[2]:4.2f}x faster a case (small cases: '
          f'the rounds, not the evaluations, take the time)')


if __name__ == '__main__':
    main()
