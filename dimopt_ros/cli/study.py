"""``dimopt sweep``, ``dimopt pareto``, ``dimopt plot`` and ``dimopt report``: design studies
and figures."""
from __future__ import annotations

import json
import os
import re
import sys

from ..core.errors import InvalidParameterError
from .args import add_path_args, add_setting_args, whole, writable_folder

MAX_JOBS = 64


def out_folder(flag: str, folder: str) -> str:
    """``folder`` usable as an output folder (made if missing); else an error naming the
    flag."""
    return writable_folder(flag, folder)


NAMESPACE = re.compile(r'(/[A-Za-z_][A-Za-z0-9_]*)+')


def _stem(path: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]', '_', os.path.splitext(os.path.basename(path))[0])


def _study(a) -> tuple:
    """``(cases, assumed, default out folder)`` of a preset or a task study."""
    if a.task:
        from ..core.evaluate import Material
        from ..core.task import load_task
        from ..study.tasks import parse_grid, task_assumptions, task_cases
        if a.preset is not None:
            raise InvalidParameterError('--preset', a.preset, 'a sweep takes --preset or '
                                        '--task, not both')
        if a.reduced:
            raise InvalidParameterError('--reduced', True, 'only with --preset')
        axes = parse_grid(a.grid)
        if not axes:
            raise InvalidParameterError('--grid', None, 'a task study needs at least one '
                                        '--grid KEY=V1,V2,...')
        loaded = load_task(a.task)
        material = Material(**loaded.material)
        cases = task_cases(loaded.task, material, axes)
        assumed = {'preset': 'task', 'task_file': a.task, 'reduced': False,
                   'assumptions': task_assumptions(a.task, loaded.task, material, axes),
                   'cases': len(cases)}
        return cases, assumed, os.path.join('studies', 'task-' + _stem(a.task))
    from ..study.presets import ASSUMPTIONS, PRESETS
    if a.grid:
        raise InvalidParameterError('--grid', a.grid[0], 'needs --task FILE.yaml')
    preset = a.preset or 'paper'
    cases = PRESETS[preset](reduced=a.reduced)
    assumed = {'preset': preset, 'reduced': a.reduced, 'assumptions': ASSUMPTIONS[preset],
               'cases': len(cases)}
    return cases, assumed, os.path.join('studies', preset + ('-reduced' if a.reduced else ''))


def _swept(assumed: dict) -> dict:
    """``{key: unit}`` of a task study's grid (empty for a preset)."""
    from ..study.tasks import unit_of
    return {k: unit_of(k) for k in (assumed.get('assumptions') or {}).get('grid', {})}


def _task_table(rows: list[dict], keys) -> str:
    head = ['case_id', *keys, 'a2 [m]', 'a3 [m]', 'a3/a2', 'objective', 'converged']
    lines = ['  '.join(head)]
    for r in rows:
        cells = [r['case_id'], *(f'{r.get(k):g}' for k in keys)]
        if r.get('error'):
            cells.append(f'no design: {r["error"]}')
        else:
            cells += [f'{r["a2"]:.6f}', f'{r["a3"]:.6f}', f'{r["ratio"]:.4f}',
                      f'{r["objective"]:.8g}', 'yes' if r['converged'] else 'NO']
        lines.append('  '.join(cells))
    return '\n'.join(lines)


def cmd_sweep(a) -> int:
    from ..study.sweep import Progress, check_same_cases, load_done, run_sweep
    from ..study.verdicts import format_verdicts, verdicts
    if not 0 <= a.jobs <= MAX_JOBS:
        raise InvalidParameterError('--jobs', a.jobs, f'must be 0 (one per core) to {MAX_JOBS}')
    if not 0 <= a.graph <= 16:
        raise InvalidParameterError('--graph', a.graph, 'must be 0 (in-process) to 16')
    if a.namespace is not None and (not a.graph or not NAMESPACE.fullmatch(a.namespace)):
        raise InvalidParameterError('--namespace', a.namespace, 'must be a ROS namespace '
                                    '(/name, letters, digits and _) and needs --graph N')
    cases, assumed, default_out = _study(a)
    task = assumed['preset'] == 'task'
    out = out_folder('--out', a.out or default_out)
    log = os.path.join(out, 'results.jsonl')
    check_same_cases(cases, load_done(log), log)    # before its assumptions are written
    with open(os.path.join(out, 'assumptions.json'), 'w', encoding='utf-8') as f:
        json.dump(assumed, f, indent=1)
    swept = _swept(assumed)
    if not a.json:
        if task:
            grid = assumed['assumptions']['grid']
            print(f'sweep of the task {a.task}: {len(cases)} cases into {out}; swept: '
                  + '; '.join(f'{k} [{swept[k]}] = {", ".join(f"{v:g}" for v in grid[k])}'
                              for k in grid))
        else:
            print(f'sweep {assumed["preset"]}: {len(cases)} cases into {out}; values the '
                  f'paper does not give, assumed here:')
            print(json.dumps(assumed['assumptions'], indent=1))
    bar = Progress(len(cases))
    try:
        rows = run_sweep(cases, out, a.jobs, bar.update, a.graph, a.namespace)
    except KeyboardInterrupt:
        print(f'dimopt: interrupted; run the same command again to resume ({out})',
              file=sys.stderr)
        return 130
    except RuntimeError as e:
        print(f'dimopt: error: {" ".join(str(e).split())}', file=sys.stderr)
        return 1
    failed = [r for r in rows if r.get('error')]
    if task:
        from ..study.figures import task_figure
        figure = task_figure(rows, os.path.join(out, 'figures'), swept) \
            if len(failed) < len(rows) else None
        if a.json:
            keep = ('case_id', *swept, 'a1', 'a2', 'a3', 'ratio', 'objective', 'converged',
                    'evaluations', 'peak_torque', 'torque_margin', 'error')
            print(json.dumps({'out': out, 'cases': len(rows), 'failed': len(failed),
                              'rows': [{k: r.get(k) for k in keep} for r in rows],
                              'figure': figure, 'assumptions': assumed}))
        else:
            print(_task_table(rows, list(swept)))
            print(f'{len(rows)} cases ({len(failed)} without a feasible design): '
                  f'{out}/results.csv, results.json' + (f'; figure {figure}' if figure else ''))
        return 0
    vs = verdicts(rows)
    with open(os.path.join(out, 'verdicts.json'), 'w', encoding='utf-8') as f:
        json.dump(vs, f, indent=1)
    if a.json:
        print(json.dumps({'out': out, 'cases': len(rows), 'failed': len(failed),
                          'verdicts': vs, 'assumptions': assumed}))
    else:
        print(format_verdicts(vs))
        print(f'{len(rows)} cases ({len(failed)} without a feasible design): '
              f'{out}/results.csv, results.json, verdicts.json')
    return 0


def cmd_pareto(a) -> int:
    from ..study.pareto import MAX_POINTS, finite_json, format_front, pareto_front
    from .args import case_from_args
    if not 2 <= a.points <= MAX_POINTS:
        raise InvalidParameterError('--points', a.points, f'must be 2 to {MAX_POINTS}')
    task, material, settings = case_from_args(a)
    out = out_folder('--out', a.out) if a.out else None
    front = pareto_front(task, material, settings, a.points)
    front['task_file'] = a.task
    front['figure'] = None
    if out:
        from ..study.plots import pareto
        front['figure'] = pareto(front, os.path.join(out, 'pareto.png'))
        with open(os.path.join(out, 'pareto.json'), 'w', encoding='utf-8') as f:
            json.dump(finite_json(front), f, indent=1)
    if a.json:
        print(json.dumps(finite_json(front)))
        return 0
    what = f'the task {a.task}' if a.task else 'the path'
    print(f'front of {front["objective_name"]} against the mass of links 2 and 3 '
          f'({front["mass_per_length"]:g} kg/m x (a2 + a3)) for {what}: '
          f'{len(front["points"])} optima with a2 + a3 <= s_k, from the reach limit '
          f'{front["reach_limit"]:.6g} m to the unconstrained optimum')
    print(format_front(front))
    for note in front['notes']:
        print(f'note: {note}')
    if front['all_converged']:
        print('every point is a converged optimum')
    if front['figure']:
        print(f'figure {front["figure"]}; table {out}/pareto.json')
    return 0


def cmd_plot(a) -> int:
    from ..recording.reader import read_bag
    from ..study.figures import run_figures
    bag = read_bag(a.file)
    out = out_folder('--out', a.out or os.path.splitext(a.file)[0] + '-plots')
    for f in run_figures(bag, out):
        print(f)
    return 0


def _report_file(flag: str, path: str) -> str:
    if os.path.isdir(path):
        raise InvalidParameterError(flag, path, 'is a folder')
    out_folder(flag, os.path.dirname(os.path.abspath(path)))
    return path


def cmd_report(a) -> int:
    from ..study.report import write_report
    if os.path.isdir(a.source):
        from ..study.figures import sweep_figures
        from ..study.verdicts import verdicts
        try:
            with open(os.path.join(a.source, 'results.json'), encoding='utf-8') as f:
                rows = json.load(f)
            with open(os.path.join(a.source, 'assumptions.json'), encoding='utf-8') as f:
                assumed = json.load(f)
        except (OSError, ValueError) as e:
            raise InvalidParameterError('source', a.source, 'is not a finished sweep folder '
                                        f'(results.json, assumptions.json: {e})') from None
        if not isinstance(rows, list) or not rows or not isinstance(assumed, dict) or \
                not all(isinstance(r, dict) and 'case_id' in r for r in rows):
            raise InvalidParameterError('source', a.source, 'holds no results')
        out = _report_file('--out', a.out or os.path.join(a.source, 'report.html'))
        swept = _swept(assumed)
        figures = sweep_figures(rows, os.path.join(a.source, 'figures'), swept)
        if assumed.get('preset') == 'task':
            out = write_report(out, f'dimopt study: task {assumed.get("task_file", "")}',
                               assumed, figures, rows,
                               ['case_id', *swept, 'a2', 'a3', 'ratio', 'objective',
                                'converged', 'evaluations', 'error'])
            print(out)
            return 0
        from ..study.sweep import FIELDS
        labels = sorted({k for r in rows for k in r} - set(FIELDS) -
                        {'settings', 'case_id', 'evaluations_per_node', 'run_id'})
        out = write_report(out, f'dimopt study: {assumed.get("preset", "")}', assumed,
                           figures, rows,
                           ['case_id', *labels, 'a2', 'a3', 'ratio', 'objective', 'stretch'],
                           verdicts(rows))
    else:
        from ..recording.inspect import summary
        from ..recording.reader import read_bag
        from ..study.figures import run_figures
        bag = read_bag(a.source)
        out = _report_file('--out', a.out or os.path.splitext(a.source)[0] + '.html')
        s = summary(bag)
        figures = run_figures(bag, os.path.splitext(a.source)[0] + '-plots')
        s.pop('history', None)
        out = write_report(out, f'dimopt run {s["run_id"]}', s.get('settings', {}), figures,
                           summary=s)
    print(out)
    return 0


def add_parsers(sub) -> None:
    from ..study.tasks import describe_keys
    w = sub.add_parser('sweep', help='a family of optimisations: the paper\'s studies, or a '
                       'task file\'s parameters over a grid')
    w.add_argument('--preset', choices=('paper', 'paper-figures', 'paper-tables'),
                   default=None, help='one of the paper\'s studies (default: paper)')
    w.add_argument('--reduced', action='store_true', help='a small version (for tests)')
    w.add_argument('--task', metavar='FILE.yaml',
                   help='a task study: the task file\'s optimum over every combination of '
                        'the --grid values')
    w.add_argument('--grid', action='append', metavar='KEY=V1,V2,...',
                   help='one axis of a task study (repeat for more); keys: '
                        + describe_keys())
    w.add_argument('--jobs', type=whole, default=0,
                   help=f'processes (0 = one per core, at most {MAX_JOBS})')
    w.add_argument('--out', help='folder of the results (resumes what it finds there)')
    w.add_argument('--graph', type=whole, default=0, metavar='N',
                   help='run the cases through the ROS graph with N dynamics nodes')
    w.add_argument('--namespace', metavar='NS',
                   help='ROS namespace of a --graph sweep\'s nodes (default: a fresh '
                        '/dimopt_sweep_<hex>)')
    w.add_argument('--json', action='store_true')
    w.set_defaults(func=cmd_sweep)
    pa = sub.add_parser('pareto', help='the front of the objective against the mass of '
                        'links 2 and 3: optima with a2 + a3 <= s_k (in-process)')
    add_path_args(pa)
    add_setting_args(pa)
    pa.add_argument('--points', type=whole, default=8,
                    help='optima on the front, the unconstrained one included (2 to 200)')
    pa.add_argument('--out', help='folder for pareto.png and pareto.json')
    pa.set_defaults(func=cmd_pareto)
    pl = sub.add_parser('plot', help='figures of a recorded run (PNG)')
    pl.add_argument('file')
    pl.add_argument('--out', help='folder of the figures')
    pl.set_defaults(func=cmd_plot)
    rp = sub.add_parser('report', help='one HTML report of a sweep folder or a recording')
    rp.add_argument('source', help='a sweep folder or an MCAP file')
    rp.add_argument('--out', help='the HTML file')
    rp.set_defaults(func=cmd_report)
