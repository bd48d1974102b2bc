"""ros2msg schema text and type hashes of installed message types, as rosbag2 writes them.

The schema is the type's own ``.msg`` text, then each dependency once, each after a line
of 80 ``=`` and ``MSG: pkg/Type``. The type hash (RIHS01) is read from the type
description JSON that rosidl installs beside the ``.msg`` file.
"""
from __future__ import annotations

import json
import os
import re
from functools import lru_cache

from ament_index_python.packages import get_package_share_directory

from .errors import RecordingError

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
              'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
SEPARATOR = '=' * 80


def _msg_file(type_name: str, ext: str) -> str:
    pkg, _, name = type_name.partition('/')
    name = name.split('/')[-1]
    path = os.path.join(get_package_share_directory(pkg), 'msg', f'{name}.{ext}')
    if not os.path.exists(path):
        raise RecordingError(f'no {ext} file for {type_name} at {path}')
    return path


def _dependencies(pkg: str, text: str) -> list[str]:
    deps = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = re.split(r'\s+', line)[0]
        if '=' in line.split(None, 1)[-1] and re.match(r'^\S+\s+\S+\s*=', line):
            continue   # a constant
        base = re.sub(r'(\[[^\]]*\]|<=\d+)$', '', field_type)
        base = re.sub(r'<=\d+', '', base)
        if base in PRIMITIVES:
            continue
        full = base if '/' in base else f'{pkg}/{base}'
        if base == 'Header':
            full = 'std_msgs/Header'
        deps.append(full)
    return deps


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """Full ros2msg text of ``pkg/Type`` (or ``pkg/msg/Type``) with its dependencies."""
    pkg, _, name = type_name.partition('/')
    name = name.split('/')[-1]
    with open(_msg_file(f'{pkg}/{name}', 'msg'), encoding='utf-8') as f:
        main = f.read().rstrip('\n')
    seen, order, todo = set(), [], _dependencies(pkg, main)
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, _, dname = dep.partition('/')
        with open(_msg_file(dep, 'msg'), encoding='utf-8') as f:
            text = f.read().rstrip('\n')
        order.append((dep, text))
        todo.extend(_dependencies(dpkg, text))
    parts = [main] + [f'{SEPARATOR}\nMSG: {dep}\n{text}' for dep, text in order]
    return '\n'.join(parts) + '\n'


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of ``pkg/Type``."""
    pkg, _, name = type_name.partition('/')
    name = name.split('/')[-1]
    with open(_msg_file(f'{pkg}/{name}', 'json'), encoding='utf-8') as f:
        data = json.load(f)
    for entry in data['type_hashes']:
        if entry['type_name'] == f'{pkg}/msg/{name}':
            return entry['hash_string']
    raise RecordingError(f'no type hash for {type_name}')


def ros_type_name(msg_class) -> str:
    """``pkg/msg/Type`` of a generated message class (what rosbag2 stores)."""
    module = msg_class.__module__.split('.')
    return f'{module[0]}/msg/{msg_class.__name__}'
