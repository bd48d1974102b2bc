"""The set-up: clear messages for missing tools, and an up-to-date tree rebuilds nothing."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

CHECK = os.path.join(ROOT, 'dimopt_ros', 'devtools', 'check_tools.py')


def _path_without(tmp_path, *missing):
    """A PATH holding links to the usual tools but ``missing``."""
    bindir = tmp_path / 'bin'
    bindir.mkdir()
    for tool in ('sh', 'cmake', 'cc', 'gcc', 'c++', 'g++', 'make', 'ninja', 'clang',
                 'clang++'):
        found = shutil.which(tool)
        if found and tool not in missing:
            os.symlink(found, bindir / tool)
    return str(bindir)


@pytest.mark.parametrize('missing,needle', [(('cmake',), 'cmake (3.16 or newer) not found'),
                                            (('cc', 'gcc', 'clang'), 'a C compiler'),
                                            (('c++', 'g++', 'clang++'), 'a C++ compiler')])
def test_missing_tool_is_named_with_how_to_get_it(tmp_path, missing, needle):
    env = dict(os.environ, PATH=_path_without(tmp_path, *missing))
    res = subprocess.run([sys.executable, CHECK], capture_output=True, text=True, env=env)
    assert res.returncode == 1
    assert needle in res.stderr and 'apt-get install' in res.stderr


def test_all_tools_present_passes():
    res = subprocess.run([sys.executable, CHECK], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_make_test_without_cmake_says_so_before_installing(tmp_path):
    """``make test`` in a clone with no venv and no cmake stops at the check, clearly."""
    clone = tmp_path / 'clone'
    subprocess.run(['git', 'clone', '-q', ROOT, str(clone)], check=True)
    path = _path_without(tmp_path, 'cmake')
    os.symlink(sys.executable, os.path.join(path, 'python3'))
    env = dict(os.environ, PATH=path)
    res = subprocess.run([shutil.which('make'), '-C', str(clone), 'test'],
                         capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode != 0
    assert 'missing: cmake' in res.stderr
    assert not (clone / '.venv').exists()


def test_set_up_is_up_to_date():
    """After set-up, ``make -q setup`` finds nothing to rebuild."""
    res = subprocess.run(['make', '-q', '-C', ROOT, 'setup'], capture_output=True, text=True)
    assert res.returncode == 0, 'make setup would rebuild: ' + res.stdout + res.stderr
