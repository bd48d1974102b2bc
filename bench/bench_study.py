"""Benchmark of the paper study (dimopt sweep --preset paper); prints ratios against the
serial run in this process.

Wall time of the whole study (the figures' direction fans and the tables, 195 cases) run
serially and on all local cores (goal: under 10 s in-process on this machine's 2 cores).
Then the reduced figures study (5 cases) through the ROS graph with 1 and 2 dynamics
nodes, against the same cases in-process.
Run: make bench (or .venv/bin/python bench/bench_study.py).
"""
from __future__ import annotations

import os

os.environ.setdefault('ROS_DOMAIN_ID', '78')

import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from dimopt_ros.study.presets import paper, paper_figures  # noqa: E402
from dimopt_ros.study.sweep import run_sweep  # noqa: E402


def timed(cases, jobs: int = 1, graph_nodes: int = 0) -> float:
    out = tempfile.mkdtemp(prefix='dimopt-study-')
    try:
        t0 = time.perf_counter()
        rows = run_sweep(cases, out, jobs=jobs, graph_nodes=graph_nodes)
        assert len(rows) == len(cases) and not any(r.get('error') for r in rows)
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(out)


def main() -> None:
    cores = os.cpu_count() or 1
    n = len(paper())
    serial = timed(paper(), 1)
    parallel = timed(paper(), cores)
    print(f'paper study ({n} cases, N = 101, global search)')
    print(f'  serial (1 process)     : {serial:6.2f} s (baseline)')
    print(f'  parallel ({cores} processes): {parallel:6.2f} s  speed-up {serial / parallel:4.2f}x'
          f'  goal < 10 s: {"met" if parallel < 10 else "not met"}')
    small = paper_figures(reduced=True)
    local = timed(small, 1)
    one, two = timed(small, graph_nodes=1), timed(small, graph_nodes=2)
    print(f'reduced figures study ({len(small)} cases, N = 51) through the ROS graph '
          f'(including start-up of the nodes)')
    print(f'  in-process, 1 process  : {local:6.2f} s (baseline)')
    print(f'  graph, 1 dynamics node : {one:6.2f} s  ({one / local:5.1f}x)')
    print(f'  graph, 2 dynamics nodes: {two:6.2f} s  ({two / local:5.1f}x; '
          f'{one / two:4.2f}x faster than 1 node)')


if __name__ == '__main__':
    main()
