"""The numerical core is ROS-free: importing all of it (and the other ROS-free modules)
loads no rclpy and no message package."""
from __future__ import annotations

import subprocess
import sys

CODE = '''
import importlib, pkgutil, sys
import dimopt_ros.core as core
for m in pkgutil.iter_modules(core.__path__):
    importlib.import_module(f'dimopt_ros.core.{m.name}')
import dimopt_ros.wire.names, dimopt_ros.loop.config, dimopt_ros.graph
EXTRA
bad = sorted(m for m in sys.modules if m.split('.')[0] in
             ('rclpy', 'rosidl_runtime_py', 'dimopt_msgs', 'std_msgs'))
print(len([m for m in sys.modules if m.startswith('dimopt_ros.core.')]), ','.join(bad))
'''


def _run(extra: str = '') -> list:
    out = subprocess.run([sys.executable, '-c', CODE.replace('EXTRA', extra)],
                         capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_core_imports_no_ros():
    words = _run()
    assert int(words[0]) >= 15 and len(words) == 1, words


def test_the_check_can_fail():
    assert 'rclpy' in _run('import rclpy')[-1]
