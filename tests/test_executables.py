"""The node executables resolve as ``ros2 run dimopt_ros <exe>`` does, and start."""
from __future__ import annotations

import os
import subprocess

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes

from conftest import executable
from dimopt_ros.wire import topics as T

NODES = ['trajectory_node', 'dynamics_node', 'optimizer_node']


def test_ament_index_lists_both_packages():
    packages = get_packages_with_prefixes()
    assert 'dimopt_ros' in packages and 'dimopt_msgs' in packages
    share = os.path.join(get_package_prefix('dimopt_ros'), 'share', 'dimopt_ros')
    assert os.path.exists(os.path.join(share, 'package.xml'))
    assert os.path.exists(os.path.join(share, 'launch', 'design_loop.launch.py'))


def test_every_executable_resolves_and_prints_help():
    """(all at once: each is an interpreter starting)"""
    paths = {exe: executable(exe) for exe in NODES + ['dimopt']}
    for exe, path in paths.items():
        assert os.access(path, os.X_OK), path
    runs = {exe: subprocess.Popen([path, '--help'], stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
            for exe, path in paths.items()}
    for exe, p in runs.items():
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0 and 'usage:' in out, (exe, err)


def test_trajectory_node_starts_and_publishes(procs, ros):
    node = ros.node('probe')
    got = []
    node.create_subscription(T.PATH.type, T.PATH.name, got.append, T.PATH.qos)
    procs.start('trajectory_node', 'trajectory_node', samples=11)
    ros.spin_until(lambda: got, what='the path of trajectory_node')
    assert len(got[0].times) == 12 and got[0].path_id      # 11 instants, the knot twice


def test_the_nodes_keep_running_until_interrupted(procs, ros):
    exes = ('dynamics_node', 'optimizer_node')
    started = {exe: procs.start(exe, exe) for exe in exes}
    probe = ros.node('probe')
    ros.spin_until(lambda: set(exes) <= set(probe.get_node_names()), what='the nodes')
    assert all(p.poll() is None for p in started.values())
    procs.expected_dead.update(exes)
    procs.stop_all()
    for exe, p in started.items():
        assert p.returncode == 0, procs.log(exe)


def test_the_nodes_take_the_packaged_fast_dds_profile_unless_one_is_set(monkeypatch):
    """run_node() points Fast DDS at config/fastdds_profiles.xml (installed in the
    package's share/) and asks for synchronous publication, only if the RMW is Fast DDS
    and the user set neither."""
    from dimopt_ros.nodes.main import use_dds_profile
    for key in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                'RMW_IMPLEMENTATION', 'RMW_FASTRTPS_PUBLICATION_MODE'):
        monkeypatch.delenv(key, raising=False)
    ours = use_dds_profile()
    assert os.environ['RMW_FASTRTPS_PUBLICATION_MODE'] == 'SYNCHRONOUS'
    monkeypatch.setenv('RMW_FASTRTPS_PUBLICATION_MODE', 'ASYNCHRONOUS')    # theirs stays
    assert use_dds_profile() == ours
    assert os.environ['RMW_FASTRTPS_PUBLICATION_MODE'] == 'ASYNCHRONOUS'
    assert ours and ours.endswith(os.path.join('share', 'dimopt_ros', 'config',
                                               'fastdds_profiles.xml'))
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == ours and os.path.isfile(ours)
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/elsewhere/theirs.xml')
    assert use_dds_profile() == '/elsewhere/theirs.xml'
    monkeypatch.delenv('FASTRTPS_DEFAULT_PROFILES_FILE')
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    assert use_dds_profile() is None and 'FASTRTPS_DEFAULT_PROFILES_FILE' not in os.environ


@pytest.mark.skipif(not os.path.isdir('/dev/shm'), reason='no /dev/shm')
def test_fast_dds_takes_the_profile_a_node_process_gets(procs, ros):
    """Fast DDS reads the profile (an unreadable one would be logged and ignored): a
    dynamics node's shared-memory segment is the profile's 4 MiB, not the default 512 KiB."""
    def big_segments() -> set:
        out = set()
        for name in os.listdir('/dev/shm'):
            try:
                if name.startswith('fastrtps_') and os.path.getsize(
                        os.path.join('/dev/shm', name)) >= 4 * 2 ** 20:
                    out.add(name)
            except OSError:       # a segment removed meanwhile
                pass
        return out
    before = big_segments()
    procs.start('dynamics_node', 'dyn_profile')
    ros.spin_until(lambda: big_segments() - before, timeout=30.0,
                   what='a 4 MiB shared-memory segment of the new dynamics node')


def test_a_bad_parameter_at_start_up_is_one_line_and_exit_2(procs):
    started = {}
    for exe, params, needle in (
            ('trajectory_node', {'duration': 1e-300}, 'duration'),
            ('dynamics_node', {'memory_mb': -1.0}, 'memory_mb'),
            ('optimizer_node', {'margin': 0.7}, 'margin'),
            ('optimizer_node', {'method': 'globl'}, 'method')):
        name = f'{exe}_{needle}'
        procs.expected_dead.add(name)
        started[name] = (exe, needle, procs.start(exe, name, **params))   # all at once
    for name, (exe, needle, p) in started.items():
        assert p.wait(timeout=60) == 2, procs.log(name)
        last = procs.log(name).strip().splitlines()[-1]
        assert last.startswith(f'{exe}: error:') and needle in last, last


def test_the_launch_file_reads_its_arguments_as_ros_does():
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        'design_loop', os.path.join(os.path.dirname(os.path.dirname(__file__)), 'launch',
                                    'design_loop.launch.py'))
    launch = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(launch)
    except ImportError as e:           # launch / launch_ros: not on PyPI
        pytest.skip(f'launch is not installed here ({e})')
    for text, value in (('True', True), ('true', True), ('TRUE', True), ('1', True),
                        ('False', False), ('no', False)):
        assert launch.ros_bool('autostart', text) is value
    with pytest.raises(ValueError, match='autostart'):
        launch.ros_bool('autostart', 'maybe')
