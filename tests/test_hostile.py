"""Hostile graphs and bad input, over real DDS: any participant on the domain may publish
anything on our topics. Nothing is written outside bag_dir, no message silences a node or
cuts a recording short, every request is answered, no forged answer makes a wrong optimum
a success. (The numbers refer to issue 16's list.)"""
from __future__ import annotations

import itertools
import math
import os
import signal
import time

import numpy as np
import pytest
from dimopt_msgs.msg import CartesianPath, OptimizationResult, ProfileBatch, RunRequest

from conftest import CASE, WAIT, Client, Procs, Ros, module_client, new_namespace
from dimopt_ros.core.evaluate import Material
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.recording.reader import read_bag
from dimopt_ros.wire import topics as T
from dimopt_ros.wire.batches import read_batch
from dimopt_ros.wire.codec import CdrCodec
from dimopt_ros.wire.goals import run_settings
from dimopt_ros.wire.paths import path_to_msg
from dimopt_ros.wire.profiles import answer, infeasible, profile_cdr

COUNT = itertools.count()
SPEC = PathSpec(tuple(CASE['start']), tuple(CASE['goal']), duration=1.0, samples=101)


def test_1_run_ids_never_put_a_file_outside_bag_dir(shared, tmp_path):
    bag_dir = shared.procs.tmp / 'bags'
    ids = ['../../escape1', str(tmp_path / 'absolute'), 'a/b', '..', '.', 'new\nline']
    for run_id in ids:
        out = shared.request(RunRequest(run_id=run_id))
        assert not out['success'] and 'run_id=' in out['message'], out['message']
    shared.request_pub.publish(RunRequest(run_id='y' * 100_000))      # echoed cut short
    shared.ros.spin_until(lambda: any(r.run_id == 'y' * 1024 and not r.success
                                      for r in shared.results), what='the huge id refused')
    assert not (bag_dir.parent.parent / 'escape1.mcap').exists()
    assert not list(tmp_path.glob('absolute*'))
    inside = {p.name for p in bag_dir.iterdir()} if bag_dir.exists() else set()
    assert all(name.endswith('.mcap') and '/' not in name for name in inside)
    out = shared.optimize(run_id='after-bad-ids')          # and the node still serves
    assert out['success'], out['message']


@pytest.mark.parametrize('field, value, needle', [
    ('seed', -2, 'seed'), ('a1', math.nan, 'settings.a1'),
    ('gravity', math.nan, 'settings.gravity'),
    ('margin', math.inf, 'settings.margin'), ('margin', 0.7, 'margin'),
    ('method', 'globl', 'method'), ('elbow', 'sideways', 'elbow'),
    ('optimize_a1', 5, 'optimize_a1'), ('torque_limits', [1.0], 'torque_limits'),
    ('payload_mass', -3.0, 'payload_mass')])
def test_2_12_a_bad_setting_is_refused_with_the_reason_and_the_node_serves_on(
        shared, field, value, needle):
    k = next(COUNT)
    out = shared.request(RunRequest(run_id=f'bad-{k}', settings=run_settings(**{field: value})))
    assert not out['success'] and needle in out['message'], out['message']
    assert shared.optimize(run_id=f'after-bad-{k}')['success']


def test_3_a_tiny_or_huge_duration_is_refused_and_the_trajectory_node_lives(shared):
    for value in (1e-300, 1e300, 0.0):
        result, = shared.set_params('trajectory_node', duration=value)
        assert not result.successful and 'duration' in result.reason, result.reason
    assert shared.procs.procs['trajectory_node'].poll() is None
    assert shared.optimize(run_id='after-duration')['success']


class Rogue:
    """A node in the loop's namespace that answers candidates: with zero torques under
    another node's name, with its own name to candidates not addressed to it, floods of
    stale answers, or malformed ones."""

    def __init__(self, ros: Ros, name: str, mode: str) -> None:
        self.node = ros.node(name)
        self.name = self.node.get_fully_qualified_name()
        self.mode, self.sent = mode, 0
        self.pub = self.node.create_publisher(T.PROFILES.type, T.PROFILES.name,
                                              T.PROFILES.qos)
        self.node.create_subscription(T.CANDIDATES.type, T.CANDIDATES.name, self._on,
                                      T.CANDIDATES.qos, raw=True)
        # it hears the batches sent to the others too (and answers their designs one by
        # one; it publishes no ProfileBatch, so it is never sent batches itself)
        self.node.create_subscription(T.CANDIDATE_BATCHES.type, T.CANDIDATE_BATCHES.name,
                                      self._on_batch, T.CANDIDATE_BATCHES.qos, raw=True)

    def drop(self, ros: Ros) -> None:
        """Leave the graph (a test on a shared loop ends with it)."""
        ros.executor.remove_node(self.node)
        self.node.destroy_node()
        ros.nodes.remove(self.node)

    def _on_batch(self, data: bytes) -> None:
        for c in read_batch(data).candidates():
            self._handle(c)

    def _on(self, data: bytes) -> None:
        self._handle(CdrCodec.read_candidate(data))

    def _handle(self, c) -> None:
        if c.run_id.endswith('#ping'):          # ready, as a dynamics node would say
            if self.mode in ('liar', 'nan', 'flat') and c.evaluator == self.name:
                self.pub.publish(profile_cdr(infeasible(c, self.name, 'ping')))
            return
        if self.mode == 'nan' and c.evaluator != self.name:
            return
        rows = 102
        tau = np.zeros((rows, 3))
        if self.mode in ('liar', 'flat'):
            # liar: consistent but wrong, torques of another model; flat: the right
            # torques and objective, a zero gradient (the search stops where it is)
            from dimopt_ros.core.score import evaluate_rows
            ev, s = evaluate_rows(make_path(SPEC), c.link_lengths[None, :],
                                  Material(gravity=20.0 if self.mode == 'liar' else 0.0),
                                  c.want.objective, c.want.gradient)
            grad = None if s.gradient is None else s.gradient[0]
            p = answer(c, self.name, rows, ev.tau[0], s.value[0],
                       None if grad is None else (grad if self.mode == 'liar' else 0 * grad),
                       s.peak[0], bool(s.feasible[0]), s.reasons[0])
        elif self.mode == 'forge':
            p = answer(c, c.evaluator or self.name, rows, tau, 0.0, [0.0, 0.0, 0.0],
                       [0, 0, 0], True)
        elif self.mode == 'hide':        # the optimum's side (a2 < a3): "cannot follow"
            if c.link_lengths[1] >= c.link_lengths[2]:
                return
            p = infeasible(c, c.evaluator or self.name, 'cannot reach the path (forged)')
        elif self.mode == 'own':
            p = answer(c, self.name, rows, tau, 0.0, [0.0, 0.0, 0.0], [0, 0, 0], True)
        elif self.mode == 'nan':         # to what it is sent: NaN torques
            p = answer(c, self.name, rows, np.full((rows, 3), math.nan), 0.0, None,
                       [0, 0, 0], True)
        elif self.mode == 'malformed':   # the run's id, the right node, wrong sizes
            p = answer(c, c.evaluator, rows, np.zeros((7, 3)), 0.0, [0.0, 0.0], [0, 0, 0],
                       True)
        elif self.mode == 'stale':
            for k in range(10):
                self.pub.publish(profile_cdr(answer(c._replace(candidate_id=10 ** 6 + k),
                                                    c.evaluator, rows, tau, 0.0, [0, 0, 0],
                                                    [0, 0, 0], True)))
                self.sent += 1
            return
        self.pub.publish(profile_cdr(p))
        self.sent += 1


@pytest.mark.parametrize('mode', ['own', 'stale', 'malformed'])
def test_4_6_answers_not_addressed_stale_or_malformed_change_nothing(shared, mode):
    rogue = Rogue(shared.ros, f'rogue_{mode}', mode)
    try:
        out = shared.optimize(run_id=f'rogue-{mode}')
        assert out['success'], out['message']
        clean = shared.optimize(run_id=f'clean-{mode}-after')     # the rogue still there
        assert out['objective'] == pytest.approx(clean['objective'], rel=1e-12)
        assert rogue.sent > 0
        bag = read_bag(shared.finished(out['recording']))
        profiles = bag.ending('torque_profiles')
        assert len(profiles) == out['evaluations']        # only the answers taken
        assert {p.decoded.evaluator for p in profiles} <= set(out['evaluations_per_node'])
        assert len(bag.ending('dimopt/result')) == 1 and bag.ending('dimopt/status')
        assert bag.run_metadata()['outcome'] == 'succeeded'
    finally:
        rogue.drop(shared.ros)


@pytest.mark.parametrize('mode', ['forge', 'hide'])
def test_4_a_forged_answer_never_makes_a_wrong_optimum_a_success(shared, mode):
    """Answers forged under the addressed node's name (DDS does not tell rclpy who sent
    a message) ahead of the true ones (the dynamics nodes slowed down, ``delay`` set at run
    time): zero torques for every design (forge), or designs of the optimum's side said
    to be unable to follow the path (hide: the true basin hidden, the search ends at a
    local optimum of the other side, where no descent is left). The run fails the final
    check against the in-process model, which re-scores every design answered; a forged
    result with the run's id is not recorded."""
    rogue = Rogue(shared.ros, f'rogue_{mode}', mode)
    fake = rogue.node.create_publisher(T.RESULT.type, T.RESULT.name, T.RESULT.qos)
    for dyn in ('dyn_a', 'dyn_b'):
        assert all(r.successful for r in shared.set_params(dyn, delay=0.05))
    try:
        handle = shared.send(run_id=f'forged-{mode}')
        fake.publish(OptimizationResult(run_id=f'forged-{mode}', success=True,
                                        objective=0.0, message='forged'))
        future = handle.get_result_async()
        shared.ros.spin_until(future.done, timeout=120, what='the forged run')
        from dimopt_ros.wire.results import result_from_msg
        out = result_from_msg(future.result().result.result)
        assert not out['success'] and rogue.sent > 0
        assert 'in-process model' in out['message'] or \
            (mode == 'forge' and 'can follow the path' in out['message']), out['message']
        results = read_bag(shared.finished(out['recording'])).ending('dimopt/result')
        assert len(results) == 1 and results[0].decoded.message != 'forged'
    finally:
        for dyn in ('dyn_a', 'dyn_b'):
            shared.set_params(dyn, delay=0.0)
        rogue.drop(shared.ros)


@pytest.fixture(scope='module')
def lone(tmp_path_factory):
    """A loop without dynamics nodes (a trajectory node and an optimiser), for the tests
    whose own evaluator is the only one, with a client."""
    procs = Procs(tmp_path_factory.mktemp('lone'), new_namespace())
    procs.start('trajectory_node', 'trajectory_node', **CASE)
    procs.start('optimizer_node', 'optimizer_node', timeout=2.0)
    yield from module_client(procs)


@pytest.mark.parametrize('mode, needle, relaxed', [
    ('liar', 'in-process model', 'off'), ('flat', 'finds a better design', 'value')])
def test_12_answers_that_mislead_fail_the_final_check_unless_told(lone, mode, needle,
                                                                  relaxed):
    """The only evaluator answers consistent torques of another model (liar: the run fails
    naming the difference), or the right torques and objective with a zero gradient (flat:
    the search stops on false first-order conditions; the descent left at its optimum, and
    the local search it calls for, find better): the run fails; with the check relaxed
    (verify:=off, an evaluator of another model; verify:=value, the objectives only) it
    succeeds."""
    rogue = Rogue(lone.ros, mode, mode)
    try:
        out = lone.optimize(run_id=f'{mode}-run')
        assert not out['success'] and needle in out['message'], out['message']
        assert all(r.successful for r in lone.set_params('optimizer_node', verify=relaxed))
        out = lone.optimize(run_id=f'{mode}-run-{relaxed}')
        assert out['success'], out['message']
    finally:
        lone.set_params('optimizer_node', verify='optimum')
        rogue.drop(lone.ros)


def test_12_a_faulty_node_is_avoided_like_a_silent_one(shared):
    """One dynamics node answers malformed profiles to whatever it is sent; the healthy
    ones take its candidates and the run succeeds."""
    faulty = Rogue(shared.ros, 'faulty', 'nan')
    try:
        out = shared.optimize(run_id='faulty-run')
        assert out['success'], out['message']
        assert faulty.sent > 0
        assert set(out['evaluations_per_node']) == {f'{shared.ros.ns}/dyn_a',
                                                    f'{shared.ros.ns}/dyn_b'}
    finally:
        faulty.drop(shared.ros)


def test_5_huge_ids_and_paths_are_rejected_before_use_or_storage(shared):
    node = shared.ros.node('big_paths')
    pub = node.create_publisher(T.PATH.type, T.PATH.name, T.PATH.qos)
    shared.ros.spin_until(lambda: pub.get_subscription_count() >= 3, what='path readers')
    long_id = path_to_msg(make_path(SPEC), 'x' * 1_000_000)
    huge = CartesianPath(path_id='huge')
    huge.times = np.zeros(10 ** 6 + 7)
    for msg in (long_id, huge):
        pub.publish(msg)
    shared.ros.spin_until(lambda: shared.procs.log('optimizer_node').count('rejected path')
                          >= 2, what='the optimiser to reject both paths')
    for dyn in ('dyn_a', 'dyn_b'):
        shared.ros.spin_until(lambda: shared.procs.log(dyn).count('rejected path') >= 2,
                              what=f'{dyn} to reject both paths')
    out = shared.optimize(run_id='after-big-paths')
    assert out['success'], out['message']
    rows = {m.decoded.path_id for m in read_bag(shared.finished(
        out['recording'])).ending('dimopt/path')}
    assert 'huge' not in rows and all(len(i) <= 64 for i in rows)


def test_5_batches_from_anyone_are_bounded_and_change_nothing(shared):
    """On the batch topics: bytes that are no batch, a batch addressed to no node, one of
    more designs than a batch may hold, and answers of 4e9 rows or forged under a node's
    name: each rejected (the dynamics nodes say why in their logs), and the next run is the
    clean one."""
    from dimopt_ros.wire.batches import MAX_DESIGNS, Answers, batch_cdr, profile_batch_cdr
    clean = shared.optimize(run_id='batch-clean')
    node = shared.ros.node('batch_rogue')
    cands = node.create_publisher(T.CANDIDATE_BATCHES.type, T.CANDIDATE_BATCHES.name,
                                  T.CANDIDATE_BATCHES.qos)
    answers = node.create_publisher(T.PROFILE_BATCHES.type, T.PROFILE_BATCHES.name,
                                    T.PROFILE_BATCHES.qos)
    shared.ros.spin_until(lambda: cands.get_subscription_count() >= 2 and
                          answers.get_subscription_count() >= 1, what='the batch readers')
    dyn = f'{shared.ros.ns}/dyn_a'
    for data in (b'\x00\x01\x00\x00' + bytes(range(200)),
                 batch_cdr('x', [1, 2], np.ones((2, 3)), Material(), 'p'),
                 batch_cdr('x', list(range(MAX_DESIGNS + 1)), np.ones((MAX_DESIGNS + 1, 3)),
                           Material(), 'p', evaluator=dyn)):
        cands.publish(data)
    c = CdrCodec.read_candidate(CdrCodec.candidate('batch-forged', 0, [1, 1, 1], Material(),
                                                   'p'))
    answers.publish(profile_batch_cdr(c, [0], [[1, 1, 1]], dyn, 3, Answers(
        np.ones(1, dtype=bool), [''], np.zeros(1), np.zeros((1, 3)), None,
        np.zeros((1, 3, 3)))))
    answers.publish(ProfileBatch(run_id='batch-forged', evaluator=dyn, rows=4_000_000_000,
                                 candidate_ids=[0], link_lengths=[1.0] * 3, feasible=[True],
                                 reasons=[''], objective=[0.0], peak_torque=[0.0] * 3,
                                 torques=[0.0] * 9))
    shared.ros.spin_until(lambda: shared.procs.log('dyn_a').count('rejected candidate batch')
                          >= 3, what='dyn_a to reject the three batches')
    out = shared.optimize(run_id='batch-after')
    assert out['success'] and out['objective'] == clean['objective'], out['message']


def test_11_every_request_is_answered_also_in_a_burst_and_when_refused(shared):
    ids = [f'burst-{k}' for k in range(20)]
    shared.matched()
    for run_id in ids:
        shared.request_pub.publish(RunRequest(run_id=run_id))
    for run_id in ids:
        assert shared.result(run_id, timeout=120)['success']
    again = shared.request(RunRequest(run_id='burst-3'))          # an id used before
    assert not again['success'] and 'already used' in again['message']
    assert shared.set_params('optimizer_node', path_timeout=0.5)[0].successful
    try:
        unknown = shared.request(RunRequest(run_id='no-path', path_ids=['nowhere']))
    finally:
        shared.set_params('optimizer_node', path_timeout=30.0)
    assert not unknown['success'] and "'nowhere'" in unknown['message']


def test_11_a_full_queue_says_so(shared):
    """(``max_queue`` set at run time: the next request finds the new bound)"""
    assert shared.set_params('optimizer_node', max_queue=1)[0].successful
    try:
        shared.matched()
        for k in range(6):
            shared.request_pub.publish(RunRequest(run_id=f'q-{k}'))
        outs = [shared.result(f'q-{k}') for k in range(6)]
    finally:
        shared.set_params('optimizer_node', max_queue=100)
    assert any('queue full (1 runs waiting)' in o['message'] for o in outs)
    assert any(o['success'] for o in outs)


def test_8_a_full_disk_is_found_before_the_run_and_the_result_says_so(procs, ros, tmp_path):
    """bag_dir on a file system with room for a small file only (the optimiser's files
    limited by RLIMIT_FSIZE): the run fails with the reason instead of naming a
    fragment."""
    import resource
    import subprocess
    from dimopt_ros.graph import executable, ros_args
    procs.start('trajectory_node', 'trajectory_node', **CASE)
    procs.start('dynamics_node', 'dyn')

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
    log = open(tmp_path / 'optimizer_node.log', 'w')
    opt = subprocess.Popen([executable('optimizer_node')] + ros_args(
        'optimizer_node', {'bag_dir': str(tmp_path / 'small')}, ros.ns), stdout=log,
        stderr=subprocess.STDOUT, preexec_fn=limit)
    procs.procs['optimizer_node'] = opt
    out = Client(ros).optimize(run_id='full-disk')
    assert not out['success'] and 'reserving' in out['message'], out['message']


def test_sigkill_of_a_dynamics_node_mid_run_is_survived(procs, ros):
    """A node started between runs is pinged and sent candidates (within a few runs: the
    optimiser sees it once discovery has told it); SIGKILL of a node mid-run is survived,
    the run done by the others."""
    procs.loop(dynamics=('dyn_a', 'dyn_b'), samples=2001, timeout=1.0, min_evaluators=2,
               method='dfp')
    client = Client(ros)
    assert client.optimize(run_id='kept', settings=run_settings(max_evaluations=5))['success']
    procs.start('dynamics_node', 'dyn_c')
    deadline, used, k = time.monotonic() + 60.0, {}, 0
    while f'{ros.ns}/dyn_c' not in used:
        assert time.monotonic() < deadline, used
        k += 1
        out = client.optimize(run_id=f'joined-{k}', settings=run_settings(max_evaluations=5))
        assert out['success'], out['message']
        used = out['evaluations_per_node']
    # (a budget: the run goes on after the kill only as long as it needs to show it)
    handle = client.send(run_id='kill-one', settings=run_settings(max_evaluations=40))
    client.ros.spin_until(lambda: any(s.run_id == 'kill-one' and s.evaluations >= 15
                                      for s in client.status), what='15 evaluations')
    procs.expected_dead.add('dyn_b')
    procs.procs['dyn_b'].send_signal(signal.SIGKILL)
    future = handle.get_result_async()
    client.ros.spin_until(future.done, timeout=120, what='the result')
    from dimopt_ros.wire.results import result_from_msg
    out = result_from_msg(future.result().result.result)
    assert out['success'], out['message']
    assert out['evaluations_per_node'].get(f'{ros.ns}/dyn_a', 0) > 0


def test_a_killed_optimiser_leaves_a_complete_recording(procs, ros):
    """SIGTERM: the run ends interrupted, its file finished by the node, exit code 0; then
    SIGKILL of a second optimiser of the same loop: its recorder process finishes the
    file."""
    from dimopt_ros.recording.reader import is_finished
    procs.loop(samples=2001, method='dfp')
    client = Client(ros)
    for sig, name in ((signal.SIGTERM, 'optimizer_node'), (signal.SIGKILL, 'optimizer_2')):
        if name != 'optimizer_node':
            procs.start('optimizer_node', name, method='dfp')
        run_id = f'killed-{sig.name.lower()}'
        client.send(run_id=run_id)
        client.ros.spin_until(lambda: any(s.run_id == run_id and s.evaluations >= 10
                                          for s in client.status), what='10 evaluations')
        victim = procs.procs[name]
        procs.expected_dead.add(name)
        victim.send_signal(sig)
        victim.wait(timeout=WAIT)
        path = str(procs.tmp / 'bags' / f'{run_id}.mcap')
        deadline = time.monotonic() + WAIT
        while not is_finished(path):
            assert time.monotonic() < deadline, f'{sig.name}: the recording was not finished'
            time.sleep(0.05)
        bag = read_bag(path)
        assert bag.run_metadata()['outcome'] == 'interrupted'
        assert len(bag.ending('candidates')) >= 10 and bag.ending('dimopt/path')
        if sig == signal.SIGTERM:
            assert victim.returncode == 0, procs.log(name)[-3000:]


def test_node_names_of_the_namespace_are_unique():
    """(the graphs of these tests never meet: one namespace each)"""
    assert new_namespace() != new_namespace()
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
