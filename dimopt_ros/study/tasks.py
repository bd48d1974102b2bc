"""Task studies: a sweep over the parameters of a task file (``dimopt sweep --task FILE.yaml
--grid payload=0,0.5,1 --grid duration=0.5,1,2``).

Each ``--grid KEY=V1,V2,...`` is one axis; the cases are every combination of the axes'
values (their cartesian product, the first axis slowest), each applied in the axes' order
to the task file's task and material (:data:`GRID_KEYS` says what each key changes). A
bad axis (unknown key, a value that is not a finite number, an empty or repeated list, a
value the task cannot take) raises :class:`~dimopt_ros.core.errors.InvalidParameterError`
naming ``--grid KEY`` and the value. ROS-free.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import asdict, replace
from typing import Any, Optional

from ..core.case import Case
from ..core.errors import InvalidParameterError
from ..core.evaluate import Material
from ..core.search import SearchSettings
from ..core.task import Task, TaskPath
from .presets import StudyCase

MAX_CASES = 10_000
WEIGHT_KEY = re.compile(r'paths\[(\d+)\]\.weight')

# key -> (unit, what it changes); 'paths[K].weight' stands for every K of the task
GRID_KEYS = {
    'payload': ('kg', 'payload mass at the tool point (the task file\'s payload.mass)'),
    'duration': ('s', 'every path\'s task time T, set to the value (a path given by '
                      'peak_speed gets this duration instead; a trapezoidal path keeps '
                      'its acceleration)'),
    'time_scale': ('-', 'every path\'s timing scaled by the value: T x k, peak speed / k, '
                        'acceleration / k^2 (the same profiles, slower or faster)'),
    'gravity': ('m/s^2', 'gravity along -z0'),
    'paths[K].weight': ('-', 'the weight of path K (counted from 0, as in the task file\'s '
                             'error messages; quote it in a shell: \'paths[1].weight=1,2\')'),
    'torque_scale': ('-', 'the task\'s torque limits times the value (the task needs '
                          'limits)'),
    'density': ('kg/m', 'mass per unit length of every link'),
    'radius': ('m', 'radius of every link'),
    'samples': ('-', 'every path\'s number of instants N (an integer)'),
}


def describe_keys() -> str:
    """One line per key, for ``--help``."""
    return '; '.join(f'{k} [{u}]: {what}' for k, (u, what) in GRID_KEYS.items())


def _known_key(key: str) -> bool:
    return key in GRID_KEYS or WEIGHT_KEY.fullmatch(key) is not None


def unit_of(key: str) -> str:
    return GRID_KEYS['paths[K].weight' if WEIGHT_KEY.fullmatch(key) else key][0]


def parse_grid(texts) -> list[tuple[str, tuple]]:
    """``[(key, values)]`` of ``--grid KEY=V1,V2,...`` arguments, checked: a known key
    given once, at least one value, each a finite number (integers for ``samples``),
    none repeated."""
    axes: list = []
    for text in texts or ():
        key, eq, rest = str(text).partition('=')
        key = key.strip()
        if not eq:
            raise InvalidParameterError('--grid', text, 'must be KEY=V1,V2,... (keys: '
                                        f'{", ".join(GRID_KEYS)})')
        if not _known_key(key):
            raise InvalidParameterError('--grid', key, f'unknown key (known: '
                                        f'{", ".join(GRID_KEYS)})')
        if key in (k for k, _ in axes):
            raise InvalidParameterError(f'--grid {key}', rest, 'given twice: give every '
                                        'value of a key in one --grid')
        parts = [p.strip() for p in rest.split(',')]
        if parts == ['']:
            raise InvalidParameterError(f'--grid {key}', rest, 'must list at least one '
                                        'value (KEY=V1,V2,...)')
        values = []
        for p in parts:
            try:
                v = float(p)
            except ValueError:
                raise InvalidParameterError(f'--grid {key}', p, 'must be a number') from None
            if not math.isfinite(v):
                raise InvalidParameterError(f'--grid {key}', v, 'must be finite')
            if key == 'samples':
                if v != int(v):
                    raise InvalidParameterError(f'--grid {key}', v, 'must be an integer')
                v = int(v)
            if v in values:
                raise InvalidParameterError(f'--grid {key}', v, 'is listed twice')
            values.append(v)
        axes.append((key, tuple(values)))
    return axes


def _spec_changed(task: Task, key: str, value, change) -> Task:
    """The task with ``change(spec)`` applied to every path's PathSpec."""
    paths = []
    for i, tp in enumerate(task.paths):
        if tp.spec is None:
            raise InvalidParameterError(f'--grid {key}', value, f'path {i} is given as '
                                        'samples, not by its end points and timing')
        try:
            spec = change(tp.spec)
        except InvalidParameterError as e:
            raise InvalidParameterError(f'--grid {key}', value, f'paths[{i}].{e.field}: '
                                        f'{e.reason}') from None
        paths.append(TaskPath(spec, tp.weight))
    return Task(tuple(paths), torque_limits=task.torque_limits)


def _material(material: Material, key: str, value, field: str) -> Material:
    try:
        return replace(material, **{field: value})
    except InvalidParameterError as e:
        raise InvalidParameterError(f'--grid {key}', value, e.reason) from None


def apply(task: Task, material: Material, key: str, value) -> tuple[Task, Material]:
    """``(task, material)`` with grid key ``key`` set to ``value`` (see GRID_KEYS)."""
    if key == 'payload':
        return task, _material(material, key, value, 'payload_mass')
    if key == 'gravity':
        return task, _material(material, key, value, 'gravity')
    if key == 'density':
        return task, _material(material, key, value, 'mass_per_length')
    if key == 'radius':
        return task, _material(material, key, value, 'radius')
    if key == 'duration':
        if not value > 0:
            raise InvalidParameterError(f'--grid {key}', value, 'must be > 0')

        def set_duration(s):
            if s.profile == 'triangular':
                return replace(s, duration=value, peak_speed=None, acceleration=None)
            return replace(s, duration=value, peak_speed=None)
        return _spec_changed(task, key, value, set_duration), material
    if key == 'time_scale':
        if not value > 0:
            raise InvalidParameterError(f'--grid {key}', value, 'must be > 0')

        def scale(s):
            return replace(s, duration=None if s.duration is None else s.duration * value,
                           peak_speed=None if s.peak_speed is None else s.peak_speed / value,
                           acceleration=None if s.acceleration is None
                           else s.acceleration / value ** 2)
        return _spec_changed(task, key, value, scale), material
    if key == 'samples':
        return _spec_changed(task, key, value, lambda s: replace(s, samples=value)), material
    if key == 'torque_scale':
        if task.torque_limits is None:
            raise InvalidParameterError(f'--grid {key}', value, 'the task has no torque '
                                        'limits to scale (limits: {torque: [...]})')
        if not value > 0:
            raise InvalidParameterError(f'--grid {key}', value, 'must be > 0')
        return Task(task.paths, torque_limits=tuple(v * value for v in task.torque_limits)), \
            material
    weight = WEIGHT_KEY.fullmatch(key)
    assert weight is not None            # parse_grid let only known keys through
    k = int(weight.group(1))
    if k >= len(task):
        raise InvalidParameterError(f'--grid {key}', value, f'the task has {len(task)} '
                                    f'path(s): K must be 0 to {len(task) - 1}')
    if not value > 0:
        raise InvalidParameterError(f'--grid {key}', value, 'must be > 0')
    paths = list(task.paths)
    paths[k] = TaskPath(paths[k].source, value)
    return Task(tuple(paths), torque_limits=task.torque_limits), material


def _token(key: str, value) -> str:
    m = WEIGHT_KEY.fullmatch(key)
    name = f'w{m.group(1)}-' if m else key
    return f'{name}{value:.12g}'.replace('+', '')


def case_id(labels: dict) -> str:
    """A safe, stable id from the swept values (a hash of them when that is too long)."""
    text = '_'.join(_token(k, v) for k, v in labels.items())
    if len(text) <= 50:
        return text
    digest = hashlib.sha1(json.dumps(list(labels.items())).encode()).hexdigest()[:10]
    return f'task-{digest}'


def task_cases(task: Task, material: Material, axes, search: Optional[SearchSettings] = None
               ) -> list[StudyCase]:
    """Every combination of the axes' values applied to the task and material."""
    search = search or SearchSettings()
    count = math.prod(len(v) for _, v in axes)
    if count > MAX_CASES:
        raise InvalidParameterError('--grid', count, f'makes more than {MAX_CASES} cases')
    for key, values in axes:          # each value alone first: the error names it
        for v in values:
            apply(task, material, key, v)
    combos: list[tuple[tuple[str, Any], ...]] = [()]
    for key, values in axes:
        combos = [c + ((key, v),) for c in combos for v in values]
    out = []
    for combo in combos:
        t, m = task, material
        for key, v in combo:
            t, m = apply(t, m, key, v)
        labels = {'study': 'task', **dict(combo)}
        out.append(StudyCase(case_id(dict(combo)), labels, Case(t, m, search)))
    return out


def task_assumptions(file: str, task: Task, material: Material, axes) -> dict:
    """What a task study holds fixed and what it sweeps (saved as assumptions.json)."""
    return {'what': f'a sweep of the task file {file} over '
                    + ', '.join(f'{k} [{unit_of(k)}]' for k, _ in axes),
            'task file': file, 'task': task.to_dict(), 'material': asdict(material),
            'grid': {k: list(v) for k, v in axes},
            'keys': {k: GRID_KEYS['paths[K].weight' if WEIGHT_KEY.fullmatch(k) else k][1]
                     for k, _ in axes},
            'search': 'global (grid + trust-region refinement), the defaults'}
