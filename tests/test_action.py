"""The optimiser as a citizen of a ROS system: the Optimize action (feedback, cancel, a
queue of goals, bad goals aborted at once with the reason), paths from other stacks
(nav_msgs/Path), the arm for RViz and Foxglove, and the trajectory node's task."""
from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from visualization_msgs.msg import MarkerArray

from conftest import CASE, Client, WAIT, run_cli
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.search import Problem, SearchSettings, optimize
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.recording.reader import read_bag
from dimopt_ros.wire import topics as T
from dimopt_ros.wire.goals import goal, run_settings
from dimopt_ros.wire.paths import path_to_nav
from dimopt_ros.wire.results import result_from_msg


def _result(client: Client, handle) -> dict:
    future = handle.get_result_async()
    client.ros.spin_until(future.done, timeout=120, what='the result')
    out = result_from_msg(future.result().result.result)
    out['status'] = future.result().status
    return out


def test_goals_queue_and_a_bad_goal_is_aborted_at_once_with_the_reason(shared):
    handles = [shared.send(run_id=f'queued-{k}') for k in range(3)]
    bad = shared.send(run_id='bad-goal', path_ids=['no/such'])
    outs = [_result(shared, h) for h in handles]
    refused = _result(shared, bad)
    assert all(o['success'] and o['status'] == GoalStatus.STATUS_SUCCEEDED for o in outs)
    assert refused['status'] == GoalStatus.STATUS_ABORTED and 'path_ids[0]' in \
        refused['message']
    assert len({o['objective'] for o in outs}) == 1


def test_cancel_ends_the_run_with_a_finished_recording(shared):
    """A goal of a long run (dfp on a path of 4 001 samples, carried by the goal), cancelled
    after its first feedback: cancelled, its file finished; the node serves on."""
    feedback = []
    long = make_path(PathSpec(tuple(CASE['start']), tuple(CASE['goal']), duration=1.0,
                              samples=4001))
    handle = shared.send(goal('to-cancel', paths=[long], settings=run_settings(method='dfp')),
                         feedback=lambda f: feedback.append(f.feedback))
    shared.ros.spin_until(lambda: len(feedback) >= 2, what='feedback of the run')
    cancel = handle.cancel_goal_async()
    shared.ros.spin_until(cancel.done, what='the cancel answer')
    out = _result(shared, handle)
    assert out['status'] == GoalStatus.STATUS_CANCELED and out['outcome'] == 'cancelled'
    assert feedback[-1].evaluations > 0 and feedback[0].stage
    bag = read_bag(shared.finished(str(shared.procs.tmp / 'bags' / 'to-cancel.mcap')))
    assert bag.run_metadata()['outcome'] == 'cancelled'
    assert len(bag.ending('dimopt/result')) == 1
    # the node serves on (the default search: the dfp above takes seconds at N = 4001)
    assert shared.optimize(run_id='after-cancel', timeout=300)['success']


def test_a_nav_path_of_another_planner_is_optimised_as_our_own_line(shared):
    """A client publishes a 1001-pose triangular-profile line as nav_msgs/Path: it gets an
    id (listed on dimopt/paths), and the optimum on it equals dimopt optimize on the same
    line to 1e-3."""
    spec = PathSpec((1.5, 0, 0.8), (1.5, 0.8, 1.1), duration=1.2, samples=1001)
    node = shared.ros.node('planner')
    index = []
    node.create_subscription(T.PATHS.type, T.PATHS.name, index.append, T.PATHS.qos)
    pub = node.create_publisher(T.PATH_INPUT.type, T.PATH_INPUT.name, T.PATH_INPUT.qos)
    nav = path_to_nav(make_path(spec), 'base_link', stamp=100.0)

    def listed():
        return next((p.path_id for m in index[-1:] for p in m.paths
                     if p.source == 'path_input'), None)
    shared.ros.resend_until(lambda: pub.publish(nav), lambda: listed() is not None,
                            'the nav path in the index')
    out = shared.optimize(goal('from-nav', path_ids=[listed()]))
    local = optimize(Problem(spec, Material(), SearchSettings()))
    assert out['success'], out['message']
    assert out['objective'] == pytest.approx(local.objective, rel=1e-3)
    np.testing.assert_allclose(out['links'], local.links, rtol=1e-3)
    assert out['task'][0]['source'] == 'path_input' and out['task'][0]['rows'] == 1002
    # a run that names no path still takes the trajectory node's, not the last that came
    plain = shared.optimize(run_id='plain-after-nav')
    assert plain['task'][0]['source'] == 'dimopt/path'
    assert plain['task'][0]['goal'] == CASE['goal']


def test_the_arm_is_published_and_recorded_for_rviz_and_foxglove(shared):
    node = shared.ros.node('viewer')
    got = {}
    for key, t in (('urdf', T.ROBOT_DESCRIPTION), ('markers', T.MARKERS),
                   ('trajectory', T.TRAJECTORY)):
        node.create_subscription(t.type, t.name, lambda m, k=key: got.__setitem__(k, m),
                                 t.qos)
    out = shared.optimize(run_id='visuals')
    shared.ros.spin_until(lambda: len(got) == 3, what='robot_description, markers and '
                                                      'trajectory')
    import pinocchio as pin
    model = pin.buildModelFromXML(got['urdf'].data)
    assert [model.names[i] for i in range(1, 4)] == ['joint1', 'joint2', 'joint3']
    assert got['urdf'].data == out['urdf']
    traj = got['trajectory']
    assert list(traj.joint_names) == ['joint1', 'joint2', 'joint3'] and len(traj.points) == 101
    assert len(traj.points[50].effort) == 3 and traj.header.frame_id == 'base_link'
    assert isinstance(got['markers'], MarkerArray)
    kinds = {m.ns for m in got['markers'].markers}
    assert {'link1', 'link2', 'link3', 'joints', 'path', 'reach_outer'} <= kinds
    bag = read_bag(shared.finished(out['recording']))
    for suffix in ('robot_description', 'arm_markers', 'joint_trajectory'):
        assert len(bag.ending(suffix)) == 1, suffix


def test_the_trajectory_node_publishes_a_task_file(shared, tmp_path):
    """(``task_file`` set at run time; a run that names no path takes the task's paths
    and weights)"""
    task = tmp_path / 'task.yaml'
    task.write_text('gravity: 9.81\npaths:\n'
                    '  - {start: [1.5, 0, 1], goal: [1.5, 1, 1], duration: 1.0, weight: 1}\n'
                    '  - {start: [1.5, 1, 1], goal: [1.0, 0.2, 0.6], duration: 0.8, '
                    'weight: 2}\n')
    assert shared.set_params('trajectory_node', task_file=str(task))[0].successful
    try:
        out = shared.optimize(run_id='task-file', settings=run_settings(gravity=9.81))
    finally:
        shared.set_params('trajectory_node', task_file='')
    from dimopt_ros.core.task import load_task
    loaded = load_task(str(task))
    local = optimize(Problem(loaded.task, Material(gravity=9.81)))
    assert out['success'], out['message']
    assert [p['weight'] for p in out['task']] == [1.0, 2.0]
    assert out['objective'] == pytest.approx(local.objective, rel=1e-9)


def test_a_bad_start_up_parameter_ends_the_node_with_its_reason(tmp_path):
    """dimopt run with a goal out of the trajectory node's max_reach: its reason, within a
    few seconds, not a path timeout."""
    res = run_cli('run', '--start', 1.5, 0, 1, '--goal', 50, 0, 1, '--duration', 1,
                  '--bag-dir', tmp_path, '--log-dir', tmp_path, check=False, timeout=60)
    assert res.returncode == 1 and 'trajectory_node exited with code 2' in res.stderr
    assert 'max_reach' in res.stderr


@pytest.mark.skipif(shutil.which('ros2') is None, reason='the ros2 CLI is not installed '
                    '(not on PyPI; checked with its Jazzy sources)')
def test_ros2_action_send_goal(shared):
    res = subprocess.run(['ros2', 'action', 'send_goal', f'{shared.ros.ns}/dimopt/optimize',
                          'dimopt_msgs/action/Optimize', '{run_id: from-ros2-cli}',
                          '--feedback'], capture_output=True, text=True, timeout=WAIT)
    assert res.returncode == 0 and 'SUCCEEDED' in res.stdout, res.stdout + res.stderr
    assert json.dumps  # (keeps the import for the JSON of results)
