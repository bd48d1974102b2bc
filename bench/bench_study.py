"""Benchmark of the paper study (dimopt sweep --preset paper); prints ratios against the
serial run in this process.

Wall time of the whole study (the figures' direction fans and the tables, 195 cases) run
serially and on all local cores (goal: under 10 s in-process on this machine's 2 cores).
The study through the ROS graph with 1 vs 2 dynamics nodes is not implemented yet.
Run: make bench (or .venv/bin/python bench/bench_study.py).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

from dimopt_ros.study.presets import paper
from dimopt_ros.study.sweep import run_sweep


def timed(jobs: int) -> float:
    out = tempfile.mkdtemp(prefix='dimopt-study-')
    try:
        t0 = time.perf_counter()
        rows = run_sweep(paper(), out, jobs=jobs)
        assert len(rows) == len(paper())
        return time.perf_counter() - t0
    finally:
        shutil.rmtree(out)


def main() -> None:
    cores = os.cpu_count() or 1
    n = len(paper())
    serial = timed(1)
    parallel = timed(cores)
    print(f'paper study ({n} cases, N = 101, global search)')
    print(f'  serial (1 process)     : {serial:6.2f} s (baseline)')
    print(f'  parallel ({cores} processes): {parallel:6.2f} s  speed-up {serial / parallel:4.2f}x'
          f'  goal < 10 s: {"met" if parallel < 10 else "not met"}')
    print('  through the ROS graph, 1 vs 2 dynamics nodes: not implemented')


if __name__ == '__main__':
    main()
