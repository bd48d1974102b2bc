"""The ``dimopt`` command line: its JSON contract, human output, a task file, the URDF,
and one-line errors (exit 2) for every bad value - also found by a property-based fuzz of
the argument parser."""
from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import run_cli
from dimopt_ros.cli import main

CASE = ['--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0]
TASK = '''gravity: 9.81
payload: {mass: 0.5}
limits: {torque: [60, 90, 40]}
paths:
  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0, weight: 1.0}
  - {start: [1.5, 1, 1], goal: [1.0, 0.2, 0.6], peak_speed: 1.5, weight: 2.0,
     profile: trapezoidal, acceleration: 4.0}
'''


def cli(*args) -> tuple[int, str, str]:
    """``dimopt`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def test_torques_json_contract_and_backends_agree():
    args = ['torques', '--links', 1.0, 1.0, 0.9, *CASE, '--samples', 51, '--gravity', 9.81,
            '--payload', 0.3, '--json']
    a = json.loads(run_cli(*args).stdout)
    b = json.loads(run_cli(*args, '--backend', 'pinocchio').stdout)
    assert set(a) >= {'t', 'q', 'qd', 'qdd', 'tau', 'objective', 'links', 'paths'}
    # 51 instants, the knot at T/2 twice (its left and right acceleration)
    assert len(a['t']) == 52 and np.shape(a['tau']) == (52, 3) and a['t'][25] == a['t'][26]
    np.testing.assert_allclose(a['tau'], b['tau'], rtol=1e-9, atol=1e-9)
    assert a['objective'] == pytest.approx(b['objective'], rel=1e-9)


def test_optimize_json_contract():
    code, out, err = cli('optimize', *CASE, '--json')
    out = json.loads(out)
    for key in ('links', 'ratio', 'objective', 'evaluations', 'rounds', 'converged',
                'far_distance', 'near_distance', 'margin', 'history', 'paths'):
        assert key in out
    assert len(out['links']) == 3 and out['links'][0] == 1.0
    assert 1.0 < (out['links'][1] + out['links'][2]) / out['far_distance'] < 1.1
    assert out['evaluations'] <= 60 and out['converged']


def test_human_output():
    code, out, _ = cli('optimize', *CASE, '--method', 'slsqp')
    assert code == 0 and 'optimum a1 a2 a3' in out and 'a3/a2' in out


def test_a_task_file_with_payload_and_limits(tmp_path):
    task = tmp_path / 'task.yaml'
    task.write_text(TASK)
    code, out, err = cli('optimize', '--task', task, '--json', '--urdf', tmp_path / 'arm.urdf')
    assert code == 0, err
    out = json.loads(out)
    assert [p['weight'] for p in out['paths']] == [1.0, 2.0]
    assert out['objective'] == pytest.approx(sum(p['weight'] * p['objective']
                                                 for p in out['paths']), rel=1e-12)
    for p in out['paths']:
        assert all(m is None or m >= -1e-6 for m in p['torque_margin'])
    import pinocchio as pin
    model = pin.buildModelFromUrdf(str(tmp_path / 'arm.urdf'))
    assert model.nq == 3
    # flags override the file's top-level values
    code, lighter, err = cli('optimize', '--task', task, '--payload', 0, '--json')
    assert code == 0 and json.loads(lighter)['objective'] < out['objective']
    code, torq, err = cli('torques', '--task', task, '--links', *out['links'], '--json')
    torq = json.loads(torq)
    assert len(torq['paths']) == 2
    assert torq['objective'] == pytest.approx(out['objective'], rel=1e-9)


def test_urdf_to_stdout_and_file(tmp_path):
    code, out, _ = cli('urdf', '--links', 1, 1, 0.9, '--payload', 0.5)
    assert code == 0 and out.startswith('<?xml') and 'payload' in out
    code, out, _ = cli('urdf', '--links', 1, 1, 0.9, '-o', tmp_path / 'a.urdf')
    assert code == 0 and (tmp_path / 'a.urdf').read_text().startswith('<?xml')


BAD = [
    (['torques', '--links', 1.0, -1.0, 1.0, *CASE], 'a2=-1.0'),
    (['torques', '--links', 1.0, 1.0, 1.0, '--start', 1.5, 0, 1, '--goal', 4, 0, 1,
      '--duration', 1.0], 'out of reach'),
    (['torques', '--links', 1.0, 1.0, 1.0, '--start', -1, 0, 1, '--goal', 1, 0, 1,
      '--duration', 1.0, '--samples', 11], 'z0 axis'),
    (['optimize', *CASE, '--samples', 1], 'samples=1'),
    (['optimize', *CASE, '--samples', 10 ** 9], 'samples='),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 0, 1, '--duration', 1.0], 'goal='),
    (['optimize', '--start', 'nan', 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0], 'start='),
    (['optimize', '--start', 'x', 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0],
     "--start='x': must be a real number"),
    (['optimize', *CASE, '--margin', 0.9], '--margin=0.9'),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1], '--duration'),
    (['optimize', *CASE, '--method', 'newton'], 'invalid choice'),
    (['optimize', *CASE, '--seed', -1], '--seed=-1'),
    (['optimize', *CASE, '--density', 'nan'], '--density=nan'),
    (['optimize', *CASE, '--gravity', 'inf'], '--gravity=inf'),
    (['optimize', *CASE, '--gravity', -9.81], '--gravity=-9.81'),
    (['optimize', *CASE, '--radius', 1e-300], '--radius='),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 1e-300],
     'duration='),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 1e300],
     'duration='),
    (['optimize', *CASE, '--method', 'dfp', '--json', '--torque-limits', 'a', 1, 1],
     "--torque-limits='a'"),
    (['optimize', *CASE, '--torque-limits', -1, 1, 1], '--torque-limits[0]=-1.0'),
    (['optimize', *CASE, '--max-evaluations', -5], '--max-evaluations=-5'),
    (['optimize', '--task', '/nonexistent/task.yaml'], 'task'),
    (['inspect', '/nonexistent.mcap'], 'no such file'),
    (['recover', '/nonexistent.mcap', 'out.mcap'], 'no such file'),
    (['sweep', '--jobs', -1], '--jobs=-1'),
    (['sweep', '--jobs', 1_000_000], '--jobs=1000000'),
    (['run', *CASE, '--dynamics-nodes', 0], '--dynamics-nodes=0'),
    (['run', *CASE, '--run-id', '../../x'], '--run-id='),
    (['run', *CASE, '--bag-dir', '/proc/x'], '--bag-dir='),
    (['run', *CASE, '--timeout', 'nan'], '--timeout=nan'),
    (['run', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 'nan'], 'duration=nan'),
    (['report', '/nonexistent-folder'], 'no such file'),
    (['frobnicate'], 'invalid choice'),
]


@pytest.mark.parametrize('args,needle', BAD)
def test_bad_arguments_give_one_line_and_exit_2(args, needle):
    code, out, err = cli(*args)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('dimopt: error:'), err
    assert needle in lines[0], lines[0]
    assert out == ''


def test_the_installed_command_says_the_same(tmp_path):
    res = run_cli('optimize', *CASE, '--seed', -1, check=False)
    assert res.returncode == 2 and res.stderr.count('\n') == 1 and 'Traceback' not in \
        res.stderr


def test_bad_task_files_name_the_key(tmp_path):
    cases = {'paths: []\n': 'paths', 'paths:\n  - {start: [1, 0, 1], goal: [1, 1, 1]}\n':
             'duration', 'paths:\n  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, '
             'weight: 0}\n': 'weight', 'colour: red\npaths: []\n': 'colour',
             'paths:\n  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: .nan}\n':
             'duration', '{{{': 'task'}
    for k, (text, needle) in enumerate(cases.items()):
        f = tmp_path / f't{k}.yaml'
        f.write_text(text)
        code, out, err = cli('optimize', '--task', f)
        assert code == 2 and err.count('\n') == 1 and needle in err, (text, err)


WORDS = st.sampled_from(['--start', '--goal', '--duration', '--peak-speed', '--samples',
                         '--gravity', '--margin', '--seed', '--method', '--links',
                         '--objective', '--density', '--radius', '--payload', '--json',
                         '--torque-limits', '--max-evaluations', '--elbow', '--profile',
                         '--acceleration', 'global', 'dfp', 'up', 'trapezoidal'])
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10 ** 12, 10 ** 12).map(str), st.text(max_size=5))


@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(['torques', 'optimize', 'urdf']),
       st.lists(st.one_of(WORDS, VALUES), max_size=14))
def test_any_command_line_gives_a_result_or_one_error_line(command, words):
    argv = [command, *words]
    if command == 'optimize':
        argv += ['--max-evaluations', '12']          # keeps each example short
    try:
        code, out, err = cli(*argv)
    except SystemExit as e:                         # --help, argparse's own exits
        assert e.code in (0, None)
        return
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('dimopt: error:'), (argv, err)
    else:
        assert out and math.isfinite(len(out))
