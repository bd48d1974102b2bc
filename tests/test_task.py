"""Tasks of several paths and the YAML task file: what a file gives, what a bad file
says (the key, one typed error), and the case's JSON round trip."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dimopt_ros.core.case import Case
from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.search import SearchSettings
from dimopt_ros.core.task import Task, TaskPath, load_task, parse_task
from dimopt_ros.core.trajectory import PathSpec, make_path

EXAMPLE = """\
gravity: 9.81                  # m/s^2, optional, default 0
payload: {mass: 0.5}           # kg at the tool point (end of link 3); optional
limits: {torque: [60, 90, 40]} # N m per joint, optional
paths:
  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0, weight: 1.0}
  - {start: [1.5, 1, 1], goal: [1.0, 0.2, 0.6], peak_speed: 1.5, weight: 2.0,
     profile: trapezoidal, acceleration: 4.0}
"""


def test_the_issue_example_file(tmp_path):
    f = tmp_path / 'task.yaml'
    f.write_text(EXAMPLE)
    task, material = load_task(f)
    assert material == {'gravity': 9.81, 'payload_mass': 0.5}
    assert task.weights == (1.0, 2.0) and task.torque_limits == (60.0, 90.0, 40.0)
    a, b = task.paths
    assert a.spec == PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0) and a.weight == 1.0
    assert b.spec == PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), peak_speed=1.5,
                              acceleration=4.0, profile='trapezoidal') and b.weight == 2.0
    assert a.path.samples == a.spec.samples + 1 and a.path is a.path   # sampled once
    loaded = load_task(f)
    assert loaded.task == task and loaded.material == material
    # flags override the file's values: the caller merges them
    mat = Material(**{**material, 'gravity': 0.0})
    assert mat.gravity == 0.0 and mat.payload_mass == 0.5


def test_a_file_with_paths_only_gives_no_material_values():
    task, material = parse_task('paths:\n  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], '
                                'duration: 2, samples: 51}\n')
    assert material == {} and task.weights == (1.0,) and task.torque_limits is None
    assert task.paths[0].spec.samples == 51


def test_a_payload_inertia_is_read():
    _task, material = parse_task('payload: {mass: 1, inertia: [0.01, 0.02, 0.03]}\n'
                                 'paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], '
                                 'duration: 1}]\n')
    assert material == {'payload_mass': 1.0, 'payload_inertia': (0.01, 0.02, 0.03)}


GOOD = '{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0}'


@pytest.mark.parametrize('text,key', [
    (f'paths: [{GOOD}, {{start: [1.5, 1, 1], goal: [1, 0, 1], duration: 1, weight: 0}}]',
     'paths[1].weight'),
    (f'paths: [{GOOD}, {{start: [1.5, 1, 1], goal: [1, 0, 1], duration: 1, weight: -2}}]',
     'paths[1].weight'),
    ('paths: [{start: [1.5, 0, 1], duration: 1.0}]', 'paths[0].goal'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1]}]', 'paths[0].duration'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, speed: 2}]',
     'paths[0].speed'),
    (f'paths: [{GOOD}]\ncolour: red', 'colour'),
    (f'payload: {{mass: 1, volume: 2}}\npaths: [{GOOD}]', 'payload.volume'),
    (f'payload: {{inertia: [0, 0, 0]}}\npaths: [{GOOD}]', 'payload.mass'),
    (f'limits: {{force: [1, 2, 3]}}\npaths: [{GOOD}]', 'limits.force'),
    (f'limits: {{torque: [1, 2]}}\npaths: [{GOOD}]', 'limits.torque'),
    (f'limits: {{torque: [1, 0, 2]}}\npaths: [{GOOD}]', 'limits.torque[1]'),
    (f'gravity: .nan\npaths: [{GOOD}]', 'gravity'),
    (f'gravity: -1\npaths: [{GOOD}]', 'gravity'),
    (f'gravity: strong\npaths: [{GOOD}]', 'gravity'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, .nan, 1], duration: 1}]', 'paths[0].goal[1]'),
    ('paths: [{start: [1.5, 0], goal: [1.5, 1, 1], duration: 1}]', 'paths[0].start'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: fast}]',
     'paths[0].duration'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, samples: 10.5}]',
     'paths[0].samples'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, samples: 1}]',
     'paths[0].samples'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, profile: sine}]',
     'paths[0].profile'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 0, 1], duration: 1}]', 'paths[0].goal'),
    ('paths: [{start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1, weight: true}]',
     'paths[0].weight'),
    ('paths: []', 'paths'),
    ('gravity: 9.81', 'paths'),
    ('paths: {start: [1, 0, 0]}', 'paths'),
    ('paths: [3]', 'paths[0]'),
    ('- just a list', 'task'),
    ('paths: [{start: [1, 0, 0]', 'task'),
])
def test_a_bad_file_names_the_key(text, key):
    with pytest.raises(InvalidParameterError) as e:
        parse_task(text)
    assert e.value.field == key, str(e.value)


def test_a_missing_file_is_an_invalid_parameter(tmp_path):
    with pytest.raises(InvalidParameterError) as e:
        load_task(tmp_path / 'nothing.yaml')
    assert e.value.field == 'task' and 'cannot read' in str(e.value)


SPEC = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)


@pytest.mark.parametrize('make,key', [
    (lambda: Task(()), 'paths'),
    (lambda: Task((1.0,)), 'paths[0]'),
    (lambda: Task.from_paths((SPEC,), (0.0,)), 'paths[0].weight'),
    (lambda: Task.from_paths((SPEC,), (math.nan,)), 'paths[0].weight'),
    (lambda: Task.from_paths((SPEC,), (1.0, 2.0)), 'weights'),
    (lambda: TaskPath(SPEC, -1.0), 'weight'),
    (lambda: TaskPath('a path'), 'path'),
    (lambda: Task((SPEC,), torque_limits=(1.0, math.nan, 1.0)), 'torque_limits[1]'),
    (lambda: Task((SPEC,), torque_limits=(1.0, 0.0, 1.0)), 'torque_limits[1]'),
    (lambda: Task((SPEC,), torque_limits=(1.0, 1.0)), 'torque_limits'),
    (lambda: Task((SPEC,), torque_limits=(1.0, 'a', 1.0)), 'torque_limits[1]'),
])
def test_a_bad_task_names_the_field(make, key):
    with pytest.raises(InvalidParameterError) as e:
        make()
    assert e.value.field == key


def test_limits_may_leave_joints_free():
    task = Task((SPEC,), torque_limits=(math.inf, 50.0, None))
    assert task.torque_limits == (math.inf, 50.0, math.inf)
    assert Task((SPEC,), torque_limits=(math.inf,) * 3).torque_limits is None
    back = Task.from_dict(json.loads(json.dumps(task.to_dict())))
    assert back.torque_limits == task.torque_limits
    loaded = parse_task(f'limits: {{torque: [.inf, 50, 40]}}\npaths: [{GOOD}]').task
    assert loaded.torque_limits == (math.inf, 50.0, 40.0)


def test_a_case_round_trips_through_json():
    task, material = parse_task(EXAMPLE)
    case = Case(task, Material(**material), SearchSettings(margin=0.02, seed=3,
                                                           max_evaluations=80))
    back = Case.from_dict(json.loads(json.dumps(case.to_dict())))
    assert back == case
    single = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0), Material(gravity=9.81))
    d = json.loads(json.dumps(single.to_dict()))
    assert 'path' in d and Case.from_dict(d) == single and single.path == d_path(d)


def d_path(d):
    return PathSpec(**{k: tuple(v) if isinstance(v, list) else v
                       for k, v in d['path'].items()})


def test_a_case_of_a_sampled_path_round_trips_through_json():
    spec = PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21)
    path = make_path(spec)
    arrays = type(path)(None, path.times, path.positions, path.velocities,
                        path.accelerations)
    case = Case(Task((TaskPath(arrays, 2.0),), torque_limits=(50.0, 50.0, 50.0)))
    back = Case.from_dict(json.loads(json.dumps(case.to_dict())))
    p = back.task.sampled()[0]
    np.testing.assert_array_equal(p.times, path.times)
    np.testing.assert_array_equal(p.accelerations, path.accelerations)
    assert back.task.weights == (2.0,) and back.task.torque_limits == (50.0, 50.0, 50.0)


def test_the_former_one_path_form_and_legacy_settings_still_load():
    d = {'path': {'start': [1.5, 0, 1], 'goal': [1.5, 1, 1], 'duration': 1.0,
                  'peak_speed': None, 'acceleration': None, 'samples': 101,
                  'profile': 'triangular'},
         'material': {'gravity': 9.81},
         'search': {'method': 'global', 'grid': 14, 'random_points': 16, 'refine': 3}}
    case = Case.from_dict(d)
    assert case.path == PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)
    with pytest.raises(InvalidParameterError) as e:
        Case.from_dict({**d, 'search': {'speed': 3}})
    assert e.value.field == 'search.speed'


def test_the_task_file_solves_like_the_same_task_built_in_python():
    task, material = parse_task(EXAMPLE.replace('[60, 90, 40]', '[600, 900, 400]')
                                .replace('peak_speed: 1.5', 'peak_speed: 1.5, samples: 41')
                                .replace('weight: 1.0}', 'weight: 1.0, samples: 41}'))
    a = Case(task, Material(**material)).solve()
    b = Case(Task.from_paths(task.specs(), (1.0, 2.0), (600.0, 900.0, 400.0)),
             Material(gravity=9.81, payload_mass=0.5)).solve()
    assert a.objective == b.objective and a.links == b.links and len(a.paths) == 2


@pytest.mark.parametrize('d,key', [
    ({'path': {'start': [1.5, 0, 1], 'goal': [1.5, 1, 1], 'duration': 1, 'speed': 2}},
     'path'),
    ({'task': {'paths': [{'spec': {'start': [1.5, 0, 1]}}]}}, 'paths[0]'),
    ({'task': {'paths': [3]}}, 'paths[0]'),
    ({'task': {'paths': [{'weight': 1}]}}, 'paths[0]'),
    ({'material': {'gravity': 1}}, 'task'),
    ({'path': {'start': [1.5, 0, 1], 'goal': [1.5, 1, 1], 'duration': 1},
      'material': {'colour': 'red'}}, 'material.colour'),
])
def test_a_bad_case_dict_is_an_invalid_parameter(d, key):
    with pytest.raises(InvalidParameterError) as e:
        Case.from_dict(d)
    assert e.value.field == key
