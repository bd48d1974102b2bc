"""The command line's shared arguments, derived from the settings declarations (the same
names' documentation and bounds as the node parameters), and their checked conversion
into the core's values. Every bad value is an error naming the flag: ``--duration=nan:
must be finite``.
"""
from __future__ import annotations

import argparse
import math
import re
from typing import Optional

from ..core.errors import InvalidParameterError
from ..core.evaluate import Material
from ..core.search import SearchSettings
from ..core.settings import kind_of, specs
from ..core.trajectory import PROFILES, PathSpec
from ..loop.config import FLAG_NAMES, run_settings_fields

# flag -> (settings class, field): the search and the model, as the optimiser's parameters
SETTING_FLAGS = {FLAG_NAMES.get(f, '--' + f.replace('_', '-')): (c, f)
                 for c, f in run_settings_fields() if f != 'torque_limits'}
FIELD_FLAGS = {f: flag for flag, (_, f) in SETTING_FLAGS.items()}
FIELD_FLAGS.update({'duration': '--duration', 'peak_speed': '--peak-speed',
                    'acceleration': '--acceleration', 'samples': '--samples',
                    'start': '--start', 'goal': '--goal', 'profile': '--profile',
                    'torque_limits': '--torque-limits', 'links': '--links'})


def real(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: must be a real number') from None


def whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: must be an integer') from None


class UsageError(Exception):
    """A bad command line: one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message: str):
        found = re.match(r'argument (\S+?)(?:/\S+)?: (.*)', message)
        if found and found.group(2).startswith("'"):
            message = f'{found.group(1)}={found.group(2)}'
        raise UsageError(message)


def named(e: InvalidParameterError) -> str:
    """The error with the field named as its flag (``mass_per_length`` -> ``--density``)."""
    base, _, rest = e.field.partition('[')
    flag = FIELD_FLAGS.get(base)
    return f'{flag}{"[" + rest if rest else ""}={e.value!r}: {e.reason}' if flag else str(e)


def writable_folder(flag: str, folder: str) -> str:
    """``folder`` made if missing and tried with a file; else an error naming ``flag``."""
    import os
    import tempfile
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise InvalidParameterError(flag, folder, 'exists and is not a folder')
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise InvalidParameterError(flag, folder, f'is not a writable folder '
                                    f'({e.strerror or e})') from None
    return folder


def add_path_args(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument('--start', nargs=3, type=real, metavar=('X', 'Y', 'Z'),
                   help='start point of the end point [m], base frame')
    p.add_argument('--goal', nargs=3, type=real, metavar=('X', 'Y', 'Z'), help='goal point [m]')
    p.add_argument('--duration', type=real, help='task time T [s]')
    p.add_argument('--peak-speed', type=real, help='peak speed along the line [m/s]')
    p.add_argument('--acceleration', type=real,
                   help='acceleration of the profile [m/s^2] (trapezoidal)')
    p.add_argument('--profile', choices=PROFILES, default='triangular')
    p.add_argument('--samples', type=whole, default=101,
                   help='instants N (the profile\'s knots included; each knot carried '
                        'twice: its left and right acceleration)')
    p.add_argument('--task', metavar='FILE.yaml',
                   help='a task of several paths with weights (instead of --start ...)')


def add_setting_args(p: argparse.ArgumentParser, search: bool = True) -> None:
    """Flags of the search (``search``) and of the model, from their declarations; unset
    flags are None (the task file's or the default value then)."""
    for flag, (cls, name) in SETTING_FLAGS.items():
        if cls is SearchSettings and not search:
            continue
        spec, kind = specs(cls)[name], kind_of(cls, name)
        kw: dict = {'help': spec.describe(), 'default': None}
        if kind is bool:
            kw.update(action='store_true', default=None)
        elif kind is tuple:
            kw.update(nargs=3, type=real, metavar=('I1', 'I2', 'I3'))
        elif spec.choices:
            kw.update(choices=spec.choices)
        else:
            kw.update(type=whole if kind is int else real)
        p.add_argument(flag, **kw)
    p.add_argument('--torque-limits', nargs=3, type=real, metavar=('T1', 'T2', 'T3'),
                   help='motor torque limits |tau_i| [N m] per joint; 0 = none on that joint')
    p.add_argument('--json', action='store_true', help='print JSON')


def given(a, cls) -> dict:
    """The settings of ``cls`` given on the command line (flags left out are not)."""
    out = {}
    for flag, (c, name) in SETTING_FLAGS.items():
        v = getattr(a, flag[2:].replace('-', '_'), None)
        if c is cls and v is not None:
            out[name] = tuple(v) if isinstance(v, list) else v
    return out


def path_spec(a) -> PathSpec:
    if a.start is None or a.goal is None:
        raise UsageError('give --start X Y Z and --goal X Y Z (and --duration or '
                         '--peak-speed), or --task FILE.yaml')
    if (a.duration is None) == (a.peak_speed is None) and a.acceleration is None:
        raise UsageError('give one of --duration and --peak-speed')
    return PathSpec(tuple(a.start), tuple(a.goal), duration=a.duration,
                    peak_speed=a.peak_speed, acceleration=a.acceleration,
                    samples=a.samples, profile=a.profile)


def limits(values) -> Optional[tuple]:
    """Torque limits from ``--torque-limits`` or a file: 0 = none on that joint; None if
    there are none at all."""
    if values is None:
        return None
    out = []
    for k, v in enumerate(values):
        if not (math.isfinite(v) and v >= 0):
            raise InvalidParameterError(f'torque_limits[{k}]', v, 'must be finite and >= 0 '
                                        '(0 = none on that joint)')
        out.append(v if v > 0 else math.inf)
    return tuple(out) if any(math.isfinite(v) for v in out) else None


def case_from_args(a, search: bool = True):
    """``(task, material, search settings)`` of the command line: a task file's values,
    then the flags given."""
    from ..core.task import Task, TaskPath, load_task
    material = {}
    task_limits = None
    if a.task:
        loaded = load_task(a.task)
        task = loaded.task
        material.update(loaded.material)
        task_limits = task.torque_limits
    else:
        task = Task((TaskPath(path_spec(a), 1.0),))
    material.update(given(a, Material))
    lim = limits(a.torque_limits) if a.torque_limits is not None else task_limits
    from dataclasses import replace
    task = replace(task, torque_limits=lim)
    settings = SearchSettings(**given(a, SearchSettings)) if search else SearchSettings()
    return task, Material(**material), settings
