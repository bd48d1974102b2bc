"""Running a family of cases: in parallel over local cores, resumable, with progress.

Every finished case is appended (one JSON line, flushed) to ``<out>/results.jsonl``; a
sweep started again with the same ``out`` skips the cases already there, so an
interrupted sweep (Ctrl-C) resumes where it stopped. At the end ``results.csv`` and
``results.json`` hold every case.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Optional

from ..core.errors import DimoptError
from .presets import StudyCase

FIELDS = ('a1', 'a2', 'a3', 'ratio', 'objective', 'evaluations', 'stretch', 'far_distance',
          'near_distance', 'converged', 'error')


def solve_case(sc: StudyCase) -> dict:
    """One case's row: its labels and its optimum (or the error that stopped it)."""
    row = {'case_id': sc.case_id, **sc.labels, 'settings': sc.case.to_dict()}
    try:
        r = sc.case.solve()
    except DimoptError as e:
        row['error'] = str(e)
        return row
    row.update(a1=r.links[0], a2=r.links[1], a3=r.links[2], ratio=r.ratio,
               objective=r.objective, evaluations=r.evaluations, converged=r.converged,
               far_distance=r.far_distance, near_distance=r.near_distance,
               stretch=(r.links[1] + r.links[2]) / r.far_distance, error='')
    return row


def load_done(path: str) -> dict:
    done = {}
    if os.path.exists(path):
        with open(path, encoding='utf-8') as f:
            for line in f:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue      # a line cut by the interruption: that case runs again
                done[row['case_id']] = row
    return done


class Progress:
    """A bar with ETA on a terminal; plain lines otherwise."""

    def __init__(self, total: int, stream=sys.stderr) -> None:
        self.total, self.stream, self.start = total, stream, time.monotonic()
        self.tty = stream.isatty()

    def update(self, done: int, label: str) -> None:
        elapsed = time.monotonic() - self.start
        eta = elapsed / max(done, 1) * (self.total - done)
        if self.tty:
            width = 30
            fill = int(width * done / max(self.total, 1))
            self.stream.write(f'\r[{"#" * fill}{"." * (width - fill)}] {done}/{self.total} '
                              f'ETA {eta:5.0f} s  {label[:30]:30s}')
            if done == self.total:
                self.stream.write('\n')
        else:
            self.stream.write(f'sweep: {done}/{self.total} done ({label}), '
                              f'{elapsed:.1f} s elapsed, ETA {eta:.1f} s\n')
        self.stream.flush()


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # workers: the parent decides


class _Interrupt:
    """SIGINT sets a flag that the sweep checks between cases (a KeyboardInterrupt raised
    inside scipy's callbacks could be swallowed there)."""

    def __enter__(self) -> '_Interrupt':
        self.hit = False
        self._old = signal.signal(signal.SIGINT, self._set)
        return self

    def _set(self, *_args) -> None:
        self.hit = True

    def check(self) -> None:
        if self.hit:
            raise KeyboardInterrupt

    def __exit__(self, *exc) -> None:
        signal.signal(signal.SIGINT, self._old)


def run_sweep(cases: list[StudyCase], out: str, jobs: int = 0,
              progress: Optional[Callable[[int, str], None]] = None,
              graph_nodes: int = 0) -> list[dict]:
    """Solve every case not yet in ``out``; return all rows in case order. With
    ``graph_nodes`` > 0 the cases go through a ROS graph with that many dynamics nodes."""
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, 'results.jsonl')
    done = load_done(log)
    todo = [c for c in cases if c.case_id not in done]
    jobs = jobs or os.cpu_count() or 1
    count = len(cases) - len(todo)
    with open(log, 'a', encoding='utf-8') as f, _Interrupt() as interrupt:
        def keep(row):
            nonlocal count
            f.write(json.dumps(row) + '\n')
            f.flush()
            done[row['case_id']] = row
            count += 1
            if progress:
                progress(count, row['case_id'])
            interrupt.check()
        if graph_nodes:
            from .graph_sweep import graph_rows
            graph_rows(cases, out, graph_nodes, keep, done)
        elif jobs == 1:
            for c in todo:
                keep(solve_case(c))
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=_ignore_sigint) as pool:
                futures = [pool.submit(solve_case, c) for c in todo]
                try:
                    for fut in as_completed(futures):
                        keep(fut.result())
                except KeyboardInterrupt:
                    for fut in futures:
                        fut.cancel()
                    raise
    rows = [done[c.case_id] for c in cases]
    write_tables(rows, out)
    return rows


def write_tables(rows: list[dict], out: str) -> None:
    with open(os.path.join(out, 'results.json'), 'w', encoding='utf-8') as f:
        json.dump(rows, f, indent=1)
    labels = sorted({k for r in rows for k in r} - set(FIELDS) - {'settings', 'case_id'})
    with open(os.path.join(out, 'results.csv'), 'w', newline='', encoding='utf-8') as f:
        w = csv.DictWriter(f, ['case_id', *labels, *FIELDS], extrasaction='ignore')
        w.writeheader()
        for r in rows:
            w.writerow(r)
