"""Design studies: the reduced paper study and its verdicts, figures, the HTML report,
task studies over a grid of a task file's parameters, the Pareto front of the objective
against the links' mass, the figures of a recorded run (the arm drawn along its path),
and the robustness of a sweep: resume after SIGINT and SIGKILL, torn and junk lines,
bad arguments."""
from __future__ import annotations

import base64
import glob
import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import Image
from scipy.optimize import minimize_scalar

from conftest import WAIT, run_cli
from dimopt_ros.cli import main
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.search import Problem, optimize
from dimopt_ros.core.task import Task, TaskPath
from dimopt_ros.core.trajectory import PathSpec

DIMOPT = os.path.join(sys.prefix, 'bin', 'dimopt')
TASK = """\
gravity: 9.81
paths:
  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0, samples: 21}
  - {start: [1.5, 1, 1], goal: [1.0, 0.2, 0.6], duration: 0.8, weight: 2.0, samples: 21}
"""
FIGURE_CASES = ('fig-z1-phi0', 'fig-z1-phi45', 'fig-z1-phi90', 'fig-z1-phi135',
                'fig-z1-phi180')


@pytest.fixture(scope='module')
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp('study') / 'paper'
    res = json.loads(run_cli('sweep', '--preset', 'paper', '--reduced', '--json', '--out',
                             out).stdout)
    return out, res


@pytest.fixture(scope='module')
def local_rows(study):
    """The reduced figures study's rows, in-process (part of the reduced paper study)."""
    out, _ = study
    rows = {r['case_id']: r for r in json.loads((out / 'results.json').read_text())}
    return {k: rows[k] for k in FIGURE_CASES}


def cli(capsys, *args) -> tuple[int, str, str]:
    """``dimopt ARGS`` in this process: exit code, stdout, stderr."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    got = capsys.readouterr()
    return code, got.out, got.err


def one_error_line(err: str, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('dimopt: error: '), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _check_png(path):
    img = Image.open(path)
    assert img.format == 'PNG' and img.size[0] >= 400 and img.size[1] >= 250
    pixels = np.asarray(img.convert('L'), dtype=float)
    assert pixels.std() > 10, f'{path} looks blank'
    axes = json.loads(img.text['Description'])
    assert axes and all(a['x'] and a['y'] for a in axes), (path, axes)


# -- the paper's study ---------------------------------------------------------------------
def test_reduced_paper_study_confirms_conclusions_1_and_3(study):
    out, res = study
    verdicts = {v['claim']: v for v in res['verdicts']}
    assert verdicts[1]['agrees'] is True and 1.0 < verdicts[1]['min'] < verdicts[1]['max'] < 1.1
    assert verdicts[3]['agrees'] is True and verdicts[3]['towards_axis'] is True
    assert verdicts[2]['agrees'] in (True, False)          # reported either way
    assumed = json.loads((out / 'assumptions.json').read_text())
    assert 'start' in assumed['assumptions']['figures']
    rows = json.loads((out / 'results.json').read_text())
    assert len(rows) == res['cases'] and (out / 'results.csv').read_text().count('\n') \
        == len(rows) + 1


def test_report_embeds_every_figure(capsys, study):
    out, _ = study
    code, html_path, err = cli(capsys, 'report', out)
    assert code == 0, err
    html_path = html_path.strip()
    figures = sorted(glob.glob(str(out / 'figures' / '*.png')))
    names = {os.path.basename(f) for f in figures}
    assert names >= {'directions.png', 'tables.png', 'objective_map.png', 'torques.png',
                     'convergence.png'}
    for f in figures:
        _check_png(f)
    html = open(html_path, encoding='utf-8').read()
    embedded = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert sorted(base64.b64decode(e) for e in embedded) == \
        sorted(open(f, 'rb').read() for f in figures)
    assert 'Conclusion 1' in html and 'Conclusion 3' in html and '<table>' in html


# -- task studies --------------------------------------------------------------------------
@pytest.fixture(scope='module')
def task_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('task') / 'task.yaml'
    path.write_text(TASK)
    return path


@pytest.fixture(scope='module')
def task_study(task_file):
    out = task_file.parent / 'study'
    res = json.loads(run_cli('sweep', '--task', task_file, '--grid', 'payload=0,1',
                             '--grid', 'paths[1].weight=1,3', '--json', '--jobs', 2,
                             '--out', out).stdout)
    return out, res


def test_a_task_study_is_the_optimum_of_each_combination(task_study):
    """Each row is the in-process optimum of the task built by hand with that payload and
    weight (the file's gravity and other path kept)."""
    out, res = task_study
    assert res['cases'] == 4 and res['failed'] == 0
    rows = {(r['payload'], r['paths[1].weight']): r for r in res['rows']}
    assert sorted(rows) == [(0, 1), (0, 3), (1, 1), (1, 3)]
    first = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21)
    second = PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), duration=0.8, samples=21)
    for (payload, weight), row in rows.items():
        task = Task((TaskPath(first, 1.0), TaskPath(second, weight)))
        local = optimize(Problem(task, Material(gravity=9.81, payload_mass=payload)))
        assert row['objective'] == pytest.approx(local.objective, rel=1e-12)
        assert [row['a1'], row['a2'], row['a3']] == pytest.approx(local.links, abs=1e-12)
        assert row['converged']
    # the payload at the tool point makes the optimum's link 3 shorter (it moves less mass)
    for w in (1, 3):
        assert rows[(1, w)]['a3'] < rows[(0, w)]['a3']
    csv = (out / 'results.csv').read_text().splitlines()
    assert len(csv) == 5 and 'payload' in csv[0] and 'paths[1].weight' in csv[0]
    assert res['figure'] and os.path.basename(res['figure']) == 'optimum_vs_grid.png'
    _check_png(res['figure'])
    axes = json.loads(Image.open(res['figure']).text['Description'])
    assert {a['x'] for a in axes} == {'payload [kg]', 'paths[1].weight [-]'}
    assert {a['y'] for a in axes} >= {'a2 [m]', 'a3 [m]'}


def test_a_task_study_resumes_reports_and_refuses_another(capsys, task_study, task_file,
                                                          tmp_path):
    out, res = task_study
    log = (out / 'results.jsonl').read_text()
    code, again, err = cli(capsys, 'sweep', '--task', task_file, '--grid', 'payload=0,1',
                           '--grid', 'paths[1].weight=1,3', '--json', '--out', out)
    assert code == 0 and json.loads(again)['rows'] == res['rows']
    assert (out / 'results.jsonl').read_text() == log          # nothing solved again
    code, html, err = cli(capsys, 'report', out)
    assert code == 0, err
    text = open(html.strip(), encoding='utf-8').read()
    assert 'task' in text and text.count('data:image/png;base64,') == 4
    assert 'Conclusion' not in text                            # no paper verdicts
    assumed = (out / 'assumptions.json').read_text()
    other = tmp_path / 'other.yaml'
    other.write_text(TASK.replace('gravity: 9.81', 'gravity: 1.62'))
    code, _, err = cli(capsys, 'sweep', '--task', other, '--grid', 'payload=0,1', '--grid',
                       'paths[1].weight=1,3', '--out', out)
    assert code == 2
    one_error_line(err, 'other settings', 'payload0_w1-1')
    assert (out / 'assumptions.json').read_text() == assumed


def test_slower_motion_keeps_the_optimum_and_costs_less(capsys, task_file, tmp_path):
    """Without gravity, time scaled by k scales every torque by 1/k^2 and U by 1/k^3 at
    any design: the optimal links do not move. And duration=T sets every path's T."""
    flat = tmp_path / 'flat.yaml'
    flat.write_text(TASK.replace('gravity: 9.81', 'gravity: 0'))
    code, out, err = cli(capsys, 'sweep', '--task', flat, '--grid', 'time_scale=0.5,1,2',
                         '--grid', 'samples=21', '--json', '--jobs', 1, '--out',
                         tmp_path / 's')
    assert code == 0, err
    rows = {r['time_scale']: r for r in json.loads(out)['rows']}
    for k in (0.5, 2):
        assert rows[k]['objective'] * k ** 3 == pytest.approx(rows[1]['objective'], rel=1e-9)
        assert [rows[k]['a2'], rows[k]['a3']] == pytest.approx(
            [rows[1]['a2'], rows[1]['a3']], abs=1e-7)
    code, out, err = cli(capsys, 'sweep', '--task', flat, '--grid', 'duration=2',
                         '--json', '--jobs', 1, '--out', tmp_path / 'd')
    assert code == 0, err
    row, = json.loads(out)['rows']
    both = Task((TaskPath(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=2.0, samples=21)),
                 TaskPath(PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), duration=2.0, samples=21),
                          2.0)))
    assert row['objective'] == pytest.approx(optimize(Problem(both)).objective, rel=1e-12)


def test_tighter_torque_limits_cost_more_and_are_met(capsys, tmp_path):
    """torque_scale on a limit of joint 2 at the unconstrained optimum's peak: slack at x2
    (the free optimum), binding at x0.95 (met, and dearer)."""
    first = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21)
    second = PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), duration=0.8, samples=21)
    free = optimize(Problem(Task((TaskPath(first, 1.0), TaskPath(second, 2.0))),
                            Material(gravity=9.81)))
    peak = max(p.peak_torque[1] for p in free.paths)
    task = tmp_path / 'limited.yaml'
    task.write_text(TASK + f'limits: {{torque: [null, {peak!r}, null]}}\n')
    code, out, err = cli(capsys, 'sweep', '--task', task, '--grid', 'torque_scale=0.95,2',
                         '--json', '--jobs', 1, '--out', tmp_path / 'lim')
    assert code == 0, err
    rows = {r['torque_scale']: r for r in json.loads(out)['rows']}
    assert rows[2]['objective'] == pytest.approx(free.objective, rel=1e-9)
    tight = rows[0.95]
    assert tight['objective'] > free.objective * (1 + 1e-6)
    assert tight['peak_torque'][1] <= 0.95 * peak * (1 + 1e-9)
    assert tight['torque_margin'][0] is None and tight['torque_margin'][1] >= -1e-9 * peak
    assert tight['torque_margin'][1] == pytest.approx(0.95 * peak - tight['peak_torque'][1])


@pytest.mark.parametrize('grid, needles', [
    (['speed=1,2'], ("--grid='speed'", 'unknown key')),
    (['payload=nan'], ('--grid payload=nan', 'must be finite')),
    (['payload='], ('--grid payload', 'at least one value')),
    (['payload=0,heavy'], ("--grid payload='heavy'", 'must be a number')),
    (['payload=0,0'], ('--grid payload=0.0', 'listed twice')),
    (['payload=-1'], ('--grid payload=-1.0', '>= 0')),
    (['samples=20.5'], ('--grid samples=20.5', 'integer')),
    (['paths[2].weight=1'], ('--grid paths[2].weight', 'K must be 0 to 1')),
    (['torque_scale=0.5'], ('--grid torque_scale', 'no torque limits')),
    (['duration=0'], ('--grid duration=0.0', '> 0')),
    (['payload=0', 'payload=1'], ('--grid payload', 'given twice')),
    (['payload'], ("--grid='payload'", 'KEY=V1,V2')),
])
def test_a_bad_grid_is_one_error_line(capsys, task_file, tmp_path, grid, needles):
    args = ['sweep', '--task', task_file, '--out', tmp_path / 'x']
    for g in grid:
        args += ['--grid', g]
    code, out, err = cli(capsys, *args)
    assert code == 2 and out == ''
    one_error_line(err, *needles)
    assert not (tmp_path / 'x' / 'results.jsonl').exists()


def test_task_study_arguments_are_checked(capsys, task_file, tmp_path):
    for args, needle in ((['--task', task_file], '--grid=None'),
                         (['--grid', 'payload=1'], 'needs --task'),
                         (['--task', task_file, '--grid', 'payload=1', '--preset', 'paper'],
                          '--preset'),
                         (['--task', task_file, '--grid', 'payload=1', '--reduced'],
                          '--reduced'),
                         (['--task', tmp_path / 'missing.yaml', '--grid', 'payload=1'],
                          'cannot read')):
        code, _, err = cli(capsys, 'sweep', *args, '--out', tmp_path / 'y')
        assert code == 2
        one_error_line(err, needle)


# -- the Pareto front ----------------------------------------------------------------------
def test_the_front_is_the_best_design_on_each_mass_limit():
    """Every constrained point is the minimum of U on its line a2 + a3 = s_k (an
    independent 1-D minimisation agrees); U falls as the mass grows up to the free
    optimum; the mass is rho (a2 + a3)."""
    from dimopt_ros.study.pareto import pareto_front
    spec = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21)
    material = Material(mass_per_length=2.0)
    front = pareto_front(Task.of(spec), material, points=4)
    pts = front['points']
    assert len(pts) == 4 and front['all_converged'] and not front['notes']
    problem = Problem(Task.of(spec), material)
    s_min = front['reach_limit']
    assert s_min == pytest.approx(problem.d_far, rel=1e-7)
    for p in pts[:-1]:
        s = p['limit']
        assert p['converged'] and p['active'] and not p['dominated']
        assert p['sum'] == pytest.approx(s, rel=1e-9) and s_min < s
        assert p['mass'] == pytest.approx(2.0 * p['sum'], rel=1e-12)
        width = problem.d_near - problem.margin_near * s      # |a2 - a3| < width

        def on_line(a2, s=s):
            return problem.objective_at([1.0, a2, s - a2])
        grid = np.linspace((s - width) / 2, (s + width) / 2, 401)   # both ends feasible
        vals = np.array([on_line(a) for a in grid])
        k = int(np.argmin(vals))
        near = minimize_scalar(on_line, bounds=(grid[max(k - 1, 0)], grid[min(k + 1, 400)]),
                               method='bounded', options={'xatol': 1e-10})
        best_x, best = (near.x, near.fun) if near.fun < vals[k] else (grid[k], vals[k])
        assert p['objective'] == pytest.approx(best, rel=1e-7)
        assert p['a2'] == pytest.approx(best_x, abs=1e-4)
    free = optimize(problem)
    assert pts[-1]['limit'] is None and pts[-1]['links'] == list(free.links)
    values = [p['objective'] for p in pts]
    masses = [p['mass'] for p in pts]
    assert all(np.diff(values) < 0) and all(np.diff(masses) > 0)


def test_pareto_command_prints_the_table_json_and_plot(capsys, task_file, tmp_path):
    code, out, err = cli(capsys, 'pareto', '--task', task_file, '--points', 3, '--out',
                         tmp_path / 'p', '--json')
    assert code == 0, err
    front = json.loads(out)
    assert len(front['points']) == 3 and front['all_converged']
    assert front['points'][-1]['objective'] < front['points'][0]['objective']
    _check_png(front['figure'])
    assert json.loads((tmp_path / 'p' / 'pareto.json').read_text())['points'] == \
        front['points']
    code, out, err = cli(capsys, 'pareto', '--task', task_file, '--points', 3)
    assert code == 0 and 'every point is a converged optimum' in out
    assert len([ln for ln in out.splitlines() if re.match(r'\s+\d ', ln)]) == 3
    for args, needle in ((['--points', 1], '--points=1'),
                         (['--method', 'slsqp'], '--method=')):
        code, _, err = cli(capsys, 'pareto', '--task', task_file, *args)
        assert code == 2
        one_error_line(err, needle)


# -- robustness of a sweep -----------------------------------------------------------------
def test_interrupted_sweep_resumes_without_redoing_cases(tmp_path):
    out = tmp_path / 'tables'
    cmd = [DIMOPT, 'sweep', '--preset', 'paper-tables', '--jobs', '1', '--out', str(out)]
    log = out / 'results.jsonl'
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + WAIT
    while not (log.exists() and log.read_text().count('\n') >= 5):
        assert time.monotonic() < deadline and proc.poll() is None, 'sweep did not start'
        time.sleep(0.05)   # polling a file the sweep appends to
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=WAIT)
    assert proc.returncode == 130 and 'resume' in err
    first = [json.loads(line)['case_id'] for line in log.read_text().splitlines()]
    assert 5 <= len(first) < 156
    resume = [DIMOPT, 'sweep', '--preset', 'paper-tables', '--jobs', '2', '--out', str(out),
              '--json']                             # on two processes: the same rows
    res = subprocess.run(resume, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    ids = [json.loads(line)['case_id'] for line in log.read_text().splitlines()]
    assert len(ids) == len(set(ids)) == 156
    assert ids[:len(first)] == first
    assert 'done' in res.stderr and f'{len(first) + 1}/156' in res.stderr


def test_a_torn_last_line_is_cut_and_its_case_solved_again(capsys, local_rows, tmp_path):
    out = tmp_path / 'torn'
    out.mkdir()
    lines = [json.dumps(local_rows[k]) for k in FIGURE_CASES[:3]]
    torn = lines[2][:len(lines[2]) // 2]
    (out / 'results.jsonl').write_text(lines[0] + '\n' + lines[1] + '\n' + torn)
    code, _, err = cli(capsys, 'sweep', '--preset', 'paper-figures', '--reduced', '--jobs',
                       1, '--json', '--out', out)
    assert code == 0, err
    kept = (out / 'results.jsonl').read_text().splitlines()
    assert kept[:2] == lines[:2] and len(kept) == 5
    assert '3/5' in err and '1/5' not in err                   # three cases solved
    again = {json.loads(x)['case_id']: json.loads(x) for x in kept[2:]}
    assert set(again) == set(FIGURE_CASES[2:])
    for k, row in again.items():
        for key in ('a1', 'a2', 'a3', 'objective'):
            assert row[key] == local_rows[k][key], (k, key)


@pytest.mark.parametrize('junk', [b'[1, 2]', b'{}', b'null', b'\x00\xff\xfe binary',
                                  b'{"case_id": 7}'])
def test_a_junk_line_is_one_error_naming_it(capsys, local_rows, tmp_path, junk):
    out = tmp_path / 'junk'
    out.mkdir()
    good = json.dumps(local_rows[FIGURE_CASES[0]]).encode()
    (out / 'results.jsonl').write_bytes(good + b'\n' + junk + b'\n')
    code, _, err = cli(capsys, 'sweep', '--preset', 'paper-figures', '--reduced', '--jobs',
                       1, '--out', out)
    assert code == 2
    one_error_line(err, 'results.jsonl:2:', 'not a result row')
    assert (out / 'results.jsonl').read_bytes() == good + b'\n' + junk + b'\n'


def test_bad_sweep_and_report_arguments_are_one_error_line(capsys, tmp_path):
    a_file = tmp_path / 'a_file'
    a_file.write_text('x')
    (tmp_path / 'empty').mkdir()
    for args, needle in ((['sweep', '--jobs', -1], '--jobs=-1'),
                         (['sweep', '--jobs', 100000], '--jobs=100000'),
                         (['sweep', '--jobs', 'many'], "--jobs='many'"),
                         (['sweep', '--graph', 17], '--graph=17'),
                         (['sweep', '--out', a_file], 'exists and is not a folder'),
                         (['sweep', '--graph', 1, '--namespace', 'no slash'], '--namespace'),
                         (['report', tmp_path / 'empty'], 'not a finished sweep folder')):
        code, out, err = cli(capsys, *args)
        assert code == 2 and out == '', args
        one_error_line(err, needle)


# -- through the graph: killed, resumed, recorded ------------------------------------------
def _processes() -> dict:
    """``{pid: (parent pid, command line)}`` of every running process (a scan of /proc;
    zombies, whose command line is empty, left out)."""
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', 'rb') as f:
                stat = f.read()
            with open(f'/proc/{entry}/cmdline', 'rb') as f:
                args = f.read()
        except OSError:
            continue
        if args:
            out[int(entry)] = (int(stat[stat.rindex(b')') + 2:].split()[1]), args)
    return out


def _graph_processes(namespace: str) -> list[int]:
    """Processes whose command line puts them in ``namespace``."""
    return [pid for pid, (_, args) in _processes().items()
            if f'__ns:={namespace}'.encode() in args.split(b'\0')]


def _descendants(pid: int) -> dict:
    """``{pid: command line}`` of the processes below ``pid``."""
    procs = _processes()
    out, front = {}, [pid]
    while front:
        parent = front.pop()
        for p, (pp, args) in procs.items():
            if pp == parent and p not in out:
                out[p] = args
                front.append(p)
    return out


def _alive(procs: dict) -> list:
    now = _processes()
    return [p for p, args in procs.items() if p in now and now[p][1] == args]


@pytest.fixture(scope='module')
def graph_study(tmp_path_factory):
    """The reduced figures study through the graph: a ``--graph 1`` sweep killed (SIGKILL)
    after its first case, then resumed with two dynamics nodes. What was seen: the
    processes below the sweep before the kill, those still alive after it, the first
    lines and the final rows."""
    out = tmp_path_factory.mktemp('graph') / 'graph'
    ns = f'/kill_{os.getpid()}'
    cmd = [DIMOPT, 'sweep', '--preset', 'paper-figures', '--reduced', '--out', str(out)]
    log = out / 'results.jsonl'
    proc = subprocess.Popen(cmd + ['--graph', '1', '--namespace', ns],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + WAIT
    while not (log.exists() and log.read_bytes().count(b'\n') >= 1):
        assert time.monotonic() < deadline and proc.poll() is None, 'sweep did not start'
        time.sleep(0.005)  # polling a file the sweep appends to
    below = _descendants(proc.pid)          # the nodes and the optimiser's recorder
    proc.kill()
    proc.wait()
    first = log.read_text().splitlines()
    while _alive(below) or _graph_processes(ns):
        if time.monotonic() > deadline:
            break           # the test says which
        time.sleep(0.05)    # the nodes end on their parent-death signal
    left = _alive(below) + _graph_processes(ns)
    res = subprocess.run(cmd + ['--graph', '2', '--json'], capture_output=True, text=True,
                         timeout=WAIT)
    assert res.returncode == 0, res.stderr
    rows = {r['case_id']: r for r in json.loads((out / 'results.json').read_text())}
    return {'out': out, 'ns': ns, 'below': below, 'left': left, 'first': first,
            'rows': rows, 'log': log.read_text().splitlines()}


def test_a_killed_graph_sweep_leaves_no_process_behind(graph_study):
    g = graph_study
    ns = g['ns'].encode()
    nodes = [p for p, args in g['below'].items() if b'__ns:=' + ns in args.split(b'\0')]
    assert len(nodes) == 2 and len(g['below']) >= 3, g['below']     # + the recorder
    assert g['left'] == [], f'left behind: {g["left"]}'
    assert 1 <= len(g['first']) < 5                               # killed mid-sweep


def test_the_resumed_graph_sweep_equals_in_process(graph_study, local_rows):
    """The killed sweep's rows are kept; the rest are run again (fresh run ids) with two
    dynamics nodes sharing every case's evaluations; every optimum is the in-process
    one."""
    from dimopt_ros.recording.reader import is_finished
    g = graph_study
    rows = g['rows']
    assert g['log'][:len(g['first'])] == g['first'] and len(g['log']) == 5
    assert rows.keys() == local_rows.keys()
    killed = {json.loads(line)['case_id'] for line in g['first']}
    for k, row in local_rows.items():
        assert not rows[k]['error'], rows[k]['error']
        for a in ('a1', 'a2', 'a3'):
            assert abs(rows[k][a] - row[a]) <= 1e-6, (k, a)
        counts = rows[k]['evaluations_per_node']
        assert len(counts) == (1 if k in killed else 2) and min(counts.values()) > 0, counts
        assert all(name.startswith(g['ns'] + '/' if k in killed else '/dimopt_sweep_')
                   for name in counts)                          # its own graph
        if k not in killed:
            # the optimiser takes a case's run while the recorder finishes the file of
            # the one before: every file is finished once the sweep is over
            assert is_finished(str(g['out'] / 'bags' / f'{rows[k]["run_id"]}.mcap'))


@pytest.fixture(scope='module')
def recorded(graph_study):
    """A recorded run of the resumed graph sweep (the last case) and its row."""
    row = graph_study['rows'][FIGURE_CASES[-1]]
    return str(graph_study['out'] / 'bags' / f'{row["run_id"]}.mcap'), row


def test_plot_draws_the_arm_reaching_along_its_path(capsys, recorded, tmp_path):
    """`dimopt plot`: convergence, torques, objective map and the arm at 5 instants; the
    arm drawn is the optimum's, its tool point on the recorded path at each instant."""
    from dimopt_ros.recording.reader import read_bag
    from dimopt_ros.study.figures import arm_poses, run_paths
    from dimopt_ros.study.plots import arm_points
    bag, row = recorded
    code, out, err = cli(capsys, 'plot', bag, '--out', tmp_path / 'plots')
    assert code == 0, err
    files = out.split()
    assert [os.path.basename(f) for f in files] == ['convergence.png', 'torques.png',
                                                    'objective_map.png', 'arm.png']
    for f in files:
        _check_png(f)
    poses = arm_poses(read_bag(bag))
    assert poses['source'] == 'dimopt/joint_trajectory'
    assert poses['links'] == [row['a1'], row['a2'], row['a3']]
    assert len(poses['times']) == 5 and poses['times'][0] == 0.0 and poses['times'][-1] == 1.0
    pts = arm_points(poses['links'], poses['q'])                 # (5, 4, 3)
    np.testing.assert_allclose(pts[:, 3], poses['positions'], atol=1e-9)
    a1, a2, a3 = poses['links']
    np.testing.assert_allclose(np.linalg.norm(pts[:, 2] - pts[:, 1], axis=1), a2, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pts[:, 3] - pts[:, 2], axis=1), a3, rtol=1e-12)
    path = run_paths(read_bag(bag))[0][1]                        # instants of the path's own
    assert set(poses['times']) <= set(path.times)


def test_report_of_a_recorded_run(capsys, recorded, tmp_path):
    code, out, err = cli(capsys, 'report', recorded[0], '--out', tmp_path / 'run.html')
    assert code == 0, err
    text = open(out.strip(), encoding='utf-8').read()
    assert text.count('data:image/png;base64,') == 4 and recorded[1]['run_id'] in text
