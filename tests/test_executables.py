"""The node executables resolve as ``ros2 run dimopt_ros <exe>`` does, and start."""
from __future__ import annotations

import os
import subprocess

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes
from dimopt_msgs.msg import CartesianPath

from conftest import executable
from dimopt_ros.interfaces import LATCHED_QOS, TOPIC_PATH

NODES = ['trajectory_node', 'dynamics_node', 'optimizer_node']


def test_ament_index_lists_both_packages():
    packages = get_packages_with_prefixes()
    assert 'dimopt_ros' in packages and 'dimopt_msgs' in packages
    share = os.path.join(get_package_prefix('dimopt_ros'), 'share', 'dimopt_ros')
    assert os.path.exists(os.path.join(share, 'package.xml'))
    assert os.path.exists(os.path.join(share, 'launch', 'design_loop.launch.py'))


@pytest.mark.parametrize('exe', NODES + ['dimopt'])
def test_executable_resolves_and_prints_help(exe):
    path = executable(exe)
    assert os.access(path, os.X_OK), path
    res = subprocess.run([path, '--help'], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert 'usage:' in res.stdout


def test_trajectory_node_starts_and_publishes(procs, ros):
    node = ros.node('probe')
    got = []
    node.create_subscription(CartesianPath, TOPIC_PATH, got.append, LATCHED_QOS)
    procs.start('trajectory_node', 'trajectory_node', samples=11)
    ros.spin_until(lambda: got, what='the path of trajectory_node')
    assert len(got[0].times) == 11 and got[0].path_id


@pytest.mark.parametrize('exe', ['dynamics_node', 'optimizer_node'])
def test_node_keeps_running_until_interrupted(procs, ros, exe):
    p = procs.start(exe, exe)
    probe = ros.node('probe')
    ros.spin_until(lambda: exe in probe.get_node_names(), what=f'{exe} to appear')
    assert p.poll() is None
    procs.stop_all()
    assert p.returncode == 0, procs.log(exe)
