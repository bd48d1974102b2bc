"""The design loop as separate processes over real DDS."""
from __future__ import annotations

import json
import math
import signal

import numpy as np
import pytest
from dimopt_msgs.msg import CartesianPath, DesignCandidate, TorqueProfile
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path as NavPath
from sensor_msgs.msg import JointState
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from conftest import Loop, run_cli, start_path
from dimopt_ros.conversions import candidate_to_msg, path_from_msg, path_to_msg
from dimopt_ros.core.case import Case
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.search import SearchSettings
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.interfaces import (LATCHED_QOS, STREAM_QOS, TOPIC_CANDIDATES,
                                   TOPIC_JOINT_STATES, TOPIC_PATH, TOPIC_PATH_INPUT,
                                   TOPIC_PROFILES, WORK_QOS)

CASE = ['--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration', 1.0, '--samples', 101]


def test_run_through_the_graph_equals_in_process(tmp_path):
    graph = json.loads(run_cli('run', *CASE, '--gravity', 9.81, '--json', '--bag-dir',
                               tmp_path, '--log-dir', tmp_path).stdout)
    local = json.loads(run_cli('optimize', *CASE, '--gravity', 9.81, '--json').stdout)
    assert graph['success'], graph['message']
    np.testing.assert_allclose(graph['links'], local['links'], rtol=0, atol=1e-6)
    assert graph['objective'] == pytest.approx(local['objective'], rel=1e-9)
    assert graph['evaluations'] == local['evaluations']
    assert sum(graph['evaluations_per_node'].values()) >= graph['evaluations'] - 1
    for key in local:
        assert key in graph, key


def test_two_dynamics_nodes_share_the_work_and_one_may_die(procs, ros):
    start_path(procs)
    procs.start('dynamics_node', 'dyn_a')
    victim = procs.start('dynamics_node', 'dyn_b')
    procs.start('optimizer_node', 'optimizer_node', method='dfp', timeout=1.0, retries=3)
    loop = Loop(ros)
    probe = loop.node
    ros.spin_until(lambda: len(probe.get_subscriptions_info_by_topic(
        '/' + TOPIC_CANDIDATES)) >= 2, what='both dynamics nodes')
    loop.start('kill-run')
    ros.spin_until(lambda: loop.evaluations('kill-run') >= 20, what='20 evaluations')
    victim.send_signal(signal.SIGKILL)
    out = loop.result('kill-run')
    assert out['success'], out['message']
    local = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=101),
                 search=SearchSettings(method='dfp')).solve()
    np.testing.assert_allclose(out['links'], local.links, rtol=0, atol=1e-6)
    counts = out['evaluations_per_node']
    assert counts.get('/dyn_a', 0) > 0 and counts.get('/dyn_b', 0) > 0, counts
    assert counts['/dyn_a'] > counts['/dyn_b']


def test_a_dynamics_node_restarted_under_its_name_is_handshaken_again(procs, ros):
    """A node killed and restarted under the same name is new to DDS, while the graph
    may still show the dead one's endpoints: the optimiser pings before every run, so
    no candidate goes out before the new node has matched (else it is lost: with no
    re-sends the run fails). Caching the handshake by endpoint gids failed this."""
    start_path(procs)
    first = procs.start('dynamics_node', 'dyn')
    procs.start('optimizer_node', 'optimizer_node', method='slsqp', timeout=60.0,
                retries=0)
    loop = Loop(ros)
    for k in range(3):
        loop.start(f'restart-{k}')
        out = loop.result(f'restart-{k}')
        assert out['success'], out['message']
        assert out['evaluations_per_node'] == {'/dyn': out['evaluations']}
        if k == 0:
            first.send_signal(signal.SIGKILL)
            first.wait(timeout=30)
            ros.spin_until(lambda: not loop.node.get_publishers_info_by_topic(
                '/' + TOPIC_PROFILES), what='the killed node to leave the graph')
            procs.start('dynamics_node', 'dyn')


def test_without_dynamics_node_the_run_fails_clearly(procs, ros):
    start_path(procs)
    procs.start('optimizer_node', 'optimizer_node', timeout=0.5, retries=1)
    loop = Loop(ros)
    loop.start('lonely')
    out = loop.result('lonely', timeout=60.0)
    assert not out['success']
    assert 'no answer' in out['message'] and 'dynamics_node' in out['message']
    ros.spin_until(lambda: any(s.state == 'failed' for s in loop.status), what='failed')


def _good_candidate(cid: int) -> DesignCandidate:
    return candidate_to_msg('hostile', cid, [1.0, 1.0, 0.9], Material(), '')


def _hostile_paths():
    good = path_to_msg(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0,
                                          samples=11)), 'good')
    short = path_to_msg(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0,
                                           samples=11)), 'short')
    short.velocities = list(short.velocities)[:-3]
    nan = path_to_msg(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0,
                                         samples=11)), 'nan')
    nan.positions[4] = math.nan
    huge = CartesianPath(path_id='huge')
    huge.times = np.zeros(10 ** 7)
    return good, [short, nan, huge]


def test_hostile_input_is_rejected_and_the_node_keeps_serving(procs, ros):
    procs.start('dynamics_node', 'dyn', stream_joint_states=False)
    node = ros.node('hostile')
    answers = []
    node.create_subscription(TorqueProfile, TOPIC_PROFILES, answers.append, WORK_QOS)
    paths = node.create_publisher(CartesianPath, TOPIC_PATH, LATCHED_QOS)
    nav = node.create_publisher(NavPath, TOPIC_PATH_INPUT, 10)
    cands = node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
    ros.spin_until(lambda: paths.get_subscription_count() and cands.get_subscription_count()
                   and nav.get_subscription_count(), what='dyn to subscribe')
    good, bad_paths = _hostile_paths()
    paths.publish(good)
    # the latched path and the first candidate travel on two topics and are taken by two
    # threads: a candidate may come first (an unknown path, counted) - so re-send it
    ros.resend_until(lambda: cands.publish(_good_candidate(0)),
                     lambda: any(a.candidate_id == 0 for a in answers), 'a first answer')
    before = procs.log('dyn').count('rejected candidate')
    cid = 0

    def still_served():
        nonlocal cid
        cid += 1
        cands.publish(_good_candidate(cid))
        ros.spin_until(lambda: any(a.candidate_id == cid and a.feasible for a in answers),
                       what=f'an answer to good candidate {cid}')

    still_served()

    def rejected(kind: str, count: int):
        ros.spin_until(lambda: f'rejected {kind} ({count} so far)' in procs.log('dyn'),
                       what=f'rejection {count} of a {kind}')

    for k, bad in enumerate(bad_paths, start=1):
        paths.publish(bad)
        rejected('path', k)
        paths.publish(good)      # the loop goes on with the good path
        still_served()
    for pose_count in (2, 0):
        msg = NavPath(poses=[PoseStamped() for _ in range(pose_count)])
        nav.publish(msg)
        still_served()
    hostile = []
    for field, value in (('link_lengths', [1.0, -1.0, 1.0]), ('link_lengths',
                                                              [1.0, math.nan, 1.0]),
                         ('link_lengths', [1.0, math.inf, 1.0]), ('gravity', math.nan),
                         ('elbow', 'sideways'), ('path_id', 'no-such-path')):
        cid += 1
        msg = _good_candidate(cid)
        setattr(msg, field, value)
        cands.publish(msg)
        hostile.append(cid)
        still_served()
    by_id = {a.candidate_id: a for a in answers}
    for h in hostile[:-1]:            # answered as infeasible, with the reason
        assert not by_id[h].feasible and by_id[h].reason, h
    assert hostile[-1] not in by_id   # unknown path: no answer, a counted rejection
    rejected('candidate', before + len(hostile))
    log = procs.log('dyn')
    assert 'velocities=30: must hold 3 values per sample (33)' in log
    assert 'positions=' in log and 'more than 100000 samples' in log
    assert 'link_lengths[1]=nan' in log and "unknown path 'no-such-path'" in log


def test_a_burst_mixing_bad_and_good_candidates_is_answered_one_by_one(procs, ros):
    """Candidates that arrive together are evaluated as one batch: each still gets its
    own answer, equal to what it gets alone; bad ones do not spoil the batch; a batch
    larger than max_batch_samples (here 5 designs of 11 samples) goes in pieces."""
    procs.start('dynamics_node', 'dyn', stream_joint_states=False, max_batch_samples=55)
    node = ros.node('burst')
    answers = {}
    node.create_subscription(TorqueProfile, TOPIC_PROFILES,
                             lambda a: answers.setdefault(a.candidate_id, a), WORK_QOS)
    paths = node.create_publisher(CartesianPath, TOPIC_PATH, LATCHED_QOS)
    cands = node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
    ros.spin_until(lambda: paths.get_subscription_count() and cands.get_subscription_count(),
                   what='dyn to subscribe')
    good, _ = _hostile_paths()
    paths.publish(good)
    ros.resend_until(lambda: cands.publish(_good_candidate(0)), lambda: 0 in answers,
                     'a first answer')
    before = procs.log('dyn').count('rejected candidate')
    rng = np.random.default_rng(7)
    links = np.column_stack([np.ones(300), rng.uniform(0.2, 2.0, (300, 2))])
    grav = {}
    for cid, L in enumerate(links, start=1):
        grav[cid] = 9.81 * (cid % 3 == 0)
        msg = candidate_to_msg('hostile', cid, L, Material(gravity=grav[cid]), '',
                               want_gradient=bool(cid % 2))
        if cid % 7 == 0:
            msg.link_lengths[1] = math.nan
        cands.publish(msg)
    ros.spin_until(lambda: all(c in answers for c in range(1, 301)), what='300 answers')
    path = path_from_msg(good)
    for cid, L in enumerate(links, start=1):
        a = answers[cid]
        if cid % 7 == 0:
            assert not a.feasible and 'link_lengths[1]=nan' in a.reason
            continue
        ev = evaluate(path, L, Material(gravity=grav[cid]), gradient=bool(cid % 2))
        assert a.feasible == bool(ev.feasible[0]) and a.reason == ev.reasons[0]
        if a.feasible:
            np.testing.assert_array_equal(np.asarray(a.torques), ev.tau[0].ravel())
            if cid % 2:
                np.testing.assert_array_equal(np.asarray(a.torque_jacobian),
                                              ev.dtau[0].ravel())
    ros.spin_until(lambda: f'rejected candidate ({before + 42} so far)' in procs.log('dyn'),
                   what='42 rejections logged')


def test_a_listener_that_never_takes_the_stream_does_not_stop_the_dynamics_node(procs, ros):
    """A PlotJuggler that hangs: it subscribes to the joint-state stream and never takes.
    A burst of 300 candidates (30 300 samples, more than the stream's depth) is still
    answered in full, and the node keeps serving."""
    import rclpy
    procs.start('dynamics_node', 'dyn')
    stuck = rclpy.create_node('stuck', context=ros.context)     # never spun
    stuck_sub = stuck.create_subscription(JointState, TOPIC_JOINT_STATES, lambda m: None,
                                          STREAM_QOS)
    node = ros.node('burst')
    answers = set()
    node.create_subscription(TorqueProfile, TOPIC_PROFILES,
                             lambda a: answers.add(a.candidate_id), WORK_QOS)
    paths = node.create_publisher(CartesianPath, TOPIC_PATH, LATCHED_QOS)
    cands = node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
    ros.spin_until(lambda: paths.get_subscription_count() and cands.get_subscription_count()
                   and stuck_sub.get_publisher_count(), what='dyn to match')
    paths.publish(path_to_msg(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0,
                                                 samples=101)), 'p101'))
    ros.resend_until(lambda: cands.publish(_good_candidate(0)), lambda: 0 in answers,
                     'a first answer')
    for cid in range(1, 301):
        cands.publish(_good_candidate(cid))
    ros.spin_until(lambda: answers >= set(range(1, 301)), what='300 answers')
    assert procs.procs['dyn'].poll() is None, procs.log('dyn')
    cands.publish(_good_candidate(301))
    ros.spin_until(lambda: 301 in answers, what='an answer after the burst')
    stuck.destroy_node()


def test_optimizer_ignores_foreign_and_broken_profiles(procs, ros):
    start_path(procs)
    procs.start('dynamics_node', 'dyn', stream_joint_states=False)
    procs.start('optimizer_node', 'optimizer_node', method='slsqp', timeout=2.0)
    loop = Loop(ros)
    noise = loop.node.create_publisher(TorqueProfile, TOPIC_PROFILES, WORK_QOS)
    loop.start('noisy')
    for cid in range(5):
        noise.publish(TorqueProfile(run_id='someone-else', candidate_id=cid))
        noise.publish(TorqueProfile(run_id='noisy', candidate_id=cid, feasible=True,
                                    torques=[1.0], times=[0.0, 1.0]))
    out = loop.result('noisy')
    assert out['success'], out['message']
    local = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=101),
                 search=SearchSettings(method='slsqp')).solve()
    np.testing.assert_allclose(out['links'], local.links, rtol=0, atol=1e-6)
    loop.start('bad-settings', method='newton')
    bad = loop.result('bad-settings')
    assert not bad['success'] and 'method' in bad['message'] and 'newton' in bad['message']


def test_trajectory_parameters_change_at_run_time(procs, ros):
    start_path(procs)
    node = ros.node('param_probe')
    got = []
    node.create_subscription(CartesianPath, TOPIC_PATH, got.append, LATCHED_QOS)
    ros.spin_until(lambda: got, what='the first path')
    client = AsyncParameterClient(node, 'trajectory_node')
    ros.spin_until(lambda: client.services_are_ready(), what='parameter services')

    def set_param(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        ros.spin_until(future.done, what=f'set {name}')
        return future.result().results[0]

    res = set_param('goal', [1.5, 1.2, 1.0])
    assert res.successful, res.reason
    ros.spin_until(lambda: len(got) >= 2, what='the new path')
    assert got[-1].path_id != got[0].path_id
    assert got[-1].goal.y == 1.2
    for value, needle in (([50.0, 0.0, 1.0], 'max_reach'), ([math.nan, 0.0, 1.0], 'finite'),
                          ([-1.5, 0.0, 1.0], 'z0 axis')):
        res = set_param('goal', value)
        assert not res.successful and needle in res.reason, res.reason
    res = set_param('samples', 1)
    assert not res.successful
    ros.spin_until(lambda: client.services_are_ready(), what='the node to stay up')
    got_goal = client.get_parameters(['goal'])
    ros.spin_until(got_goal.done, what='get goal')
    assert list(got_goal.result().values[0].double_array_value) == [1.5, 1.2, 1.0]
    assert len(got) == 2


def test_autostart_runs_once_the_path_is_in(procs, ros):
    loop = Loop(ros)
    start_path(procs, samples=41)
    procs.start('dynamics_node', 'dyn', stream_joint_states=False)
    procs.start('optimizer_node', 'optimizer_node', autostart=True, run_id='auto',
                method='slsqp', record=False)
    out = loop.result('auto')
    assert out['success'] and out['recording'] == ''


def test_a_lane_serves_its_subscription_outside_the_executor(ros):
    """The hot path's subscriptions (runner.Lane) are taken by a thread of their own
    while the executor spins (it must not take them); they match like any other; close()
    ends the thread."""
    import threading

    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from dimopt_ros.nodes.runner import Lane
    got, threads = [], set()

    def take(batch):
        threads.add(threading.current_thread().name)
        got.extend(batch)
    lane = Lane(ros.node('lane_owner'), String, 'test/lane', WORK_QOS, take)
    pub = ros.node('lane_talker').create_publisher(String, 'test/lane', WORK_QOS)
    ros.spin_until(lambda: pub.get_subscription_count() == 1, what='the lane to match')
    for i in range(50):
        pub.publish(String(data=str(i)))
    ros.spin_until(lambda: len(got) == 50, what=lambda: f'50 messages, got {len(got)}')
    assert [deserialize_message(b, String).data for b in got] == [str(i) for i in range(50)]
    assert threads == {'lane /test/lane'}
    lane.close()
    assert not lane._thread.is_alive()


def test_malformed_answers_are_asked_again_and_then_fail_the_batch():
    """The optimiser's evaluator checks a batch's answers at once; an answer malformed on
    its own is counted and its candidate re-sent; one that stays malformed fails the
    batch after the re-sends. (The evaluator's publish is answered here directly by the
    core's evaluation, no DDS: the DDS side is the tests above.)"""
    from dimopt_ros import conversions as cv
    from dimopt_ros.core.errors import EvaluationError
    from dimopt_ros.graph_evaluator import GraphEvaluator
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21))
    links = np.array([[1.0, 1.0, 0.9], [1.0, 1.1, 1.0], [1.0, 0.2, 0.2]])
    asked: list = []

    def answer(data, broken):
        c = cv.from_wire(data, DesignCandidate)
        asked.append(c.candidate_id)
        ev = evaluate(path, c.link_lengths[None, :], gradient=c.want_gradient)
        p = cv.profile_data(ev, 0, c, 'p', '/fake', 1.0)
        if broken(c.candidate_id, asked.count(c.candidate_id)):
            p = p._replace(torques=p.torques.ravel()[:5])
        evaluator.on_profile(p)
    evaluator = GraphEvaluator('r', 'p', Material(),
                               lambda d: answer(d, lambda c, n: c == 1 and n == 1),
                               lambda: ['/fake'], timeout=5.0, retries=2)
    got = evaluator(links, gradient=True)
    want = evaluate(path, links, gradient=True)
    assert asked == [0, 1, 2, 1] and evaluator.ignored['malformed'] == 1
    assert list(got.feasible) == [True, True, False]
    for name in ('tau', 'dtau', 'q', 'dqd'):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    evaluator._publish = lambda d: answer(d, lambda c, n: c == 3)    # ids go on: 3, 4
    asked.clear()
    with pytest.raises(EvaluationError, match='malformed torque profiles after 2 re-sends'):
        evaluator(links[:2], gradient=False)
    assert asked == [3, 4, 3, 3]
