"""``dimopt``: the command line of the numerical core (no ROS graph needed) and the
bring-up of the ROS graph (``dimopt run``).

Every sub-command prints a human summary, or with ``--json`` one JSON document. Bad
arguments give one line on stderr and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Optional, Sequence

import numpy as np

from .core.arm import ELBOWS
from .core.case import Case
from .core.errors import DimoptError
from .core.evaluate import BACKENDS, Material, evaluate
from .core.objective import OBJECTIVES, objective
from .core.search import METHODS, SearchSettings
from .core.trajectory import PROFILES, PathSpec, make_path


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (see main)
        raise UsageError(message)


def add_path_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--start', nargs=3, type=float, required=True, metavar=('X', 'Y', 'Z'),
                   help='start point of the end point [m], base frame')
    p.add_argument('--goal', nargs=3, type=float, required=True, metavar=('X', 'Y', 'Z'),
                   help='goal point [m]')
    timing = p.add_mutually_exclusive_group(required=True)
    timing.add_argument('--duration', type=float, help='task time T [s]')
    timing.add_argument('--peak-speed', type=float, help='peak speed along the line [m/s]')
    p.add_argument('--acceleration', type=float,
                   help='acceleration limit [m/s^2] (trapezoidal profile)')
    p.add_argument('--profile', choices=PROFILES, default='triangular')
    p.add_argument('--samples', type=int, default=101, help='number of instants N')
    p.add_argument('--gravity', type=float, default=0.0,
                   help='gravity along -z0 [m/s^2]; 0 = off')
    p.add_argument('--elbow', choices=ELBOWS, default='up')
    p.add_argument('--density', type=float, default=1.0, help='mass per length [kg/m]')
    p.add_argument('--radius', type=float, default=0.1, help='link radius [m]')
    p.add_argument('--json', action='store_true', help='print JSON')


def add_search_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('--a1', type=float, default=1.0, help='length of link 1 [m] (fixed)')
    p.add_argument('--optimize-a1', action='store_true', help='optimise a1 too (slsqp/dfp)')
    p.add_argument('--margin', type=float, default=0.0,
                   help='fraction of reach kept clear of the stretched/folded singularities')
    p.add_argument('--method', choices=METHODS, default='global')
    p.add_argument('--objective', choices=OBJECTIVES, default='effort')
    p.add_argument('--seed', type=int, default=0)


def path_spec(a) -> PathSpec:
    return PathSpec(tuple(a.start), tuple(a.goal), duration=a.duration,
                    peak_speed=a.peak_speed, acceleration=a.acceleration,
                    samples=a.samples, profile=a.profile)


def material(a) -> Material:
    return Material(mass_per_length=a.density, radius=a.radius, gravity=a.gravity,
                    elbow=a.elbow)


def case_from_args(a) -> Case:
    return Case(path_spec(a), material(a),
                SearchSettings(method=a.method, objective=a.objective, margin=a.margin,
                               a1=a.a1, optimize_a1=a.optimize_a1, seed=a.seed))


def result_json(result) -> dict:
    return result.to_json()


def cmd_torques(a) -> int:
    path = make_path(path_spec(a))
    ev = evaluate(path, a.links, material(a), backend=a.backend, margin=a.margin,
                  strict=True)
    U, _ = objective('effort', ev.times, ev.tau, ev.qd)
    out = {'t': ev.times.tolist(), 'q': ev.q[0].tolist(), 'qd': ev.qd[0].tolist(),
           'qdd': ev.qdd[0].tolist(), 'tau': ev.tau[0].tolist(), 'objective': float(U[0]),
           'links': list(map(float, a.links)), 'backend': a.backend}
    if a.json:
        print(json.dumps(out))
    else:
        peak = np.max(np.abs(ev.tau[0]), axis=0)
        print(f'links a1 a2 a3 = {a.links} m, {path.samples} samples over '
              f'{path.duration:.6g} s ({a.backend})')
        print(f'U = {out["objective"]:.8g} N^2 m^2 s; peak |tau| = '
              f'{peak[0]:.6g}, {peak[1]:.6g}, {peak[2]:.6g} N m')
    return 0


def print_result(out: dict) -> None:
    a1, a2, a3 = out['links']
    print(f'optimum a1 a2 a3 = {a1:.6f} {a2:.6f} {a3:.6f} m  (a3/a2 = {out["ratio"]:.4f})')
    print(f'{out["objective_name"]} = {out["objective"]:.8g} after {out["evaluations"]} '
          f'evaluations ({out["method"]}; converged: {out["converged"]}: {out["message"]})')
    print(f'far distance {out["far_distance"]:.6g} m, near {out["near_distance"]:.6g} m, '
          f'(a2+a3)/far = {(a2 + a3) / out["far_distance"]:.4f}')


def cmd_optimize(a) -> int:
    out = result_json(case_from_args(a).solve())
    if a.json:
        print(json.dumps(out))
    else:
        print_result(out)
    return 0


def cmd_inspect(a) -> int:
    from .recording.inspect import rescore, summary
    from .recording.reader import read_bag
    bag = read_bag(a.file)
    out = summary(bag)
    if a.objective:
        out['rescored'] = rescore(bag, a.objective)
    if a.json:
        print(json.dumps(out))
        return 0
    print(f'{out["file"]}: run {out["run_id"]} {out["outcome"]}'
          + (f' ({out["message"]})' if out['message'] else ''))
    print(f'{out["candidates"]} candidates, {out["profiles"]} torque profiles, '
          f'{out["infeasible"]} infeasible; messages per topic: {out["messages"]}')
    if out.get('links'):
        print(f'best a1 a2 a3 = {" ".join(f"{v:.6f}" for v in out["links"])} m, '
              f'{out["objective_name"]} = {out["objective"]:.8g}')
    for h in out['history'][-5:]:
        print(f'  batch {h["iteration"]}: {h["evaluations"]} evaluations, best '
              f'{h["best_objective"]:.8g} ({h["state"]})')
    if a.objective:
        r = out['rescored']
        if r['best']:
            print(f're-scored with {a.objective}: best of {r["designs"]} designs is '
                  f'{r["best"]["links"]} with {r["best"]["value"]:.8g}')
    return 0


def cmd_runs(a) -> int:
    from .recording.inspect import list_runs
    rows = list_runs(a.folder)
    if a.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        links = ' '.join(f'{v:.4f}' for v in r['links']) if r['links'] else '-'
        obj = f'{r["objective"]:.6g}' if r['objective'] is not None else '-'
        print(f'{r["outcome"]:12s} {r["run_id"] or "-":32s} a = {links:22s} U = {obj:12s} '
              f'{r["file"]}')
    return 0


def cmd_recover(a) -> int:
    from .recording.reader import recover
    kept = recover(a.file, a.out)
    print(f'{a.out}: recovered {kept["messages"]} messages and {kept["metadata"]} metadata '
          f'records from {a.file} (stopped at: {kept["stopped_at"]})')
    return 0


def cmd_sweep(a) -> int:
    import os

    from .study.presets import ASSUMPTIONS, PRESETS
    from .study.sweep import Progress, run_sweep
    from .study.verdicts import format_verdicts, verdicts
    cases = PRESETS[a.preset](reduced=a.reduced)
    out = a.out or os.path.join('studies', a.preset + ('-reduced' if a.reduced else ''))
    assumed = {'preset': a.preset, 'reduced': a.reduced, 'assumptions': ASSUMPTIONS[a.preset],
               'cases': len(cases)}
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, 'assumptions.json'), 'w', encoding='utf-8') as f:
        json.dump(assumed, f, indent=1)
    if not a.json:
        print(f'sweep {a.preset}: {len(cases)} cases into {out}; values the paper does not '
              f'give, assumed here:')
        print(json.dumps(ASSUMPTIONS[a.preset], indent=1))
    bar = Progress(len(cases))
    try:
        rows = run_sweep(cases, out, a.jobs, bar.update, a.graph)
    except KeyboardInterrupt:
        print(f'dimopt: interrupted; run the same command again to resume ({out})',
              file=sys.stderr)
        return 130
    except RuntimeError as e:
        print(f'dimopt: error: {e}', file=sys.stderr)
        return 1
    vs = verdicts(rows)
    with open(os.path.join(out, 'verdicts.json'), 'w', encoding='utf-8') as f:
        json.dump(vs, f, indent=1)
    failed = [r for r in rows if r.get('error')]
    if a.json:
        print(json.dumps({'out': out, 'cases': len(rows), 'failed': len(failed),
                          'verdicts': vs, 'assumptions': assumed}))
    else:
        print(format_verdicts(vs))
        print(f'{len(rows)} cases ({len(failed)} without a feasible design): '
              f'{out}/results.csv, results.json, verdicts.json')
    return 0


def cmd_plot(a) -> int:
    import os

    from .recording.reader import read_bag
    from .study.figures import run_figures
    out = a.out or os.path.splitext(a.file)[0] + '-plots'
    for f in run_figures(read_bag(a.file), out):
        print(f)
    return 0


def cmd_report(a) -> int:
    import os

    from .study.report import write_report
    if os.path.isdir(a.source):
        from .study.figures import sweep_figures
        with open(os.path.join(a.source, 'results.json'), encoding='utf-8') as f:
            rows = json.load(f)
        with open(os.path.join(a.source, 'assumptions.json'), encoding='utf-8') as f:
            assumed = json.load(f)
        from .study.verdicts import verdicts
        figures = sweep_figures(rows, os.path.join(a.source, 'figures'))
        labels = sorted({k for r in rows for k in r} - {'settings', 'case_id', 'error'} -
                        {'a1', 'a2', 'a3', 'ratio', 'objective', 'evaluations', 'stretch',
                         'far_distance', 'near_distance', 'converged'})
        out = write_report(a.out or os.path.join(a.source, 'report.html'),
                           f'dimopt study: {assumed["preset"]}', assumed, figures, rows,
                           ['case_id', *labels, 'a2', 'a3', 'ratio', 'objective', 'stretch'],
                           verdicts(rows))
    else:
        from .recording.inspect import summary
        from .recording.reader import read_bag
        from .study.figures import run_figures
        bag = read_bag(a.source)
        s = summary(bag)
        figures = run_figures(bag, os.path.splitext(a.source)[0] + '-plots')
        s.pop('history', None)
        out = write_report(a.out or os.path.splitext(a.source)[0] + '.html',
                           f'dimopt run {s["run_id"]}', s.get('settings', {}), figures,
                           summary=s)
    print(out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog='dimopt', description='Link-length optimisation of a 3R arm '
                '(Cho & Moon 1988) - numerical core and ROS 2 bring-up.')
    sub = p.add_subparsers(dest='command', required=True, parser_class=_Parser)
    t = sub.add_parser('torques', help='joint motion and torques of one design along a path')
    t.add_argument('--links', nargs=3, type=float, required=True, metavar=('A1', 'A2', 'A3'))
    add_path_args(t)
    t.add_argument('--backend', choices=BACKENDS, default='numpy')
    t.add_argument('--margin', type=float, default=0.0)
    t.set_defaults(func=cmd_torques)
    o = sub.add_parser('optimize', help='optimal link lengths for a path (in-process)')
    add_path_args(o)
    add_search_args(o)
    o.set_defaults(func=cmd_optimize)
    from .bringup import add_run_parser
    add_run_parser(sub)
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
    c = sub.add_parser('recover', help='rewrite a cut-short recording as a finished file')
    c.add_argument('file')
    c.add_argument('out')
    c.set_defaults(func=cmd_recover)
    w = sub.add_parser('sweep', help='a family of optimisations: the paper\'s studies')
    w.add_argument('--preset', choices=('paper', 'paper-figures', 'paper-tables'),
                   default='paper')
    w.add_argument('--reduced', action='store_true', help='a small version (for tests)')
    w.add_argument('--jobs', type=int, default=0, help='processes (0 = one per core)')
    w.add_argument('--out', help='folder of the results (resumes what it finds there)')
    w.add_argument('--graph', type=int, default=0, metavar='N',
                   help='run the cases through the ROS graph with N dynamics nodes')
    w.add_argument('--json', action='store_true')
    w.set_defaults(func=cmd_sweep)
    pl = sub.add_parser('plot', help='figures of a recorded run (PNG)')
    pl.add_argument('file')
    pl.add_argument('--out', help='folder of the figures')
    pl.set_defaults(func=cmd_plot)
    rp = sub.add_parser('report', help='one HTML report of a sweep folder or a recording')
    rp.add_argument('source', help='a sweep folder or an MCAP file')
    rp.add_argument('--out', help='the HTML file')
    rp.set_defaults(func=cmd_report)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except UsageError as e:
        print(f'dimopt: error: {e}', file=sys.stderr)
        return 2
    except DimoptError as e:
        print(f'dimopt: error: {e}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
