"""The wire: our CDR codec of candidates, profiles, paths and joint states against rclpy's
serialisation both ways, every message family round-tripped, and property-based fuzz of
every decoder (no input, however malformed, raises anything but a DimoptError)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from dimopt_msgs.msg import CandidateBatch, DesignCandidate, ProfileBatch, TorqueProfile
from sensor_msgs.msg import JointState

from dimopt_ros.core.errors import DimoptError, InvalidParameterError
from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.core.score import evaluate_rows
from dimopt_ros.nodes.optimizer_io import exact
from dimopt_ros.wire.batches import (MAX_DESIGNS, Answers, batch_cdr, check_batch_ids,
                                     profile_batch_cdr, read_batch, read_profile_batch,
                                     refused_batch_cdr)
from dimopt_ros.wire.candidates import (CandidateData, Want, candidate_cdr, candidate_from_msg,
                                        candidate_to_msg, candidate_values, check_ids,
                                        read_candidate)
from dimopt_ros.wire.cdr import CdrError
from dimopt_ros.wire.joint_states import joint_state_rows, row_stamps
from dimopt_ros.wire.names import is_safe_id, safe_id
from dimopt_ros.wire.paths import (path_digest, path_from_msg, path_from_nav, path_to_msg,
                                   path_to_nav, read_path)
from dimopt_ros.wire.profiles import (answer, check_profile, profile_cdr, profile_from_msg,
                                      read_profile)

PATH = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=11))
MATERIAL = Material(gravity=9.81, payload_mass=0.5, payload_inertia=(0.01, 0.02, 0.03))
FUZZ = settings(max_examples=300, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


def _candidate(run_id='run-1', want=Want('energy', True, True, True)) -> CandidateData:
    return CandidateData(run_id, 7, 'path-1', 'abcdef0123456789', '/dyn', np.array([1, 1, .9]),
                         MATERIAL.mass_per_length, MATERIAL.radius, MATERIAL.gravity,
                         MATERIAL.elbow, MATERIAL.payload_mass,
                         np.array(MATERIAL.payload_inertia), want, 1_700_000_000_123_456_789)


def test_candidate_bytes_are_what_rclpy_reads_and_writes():
    c = _candidate()
    data = candidate_cdr(c.run_id, c.candidate_id, c.link_lengths, MATERIAL, c.path_id,
                         c.path_digest, c.evaluator, c.want, c.stamp_ns)
    msg = deserialize_message(data, DesignCandidate)
    assert candidate_from_msg(msg)._replace(link_lengths=None, payload_inertia=None) == \
        c._replace(link_lengths=None, payload_inertia=None)
    back = read_candidate(serialize_message(candidate_to_msg(c)))
    np.testing.assert_array_equal(back.link_lengths, c.link_lengths)
    assert back.want == c.want and back.stamp_ns == c.stamp_ns
    links, material = candidate_values(back)
    assert material == MATERIAL and list(links) == [1, 1, .9]


def test_profile_bytes_are_what_rclpy_reads_and_writes():
    ev = evaluate(PATH, [1, 1, .9], MATERIAL, gradient=True)
    c = _candidate()
    p = answer(c, '/dyn', PATH.samples, ev.tau[0], 12.5, [1.0, 2.0, 3.0], [4, 5, 6], True, '',
               ev.times, ev.q[0], ev.qd[0], ev.qdd[0], ev.dtau[0], 42)
    data = profile_cdr(p)
    msg = deserialize_message(data, TorqueProfile)
    np.testing.assert_array_equal(np.asarray(msg.torques), ev.tau[0].ravel())
    np.testing.assert_array_equal(np.asarray(msg.torque_jacobian), ev.dtau[0].ravel())
    assert list(msg.gradient) == [1, 2, 3] and msg.objective == 12.5
    back = read_profile(serialize_message(msg))
    for name in ('times', 'positions', 'velocities', 'accelerations', 'torques',
                 'torque_jacobian', 'gradient', 'peak_torque'):
        np.testing.assert_array_equal(getattr(back, name), getattr(p, name), err_msg=name)
    assert profile_from_msg(msg)._replace(raw=b'') .run_id == p.run_id
    check_profile(back, PATH.samples, c.want)


def test_a_lean_answer_holds_only_what_was_asked():
    ev = evaluate(PATH, [1, 1, .9], MATERIAL)
    p = answer(_candidate(want=Want('effort')), '/dyn', PATH.samples, ev.tau[0], 1.0, None,
               np.abs(ev.tau[0]).max(0), True, '', ev.times, ev.q[0], ev.qd[0], ev.qdd[0])
    assert p.torques.size == 3 * PATH.samples
    assert not (p.times.size or p.positions.size or p.velocities.size or p.gradient.size or
                p.torque_jacobian.size)
    assert len(profile_cdr(p)) < 8 * 3 * PATH.samples + 200


@pytest.mark.parametrize('field, value, needle', [
    ('torques', np.zeros(5), 'torques=5: must hold 3 values per row'),
    ('torques', np.full(36, math.nan), 'torques=\'non-finite\''),
    ('gradient', np.zeros(2), 'gradient=2: must hold 3 values'),
    ('objective', math.inf, 'objective=inf')])
def test_malformed_answers_are_refused_naming_the_field(field, value, needle):
    ev = evaluate(PATH, [1, 1, .9], MATERIAL)
    p = answer(_candidate(want=Want('effort', True)), '/dyn', PATH.samples, ev.tau[0], 1.0,
               [1, 2, 3], [1, 1, 1], True)
    with pytest.raises(InvalidParameterError, match=needle.replace('[', r'\[')):
        check_profile(p._replace(**{field: value}), PATH.samples, Want('effort', True))


def test_path_bytes_round_trip_with_knots_and_spec():
    msg = path_to_msg(PATH, 'p-1', 'base_link', 12.25)
    data = serialize_message(msg)
    ours = read_path(data)
    assert ours.path_id == 'p-1' and ours.header.frame_id == 'base_link'
    back = path_from_msg(ours)
    assert back.spec == PATH.spec
    for name in ('times', 'positions', 'velocities', 'accelerations'):
        np.testing.assert_array_equal(getattr(back, name), getattr(PATH, name))
    assert path_digest(back) == path_digest(PATH)
    other = path_from_msg(msg)
    other_moved = path_to_msg(make_path(PathSpec((1.5, 0, 1), (1.5, 1.1, 1), duration=1.0,
                                                 samples=11)), 'p-1')
    assert path_digest(path_from_msg(other_moved)) != path_digest(other)


def test_a_path_whose_arrays_do_not_match_its_spec_keeps_no_spec():
    msg = path_to_msg(PATH, 'p-2')
    msg.positions = np.asarray(msg.positions) + 1e-3
    assert path_from_msg(msg).spec is None


def test_a_nav_path_of_our_own_profile_gets_exact_rates_and_its_knot():
    fine = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=1001))
    back = path_from_nav(path_to_nav(fine))
    assert back.samples == fine.samples
    np.testing.assert_allclose(back.times, fine.times, atol=1e-9)
    np.testing.assert_allclose(back.velocities, fine.velocities, atol=1e-8)
    np.testing.assert_allclose(back.accelerations, fine.accelerations, atol=1e-6)


def test_joint_state_rows_are_what_rclpy_serialises():
    ev = evaluate(PATH, [1, 1, .9], MATERIAL)
    stamps = row_stamps(1_700_000_000_999_000_000, PATH.times)
    rows = joint_state_rows('run-1/7', stamps, ev.q[0], ev.qd[0], ev.tau[0])
    assert len(rows) == PATH.samples
    for k in (0, 5, 6, len(rows) - 1):
        msg = deserialize_message(rows[k], JointState)
        assert msg.header.frame_id == 'run-1/7'
        assert list(msg.name) == ['joint1', 'joint2', 'joint3']
        assert msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec == stamps[k]
        np.testing.assert_array_equal(msg.effort, ev.tau[0, k])


@pytest.mark.parametrize('text, ok', [
    ('run-1', True), ('a.b_c-9', True), ('x' * 64, True), ('x' * 65, False), ('', False),
    ('..', False), ('.', False), ('../../x', False), ('/abs', False), ('a/b', False),
    ('-rf', False), ('a\nb', False), ('a\x00b', False), ('é', False), (3, False)])
def test_identifiers_are_one_safe_name_component(text, ok):
    assert is_safe_id(text) is ok
    if not ok:
        with pytest.raises(InvalidParameterError, match='run_id='):
            safe_id('run_id', text)


def test_candidate_ids_are_checked():
    with pytest.raises(InvalidParameterError, match='run_id'):
        check_ids(_candidate(run_id='../../escape'))
    check_ids(_candidate(run_id='run-1#ping'))


@FUZZ
@given(st.binary(max_size=600))
def test_any_bytes_decode_or_raise_a_cdr_error(data):
    for read in (read_candidate, read_profile, read_path, read_batch, read_profile_batch):
        try:
            read(b'\x00\x01\x00\x00' + data)
        except CdrError:
            pass


@FUZZ
@given(st.integers(0, 400), st.integers(0, 255))
def test_a_corrupted_candidate_or_profile_decodes_or_raises_a_dimopt_error(at, byte):
    """Flipping any byte of a valid message: read and validate it as the nodes do."""
    c = _candidate()
    data = bytearray(candidate_cdr(c.run_id, 1, c.link_lengths, MATERIAL, c.path_id,
                                   evaluator=c.evaluator))
    data[at % len(data)] = byte
    try:
        got = read_candidate(bytes(data))
        check_ids(got)
        candidate_values(got)
    except DimoptError:
        pass
    ev = evaluate(PATH, [1, 1, .9], MATERIAL)
    p = bytearray(profile_cdr(answer(c, '/dyn', PATH.samples, ev.tau[0], 1.0, None, [1, 1, 1],
                                     True)))
    p[(at * 7) % len(p)] = byte
    try:
        check_profile(read_profile(bytes(p)), PATH.samples, Want())
    except DimoptError:
        pass


BATCH = np.array([[1.0, 1.0, 0.9], [0.5, 0.2, 0.2], [1.1, 0.9, 0.8]])    # the 2nd: too short


def _batch_answer(want: Want) -> tuple:
    """A CandidateBatch of BATCH and its ProfileBatch (as a dynamics node answers it)."""
    data = batch_cdr('run-1', [5, 6, 9], BATCH, MATERIAL, 'path-1', 'abc', '/dyn', want,
                     1_700_000_000_123_456_789)
    b = read_batch(data)
    links, material = b.values()
    ev, sc = evaluate_rows(PATH, links, material, want.objective, want.gradient,
                           want.jacobians)
    out = profile_batch_cdr(b.head, b.ids, links, '/dyn', PATH.samples, Answers(
        sc.feasible, sc.reasons, sc.value, sc.peak, sc.gradient, ev.tau, ev.q, ev.qd, ev.qdd,
        ev.dtau), PATH.times, 42)
    return data, b, ev, sc, out


@pytest.mark.parametrize('want', [Want('effort', True, True, True), Want('energy'),
                                  Want('peak', True)])
def test_a_batch_is_its_designs_single_messages(want):
    """A CandidateBatch reads back as one DesignCandidate per design, and its ProfileBatch
    as the TorqueProfile each would have been answered with, byte for byte; rclpy reads and
    writes both as we do."""
    data, b, ev, sc, out = _batch_answer(want)
    assert sc.feasible[0] and not sc.feasible[1]        # both kinds of answer
    for i, c in enumerate(b.candidates()):
        single = read_candidate(candidate_cdr('run-1', [5, 6, 9][i], BATCH[i], MATERIAL,
                                              'path-1', 'abc', '/dyn', want,
                                              1_700_000_000_123_456_789))
        assert c._replace(link_lengths=0, payload_inertia=0) == \
            single._replace(link_lengths=0, payload_inertia=0)
        np.testing.assert_array_equal(c.link_lengths, single.link_lengths)
    got = read_profile_batch(out)
    for i, c in enumerate(b.candidates()):
        one = answer(c, '/dyn', PATH.samples, ev.tau[i], sc.value[i],
                     None if sc.gradient is None else sc.gradient[i], sc.peak[i],
                     bool(sc.feasible[i]), sc.reasons[i], PATH.times, ev.q[i], ev.qd[i],
                     ev.qdd[i], None if ev.dtau is None else ev.dtau[i], 42)
        assert profile_cdr(got[i]) == profile_cdr(one)
    assert got[1].reason and not got[1].torques.size
    again = read_batch(exact(deserialize_message(data, CandidateBatch)))
    assert again.head._replace(link_lengths=0, payload_inertia=0) == \
        b.head._replace(link_lengths=0, payload_inertia=0)
    assert [profile_cdr(p) for p in read_profile_batch(
        exact(deserialize_message(out, ProfileBatch)))] == [profile_cdr(p) for p in got]


def test_a_refused_batch_answers_every_design_with_the_reason():
    b = read_batch(batch_cdr('run-1#ping', [0, 1], BATCH[:2], MATERIAL, 'p'))
    got = read_profile_batch(refused_batch_cdr(b.head, b.ids, b.links, '/dyn', 'ping'))
    assert [(p.candidate_id, p.feasible, p.reason) for p in got] == \
        [(0, False, 'ping'), (1, False, 'ping')]


@pytest.mark.parametrize('ids, links, needle', [
    ([], np.zeros((0, 3)), 'designs'), ([1, 2], BATCH[:1], 'link_lengths'),
    (list(range(MAX_DESIGNS + 1)), np.ones((MAX_DESIGNS + 1, 3)), 'designs')])
def test_a_malformed_batch_is_refused_naming_the_field(ids, links, needle):
    w = batch_cdr('r', ids, np.asarray(links).reshape(-1), MATERIAL, 'p')
    with pytest.raises(CdrError, match=needle):
        read_batch(w)


def test_a_batch_with_a_bad_design_or_repeated_ids_is_refused_naming_it():
    b = read_batch(batch_cdr('r', [1, 2, 3], [[1, 1, 1], [1, -1, 1], [1, 1, 1]], MATERIAL, 'p'))
    with pytest.raises(InvalidParameterError, match=r'link_lengths\[4\]'):
        b.values()
    with pytest.raises(InvalidParameterError, match='candidate_ids'):
        check_batch_ids(read_batch(batch_cdr('r', [1, 1], BATCH[:2], MATERIAL, 'p')))


@pytest.mark.parametrize('field', ['objective', 'peak_torque', 'torques', 'reasons'])
def test_a_profile_batch_of_sizes_that_do_not_fit_is_refused(field):
    _, b, ev, sc, out = _batch_answer(Want())
    msg = deserialize_message(out, ProfileBatch)
    setattr(msg, field, list(getattr(msg, field))[:-1])
    with pytest.raises(CdrError, match=field if field != 'reasons' else 'reasons'):
        read_profile_batch(exact(msg))


@FUZZ
@given(st.integers(0, 4000), st.integers(0, 255))
def test_a_corrupted_batch_decodes_or_raises_a_dimopt_error(at, byte):
    """Flipping any byte of a valid batch or its answer: read and check as the nodes do."""
    data, _, _, _, out = _batch_answer(Want('effort', True))
    d = bytearray(data)
    d[at % len(d)] = byte
    try:
        b = read_batch(bytes(d))
        check_batch_ids(b)
        b.values()
        check_ids(b.head)
    except DimoptError:
        pass
    o = bytearray(out)
    o[(at * 7) % len(o)] = byte
    try:
        for p in read_profile_batch(bytes(o)):
            check_profile(p, PATH.samples, Want('effort', True))
    except DimoptError:
        pass
