"""The ``dimopt`` command line: its JSON contract, human output and one-line errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import run_cli

CASE = ['--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0]


def test_torques_json_contract_and_backends_agree():
    args = ['torques', '--links', 1.0, 1.0, 0.9, *CASE, '--samples', 51, '--gravity', 9.81,
            '--json']
    a = json.loads(run_cli(*args).stdout)
    b = json.loads(run_cli(*args, '--backend', 'pinocchio').stdout)
    assert set(a) >= {'t', 'q', 'qd', 'qdd', 'tau', 'objective', 'links'}
    assert len(a['t']) == 51 and np.shape(a['tau']) == (51, 3) and np.shape(a['q']) == (51, 3)
    np.testing.assert_allclose(a['tau'], b['tau'], rtol=1e-9, atol=1e-9)
    assert a['objective'] == pytest.approx(b['objective'], rel=1e-9)


def test_optimize_json_contract():
    out = json.loads(run_cli('optimize', *CASE, '--json').stdout)
    for key in ('links', 'ratio', 'objective', 'evaluations', 'converged', 'far_distance',
                'near_distance', 'margin', 'history'):
        assert key in out
    assert len(out['links']) == 3 and out['links'][0] == 1.0
    assert 1.0 < (out['links'][1] + out['links'][2]) / out['far_distance'] < 1.1
    assert out['evaluations'] >= len(out['history']) - 1 > 0


def test_human_output():
    out = run_cli('optimize', *CASE, '--method', 'slsqp').stdout
    assert 'optimum a1 a2 a3' in out and 'a3/a2' in out


@pytest.mark.parametrize('args,needle', [
    (['torques', '--links', 1.0, -1.0, 1.0, *CASE], 'a2=-1.0'),
    (['torques', '--links', 1.0, 1.0, 1.0, '--start', 1.5, 0, 1, '--goal', 4, 0, 1,
      '--duration', 1.0], 'out of reach'),
    (['torques', '--links', 1.0, 1.0, 1.0, '--start', -1, 0, 1, '--goal', 1, 0, 1,
      '--duration', 1.0, '--samples', 11], 'z0 axis'),
    (['optimize', *CASE, '--samples', 1], 'samples=1'),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 0, 1, '--duration', 1.0], 'goal='),
    (['optimize', '--start', 'nan', 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0],
     'start='),
    (['optimize', *CASE, '--margin', 0.9], 'margin=0.9'),
    (['optimize', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1], 'one of the arguments'),
    (['optimize', *CASE, '--method', 'newton'], 'invalid choice'),
    (['frobnicate'], 'invalid choice'),
])
def test_bad_arguments_give_one_line_and_exit_2(args, needle):
    res = run_cli(*args, check=False)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('dimopt: error:'), res.stderr
    assert needle in lines[0]
    assert res.stdout == ''
