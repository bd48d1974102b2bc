"""Benchmark of cost against path length (issue 21): time, peak memory and recording size
for N = 101, 1 001, 10 001 and 100 000 samples of the default case (global search).

1. in-process: ``dimopt optimize --samples N --json`` as a process of its own; its wall
   time and peak RSS (the child's own rusage, from wait4); start-up included (N = 101 is
   mostly start-up; the table also gives the time above it);
2. through the graph (one loop per N: a trajectory node at N samples, one dynamics node,
   the optimiser recording to a temporary folder): the same run as an Optimize goal, not
   recorded, recorded without the joint-state streams (record_joint_states:=off) and
   with the default (all), in turn: wall time (goal to result; and to the finished file,
   the action's result), the recording's bytes per evaluation, the same optimum as in
   process; and the peak RSS (VmHWM) of each node process and of the recorder process,
   read before the loop is stopped.
Goals: time linear in N (a growth factor <= 10 per tenfold N: in-process; through the
graph not recorded, to the result; recorded, to the action's result, which comes with the
finished file: the recorder process builds the streams, at most joint_states_max_rows
whatever N, while the run goes on, and on 2 cores it shares a core with a run long
enough to overlap it, so the time to the result takes in part of that fixed work), memory
flat past the chunk size (memory_mb = 256 MB of working arrays), peak RSS of the
in-process run at N = 100 000 <= 1 GB, recording <= 0.4 MB per evaluation at N = 10 001.
N = 100 000 through the graph takes about half a minute (``--quick`` leaves it out).
Uses its own ROS_DOMAIN_ID (79 unless set) and discovery on this machine.
Run: make bench (or .venv/bin/python bench/bench_scaling.py [--quick] [--no-graph]).
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import common  # noqa: E402

common.ros_env('79')

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from common import median  # noqa: E402
from dimopt_ros.core.memory import tune_allocator  # noqa: E402
from dimopt_ros.recording.reader import is_finished  # noqa: E402

SIZES = (101, 1001, 10001, 100000)
CASE = dict(start=[1.5, 0.0, 1.0], goal=[1.5, 1.0, 1.0], duration=1.0)
RUNS = itertools.count(1)
WAYS = {'not recorded': dict(record=False),
        'recorded, streams off': dict(record=True, record_joint_states='off'),
        'recorded, default (all)': dict(record=True, record_joint_states='all')}
ALL = 'recorded, default (all)'
MAX_MB_PER_EVALUATION = 0.4     # at N = 10 001
MAX_RSS_MB = 1000.0             # in-process at N = 100 000


def repeats(n: int) -> int:
    """Runs of each kind at ``n`` samples (medians of these: one run at 100 000 was seen
    40 % off another)."""
    return 3


def dimopt_optimize(n: int) -> dict:
    """One ``dimopt optimize`` process at ``n`` samples: its JSON, wall time [s] and
    peak RSS [MB] (the child's own, from wait4)."""
    args = [os.path.join(sys.prefix, 'bin', 'dimopt'), 'optimize', '--start',
            *map(str, CASE['start']), '--goal', *map(str, CASE['goal']), '--duration',
            str(CASE['duration']), '--samples', str(n), '--json']
    with tempfile.TemporaryFile() as out:
        t0 = time.perf_counter()
        p = subprocess.Popen(args, stdout=out, stderr=subprocess.PIPE,
                             stdin=subprocess.DEVNULL)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode:
            raise RuntimeError(f'dimopt optimize --samples {n} exited {p.returncode}: '
                               f'{p.stderr.read().decode(errors="replace")[-500:]}')
        p.stderr.close()
        out.seek(0)
        result = json.loads(out.read())
    return dict(result=result, wall=wall, rss_mb=usage.ru_maxrss / 1024)


def in_process(sizes) -> dict:
    print('1. in-process: dimopt optimize --samples N (a process each; wall time with '
          'start-up, peak RSS)')
    rows = {}
    for n in sizes:
        runs = [dimopt_optimize(n) for _ in range(repeats(n))]
        r = runs[-1]['result']
        rows[n] = dict(wall=median([x['wall'] for x in runs]),
                       rss=max(x['rss_mb'] for x in runs), result=r)
        print(f'   N = {n:6d}: {rows[n]["wall"]:6.2f} s, peak RSS {rows[n]["rss"]:6.0f} MB, '
              f'{r["evaluations"]} evaluations, {r["rounds"]} rounds, '
              f'U = {r["objective"]:.10g} (runs: {len(runs)})', flush=True)
    return rows


def through_graph(sizes, local: dict) -> dict:
    print('\n2. through the graph (a loop per N; goal to result; runs in turn)')
    tmp = Path(tempfile.mkdtemp(prefix='dimopt-bench-scaling-'))
    ros = common.Ros()
    rows = {}
    try:
        for n in sizes:
            t0 = time.perf_counter()
            loop = common.Loop(ros, f'n{n}', tmp / 'log', dict(CASE, samples=n),
                               dict(record=True, bag_dir=str(tmp / 'bags')))
            try:
                loop.warm(1 if n > 1001 else 2, 'warm')
                got = common.in_turn(repeats(n), WAYS, lambda way, i: run(loop, way, n))
                rss = loop.peak_rss()
            finally:
                loop.stop()
            row = rows[n] = {'rss': rss, 'seconds': time.perf_counter() - t0}
            for way, runs in got.items():
                row[way] = dict(to_result=median([r[0].to_result for r in runs]),
                                to_done=median([r[0].to_done for r in runs]),
                                bytes=median([r[1] / r[0].result['evaluations']
                                              for r in runs]),
                                result=runs[-1][0].result)
            out = row['recorded, default (all)']['result']
            gap = abs(out['objective'] / local[n]['result']['objective'] - 1) \
                if n in local else math.nan
            print(f'   N = {n:6d} ({row["seconds"]:.0f} s with the loop\'s start): '
                  f'{out["evaluations"]} evaluations, {out["rounds"]} rounds, U = '
                  f'{out["objective"]:.10g} (in-process: relative difference {gap:.1e})')
            for way in WAYS:
                w = row[way]
                print(f'      {way:24s}: {w["to_result"]:7.3f} s to the result, '
                      f'{w["to_done"]:7.3f} s to the finished file'
                      + (f', {w["bytes"] / 1e6:7.3f} MB per evaluation' if w['bytes'] else ''))
            print('      peak RSS ' + ', '.join(f'{k} {v:.0f} MB' for k, v in rss.items()),
                  flush=True)
    finally:
        ros.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return rows


def run(loop: common.Loop, way: str, n: int):
    loop.set('optimizer_node', **WAYS[way])
    r = loop.run(f'n{n}-{next(RUNS)}')
    size = 0
    path = r.result['recording']
    if path:
        if not is_finished(path):
            raise RuntimeError(f'{path}: not finished at the action result')
        size = os.path.getsize(path)
        os.unlink(path)
    return r, size


def growth(values: dict) -> str:
    """``x`` factors from each N to the next."""
    ns = sorted(values)
    return ', '.join(f'{values[b] / values[a]:5.2f}x' for a, b in zip(ns, ns[1:])
                     if values[a] > 0)


def table(local: dict, graph: dict) -> list:
    print('\nsummary (times in s, memory in MB; peak RSS of the dynamics node, the '
          'optimiser and its recorder\nprocess)')
    print('         | in-process     | graph: to the result      to file | MB per eval. | '
          'peak RSS')
    print('       N |    wall    RSS | not rec.    off    all      all |    off    all | '
          ' dyn  opt  rec')
    goals = []
    for n in sorted(set(local) | set(graph)):
        lo = local.get(n)
        g = graph.get(n)
        cells = f'{n:8d} | '
        cells += f'{lo["wall"]:7.2f} {lo["rss"]:6.0f} | ' if lo else f'{"":14s} | '
        if g:
            rss = g['rss']
            dyn = max(v for k, v in rss.items() if k.startswith('dynamics'))
            opt = rss.get('optimizer_node', math.nan)
            rec = max([v for k, v in rss.items() if k.startswith('optimizer_node/')] or
                      [math.nan])
            cells += (f'{g["not recorded"]["to_result"]:8.2f} '
                      f'{g["recorded, streams off"]["to_result"]:6.2f} '
                      f'{g["recorded, default (all)"]["to_result"]:6.2f} '
                      f'{g["recorded, default (all)"]["to_done"]:8.2f} | '
                      f'{g["recorded, streams off"]["bytes"] / 1e6:6.3f} '
                      f'{g["recorded, default (all)"]["bytes"] / 1e6:6.3f} | '
                      f'{dyn:4.0f} {opt:4.0f} {rec:4.0f}')
        print(cells)
    print('growth from each N to the next (10x the samples):')
    if local:
        print(f'   in-process wall  {growth({n: r["wall"] for n, r in local.items()})}')
        above = {n: r['wall'] - local[min(local)]['wall'] for n, r in local.items()
                 if n > min(local)}
        if len(above) > 1:
            print(f'   ... above N = {min(local)} {growth(above)}')
        print(f'   in-process RSS   {growth({n: r["rss"] for n, r in local.items()})}')
    if graph:
        for way in WAYS:
            print(f'   graph, {way:24s} {growth({n: g[way]["to_result"] for n, g in graph.items()})}')  # noqa: E501
        print(f'   ... to the finished file (all) '
              f'{growth({n: g[ALL]["to_done"] for n, g in graph.items()})}')
        for way in list(WAYS)[1:]:
            print(f'   bytes/eval, {way:19s} {growth({n: g[way]["bytes"] for n, g in graph.items()})}')  # noqa: E501
        dyn = {n: max(v for k, v in g['rss'].items() if k.startswith('dynamics'))
               for n, g in graph.items()}
        print(f'   dynamics node RSS {growth(dyn)}')
        opt = {n: g['rss']['optimizer_node'] for n, g in graph.items()}
        print(f'   optimiser RSS     {growth(opt)}')
    if 100000 in local:
        rss = local[100000]['rss']
        goals.append(('in-process peak RSS at N = 100 000', f'<= {MAX_RSS_MB:.0f} MB',
                      f'{rss:.0f} MB', rss <= MAX_RSS_MB))
    if 10001 in graph:
        mb = graph[10001]['recorded, default (all)']['bytes'] / 1e6
        goals.append(('recording per evaluation at N = 10 001 (default)',
                      f'<= {MAX_MB_PER_EVALUATION} MB', f'{mb:.3f} MB',
                      mb <= MAX_MB_PER_EVALUATION))
    # through the graph: the run not recorded (to its result), and the whole job of a
    # recorded one (to the action's result, which waits for the finished file): the
    # recorder builds the streams (at most joint_states_max_rows, whatever N) while the
    # run goes on, and on 2 cores a run long enough to overlap them shares a core with
    # it, so its time to the result takes in part of that fixed work (at N = 10 001, not
    # at 1 001, where the file is finished after the result)
    for what, values in (('in-process time', {n: r['wall'] for n, r in local.items()}),
                         ('graph time (not recorded, to the result)',
                          {n: g['not recorded']['to_result'] for n, g in graph.items()}),
                         ('graph time (recorded, default, to the finished file)',
                          {n: g[ALL]['to_done'] for n, g in graph.items()})):
        ns = sorted(values)
        if len(ns) > 1:
            worst = max(values[b] / values[a] for a, b in zip(ns, ns[1:]))
            goals.append((f'{what}: growth per 10x N', '<= 10x', f'{worst:.2f}x',
                          worst <= 10.0))
    return goals


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true',
                    help='N = 100 000 in-process only (not through the graph)')
    ap.add_argument('--no-graph', action='store_true', help='in-process only')
    a = ap.parse_args()
    tune_allocator()
    t0 = time.perf_counter()
    print(f'bench_scaling: {common.load()} at the start')
    local = in_process(SIZES)
    graph = {} if a.no_graph else through_graph(SIZES[:-1] if a.quick else SIZES, local)
    goals = table(local, graph)
    print('\ngoals:')
    for what, target, measured, met in goals:
        print(f'   {what:56s} {target:10s} {measured:10s} {"met" if met else "NOT MET"}')
    print(f'({time.perf_counter() - t0:.0f} s; {common.load()} at the end)')


if __name__ == '__main__':
    main()
