"""A task: the moves an arm repeats (several paths with weights) and its motors' torque
limits; and the YAML task file.

The objective of a task is sum_k w_k f_k over its paths for ``effort``, ``rms`` and
``energy`` (``peak``: the largest over the paths); a design must reach every path; with
``torque_limits`` every joint's torque must stay within +-tau_max,i [N m] along every
path. One path is a task of one (:meth:`Task.of`). Each path of a task is a
:class:`TaskPath` (its PathSpec or sampled Path, and its weight).

The task file (issue 18; every key but ``paths`` optional):

    gravity: 9.81                  # m/s^2 along -z0 (default 0)
    payload: {mass: 0.5, inertia: [0.001, 0.001, 0.001]}   # kg; kg m^2 about its centre
    limits: {torque: [60, 90, 40]} # N m per joint
    paths:
      - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0, weight: 1.0}
      - {start: [1.5, 1, 1], goal: [1.0, 0.2, 0.6], peak_speed: 1.5, weight: 2.0,
         profile: trapezoidal, acceleration: 4.0, samples: 101}

:func:`load_task` returns a :class:`TaskFile`: the task and the file's material values
(``gravity``, ``payload_mass``, ``payload_inertia``: only those the file gives), for the
caller to merge with its own (command-line flags override the file). A torque limit of
``.inf`` (or null) is no limit on that joint. A bad file raises
:class:`~dimopt_ros.core.errors.InvalidParameterError` naming the key, e.g.
``paths[1].weight``.

Over 300 lines: the task and its file belong together; checking every key of the file
with a reason naming it is most of the module.
"""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Iterator, Optional, Union, cast

import numpy as np

from .errors import InvalidParameterError
from .trajectory import Path, PathSpec, make_path, path_from_arrays

PATH_KEYS = ('start', 'goal', 'duration', 'peak_speed', 'acceleration', 'profile',
             'samples', 'weight')
TOP_KEYS = ('gravity', 'payload', 'limits', 'paths')
MAX_PATHS = 1000


def _number(key: str, value: Any, positive: bool = False, non_negative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(key, value, 'must be a number')
    v = float(value)
    if not math.isfinite(v):
        raise InvalidParameterError(key, value, 'must be finite')
    if positive and v <= 0.0:
        raise InvalidParameterError(key, value, 'must be > 0')
    if non_negative and v < 0.0:
        raise InvalidParameterError(key, value, 'must be >= 0')
    return v


def _vector(key: str, value: Any, n: int = 3, positive: bool = False,
            non_negative: bool = False) -> tuple[float, ...]:
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, '__len__') \
            or len(value) != n:
        raise InvalidParameterError(key, value, f'must be a list of {n} numbers')
    return tuple(_number(f'{key}[{i}]', v, positive, non_negative)
                 for i, v in enumerate(value))


def _limits(key: str, value: Any) -> Optional[tuple[float, ...]]:
    """Torque limits: 3 values > 0 [N m], inf = no limit on that joint (None if none)."""
    if value is None:
        return None
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, '__len__') \
            or len(value) != 3:
        raise InvalidParameterError(key, value, 'must be a list of 3 numbers')
    out = []
    for i, v in enumerate(value):
        if v is None:
            v = math.inf
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise InvalidParameterError(f'{key}[{i}]', v, 'must be a number')
        v = float(v)
        if math.isnan(v) or v <= 0.0:
            raise InvalidParameterError(f'{key}[{i}]', v, 'must be > 0 (inf: no limit)')
        out.append(v)
    return tuple(out) if any(math.isfinite(v) for v in out) else None


@dataclass(frozen=True)
class TaskPath:
    """One move of a task: a :class:`PathSpec` (sampled when needed) or an already
    sampled :class:`Path`, and its weight w > 0."""

    source: Union[PathSpec, Path]
    weight: float = 1.0
    _sampled: list[Path] = field(default_factory=list, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.source, TaskPath):
            raise InvalidParameterError('path', 'TaskPath', 'must be a PathSpec or a Path')
        if not isinstance(self.source, (PathSpec, Path)):
            raise InvalidParameterError('path', type(self.source).__name__,
                                        'must be a PathSpec or a Path')
        object.__setattr__(self, 'weight', _number('weight', self.weight, positive=True))

    @property
    def spec(self) -> Optional[PathSpec]:
        """The spec of the path (None for a path given as arrays)."""
        return self.source if isinstance(self.source, PathSpec) else self.source.spec

    @property
    def path(self) -> Path:
        """The sampled path (made once)."""
        if isinstance(self.source, Path):
            return self.source
        if not self._sampled:
            self._sampled.append(make_path(self.source))
        return self._sampled[0]

    def to_dict(self) -> dict[str, Any]:
        if self.spec is not None:
            return {'spec': asdict(self.spec), 'weight': self.weight}
        p = self.source
        assert isinstance(p, Path)          # a PathSpec is its own spec
        return {'arrays': {'times': p.times.tolist(), 'positions': p.positions.tolist(),
                           'velocities': p.velocities.tolist(),
                           'accelerations': p.accelerations.tolist()},
                'weight': self.weight}

    @classmethod
    def from_dict(cls, d: Any, where: str = 'path') -> 'TaskPath':
        if not isinstance(d, dict):
            raise InvalidParameterError(where, d, 'must be a mapping (spec or arrays)')
        source: Union[PathSpec, Path]
        if 'spec' in d:
            source = _spec_from_dict(d['spec'], where)
        elif 'arrays' in d:
            a = d['arrays']
            source = path_from_arrays(a['times'], a['positions'], a['velocities'],
                                      a['accelerations'])
        else:
            raise InvalidParameterError(where, d, 'needs spec or arrays')
        return cls(source, d.get('weight', 1.0))


@dataclass(frozen=True)
class Task:
    """Paths (each a :class:`TaskPath`: a PathSpec or a sampled Path, and its weight
    w > 0) and optional per-joint torque limits ``torque_limits`` [N m] (3 values > 0;
    inf: no limit on that joint; None: no limits; keyword only). A PathSpec or Path given
    in ``paths`` is a TaskPath of weight 1."""

    paths: tuple[TaskPath, ...]
    torque_limits: Optional[tuple[float, ...]] = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        paths: Any = self.paths             # what was given: normalised here
        if isinstance(paths, (PathSpec, Path, TaskPath)):
            paths = (paths,)
        if isinstance(paths, (str, bytes, dict)) or not hasattr(paths, '__iter__'):
            raise InvalidParameterError('paths', paths, 'must be a list of paths')
        paths = tuple(paths)
        if not paths:
            raise InvalidParameterError('paths', [], 'must hold at least one path')
        if len(paths) > MAX_PATHS:
            raise InvalidParameterError('paths', len(paths), f'more than {MAX_PATHS} paths')
        out = []
        for i, p in enumerate(paths):
            if isinstance(p, (PathSpec, Path)):
                p = TaskPath(p)
            if not isinstance(p, TaskPath):
                raise InvalidParameterError(f'paths[{i}]', type(p).__name__,
                                            'must be a TaskPath, a PathSpec or a Path')
            out.append(p)
        object.__setattr__(self, 'paths', tuple(out))
        object.__setattr__(self, 'torque_limits', _limits('torque_limits',
                                                          self.torque_limits))

    @classmethod
    def of(cls, what: Union['Task', TaskPath, PathSpec, Path],
           torque_limits: Optional[tuple[float, ...]] = None) -> 'Task':
        """A task from a Task (itself, with ``torque_limits`` if given), a TaskPath, a
        PathSpec or a Path (a task of one)."""
        if isinstance(what, Task):
            return what if torque_limits is None else cls(what.paths,
                                                          torque_limits=torque_limits)
        # a PathSpec or Path becomes a TaskPath in __post_init__
        return cls(cast('tuple[TaskPath, ...]', (what,)), torque_limits=torque_limits)

    @classmethod
    def from_paths(cls, paths: Iterable[Union[PathSpec, Path]],
                   weights: Optional[Iterable[float]] = None,
                   torque_limits: Optional[tuple[float, ...]] = None) -> 'Task':
        """A task from PathSpecs / Paths and their weights (default 1 each)."""
        paths = tuple(paths)
        weights = (1.0,) * len(paths) if weights is None else tuple(weights)
        if len(weights) != len(paths):
            raise InvalidParameterError('weights', weights,
                                        f'must hold one weight per path ({len(paths)})')
        out = []
        for i, (p, w) in enumerate(zip(paths, weights)):
            try:
                out.append(TaskPath(p, w))
            except InvalidParameterError as e:
                raise InvalidParameterError(f'paths[{i}].{e.field}', e.value,
                                            e.reason) from None
        return cls(tuple(out), torque_limits=torque_limits)

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def weights(self) -> tuple[float, ...]:
        return tuple(p.weight for p in self.paths)

    def sampled(self) -> list[Path]:
        """The paths sampled (each made once)."""
        return [p.path for p in self.paths]

    def specs(self) -> list[Optional[PathSpec]]:
        """The spec of each path (None for a path given as arrays)."""
        return [p.spec for p in self.paths]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (sampled paths without a spec as their arrays; a joint without
        a limit as null)."""
        return {'paths': [p.to_dict() for p in self.paths],
                'torque_limits': None if self.torque_limits is None else
                [v if math.isfinite(v) else None for v in self.torque_limits]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'Task':
        paths = [TaskPath.from_dict(p, f'paths[{i}]') for i, p in enumerate(d.get('paths', []))]
        limits = d.get('torque_limits')
        return cls(tuple(paths), torque_limits=tuple(limits) if limits is not None else None)


def _spec_from_dict(d: Any, where: str = 'path') -> PathSpec:
    if not isinstance(d, dict):
        raise InvalidParameterError(where, d, 'must be a mapping of PathSpec fields')
    d = dict(d)
    for key in ('start', 'goal'):
        if isinstance(d.get(key), list):
            d[key] = tuple(d[key])
    try:
        return PathSpec(**d)
    except TypeError as e:          # an unknown or missing field
        raise InvalidParameterError(where, sorted(d), str(e)) from None


# -- the task file -----------------------------------------------------------------------
def _path_from_mapping(i: int, entry: Any) -> tuple[PathSpec, float]:
    where = f'paths[{i}]'
    if not isinstance(entry, dict):
        raise InvalidParameterError(where, entry, 'must be a mapping of path keys')
    for key in entry:
        if key not in PATH_KEYS:
            raise InvalidParameterError(f'{where}.{key}', entry[key],
                                        f'unknown key (known: {", ".join(PATH_KEYS)})')
    for key in ('start', 'goal'):
        if key not in entry:
            raise InvalidParameterError(f'{where}.{key}', None, 'missing')
    kwargs: dict[str, Any] = {'start': _vector(f'{where}.start', entry['start']),
                              'goal': _vector(f'{where}.goal', entry['goal'])}
    for key in ('duration', 'peak_speed', 'acceleration'):
        if entry.get(key) is not None:
            kwargs[key] = _number(f'{where}.{key}', entry[key], positive=True)
    if 'profile' in entry:
        if not isinstance(entry['profile'], str):
            raise InvalidParameterError(f'{where}.profile', entry['profile'],
                                        'must be a string')
        kwargs['profile'] = entry['profile']
    if 'samples' in entry:
        n = entry['samples']
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise InvalidParameterError(f'{where}.samples', n, 'must be an integer')
        kwargs['samples'] = int(n)
    if not any(k in kwargs for k in ('duration', 'peak_speed', 'acceleration')):
        raise InvalidParameterError(f'{where}.duration', None,
                                    'missing: give duration or peak_speed (or acceleration)')
    weight = _number(f'{where}.weight', entry.get('weight', 1.0), positive=True)
    try:
        spec = PathSpec(**kwargs)
    except InvalidParameterError as e:
        raise InvalidParameterError(f'{where}.{e.field}', e.value, e.reason) from None
    return spec, weight


@dataclass(frozen=True)
class TaskFile:
    """A loaded task file: the task and the file's material values (``gravity``,
    ``payload_mass``, ``payload_inertia``: only those it gives). Unpacks as
    ``task, material = load_task(...)``."""

    task: Task
    material: dict[str, Any]

    def __iter__(self) -> Iterator[Any]:
        return iter((self.task, self.material))


def task_from_mapping(data: Any) -> TaskFile:
    """The task of a parsed task file and its material values (``gravity``,
    ``payload_mass``, ``payload_inertia``; only those given)."""
    if not isinstance(data, dict):
        raise InvalidParameterError('task', data, 'must be a mapping with a paths list')
    for key in data:
        if key not in TOP_KEYS:
            raise InvalidParameterError(str(key), data[key],
                                        f'unknown key (known: {", ".join(TOP_KEYS)})')
    material: dict[str, Any] = {}
    if data.get('gravity') is not None:
        material['gravity'] = _number('gravity', data['gravity'], non_negative=True)
    if data.get('payload') is not None:
        payload = data['payload']
        if not isinstance(payload, dict):
            raise InvalidParameterError('payload', payload, 'must be a mapping {mass, inertia}')
        for key in payload:
            if key not in ('mass', 'inertia'):
                raise InvalidParameterError(f'payload.{key}', payload[key],
                                            'unknown key (known: mass, inertia)')
        if 'mass' not in payload:
            raise InvalidParameterError('payload.mass', None, 'missing')
        material['payload_mass'] = _number('payload.mass', payload['mass'],
                                           non_negative=True)
        if payload.get('inertia') is not None:
            material['payload_inertia'] = _vector('payload.inertia', payload['inertia'],
                                                  non_negative=True)
    limits = None
    if data.get('limits') is not None:
        lim = data['limits']
        if not isinstance(lim, dict):
            raise InvalidParameterError('limits', lim, 'must be a mapping {torque}')
        for key in lim:
            if key != 'torque':
                raise InvalidParameterError(f'limits.{key}', lim[key],
                                            'unknown key (known: torque)')
        if lim.get('torque') is not None:
            limits = _limits('limits.torque', lim['torque'])
    if 'paths' not in data:
        raise InvalidParameterError('paths', None, 'missing')
    entries = data['paths']
    if not isinstance(entries, list):
        raise InvalidParameterError('paths', entries, 'must be a list of paths')
    if not entries:
        raise InvalidParameterError('paths', [], 'must hold at least one path')
    if len(entries) > MAX_PATHS:
        raise InvalidParameterError('paths', len(entries), f'more than {MAX_PATHS} paths')
    paths = tuple(TaskPath(*_path_from_mapping(i, e)) for i, e in enumerate(entries))
    return TaskFile(Task(paths, torque_limits=limits), material)


def parse_task(text: str, name: str = 'task') -> TaskFile:
    """The task (and material values) of task-file text (YAML)."""
    import yaml
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise InvalidParameterError(name, 'YAML', f'not a valid task file: {e}') from None
    return task_from_mapping(data)


def load_task(path: Union[str, os.PathLike[str]]) -> TaskFile:
    """The task (and material values) of the task file at ``path``."""
    try:
        with open(path, encoding='utf-8') as f:
            text = f.read()
    except OSError as e:
        raise InvalidParameterError('task', str(path), f'cannot read: {e.strerror}') from None
    return parse_task(text, 'task')
