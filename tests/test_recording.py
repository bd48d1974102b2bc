"""Recorded runs through the graph: rosbag2 conventions, an independent reader (rosbags,
types from the file's schema text only) against what a probe heard live, replay, inspect,
runs, a killed recorder's recoverable file, and the committed example bags."""
from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml
from dimopt_msgs.msg import OptimizationStatus, TorqueProfile
from mcap.reader import make_reader
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from conftest import ROOT, WAIT, Client, executable, run_cli
from dimopt_ros.nodes.lane import Lane
from dimopt_ros.recording.files import create_exclusive
from dimopt_ros.recording.process import Recorders
from dimopt_ros.recording.qos import qos_yaml
from dimopt_ros.recording.reader import read_bag
from dimopt_ros.wire import topics as T
from dimopt_ros.wire.batches import read_profile_batch
from dimopt_ros.wire.profiles import profile_to_msg


def rosbags_read(path):
    """Every message of ``path`` decoded by rosbags with types registered from the schema
    text in the file only: ``{topic: [objects]}`` and the connections."""
    reader = McapReader(Path(path))
    reader.open()
    store = get_typestore(Stores.EMPTY)
    for c in reader.connections:
        store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
    out: dict = {}
    for c, _, raw in reader.messages(reader.connections):
        out.setdefault(c.topic, []).append(store.deserialize_cdr(raw, c.msgtype))
    connections = list(reader.connections)
    reader.close()
    return out, connections


def same(ros_msg, obj) -> bool:
    """Field-for-field equality of an rclpy message and a rosbags object."""
    for name in ros_msg.get_fields_and_field_types():
        a, b = getattr(ros_msg, name), getattr(obj, name)
        if hasattr(a, 'get_fields_and_field_types'):
            if not same(a, b):
                return False
        elif isinstance(a, (list, tuple)) and a and hasattr(a[0], 'get_fields_and_field_types'):
            if len(a) != len(b) or not all(same(x, y) for x, y in zip(a, b)):
                return False
        elif isinstance(a, (np.ndarray, list, tuple)) or isinstance(b, np.ndarray):
            if not np.array_equal(np.asarray(a), np.asarray(b)):
                return False
        elif a != b:
            return False
    return True


@pytest.fixture(scope='module')
def recorded(shared):
    """A run of the shared loop, recorded, with the answers and streams a probe heard."""
    node = shared.ros.node('listener')
    # kept by run id (a joint state's frame is '<run id>/<candidate id>'): the waits below
    # look at one run's share, not at every message heard so far
    profiles: dict = defaultdict(list)
    states: dict = defaultdict(list)

    def heard(data: bytes) -> None:
        """A ProfileBatch (a round of many designs; one design is answered on its own): the
        TorqueProfile of each design."""
        for p in read_profile_batch(data):
            profiles[p.run_id].append(profile_to_msg(p))
    subs = [node.create_subscription(T.PROFILES.type, T.PROFILES.name,
                                     lambda p: profiles[p.run_id].append(p), T.PROFILES.qos),
            node.create_subscription(T.PROFILE_BATCHES.type, T.PROFILE_BATCHES.name, heard,
                                     T.PROFILE_BATCHES.qos, raw=True),
            None]

    def streamed(batch: list) -> None:
        """Joint states (CDR bytes, taken by a thread of their own, many at a time: through
        the executor, one callback each, the 4 000 of a run took seconds of this process)."""
        for data in batch:
            j = deserialize_message(data, JointState)
            states[j.header.frame_id.split('/')[0]].append(j)
    lane = Lane(node, T.JOINT_STATES.type, T.JOINT_STATES.name, T.RECORD_QOS, streamed)
    subs[-1] = lane.sub
    shared.ros.spin_until(lambda: all(s.get_publisher_count() >= 2 for s in subs),
                          what='the dynamics nodes\' answers and streams')
    # matched on this side does not mean matched on the nodes' side yet: runs first,
    # until one's answers are all heard, from both nodes
    for k in range(10):
        warm = shared.optimize(run_id=f'rec-warm-{k}', settings=None)
        try:
            shared.ros.spin_until(lambda: len(profiles[f'rec-warm-{k}']) >= warm['evaluations'],
                                  timeout=5.0, what='a first run\'s answers')
        except AssertionError:
            continue
        if len({p.evaluator for p in profiles[f'rec-warm-{k}']}) >= 2:
            break
    else:
        raise AssertionError('no run of 10 was heard whole by the listener')
    out = shared.optimize(run_id='rec', settings=None)
    path = shared.finished(out['recording'])
    shared.ros.spin_until(lambda: len(profiles['rec']) >= out['evaluations'],
                          what='every answer heard live')
    rows = sum(len(p.torques) // 3 for p in profiles['rec'] if p.feasible)
    shared.ros.spin_until(lambda: len(states['rec']) >= rows,
                          what='every joint state heard live')
    lane.close()
    for sub in subs:        # the nodes stream joint states only while someone listens
        node.destroy_subscription(sub)
    return out, path, list(profiles['rec']), list(states['rec']), shared


def test_a_recording_reads_back_with_an_independent_reader(recorded):
    out, path, profiles, states, shared = recorded
    got, connections = rosbags_read(path)
    n = out['evaluations']
    assert len(got['/' + shared.ros.ns.strip('/') + '/dimopt/candidates']) == n
    topic = lambda s: f'{shared.ros.ns}/dimopt/{s}'          # noqa: E731
    assert len(got[topic('torque_profiles')]) == n
    assert len(got[topic('path')]) == 1 and len(got[topic('result')]) == 1
    assert len(got[topic('status')]) >= out['rounds']
    rec_p = {p.candidate_id: p for p in got[topic('torque_profiles')]}
    for p in profiles:                  # what DDS delivered is what the file holds
        assert same(p, rec_p[p.candidate_id])
    # the stream of every distinct design, built by the recorder: what the nodes streamed
    key = (lambda j: (j.header.frame_id, j.header.stamp.sec, j.header.stamp.nanosec))
    rec_j = {key(j): j for j in got[topic('joint_states')]}
    heard = {key(j): j for j in states}
    assert len(rec_j) == len(heard) > 0
    for k, j in heard.items():       # the torques as answered; the motion by the same IK
        r = rec_j[k]                 # (carried as complex numbers with a gradient: 1e-15)
        assert list(j.name) == list(r.name) and list(j.effort) == list(r.effort)
        np.testing.assert_allclose(j.position, r.position, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(j.velocity, r.velocity, rtol=1e-12, atol=1e-12)
    result = got[topic('result')][0]
    assert result.run_id == 'rec' and list(result.links) == out['links']
    assert result.header.frame_id == 'base_link' and result.header.stamp.sec > 0


def test_a_recording_follows_the_rosbag2_conventions(recorded):
    out, path, _, _, shared = recorded
    endpoints = {}
    for name in ('dimopt/torque_profiles', 'dimopt/path'):
        topic = f'{shared.ros.ns}/{name}'
        shared.ros.spin_until(lambda: shared.node.get_publishers_info_by_topic(topic),
                              what=f'the publisher of {topic}')
        endpoints[topic] = shared.node.get_publishers_info_by_topic(topic)
    with open(path, 'rb') as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert set(channel.metadata) >= {'offered_qos_profiles', 'topic_type_hash'}
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0][
                'reliability'] == 'reliable'
            assert schema.name.count('/') == 2 and '/msg/' in schema.name
        text = next(s for s in summary.schemas.values()
                    if s.name == 'dimopt_msgs/msg/TorqueProfile').data.decode()
        assert text.startswith('# The answer') and f'\n{"=" * 80}\nMSG: std_msgs/Header\n' \
            in text and text.count('MSG: builtin_interfaces/Time') == 1
        assert summary.chunk_indexes and all(c.compression == 'zstd'
                                             for c in summary.chunk_indexes)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        info = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        bag = info['rosbag2_bagfile_information']
        assert bag['version'] == 9 and bag['storage_identifier'] == 'mcap'
        assert bag['message_count'] == sum(summary.statistics.channel_message_counts.values())
        assert metadata['dimopt.run']['run_id'] == 'rec'
        assert json.loads(metadata['dimopt.run']['task'])[0]['source'] == 'dimopt/path'
        assert metadata['dimopt.outcome']['outcome'] == 'succeeded'
        last: dict = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.log_time > last.get(channel.id, -1)
            last[channel.id] = message.log_time
    for topic, infos in endpoints.items():   # the type hash DDS announces is the recorded one
        channel = next(c for c in summary.channels.values() if c.topic == topic)
        h = infos[0].topic_type_hash
        assert channel.metadata['topic_type_hash'] == f'RIHS0{h.version}_{h.value.hex()}'


def test_inspect_and_runs_summarise_and_rescore(recorded):
    out, path, profiles, _, _ = recorded
    s = json.loads(run_cli('inspect', path, '--json', '--objective', 'peak').stdout)
    assert s['run_id'] == 'rec' and s['outcome'] == 'succeeded'
    assert s['links'] == out['links'] and s['evaluations'] == out['evaluations']
    assert s['task'][0]['goal'] == [1.5, 1.0, 1.0]
    best_peak = min(float(np.max(np.abs(p.torques))) for p in profiles if p.feasible)
    assert s['rescored']['best']['value'] == pytest.approx(best_peak, rel=1e-12)
    energy = json.loads(run_cli('inspect', path, '--json', '--objective', 'energy').stdout)
    assert energy['rescored']['designs'] == sum(p.feasible for p in profiles)
    runs = json.loads(run_cli('runs', os.path.dirname(path), '--json').stdout)
    mine = next(r for r in runs if r['run_id'] == 'rec')
    assert mine['outcome'] == 'succeeded' and mine['task_text'].startswith('(1.5,0,1)')


def test_replay_republishes_field_for_field_in_order(recorded, ros, procs):
    out, path, profiles, _, shared = recorded
    node = ros.node('replay_probe')
    got = []
    node.create_subscription(TorqueProfile, '/replayed', got.append, T.PROFILES.qos)
    topic = f'{shared.ros.ns}/dimopt/torque_profiles'
    proc = subprocess.Popen([executable('replay'), path, '--rate', '4', '--topics', topic,
                             '--wait-for-subscribers', '--ros-args', '-r',
                             f'{topic}:=/replayed'], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    try:
        ros.spin_until(lambda: len(got) >= len(profiles), what='the replay')
    finally:
        proc.wait(timeout=WAIT)
    assert proc.returncode == 0
    assert sorted(p.candidate_id for p in got) == sorted(p.candidate_id for p in profiles)
    by_id = {p.candidate_id: p for p in profiles}
    assert all(p == by_id[p.candidate_id] for p in got)


def _status_bag(path: str, gaps) -> None:
    """A recording of status messages ``gaps`` seconds apart."""
    os.close(create_exclusive(path))
    rec = Recorders().open(path, {'run_id': 'timed'})
    t = time.time_ns()
    qos = qos_yaml(T.STATUS.qos)
    for i, gap in enumerate([0.0] + list(gaps)):
        t += int(gap * 1e9)
        rec.record('/dimopt/status', 'dimopt_msgs/msg/OptimizationStatus', qos,
                   serialize_message(OptimizationStatus(run_id='timed', iteration=i)), t)
    rec.close({'outcome': 'succeeded'}, lambda e: None)


def test_replay_keeps_the_timing_the_offset_and_loops(tmp_path, ros):
    path = str(tmp_path / 'timed.mcap')
    gaps = [0.20, 0.35, 0.20, 0.50, 0.25]
    _status_bag(path, gaps)
    node = rclpy_node = ros.node('timing_probe')
    arrivals = []
    node.create_subscription(OptimizationStatus, '/dimopt/status',
                             lambda m: arrivals.append((time.monotonic(), m.iteration)),
                             T.STATUS.qos)
    proc = subprocess.Popen([executable('replay'), path, '--wait-for-subscribers'])
    try:
        ros.spin_until(lambda: len(arrivals) == len(gaps) + 1, what='the timed replay')
    finally:
        proc.wait(timeout=WAIT)
    assert [i for _, i in arrivals] == list(range(len(gaps) + 1))
    # on schedule: each arrival at its recorded time after the start, give or take what a
    # busy machine (the other test workers) delays a message by, and no drift: a message
    # late by more than 0.15 s does not make the next ones late (two of six were, once,
    # in a fresh clone's run: the first by 0.31 s, the last by 0.17 s)
    t = np.array([a for a, _ in arrivals])
    due = np.concatenate([[0.0], np.cumsum(gaps)])
    late = (t - due) - np.min(t - due)
    assert np.sum(late > 0.15) <= 2 and np.median(late) < 0.1, (t - t[0], due)
    arrivals.clear()
    proc = subprocess.Popen([executable('replay'), path, '--loop', '--rate', '8',
                             '--start-offset', '0.5', '--wait-for-subscribers'])
    try:
        ros.spin_until(lambda: len(arrivals) >= 8, what='a looped replay from an offset')
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=WAIT)
    assert [i for _, i in arrivals][:8] == [2, 3, 4, 5, 2, 3, 4, 5]     # from 0.55 s on
    assert rclpy_node is node


@pytest.mark.parametrize('args, needle', [
    (['--rate', 'nan'], '--rate=nan'), (['--start-offset', 'nan'], '--start-offset=nan'),
    (['--start-offset', '-1'], '--start-offset=-1'), (['--topics', '/nowhere'], 'topics')])
def test_replay_refuses_bad_arguments_with_one_line(tmp_path, args, needle):
    path = str(tmp_path / 'r.mcap')
    _status_bag(path, [0.1])
    res = subprocess.run([executable('replay'), path, *args], capture_output=True, text=True,
                         timeout=WAIT)
    assert res.returncode == 2 and 'Traceback' not in res.stderr, res.stderr
    assert res.stderr.strip().splitlines()[-1].startswith('replay: error:') and \
        needle in res.stderr


@pytest.mark.parametrize('cut', [0, 7, 100, 0.5, -1])
def test_corrupt_or_truncated_files_give_one_line_and_exit_2(tmp_path, cut):
    src = sorted(glob.glob(os.path.join(ROOT, 'bags', '**', '*.mcap'), recursive=True))[0]
    data = open(src, 'rb').read()
    if cut == -1:
        data = data[:200] + bytes(b ^ 0x5A for b in data[200:400]) + data[400:]
    else:
        data = data[:int(len(data) * cut) if isinstance(cut, float) else cut]
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(data)
    res = run_cli('inspect', bad, check=False)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert 'Traceback' not in res.stderr and str(bad) in res.stderr
    rep = subprocess.run([executable('replay'), str(bad)], capture_output=True, text=True,
                         timeout=WAIT)
    assert rep.returncode == 2 and 'Traceback' not in rep.stderr, rep.stderr


def test_sigkill_of_the_recorder_leaves_recoverable_chunks(procs, ros, tmp_path):
    procs.loop(samples=4001, method='dfp')
    client = Client(ros)
    client.send(run_id='killed')
    path = str(procs.tmp / 'bags' / 'killed.mcap')
    client.ros.spin_until(lambda: os.path.exists(path) and os.path.getsize(path) > 0 and
                          len(open(path, 'rb').read(2_000_000).rstrip(b'\0')) > 600_000,
                          what='chunks of the run on disk')
    opt = procs.procs['optimizer_node'].pid
    children = [int(c) for task in glob.glob(f'/proc/{opt}/task/*/children')
                for c in open(task).read().split()]
    procs.expected_dead.add('optimizer_node')
    for pid in children:                # the recorder process (and the node with it)
        os.kill(pid, signal.SIGKILL)
    os.kill(opt, signal.SIGKILL)
    res = run_cli('inspect', path, check=False)
    assert res.returncode == 2 and 'dimopt recover' in res.stderr
    out = tmp_path / 'recovered.mcap'
    res = run_cli('recover', path, out)
    assert 'recovered' in res.stdout
    bag = read_bag(str(out))
    assert bag.ending('candidates') and bag.run_metadata()['run_id'] == 'killed'
    assert sum(len(v) for v in rosbags_read(str(out))[0].values()) == len(bag.messages)


def test_the_committed_example_bags_read_back():
    files = sorted(glob.glob(os.path.join(ROOT, 'bags', '**', '*.mcap'), recursive=True))
    assert len(files) >= 2
    gravities = set()
    for path in files:
        bag = read_bag(path)
        got, _ = rosbags_read(path)
        assert sum(len(v) for v in got.values()) == len(bag.messages) > 0
        meta = bag.run_metadata()
        assert meta['outcome'] == 'succeeded'
        gravities.add(meta['settings']['material']['gravity'])
    assert {0.0, 9.81} <= gravities
