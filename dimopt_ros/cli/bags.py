"""``dimopt inspect``, ``dimopt runs`` and ``dimopt recover``: recorded runs (MCAP), no ROS
graph needed."""
from __future__ import annotations

import json

from ..core.objective import OBJECTIVES


def cmd_inspect(a) -> int:
    from ..recording.inspect import rescore, summary
    from ..recording.reader import read_bag
    bag = read_bag(a.file)
    out = summary(bag)
    if a.objective:
        out['rescored'] = rescore(bag, a.objective)
    if a.json:
        print(json.dumps(out))
        return 0
    print(f'{out["file"]}: run {out["run_id"]} {out["outcome"]}'
          + (f' ({out["message"]})' if out['message'] else ''))
    for k, p in enumerate(out.get('task') or []):
        print(f'  path {k + 1} {p.get("path_id", "")}: {p.get("start")} -> {p.get("goal")}, '
              f'{p.get("duration", 0):.6g} s, {p.get("rows")} rows, weight '
              f'{p.get("weight", 1):g}')
    print(f'{out["candidates"]} candidates, {out["profiles"]} torque profiles, '
          f'{out["infeasible"]} infeasible; messages per topic: {out["messages"]}')
    if out.get('links'):
        print(f'best a1 a2 a3 = {" ".join(f"{v:.6f}" for v in out["links"])} m, '
              f'{out["objective_name"]} = {out["objective"]:.8g}')
    for h in out['history'][-5:]:
        print(f'  round {h["iteration"]}: {h["evaluations"]} evaluations, best '
              f'{h["best_objective"]:.8g} ({h["state"]})')
    if a.objective:
        r = out['rescored']
        if r['best']:
            print(f're-scored with {a.objective}: best of {r["designs"]} designs is '
                  f'{r["best"]["links"]} with {r["best"]["value"]:.8g}')
    return 0


def cmd_runs(a) -> int:
    from ..recording.inspect import list_runs
    rows = list_runs(a.folder)
    if a.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        links = ' '.join(f'{v:.4f}' for v in r['links']) if r['links'] else '-'
        obj = f'{r["objective"]:.6g}' if r['objective'] is not None else '-'
        task = r.get('task_text') or ''
        print(f'{r["outcome"]:12s} {r["run_id"] or "-":32s} a = {links:22s} U = {obj:12s} '
              f'{task:30s} {r["file"]}')
    return 0


def cmd_recover(a) -> int:
    from ..recording.recover import recover
    kept = recover(a.file, a.out, force=a.force)
    dropped = kept['dropped_chunks']
    print(f'{a.out}: recovered {kept["messages"]} messages and {kept["metadata"]} metadata '
          f'records from {a.file} (stopped at: {kept["stopped_at"]})'
          + (f'; left out {len(dropped)} corrupt chunk(s): {", ".join(dropped)}'
             if dropped else ''))
    return 0


def add_parsers(sub) -> None:
    i = sub.add_parser('inspect', help='summary of a recorded run (MCAP); re-score it')
    i.add_argument('file')
    i.add_argument('--objective', choices=OBJECTIVES,
                   help='re-score every recorded torque profile with this objective')
    i.add_argument('--json', action='store_true')
    i.set_defaults(func=cmd_inspect)
    r = sub.add_parser('runs', help='list the recorded runs in a folder')
    r.add_argument('folder', nargs='?', default='bags')
    r.add_argument('--json', action='store_true')
    r.set_defaults(func=cmd_runs)
    c = sub.add_parser('recover', help='rewrite a cut-short or damaged recording as a '
                       'finished file')
    c.add_argument('file')
    c.add_argument('out')
    c.add_argument('--force', action='store_true', help='replace OUT if it exists')
    c.set_defaults(func=cmd_recover)
