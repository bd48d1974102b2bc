"""Every dimopt_msgs message crosses real DDS unchanged; every conversion round-trips."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dimopt_msgs import msg as dm
from msgfill import fill

from dimopt_ros import conversions as cv
from dimopt_ros.core.case import Case
from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.interfaces import LATCHED_QOS, WORK_QOS

TYPES = [dm.CartesianPath, dm.DesignCandidate, dm.TorqueProfile, dm.OptimizationStatus,
         dm.OptimizationResult, dm.RunRequest, dm.EvaluatedDesign]


def test_every_message_type_is_tested():
    defined = {n for n in dir(dm) if not n.startswith('_') and isinstance(getattr(dm, n), type)}
    assert defined == {t.__name__ for t in TYPES}


@pytest.mark.parametrize('qos', [WORK_QOS, LATCHED_QOS], ids=['volatile', 'latched'])
def test_every_message_crosses_dds_field_for_field(ros, qos):
    sender, receiver = ros.node('sender'), ros.node('receiver')
    got = {t.__name__: [] for t in TYPES}
    pubs = {}
    for t in TYPES:
        topic = f'test/{t.__name__.lower()}'
        receiver.create_subscription(t, topic, got[t.__name__].append, qos)
        pubs[t.__name__] = (sender.create_publisher(t, topic, qos), fill(t()))
    ros.spin_until(lambda: all(p.get_subscription_count() for p, _ in pubs.values()),
                   what='subscriptions to match')
    for pub, msg in pubs.values():
        pub.publish(msg)
    ros.spin_until(lambda: all(got.values()), what='every message')
    for name, (_, msg) in pubs.items():
        assert got[name][0] == msg, name
        assert got[name][0] != type(msg)(), name     # the filled message is not default


def test_the_field_comparison_can_fail():
    a, b = fill(dm.TorqueProfile()), None
    b = dm.TorqueProfile(**{f: getattr(a, f) for f in a.get_fields_and_field_types()})
    assert a == b
    b.torques = list(b.torques)[:-1] + [b.torques[-1] + 1e-12]
    assert a != b


def _path():
    return make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21))


def test_path_round_trip_keeps_arrays_and_spec():
    path = _path()
    back = cv.path_from_msg(cv.path_to_msg(path, 'p1', 'world', 12.5))
    for name in ('times', 'positions', 'velocities', 'accelerations'):
        assert np.array_equal(getattr(back, name), getattr(path, name)), name
    assert back.spec.start == path.spec.start and back.spec.goal == path.spec.goal
    assert back.spec.timing() == pytest.approx(path.spec.timing(), rel=1e-15)


def test_nav_path_round_trip_differentiates_smoothly():
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=201))
    nav = cv.path_to_nav(path, 'world', 100.0)
    assert nav.poses[-1].header.stamp.sec == 101
    back = cv.path_from_nav(nav)
    np.testing.assert_allclose(back.times, path.times, atol=2e-9)
    np.testing.assert_allclose(back.positions, path.positions, atol=1e-12)
    inner = slice(2, -2)
    np.testing.assert_allclose(back.velocities[inner], path.velocities[inner], atol=0.03)


def test_candidate_round_trip_and_validation():
    mat = Material(mass_per_length=2.0, radius=0.05, gravity=9.81, elbow='down')
    msg = cv.candidate_to_msg('r', 4, [1.0, 0.7, 0.6], mat, 'p', '/dyn', True)
    links, back = cv.candidate_from_msg(msg)
    assert list(links) == [1.0, 0.7, 0.6] and back == mat
    msg.link_lengths[1] = math.nan
    with pytest.raises(InvalidParameterError, match=r'link_lengths\[1\]'):
        cv.candidate_from_msg(msg)


def test_profile_round_trip_rebuilds_the_evaluation():
    path = _path()
    ev = evaluate(path, [[1.0, 1.0, 0.9], [1.0, 0.2, 0.2]], Material(gravity=9.81),
                  gradient=True)
    cand = cv.candidate_to_msg('r', 1, ev.links[0], Material(), 'p')
    msgs = [cv.profile_to_msg(ev, i, cand, 'p', '/dyn', 1.0) for i in range(2)]
    assert not msgs[1].feasible and 'out of reach' in msgs[1].reason
    back = cv.evaluation_from_profiles(ev.links, msgs, gradient=True)
    for name in ('q', 'qd', 'qdd', 'tau', 'dtau', 'dqd'):
        assert np.array_equal(getattr(back, name), getattr(ev, name)), name
    assert list(back.feasible) == [True, False]


@pytest.mark.parametrize('field,value', [('torques', [1.0, 2.0]),
                                         ('velocities', [math.nan] * 63),
                                         ('torque_jacobian', [0.0] * 10)])
def test_malformed_profiles_are_refused_naming_the_field(field, value):
    path = _path()
    ev = evaluate(path, [1.0, 1.0, 0.9], gradient=True)
    msg = cv.profile_to_msg(ev, 0, cv.candidate_to_msg('r', 1, ev.links[0], Material()),
                            'p', '/dyn', 1.0)
    setattr(msg, field, value)
    with pytest.raises(InvalidParameterError) as e:
        cv.evaluation_from_profiles(ev.links, [msg], gradient=True)
    assert e.value.field == field


@pytest.mark.parametrize('run_id', ['r', 'run-7', 'a-run-id-of-odd-length', 'é'])
def test_candidate_cdr_is_what_rclpy_reads_and_writes(run_id):
    """The optimiser writes candidates and the dynamics node reads them as CDR bytes of
    its own: rclpy must read ours as the message, ours must read rclpy's, for strings of
    every alignment."""
    from rclpy.serialization import deserialize_message, serialize_message
    mat = Material(mass_per_length=2.0, radius=0.05, gravity=9.81, elbow='down')
    msg = cv.candidate_to_msg(run_id, 4, [1.0, 0.7, 0.6], mat, 'p' * len(run_id), '/dyn',
                              True)
    ours = cv.candidate_to_cdr(run_id, 4, [1.0, 0.7, 0.6], mat, 'p' * len(run_id), '/dyn',
                               True)
    assert deserialize_message(ours, dm.DesignCandidate) == msg
    back = cv.from_wire(serialize_message(msg), dm.DesignCandidate)
    assert back._replace(link_lengths=list(back.link_lengths)) == cv.CandidateData(
        run_id, 4, 'p' * len(run_id), '/dyn', [1.0, 0.7, 0.6], 2.0, 0.05, 9.81, 'down', True)
    assert cv.candidate_from_msg(back)[1] == mat


@pytest.mark.parametrize('gradient', [False, True])
def test_profile_cdr_round_trips_and_stacks_into_the_batch_evaluation(gradient):
    """Profiles written as CDR by the dynamics node are read by rclpy as the message
    profile_to_msg builds, and rclpy's bytes are read back by ours; the optimiser's
    stacking of one answer per design equals the batch evaluation, infeasible rows
    (zero, with their reason) included."""
    from rclpy.serialization import deserialize_message, serialize_message
    path = _path()
    links = np.array([[1.0, 1.0, 0.9], [1.0, 0.2, 0.2], [1.0, 1.2, 1.1]])
    ev = evaluate(path, links, Material(gravity=9.81), gradient=gradient)
    cand = cv.candidate_to_msg('run-3', 1, links[0], Material(), 'p')
    datas = [cv.profile_data(ev, i, cand, 'p', '/dyn', 2.5) for i in range(3)]
    wire = [cv.profile_to_cdr(d) for d in datas]
    msgs = [cv.profile_to_msg(ev, i, cand, 'p', '/dyn', 2.5) for i in range(3)]
    assert [deserialize_message(b, dm.TorqueProfile) for b in wire] == msgs
    back = [cv.from_wire(serialize_message(m), dm.TorqueProfile) for m in msgs]
    for d, b in zip(datas, back):
        for name in set(d._fields) - {'raw', 'layout'}:     # what it was read from
            assert np.array_equal(np.ravel(getattr(d, name)), np.ravel(getattr(b, name)))
    got = cv.evaluation_from_profiles(links, back, gradient)
    assert list(got.feasible) == [True, False, True] and got.reasons == ev.reasons
    for name in ('q', 'qd', 'qdd', 'tau') + (('dqd', 'dtau') if gradient else ()):
        assert np.array_equal(getattr(got, name), getattr(ev, name)), name
    other = evaluate(make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=2.0,
                                        samples=20)), links[2])
    late = cv.profile_data(other, 0, cand, 'p', '/dyn', 1.0)
    with pytest.raises(InvalidParameterError) as e:
        cv.evaluation_from_profiles(links[[0, 2]], [back[0], late], gradient)
    assert e.value.field == 'times'


@pytest.mark.parametrize('gradient', [False, True])
def test_a_batch_of_answers_written_at_once_is_the_answers_written_one_by_one(gradient):
    """The dynamics node writes the feasible answers of one run from one template: the
    bytes must be those written one at a time (two runs, infeasible designs with their
    reasons in between); the optimiser writes the candidates for one node likewise:
    rclpy must read each as the message."""
    path = _path()
    rng = np.random.default_rng(3)
    links = np.column_stack([np.ones(40), rng.uniform(0.2, 1.5, 40), rng.uniform(0.2, 1.5, 40)])
    ev = evaluate(path, links, Material(gravity=9.81), gradient=gradient)
    assert 0 < ev.feasible.sum() < 40
    cands = [cv.CandidateData('run-a' if i % 3 else 'b', 7 * i, '', '', links[i], 1.0, 0.1,
                              9.81, 'up', gradient) for i in range(40)]
    values = rng.uniform(0.0, 5.0, 40)
    one_by_one = [cv.profile_to_cdr(cv.profile_data(ev, i, c, 'p', '/dyn', values[i], 99))
                  for i, c in enumerate(cands)]
    assert cv.profiles_to_cdr(ev, cands, 'p', '/dyn', values, 99) == one_by_one
    from rclpy.serialization import deserialize_message
    mat = Material(gravity=9.81)
    wire = cv.candidates_to_cdr('run-a', [c.candidate_id for c in cands], links, mat, 'p',
                                '/dyn', gradient)
    assert [deserialize_message(b, dm.DesignCandidate) for b in wire] == [
        cv.candidate_to_msg('run-a', c.candidate_id, links[i], mat, 'p', '/dyn', gradient)
        for i, c in enumerate(cands)]


def _same_profile(ours, msg) -> None:
    """A profile we read from bytes is rclpy's message of those bytes, field for field."""
    for name in msg.get_fields_and_field_types():
        if name != 'header':
            assert np.array_equal(np.ravel(getattr(ours, name)),
                                  np.ravel(getattr(msg, name))), name
    assert ours.stamp_ns == cv.profile_stamp_ns(msg)


@pytest.mark.parametrize('gradient', [False, True])
def test_profiles_read_from_a_layout_seen_before_are_the_profiles_rclpy_reads(gradient):
    """The optimiser reads a profile laid out as one before (same strings, sizes, flags:
    one node's answers to one run) straight from that layout. Profiles of the same size
    that differ anywhere else (another run id or node of the same length, sizes split
    otherwise) must be read as rclpy reads them, and their stacking must check them."""
    from rclpy.serialization import deserialize_message
    path = _path()
    rng = np.random.default_rng(5)
    links = np.column_stack([np.ones(30), rng.uniform(0.2, 1.5, 30), rng.uniform(0.2, 1.5, 30)])
    ev = evaluate(path, links, Material(gravity=9.81), gradient=gradient)
    assert 0 < ev.feasible.sum() < 30
    values = rng.uniform(0.0, 5.0, 30)
    wire = []
    for run_id, node in (('run-a', '/dyn1'), ('run-b', '/dyn2'), ('run-a', '/dyn2')):
        cands = [cv.CandidateData(run_id, i, 'p', node, links[i], 1.0, 0.1, 9.81, 'up',
                                  gradient) for i in range(30)]
        wire += cv.profiles_to_cdr(ev, cands, 'p', node, values, 10 ** 9 + len(wire))
    order = rng.permutation(len(wire))          # the three kinds interleaved
    back = [cv.from_wire(wire[i], dm.TorqueProfile) for i in order]
    assert sum(b.layout is not None for b in back) == 3 * ev.feasible.sum()
    assert len({id(b.layout) for b in back if b.layout is not None}) == 3
    for i, b in zip(order, back):
        _same_profile(b, deserialize_message(wire[i], dm.TorqueProfile))
    for k in range(3):                           # each run and node's batch, stacked
        mine = [b for i, b in sorted(zip(order, back), key=lambda x: x[0])
                if k * 30 <= i < (k + 1) * 30]
        got = cv.evaluation_from_profiles(links, mine, gradient)
        for name in ('q', 'qd', 'qdd', 'tau') + (('dqd', 'dtau') if gradient else ()):
            assert np.array_equal(getattr(got, name), getattr(ev, name)), name
        assert got.reasons == ev.reasons
    ok = [i for i in range(30) if ev.feasible[i]][:2]
    nan = bytearray(wire[ok[1]])                 # a value of one layout's torques
    start = back[list(order).index(ok[0])].layout.at['torques'][0]
    nan[start + 8:start + 16] = np.float64(np.nan).tobytes()
    again = [cv.from_wire(wire[ok[0]], dm.TorqueProfile),
             cv.from_wire(bytes(nan), dm.TorqueProfile)]
    assert again[0].layout is again[1].layout
    with pytest.raises(InvalidParameterError) as e:
        cv.evaluation_from_profiles(links[ok], again, gradient)
    assert e.value.field == 'torques'
    n = path.times.size                          # the same size, split otherwise
    cand = cv.CandidateData('run-a', 0, 'p', '/dyn1', links[ok[0]], 1.0, 0.1, 9.81, 'up',
                            gradient)
    p = cv.profile_data(ev, ok[0], cand, 'p', '/dyn1', 1.0)
    odd = p._replace(positions=np.ones(3 * n + 3), velocities=np.ones(3 * n - 3))
    data = cv.profile_to_cdr(odd)
    assert len(data) == len(wire[ok[0]])
    read = cv.from_wire(data, dm.TorqueProfile)
    _same_profile(read, deserialize_message(data, dm.TorqueProfile))
    assert read.layout is not again[0].layout
    with pytest.raises(InvalidParameterError) as e:
        cv.evaluation_from_profiles(links[ok], [again[0], read], gradient)
    assert e.value.field == 'positions'


def test_candidates_read_from_a_layout_seen_before_are_the_candidates_rclpy_reads():
    from rclpy.serialization import deserialize_message
    links = np.array([[1.0, 0.8, 1.2], [1.1, 0.7, 0.9], [0.9, 1.3, 0.6]])
    wire = []
    for run_id, node, mat in (('run-a', '/dyn1', Material()), ('run-b', '/dyn2', Material()),
                              ('run-a', '/dyn1', Material(gravity=9.81))):
        wire += cv.candidates_to_cdr(run_id, [4, 5, 6], links, mat, 'p', node, True)
    assert len({len(w) for w in wire}) == 1
    for data in wire + wire[::-1]:
        ours, msg = cv.from_wire(data, dm.DesignCandidate), deserialize_message(
            data, dm.DesignCandidate)
        for name in msg.get_fields_and_field_types():
            if name != 'header':
                assert np.array_equal(getattr(ours, name), getattr(msg, name)), name


def test_bytes_that_are_not_the_message_raise_naming_the_field():
    from dimopt_ros.cdr import CdrError
    path = _path()
    ev = evaluate(path, [1.0, 1.0, 0.9])
    cand = cv.candidate_to_msg('r', 1, ev.links[0], Material())
    wire = cv.profile_to_cdr(cv.profile_data(ev, 0, cand, 'p', '/dyn', 1.0))
    with pytest.raises(CdrError, match=r'TorqueProfile\.velocities: message ends'):
        cv.from_wire(wire[:1200], dm.TorqueProfile)
    huge = bytearray(wire)
    offset = wire.index((21).to_bytes(4, 'little'))       # the times count
    huge[offset:offset + 4] = (10 ** 9).to_bytes(4, 'little')
    with pytest.raises(CdrError, match=r'TorqueProfile\.times: message ends'):
        cv.from_wire(bytes(huge), dm.TorqueProfile)
    with pytest.raises(CdrError, match='DesignCandidate'):
        cv.from_wire(b'\0\0\0\0garbage', dm.DesignCandidate)       # big endian: rclpy's
    with pytest.raises(CdrError, match='DesignCandidate'):
        cv.from_wire(b'', dm.DesignCandidate)


def _stream(run_id='r', candidate=1, stamp=50.0):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    path = _path()
    ev = evaluate(path, [1.0, 1.0, 0.9], Material(gravity=9.81))
    msg = cv.profile_to_msg(ev, 0, cv.candidate_to_msg(run_id, candidate, ev.links[0],
                                                       Material()), 'p', '/dyn', 1.0)
    cdr = cv.joint_state_cdr(msg, stamp)
    return ev, cdr, [deserialize_message(b, JointState) for b in cdr]


def test_joint_states_carry_the_torques_in_effort():
    ev, _, states = _stream()
    assert len(states) == 21 and list(states[0].name) == ['joint1', 'joint2', 'joint3']
    np.testing.assert_array_equal([s.effort for s in states], ev.tau[0])
    np.testing.assert_array_equal([s.position for s in states], ev.q[0])
    np.testing.assert_array_equal([s.velocity for s in states], ev.qd[0])
    for s, t in zip(states, ev.times):
        assert s.header.stamp == cv.time_to_msg(50.0 + t)
    assert cv.time_from_msg(states[-1].header.stamp) == pytest.approx(51.0)


@pytest.mark.parametrize('run_id', ['r', 'run-7', 'a-run-id-of-odd-length', 'é'])
def test_joint_state_bytes_are_what_rclpy_serialises(run_id):
    """The stream is serialised by our own code; rclpy's serialisation of the decoded
    message must give the same bytes, for frame ids of every alignment, but for the
    padding (rclpy leaves it uninitialised; ours is zero)."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    _, cdr, states = _stream(run_id, 12345, 1.7)
    for b, js in zip(cdr, states):
        theirs = serialize_message(js)
        assert len(theirs) == len(b)
        assert deserialize_message(theirs, JointState) == js
        differ = [i for i, (x, y) in enumerate(zip(b, theirs)) if x != y]
        assert all(b[i] == 0 for i in differ)          # only padding may differ
        assert js.header.frame_id == f'{run_id}/12345'


def test_frame_id_is_read_from_the_cdr_bytes():
    _, cdr, _ = _stream('run-7', 3)
    for b in cdr[:3]:
        assert cv.header_frame_id(b) == 'run-7/3'
    assert cv.header_frame_id(b'') == ''


def test_the_run_of_a_result_is_read_from_its_bytes_alone():
    """The optimiser reads only the run id of its own result coming back (rclpy reads
    the whole history); a status has the same first fields."""
    from rclpy.serialization import serialize_message
    from dimopt_ros.cdr import CdrError
    result = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)).solve()
    data = serialize_message(cv.result_to_msg('run-é7', result, 'ok', {'/a': 3}, '{}', 1.0,
                                              2.0, 'x.mcap', result.history))
    assert cv.run_tag_from_cdr(data) == cv.RunTag('run-é7')
    status = serialize_message(cv.status_to_msg('s-1', 'running', 2, 9, None, 1.0))
    assert cv.run_tag_from_cdr(status, 'OptimizationStatus').run_id == 's-1'
    with pytest.raises(CdrError, match='OptimizationResult.run_id'):
        cv.run_tag_from_cdr(data[:20])


def test_result_round_trip():
    result = Case(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0)).solve()
    msg = cv.result_to_msg('r1', result, 'ok', {'/a': 3, '/b': 4}, '{}', 1.0, 2.0,
                           'x.mcap', result.history)
    out = cv.result_from_msg(msg)
    assert out['links'] == list(result.links) and out['objective'] == result.objective
    assert out['evaluations_per_node'] == {'/a': 3, '/b': 4}
    assert len(out['history']) == len(result.history)
    assert out['history'][0]['links'] == list(result.history[0].links)


def test_run_request_overrides_only_what_it_sets():
    assert cv.run_request_overrides(dm.RunRequest(gravity=-1.0, margin=-1.0, seed=3)) == \
        {'seed': 3}
    over = cv.run_request_overrides(dm.RunRequest(method='dfp', elbow='down', gravity=0.0,
                                                  margin=0.05, a1=1.5, seed=0))
    assert over == {'method': 'dfp', 'elbow': 'down', 'gravity': 0.0, 'margin': 0.05,
                    'a1': 1.5, 'seed': 0}
