"""Design studies: the reduced paper study and its verdicts, figures, the HTML report,
and a sweep that resumes after SIGINT."""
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

from conftest import ROOT, WAIT, run_cli


@pytest.fixture(scope='module')
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp('study') / 'paper'
    res = json.loads(run_cli('sweep', '--preset', 'paper', '--reduced', '--json', '--out',
                             out).stdout)
    return out, res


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


def _check_png(path):
    img = Image.open(path)
    assert img.format == 'PNG' and img.size[0] >= 400 and img.size[1] >= 250
    pixels = np.asarray(img.convert('L'), dtype=float)
    assert pixels.std() > 10, f'{path} looks blank'
    axes = json.loads(img.text['Description'])
    assert axes and all(a['x'] and a['y'] for a in axes), (path, axes)


def test_report_embeds_every_figure(study):
    out, _ = study
    html_path = run_cli('report', out).stdout.strip()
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


def test_plot_and_report_of_a_recorded_run(tmp_path):
    bag = os.path.join(ROOT, 'bags', 'examples', 'paper_gravity.mcap')
    files = run_cli('plot', bag, '--out', tmp_path / 'plots').stdout.split()
    assert len(files) == 3
    for f in files:
        _check_png(f)
    html = run_cli('report', bag, '--out', tmp_path / 'run.html').stdout.strip()
    assert open(html, encoding='utf-8').read().count('data:image/png;base64,') == 3


def test_interrupted_sweep_resumes_without_redoing_cases(tmp_path):
    out = tmp_path / 'tables'
    cmd = [os.path.join(sys.prefix, 'bin', 'dimopt'), 'sweep', '--preset', 'paper-tables',
           '--jobs', '1', '--out', str(out)]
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
    res = subprocess.run(cmd + ['--json'], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    ids = [json.loads(line)['case_id'] for line in log.read_text().splitlines()]
    assert len(ids) == len(set(ids)) == 156
    assert ids[:len(first)] == first
    assert 'done' in res.stderr and f'{len(first) + 1}/156' in res.stderr


def test_sweep_through_the_graph_equals_in_process(tmp_path):
    """Two dynamics nodes share every case's evaluations; the optima are the in-process
    ones."""
    graph = tmp_path / 'graph'
    local = tmp_path / 'local'
    run_cli('sweep', '--preset', 'paper-figures', '--reduced', '--graph', 2, '--out', graph,
            '--json')
    run_cli('sweep', '--preset', 'paper-figures', '--reduced', '--out', local, '--json')
    g = {r['case_id']: r for r in json.loads((graph / 'results.json').read_text())}
    lo = {r['case_id']: r for r in json.loads((local / 'results.json').read_text())}
    assert g.keys() == lo.keys() and len(g) == 5
    for k, row in lo.items():
        assert not g[k]['error'], g[k]['error']
        for a in ('a1', 'a2', 'a3'):
            assert abs(g[k][a] - row[a]) <= 1e-6, (k, a)
        counts = g[k]['evaluations_per_node']
        assert len(counts) == 2 and min(counts.values()) > 0, counts
    bags = glob.glob(str(graph / 'bags' / '*.mcap'))
    # the optimiser takes a case's run while the recorder finishes the file of the one
    # before: every file is finished once the sweep is over (its nodes stopped)
    from dimopt_ros.recording.reader import is_finished
    assert len(bags) == 5 and all(is_finished(b) for b in bags)
