"""Packaging: every package the code imports is declared in package.xml (what rosdep and
colcon read), and colcon test finds the test suite (setup.py declares pytest)."""
from __future__ import annotations

import ast
import os
import re
import sys

from conftest import ROOT

# import name -> package.xml key (rosdep); None: the standard library or our own
KEYS = {'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces',
        'builtin_interfaces': 'builtin_interfaces', 'std_msgs': 'std_msgs',
        'geometry_msgs': 'geometry_msgs', 'nav_msgs': 'nav_msgs', 'sensor_msgs': 'sensor_msgs',
        'trajectory_msgs': 'trajectory_msgs', 'visualization_msgs': 'visualization_msgs',
        'action_msgs': 'action_msgs', 'unique_identifier_msgs': 'unique_identifier_msgs',
        'ament_index_python': 'ament_index_python',
        'launch': 'launch', 'launch_ros': 'launch_ros', 'numpy': 'python3-numpy',
        'scipy': 'python3-scipy', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
        'zstandard': 'python3-zstandard', 'pinocchio': 'pinocchio', 'mcap': 'python3-mcap',
        'mcap_ros2': 'python3-mcap', 'dimopt_msgs': 'dimopt_msgs', 'dimopt_ros': None}


def imported_modules() -> set:
    found = set()
    for folder in ('dimopt_ros', 'launch'):
        for base, _, files in os.walk(os.path.join(ROOT, folder)):
            for name in files:
                if name.endswith('.py'):
                    with open(os.path.join(base, name), encoding='utf-8') as f:
                        tree = ast.parse(f.read())
                    for node in ast.walk(tree):
                        if isinstance(node, ast.Import):
                            found |= {a.name.split('.')[0] for a in node.names}
                        elif isinstance(node, ast.ImportFrom) and node.level == 0:
                            found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names)


def test_every_imported_package_is_declared_in_package_xml():
    with open(os.path.join(ROOT, 'package.xml'), encoding='utf-8') as f:
        declared = set(re.findall(r'<(?:exec_)?depend>([^<]+)</', f.read()))
    used = imported_modules()
    unknown = used - set(KEYS)
    assert not unknown, f'imported but not mapped to a rosdep key here: {sorted(unknown)}'
    missing = {KEYS[m] for m in used if KEYS[m] and KEYS[m] not in declared}
    assert not missing, f'imported but not declared in package.xml: {sorted(missing)}'


def test_colcon_test_finds_pytest():
    with open(os.path.join(ROOT, 'setup.py'), encoding='utf-8') as f:
        text = f.read()
    assert re.search(r"tests_require=\[[^\]]*'pytest'", text)
    with open(os.path.join(ROOT, 'setup.cfg'), encoding='utf-8') as f:
        assert 'testpaths = tests' in f.read()
