"""The design loop as separate processes over real DDS: runs as Optimize goals and run
requests, equal to in-process; the settings' defaults; what a result says."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import CASE, run_cli
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.search import Problem, SearchSettings, optimize
from dimopt_ros.core.task import Task, TaskPath
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.wire.goals import goal, run_settings

SPEC = PathSpec(tuple(CASE['start']), tuple(CASE['goal']), duration=1.0, samples=101)


def in_process(spec=SPEC, material=Material(), search=SearchSettings(), limits=None):
    return optimize(Problem(Task((TaskPath(spec, 1.0),), torque_limits=limits), material,
                            search))


def test_a_goal_runs_on_the_trajectory_nodes_path_as_in_process(shared):
    feedback = []
    out = shared.optimize(run_id='same', feedback=lambda f: feedback.append(f.feedback))
    local = in_process()
    assert out['success'] and out['outcome'] == 'succeeded', out['message']
    assert out['status'] == 4                                   # GoalStatus.SUCCEEDED
    np.testing.assert_allclose(out['links'], local.links, rtol=0, atol=1e-9)
    assert out['objective'] == pytest.approx(local.objective, rel=1e-9)
    assert out['evaluations'] == local.evaluations and out['rounds'] == local.rounds
    counts = out['evaluations_per_node']
    assert set(counts) == {f'{shared.ros.ns}/dyn_a', f'{shared.ros.ns}/dyn_b'}, counts
    assert sum(counts.values()) == out['evaluations']
    assert feedback and feedback[-1].evaluations <= out['evaluations']
    # traceable: stamped with the node's clock and the path's frame, every setting, the task
    assert out['stamp'] > 1e9 and out['frame_id'] == 'base_link'
    assert out['settings']['material']['gravity'] == 0.0
    assert out['settings']['material']['elbow'] == 'up'
    assert out['settings']['search']['method'] == 'global'
    task = out['task']
    assert len(task) == 1 and task[0]['source'] == 'dimopt/path'
    assert task[0]['start'] == CASE['start'] and task[0]['goal'] == CASE['goal']
    assert out['urdf'].startswith('<?xml') and 'joint3' in out['urdf']
    assert len(out['paths']) == 1 and len(out['paths'][0]['peak_torque']) == 3


def test_batches_and_a_message_per_design_give_the_same_run(shared):
    """The default sends a round's candidates for a node as one CandidateBatch and takes
    one ProfileBatch back; batches:=false sends a DesignCandidate per design: the same
    optimum, evaluations and rounds, and the same recording (a DesignCandidate and a
    TorqueProfile per evaluation, either way)."""
    from dimopt_ros.recording.reader import read_bag
    batched = shared.optimize(run_id='batched')
    assert all(r.successful for r in shared.set_params('optimizer_node', batches=False))
    try:
        single = shared.optimize(run_id='single')
    finally:
        shared.set_params('optimizer_node', batches=True)
    assert batched['success'] and single['success'], (batched['message'], single['message'])
    assert batched['links'] == single['links'] and batched['objective'] == single['objective']
    assert (batched['evaluations'], batched['rounds']) == (single['evaluations'],
                                                           single['rounds'])
    for out in (batched, single):
        assert len(out['evaluations_per_node']) == 2           # both nodes took designs
        bag = read_bag(shared.finished(out['recording']))
        assert len(bag.ending('dimopt/candidates')) == out['evaluations']
        profiles = [m.decoded for m in bag.ending('dimopt/torque_profiles')]
        assert len(profiles) == out['evaluations']
        assert sorted(p.candidate_id for p in profiles) == \
            sorted(m.decoded.candidate_id for m in bag.ending('dimopt/candidates'))


def test_unset_request_fields_take_the_optimisers_parameters(shared):
    """`ros2 topic pub /dimopt/run_request dimopt_msgs/msg/RunRequest '{run_id: x}'` with
    the optimiser at gravity:=9.81 seed:=7 runs with g = 9.81 and seed 7."""
    from dimopt_msgs.msg import RunRequest
    assert all(r.successful for r in shared.set_params('optimizer_node', gravity=9.81, seed=7))
    try:
        out = shared.request(RunRequest(run_id='unset'))
        assert out['success'], out['message']
        assert out['settings']['material']['gravity'] == 9.81
        assert out['settings']['search']['seed'] == 7 and out['seed'] == 7
        local = in_process(material=Material(gravity=9.81), search=SearchSettings(seed=7))
        assert out['objective'] == pytest.approx(local.objective, rel=1e-9)
        # a set field wins over the parameter; 0 is a value, not "unset"
        req = RunRequest(run_id='set-zero', settings=run_settings(gravity=0.0, seed=0))
        out = shared.request(req)
        assert out['settings']['material']['gravity'] == 0.0 and out['seed'] == 0
    finally:
        shared.set_params('optimizer_node', gravity=0.0, seed=0)


@pytest.mark.parametrize('name, value, needle', [
    ('method', 'globl', 'method'), ('elbow', 'sideways', 'elbow'),
    ('objective', 'speed', 'objective'), ('margin', 0.5, 'margin'),
    ('record_joint_states', 'some', 'record_joint_states')])
def test_bad_parameter_values_are_refused_when_set(shared, name, value, needle):
    result, = shared.set_params('optimizer_node', **{name: value})
    assert not result.successful and needle in result.reason


@pytest.mark.parametrize('name, value', [
    ('recorder', 'inline'), ('hot_path_thread', False), ('max_paths', 3),
    ('trajectory_node', 'other'), ('result_timeout', 60.0),
    ('autostart', True), ('run_id', 'x')])
def test_start_up_settings_are_refused_at_run_time(shared, name, value):
    """The settings the optimiser's lanes, path book, recorders, action server and clients
    are made with: a change at run time would be accepted and ignored."""
    result, = shared.set_params('optimizer_node', **{name: value})
    assert not result.successful and 'start-up only' in result.reason and name in result.reason


def test_a_task_of_two_paths_with_weights_equals_in_process(shared):
    """Paths in the goal itself (any node's CartesianPath), weighted."""
    second = PathSpec((1.5, 1, 1), (1.0, 0.2, 0.6), duration=0.8, samples=61)
    paths = [make_path(SPEC), make_path(second)]
    out = shared.optimize(goal('two', paths, weights=(1.0, 2.0),
                               settings=run_settings(gravity=9.81)))
    local = optimize(Problem(Task((TaskPath(SPEC, 1.0), TaskPath(second, 2.0))),
                             Material(gravity=9.81)))
    assert out['success'], out['message']
    assert out['objective'] == pytest.approx(local.objective, rel=1e-9)
    np.testing.assert_allclose(out['links'], local.links, atol=1e-9)
    assert [p['weight'] for p in out['paths']] == [1.0, 2.0]
    assert [p['path_id'] for p in out['task']] == ['two-p1', 'two-p2']
    total = sum(p['weight'] * p['objective'] for p in out['paths'])
    assert total == pytest.approx(out['objective'], rel=1e-12)


def test_torque_limits_through_the_graph(shared):
    free = in_process(material=Material(gravity=9.81))
    limits = (math.inf, 0.97 * free.paths[0].peak_torque[1], math.inf)
    out = shared.optimize(goal('limited', [make_path(SPEC)], settings=run_settings(
        material=Material(gravity=9.81), torque_limits=limits)))
    local = in_process(material=Material(gravity=9.81), limits=limits)
    assert out['success'], out['message']
    assert out['objective'] == pytest.approx(local.objective, rel=1e-7)
    assert out['objective'] > free.objective
    assert out['paths'][0]['torque_margin'][1] >= -1e-6 * limits[1]


def test_run_through_dimopt_run_equals_in_process(tmp_path):
    out = json.loads(run_cli('run', '--start', *CASE['start'], '--goal', *CASE['goal'],
                             '--duration', 1.0, '--gravity', 9.81, '--json', '--bag-dir',
                             tmp_path / 'bags', '--log-dir', tmp_path / 'log',
                             '--run-id', 'cli-run').stdout)
    local = json.loads(run_cli('optimize', '--start', *CASE['start'], '--goal',
                               *CASE['goal'], '--duration', 1.0, '--gravity', 9.81,
                               '--json').stdout)
    assert out['success'], out['message']
    assert out['objective'] == pytest.approx(local['objective'], rel=1e-9)
    assert out['evaluations'] == local['evaluations']
    assert out['recording'] == str(tmp_path / 'bags' / 'cli-run.mcap')
    for key in local:
        assert key in out, key
    assert math.isfinite(out['objective'])


def test_evaluators_without_jacobians_are_searched_derivative_free(shared):
    """Dynamics nodes that answer without gradients (as ones of another stack; set at run
    time, ``gradients:=false``): the search goes on with finite differences, as in-process
    with an evaluator that withholds them, and reaches the optimum. A setting the node's
    subscriptions are made with is refused at run time."""
    from dimopt_ros.core.score import InProcessEvaluator
    refused, = shared.set_params('dyn_a', hot_path_thread=False)
    assert not refused.successful and 'start-up' in refused.reason
    for dyn in ('dyn_a', 'dyn_b'):
        assert all(r.successful for r in shared.set_params(dyn, gradients=False))
    try:
        out = shared.optimize(run_id='no-jacobians')
    finally:
        for dyn in ('dyn_a', 'dyn_b'):
            shared.set_params(dyn, gradients=True)
    problem = Problem(SPEC)
    local = optimize(Problem(SPEC, evaluator=InProcessEvaluator(problem.paths,
                                                                gradients=False)))
    exact = in_process()
    assert out['success'], out['message']
    assert out['gradient'] == 'finite differences' == local.gradient
    assert out['evaluations'] == local.evaluations <= 150
    assert out['objective'] == pytest.approx(local.objective, rel=1e-9)
    assert out['objective'] == pytest.approx(exact.objective, rel=1e-6)


def test_a_long_path_in_small_memory_through_the_graph(shared):
    """N = 20 001 (the goal's path) with 2 MB of working memory for the dynamics nodes'
    evaluations (many chunks) and the optimiser's, set at run time: the optimum of the
    in-process search, lean answers."""
    spec = PathSpec(tuple(CASE['start']), tuple(CASE['goal']), duration=1.0, samples=20001)
    small = {'dyn_a': {'memory_mb': 2.0}, 'dyn_b': {'memory_mb': 2.0},
             'optimizer_node': {'memory_mb': 2.0, 'record_joint_states': 'off'}}
    from dimopt_ros.loop.config import DynamicsSettings, LoopSettings
    dyn = {'memory_mb': DynamicsSettings().memory_mb}
    default = {'dyn_a': dyn, 'dyn_b': dyn, 'optimizer_node': {
        'memory_mb': SearchSettings().memory_mb,
        'record_joint_states': LoopSettings().record_joint_states}}
    for node, values in small.items():
        assert all(r.successful for r in shared.set_params(node, **values))
    try:
        out = shared.optimize(goal('long', [make_path(spec)]), timeout=300)
    finally:
        for node, values in default.items():
            shared.set_params(node, **values)
    local = in_process(spec, search=SearchSettings(memory_mb=2.0))
    assert out['success'], out['message']
    assert out['objective'] == pytest.approx(local.objective, rel=1e-9)
    np.testing.assert_allclose(out['links'], local.links, atol=1e-9)
    import os
    size = os.path.getsize(out['recording'])
    assert size / out['evaluations'] < 0.4e6 * 2          # ~ torques only: 0.48 MB raw


def test_a_dynamics_node_is_ready_only_once_it_holds_the_runs_path(procs, ros):
    """The handshake's ping names the run's path: a node that does not hold it yet answers
    with that reason (not 'ping'), and 'ping' once the path has come."""
    from dimopt_ros.wire import topics as T
    from dimopt_ros.wire.candidates import candidate_cdr
    from dimopt_ros.wire.codec import CdrCodec
    from dimopt_ros.wire.paths import path_digest, path_to_msg
    procs.start('dynamics_node', 'dyn')
    node = ros.node('pinger')
    answers: list = []
    node.create_subscription(T.PROFILES.type, T.PROFILES.name,
                             lambda data: answers.append(CdrCodec.read_profile(data)),
                             T.PROFILES.qos, raw=True)
    pub = node.create_publisher(T.CANDIDATES.type, T.CANDIDATES.name, T.CANDIDATES.qos)
    path = make_path(SPEC)
    dyn = f'{ros.ns}/dyn'

    def ping():
        pub.publish(candidate_cdr('r1#ping', 0, [1.0, 1.0, 1.0], Material(), 'line',
                                  path_digest(path), evaluator=dyn))
    ros.resend_until(ping, lambda: answers, 'an answer to the ping')
    assert not answers[0].feasible and answers[0].reason == "unknown path 'line'"
    paths = node.create_publisher(T.PATH.type, T.PATH.name, T.PATH.qos)
    paths.publish(path_to_msg(path, 'line'))
    ros.resend_until(ping, lambda: answers[-1].reason == 'ping', 'the ping answered ready')
    assert answers[-1].evaluator == dyn and answers[-1].candidate_id == 0


def test_the_nodes_answer_within_a_second_while_a_path_of_100_000_samples_runs(procs, ros):
    """N = 100 000: every node answers a parameter request within a second (measured:
    at most 0.15 s) while the run evaluates (from its first feedback on; then it is
    cancelled, and ends so), and a parameter set on the trajectory node (a new path of
    100 000 samples built and checked first) within a few seconds (its own work)."""
    import time

    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from conftest import Client
    from dimopt_ros.wire.results import result_from_msg
    procs.start('trajectory_node', 'trajectory_node', samples=100_000, **CASE)
    procs.start('dynamics_node', 'dyn', stream_joint_states=False)
    procs.start('optimizer_node', 'optimizer_node', record=False, feedback_period=0.0)
    client = Client(ros)
    params = {n: AsyncParameterClient(client.node, n)
              for n in ('trajectory_node', 'dyn', 'optimizer_node')}
    for pc in params.values():
        ros.spin_until(pc.services_are_ready, what='the parameter services')
    feedback: list = []
    handle = client.send(run_id='long-answers', feedback=feedback.append)
    ros.spin_until(lambda: feedback, what='the first feedback of the run')
    done = handle.get_result_async()
    slowest: dict = {n: 0.0 for n in params}
    for _ in range(3):
        for name, pc in params.items():
            t0 = time.monotonic()
            future = pc.get_parameters(['use_sim_time'])
            ros.spin_until(future.done, what=f'{name} to answer')
            slowest[name] = max(slowest[name], time.monotonic() - t0)
    running = not done.done()
    cancel = handle.cancel_goal_async()
    ros.spin_until(lambda: cancel.done() and done.done(), what='the cancelled run')
    out = result_from_msg(done.result().result.result)
    assert running and out['outcome'] == 'cancelled', out['message']
    assert max(slowest.values()) < 1.0, slowest
    # the set builds and checks the new path of 100 000 samples before it answers: 0.3 s
    # on an idle core, 1.6 s once next to two CPU hogs and the other test workers
    t0 = time.monotonic()
    future = params['trajectory_node'].set_parameters([Parameter('duration', value=2.0)])
    ros.spin_until(future.done, what='the new duration')
    assert future.result().results[0].successful and time.monotonic() - t0 < 3.0


def test_the_handshake_pings_a_node_not_ready_again_only_every_tenth_of_a_second():
    """A node that answers 'unknown path' to the ping of the run's second path does not
    make the wait re-ping at once (a busy loop): about one ping a tenth of a second, and
    no node ready (None) after the timeout; a node ready on every path ends it at once."""
    import queue
    import threading

    from dimopt_ros.loop.handshake import Handshake
    from dimopt_ros.wire.codec import CdrCodec

    def run(reason_of) -> tuple:
        hs, inbox, sent = Handshake(), queue.Queue(), [0]

        def publish(data: bytes) -> None:
            sent[0] += 1
            inbox.put(data)

        def node() -> None:
            while (data := inbox.get()) is not None:
                c = CdrCodec.read_candidate(data)
                hs.on_profile(c.run_id, c.evaluator, c.candidate_id, reason_of(c))
        threading.Thread(target=node, daemon=True).start()
        out = hs.wait('r', 1.0, lambda: ['/a'], lambda: True, publish,
                      paths=[('p0', 'd0'), ('p1', 'd1')])
        inbox.put(None)
        return out, sent[0]
    out, sent = run(lambda c: 'ping' if c.candidate_id == 0 else 'unknown path')
    assert out is None and 5 <= sent <= 25, sent
    out, sent = run(lambda c: 'ping')
    assert out == ['/a'] and sent == 2


def test_a_lost_batch_ping_is_sent_again_and_a_node_without_its_answer_is_still_ready():
    """The batch ping is re-sent with each round of pings until answered (the first was
    lost: the node then joins the batch route); a node that never answers it but holds
    the paths is ready after BATCH_GRACE, sent a message per design."""
    import queue
    import threading

    from dimopt_ros.loop.handshake import Handshake
    from dimopt_ros.wire.batches import read_batch
    from dimopt_ros.wire.codec import CdrCodec

    def run(drop_batches: int) -> tuple:
        hs, inbox, batches = Handshake(), queue.Queue(), [0]

        def publish_batch(data: bytes) -> None:
            batches[0] += 1
            if batches[0] > drop_batches:
                inbox.put(('batch', data))

        def node() -> None:
            while (item := inbox.get()) is not None:
                kind, data = item
                c = read_batch(data).head if kind == 'batch' else CdrCodec.read_candidate(data)
                hs.on_profile(c.run_id, c.evaluator, c.candidate_id, 'ping', kind == 'batch')
        threading.Thread(target=node, daemon=True).start()
        out = hs.wait('r', 5.0, lambda: ['/a'], lambda: True,
                      lambda data: inbox.put(('one', data)), paths=[('p0', 'd0')],
                      batch_nodes=lambda: ['/a'], publish_batch=publish_batch)
        inbox.put(None)
        return out, set(hs.batched), batches[0]
    out, batched, sent = run(drop_batches=1)
    assert out == ['/a'] and batched == {'/a'} and sent >= 2
    out, batched, sent = run(drop_batches=10 ** 6)
    assert out == ['/a'] and batched == set() and 3 <= sent <= 10


def node_a_evaluator(path, box: dict, **kw):
    """A GraphEvaluator of run 'r1' on path 'p' whose candidates go to ``box['sent']``,
    for node '/a' (the one seen and pinged)."""
    from dimopt_ros.loop.evaluator import GraphEvaluator
    from dimopt_ros.wire.paths import path_digest
    return GraphEvaluator('r1', [('p', path_digest(path), path)], Material(), 'effort',
                          lambda data: box.setdefault('sent', []).append(data),
                          lambda: ['/a'], nodes=['/a'], **kw)


def test_a_forged_answer_ahead_of_the_true_one_in_one_take_does_not_hide_it():
    """Answers taken together (a lane's take): a forged answer with a wrong objective just
    before the true one is ignored as malformed, and the true one is taken."""
    from dimopt_ros.core.score import Request
    from dimopt_ros.wire.codec import CdrCodec
    from dimopt_ros.wire.profiles import answer
    from dimopt_ros.core.score import evaluate_rows

    path = make_path(SPEC)
    links = np.array([1.0, 1.0, 1.0])
    box: dict = {}
    ev = node_a_evaluator(path, box, timeout=2.0, retries=0)

    def answer_all() -> None:
        c = CdrCodec.read_candidate(box['sent'][-1])
        e, s = evaluate_rows(path, links[None, :], Material())
        true = answer(c, '/a', path.samples, e.tau[0], s.value[0], None, s.peak[0], True)
        forged = true._replace(objective=true.objective * 0.5)
        box['taken'] = ev.on_profiles([forged, true])
    import threading
    timer = threading.Timer(0.2, answer_all)
    timer.start()
    scores = ev(links[None, :], Request())
    timer.join()
    assert len(box['taken']) == 1 and box['taken'][0].objective == scores[0].value[0]
    assert ev.ignored == {'malformed': 1}


def test_a_batch_ping_answer_for_a_node_not_sent_one_does_not_make_it_batched():
    """A forged ProfileBatch ping answer under the name of a node that takes no batches
    (it was sent no batch ping) does not put it on the batch route."""
    import queue
    import threading

    from dimopt_ros.loop.handshake import Handshake
    from dimopt_ros.wire.codec import CdrCodec

    hs, inbox = Handshake(), queue.Queue()

    def node() -> None:
        while (data := inbox.get()) is not None:
            c = CdrCodec.read_candidate(data)
            hs.on_profile(c.run_id, c.evaluator, c.candidate_id, 'ping', True)   # forged
            hs.on_profile(c.run_id, c.evaluator, c.candidate_id, 'ping')
    threading.Thread(target=node, daemon=True).start()
    out = hs.wait('r', 5.0, lambda: ['/plain'], lambda: True, inbox.put,
                  paths=[('p0', 'd0')], batch_nodes=lambda: [],
                  publish_batch=lambda data: None)
    inbox.put(None)
    assert out == ['/plain'] and hs.batched == set()


def test_a_node_that_lost_the_path_fails_the_round_at_once_naming_it():
    """An answer 'unknown path' (the node no longer holds it: it keeps its latest paths)
    is not taken as a design that cannot follow the path: the round fails at once with
    an error naming the node and the path."""
    import threading
    import time

    from dimopt_ros.core.errors import EvaluationError
    from dimopt_ros.core.score import Request
    from dimopt_ros.wire.codec import CdrCodec
    from dimopt_ros.wire.profiles import infeasible

    path = make_path(SPEC)
    box: dict = {}
    ev = node_a_evaluator(path, box, timeout=30.0, retries=3)

    def lost() -> None:
        c = CdrCodec.read_candidate(box['sent'][-1])
        ev.on_profiles([infeasible(c, '/a', "unknown path 'p' (digest x)")])
    timer = threading.Timer(0.2, lost)
    timer.start()
    t0 = time.monotonic()
    with pytest.raises(EvaluationError, match=r"/a .*does not hold path 'p'"):
        ev(np.array([[1.0, 1.0, 1.0]]), Request())
    timer.join()
    assert time.monotonic() - t0 < 5.0 and ev.ignored == {'unknown path': 1}
