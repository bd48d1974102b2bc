"""Running a family of cases: in parallel over local cores, resumable, with progress.

Every finished case is appended (one JSON line, written whole and flushed) to
``<out>/results.jsonl``; a sweep started again with the same ``out`` skips the cases
already there, so an interrupted sweep (Ctrl-C, a kill) resumes where it stopped: a line
cut short by the interruption is cut off before appending, any other line that is not a
result row is an error naming it, and so is a row of a case with other settings (the
folder holds another study). Worker processes end with the sweep. At the end
``results.csv`` and ``results.json`` hold every case.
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
from ..core.memory import tune_allocator_unless_disabled
from ..graph import die_with_parent
from .presets import StudyCase

MAX_JOBS = 64

FIELDS = ('a1', 'a2', 'a3', 'ratio', 'objective', 'evaluations', 'stretch', 'far_distance',
          'near_distance', 'converged', 'peak_torque', 'torque_margin', 'error')


def result_row(sc: StudyCase, r: dict, run_id: str = '') -> dict:
    """A case's row from a result's JSON (``dimopt optimize``'s, or a run's through the
    graph: then also its run id and the evaluations per node)."""
    row = {'case_id': sc.case_id, **sc.labels, 'settings': sc.case.to_dict()}
    if run_id:
        row['run_id'] = run_id
    if not r.get('success', True):
        row['error'] = r.get('message', 'failed')
        return row
    links = r['links']
    row.update(a1=links[0], a2=links[1], a3=links[2], ratio=r['ratio'],
               objective=r['objective'], evaluations=r['evaluations'],
               converged=r['converged'], far_distance=r['far_distance'],
               near_distance=r['near_distance'],
               stretch=(links[1] + links[2]) / r['far_distance'], error='')
    peaks = [p['peak_torque'] for p in r.get('paths') or [] if p.get('peak_torque')]
    if peaks:                  # [N m] per joint, the largest over the paths
        row['peak_torque'] = [max(p[i] for p in peaks) for i in range(3)]
    if r.get('torque_margin'):  # [N m] limit - peak per joint (None: no limit)
        row['torque_margin'] = list(r['torque_margin'])
    if 'evaluations_per_node' in r:
        row['evaluations_per_node'] = r['evaluations_per_node']
    return row


def solve_case(sc: StudyCase) -> dict:
    """One case's row: its labels and its optimum (or the error that stopped it)."""
    try:
        r = sc.case.solve()
    except DimoptError as e:
        return {'case_id': sc.case_id, **sc.labels, 'settings': sc.case.to_dict(),
                'error': str(e)}
    return result_row(sc, r.to_json(with_history=False))


def load_done(path: str) -> dict:
    """The rows of ``results.jsonl``; a last line without its newline (cut by an
    interruption) is cut off the file: that case runs again. Raises DimoptError naming a
    line that is not a row."""
    done: dict = {}
    if not os.path.exists(path):
        return done
    with open(path, 'rb') as f:
        data = f.read()
    whole = data.rfind(b'\n') + 1
    if whole < len(data):
        with open(path, 'r+b') as f:
            f.truncate(whole)
    for k, line in enumerate(data[:whole].splitlines(), start=1):
        try:
            row = json.loads(line.decode('utf-8'))
        except (ValueError, UnicodeDecodeError):
            row = None
        if not isinstance(row, dict) or not isinstance(row.get('case_id'), str):
            raise DimoptError(f'{path}:{k}: not a result row ({line[:60]!r}); move the '
                              'file away to start the sweep afresh')
        done[row['case_id']] = row
    return done


def check_same_cases(cases: list[StudyCase], done: dict, log: str) -> None:
    """Raise DimoptError if a row of ``done`` has a case's id but other settings (the
    folder holds another study's results: resuming would mix them)."""
    for c in cases:
        row = done.get(c.case_id)
        if row is None:
            continue
        mine = json.loads(json.dumps(c.case.to_dict()))
        if row.get('settings') != mine:
            theirs = row.get('settings') if isinstance(row.get('settings'), dict) else {}
            keys = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            raise DimoptError(f'{log}: case {c.case_id} was solved with other settings '
                              f'({", ".join(keys)} differ): this folder holds another '
                              'study; give another --out (or move the file away)')


class Progress:
    """A bar with ETA on a terminal; plain lines otherwise."""

    def __init__(self, total: int, stream=None) -> None:
        stream = stream if stream is not None else sys.stderr    # the current one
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


def _worker_start() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # workers: the parent decides
    tune_allocator_unless_disabled()               # (a worker may be spawned, not forked)
    die_with_parent()                             # and they end with it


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
              graph_nodes: int = 0, namespace: Optional[str] = None) -> list[dict]:
    """Solve every case not yet in ``out``; return all rows in case order. With
    ``graph_nodes`` > 0 the cases go through a ROS graph with that many dynamics nodes
    (in ``namespace``, a fresh one by default)."""
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, 'results.jsonl')
    if not 0 <= jobs <= MAX_JOBS:
        raise DimoptError(f'jobs={jobs}: must be 0 (one per core) to {MAX_JOBS}')
    done = load_done(log)
    check_same_cases(cases, done, log)
    todo = [c for c in cases if c.case_id not in done]
    jobs = min(jobs or os.cpu_count() or 1, max(1, len(todo)))
    count = len(cases) - len(todo)
    with open(log, 'a', encoding='utf-8') as f, _Interrupt() as interrupt:
        def keep(row):
            nonlocal count
            f.write(json.dumps(row) + '\n')      # one write of the whole line
            f.flush()
            done[row['case_id']] = row
            count += 1
            if progress:
                progress(count, row['case_id'])
            interrupt.check()
        if graph_nodes:
            from .graph_sweep import graph_rows
            graph_rows(cases, out, graph_nodes, keep, done, namespace=namespace)
        elif jobs == 1:
            for c in todo:
                keep(solve_case(c))
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=_worker_start) as pool:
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
