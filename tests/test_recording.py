"""Recorded runs: rosbag2 conventions, an independent reader (rosbags, types from the
file's schema text only), SIGTERM / SIGKILL mid-run, replay, inspect and recover."""
from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import time
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
import zstandard
from dimopt_msgs.msg import DesignCandidate, OptimizationStatus, TorqueProfile
from sensor_msgs.msg import JointState
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from rosbags.rosbag2.storage_mcap import McapReader
from rclpy.serialization import deserialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from conftest import ROOT, WAIT, Loop, executable, run_cli, start_path
from dimopt_ros.conversions import candidate_to_msg, header_frame_id
from dimopt_ros.core.evaluate import Material
from dimopt_ros.interfaces import (RECORD_QOS, STREAM_QOS, TOPIC_CANDIDATES,
                                   TOPIC_JOINT_STATES, TOPIC_PROFILES, TOPIC_STATUS,
                                   WORK_QOS)
from dimopt_ros.recording.errors import RecordingError
from dimopt_ros.recording.reader import read_bag
from dimopt_ros.recording.writer import RunRecorder


def rosbags_read(path):
    """Every message of ``path`` decoded by rosbags with types registered from the schema
    text in the file only: [(topic, msgtype, log_time, object)]."""
    reader = McapReader(Path(path))
    reader.open()
    store = get_typestore(Stores.EMPTY)
    for c in reader.connections:
        store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
    out = [(c.topic, c.msgtype, t, store.deserialize_cdr(raw, c.msgtype))
           for c, t, raw in reader.messages(reader.connections)]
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


@pytest.fixture
def recorded(procs, ros, tmp_path):
    """A run recorded through the graph, with what a probe received live."""
    start_path(procs, samples=41)
    procs.start('dynamics_node', 'dyn')
    procs.start('optimizer_node', 'optimizer_node', method='slsqp', gravity=9.81)
    loop = Loop(ros)
    live = {'candidates': [], 'profiles': [], 'status': [], 'joint_states': []}
    subs = [loop.node.create_subscription(DesignCandidate, TOPIC_CANDIDATES,
                                          live['candidates'].append, WORK_QOS),
            loop.node.create_subscription(TorqueProfile, TOPIC_PROFILES,
                                          live['profiles'].append, WORK_QOS),
            loop.node.create_subscription(JointState, TOPIC_JOINT_STATES,   # PlotJuggler
                                          live['joint_states'].append, RECORD_QOS)]
    ros.spin_until(lambda: all(s.get_publisher_count() > 0 for s in subs),
                   what='the probe to hear optimizer_node and dyn')
    # both ends matched: dyn answers the probe's own warm-up candidate
    warm = loop.node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)
    ros.resend_until(lambda: warm.publish(candidate_to_msg('warmup', 0, [1.0, 1.0, 1.0],
                                                           Material())),
                     lambda: any(p.run_id == 'warmup' for p in live['profiles']), 'warm-up')
    for k in live:
        live[k].clear()
    loop.start('rec')
    out = loop.result('rec')
    assert out['success'], out['message']
    assert loop.recording('rec') == out['recording']
    ros.spin_until(lambda: len([p for p in live['profiles'] if p.run_id == 'rec'])
                   >= out['evaluations'],
                   what=lambda: f'profiles: {len(live["profiles"])} of '
                                f'{out["evaluations"]}, {len(live["candidates"])} candidates')
    samples = sum(len(p.times) for p in live['profiles'] if p.run_id == 'rec' and p.feasible)
    ros.spin_until(lambda: len([j for j in live['joint_states']
                                if j.header.frame_id.startswith('rec/')]) >= samples,
                   what=lambda: f'{samples} joint states, got {len(live["joint_states"])}')
    for k in live:
        live[k][:] = [m for m in live[k] if m.header.frame_id.startswith('rec/')] \
            if k == 'joint_states' else [m for m in live[k] if m.run_id == 'rec']
    return out, live, loop, ros


def test_recording_reads_back_with_an_independent_reader(recorded):
    out, live, loop, _ = recorded
    path = out['recording']
    assert os.path.exists(path)
    messages, connections = rosbags_read(path)
    by_topic = {}
    for topic, _, _, obj in messages:
        by_topic.setdefault(topic, []).append(obj)
    n = out['evaluations']
    assert len(by_topic['/dimopt/candidates']) == n
    assert len(by_topic['/dimopt/torque_profiles']) == n
    assert len(by_topic['/dimopt/path']) == 1 and len(by_topic['/dimopt/result']) == 1
    assert len(by_topic['/dimopt/status']) >= n
    feasible = [p for p in by_topic['/dimopt/torque_profiles'] if p.feasible]
    assert len(by_topic['/dimopt/joint_states']) == sum(len(p.times) for p in feasible)
    # the recorder builds the stream from the profiles: what the dynamics node streamed
    key = (lambda j: (j.header.frame_id, j.header.stamp.sec, j.header.stamp.nanosec))
    rec_j = {key(j): j for j in by_topic['/dimopt/joint_states']}
    assert len(rec_j) == len(live['joint_states']) > 0
    for j in live['joint_states']:
        assert same(j, rec_j[key(j)])
    rec_c = {c.candidate_id: c for c in by_topic['/dimopt/candidates']}
    assert len(live['candidates']) >= n - 1    # the probe may miss the very first one
    for c in live['candidates']:
        assert same(c, rec_c[c.candidate_id])
    rec_p = {p.candidate_id: p for p in by_topic['/dimopt/torque_profiles']}
    for p in live['profiles']:
        assert same(p, rec_p[p.candidate_id])
    live_results = [r for r in loop.results if r.run_id == 'rec']
    assert same(live_results[0], by_topic['/dimopt/result'][0])
    assert list(by_topic['/dimopt/result'][0].links) == out['links']
    assert {c.topic for c in connections} >= {'/dimopt/path', '/dimopt/candidates'}


def test_recording_follows_the_rosbag2_conventions(recorded):
    out, _, loop, ros = recorded
    endpoints = {}
    for topic in ('/dimopt/torque_profiles', '/dimopt/path'):   # as DDS announces them
        ros.spin_until(lambda: loop.node.get_publishers_info_by_topic(topic),
                       what=f'the publisher of {topic}')
        endpoints[topic] = loop.node.get_publishers_info_by_topic(topic)
    with open(out['recording'], 'rb') as f:
        reader = make_reader(f, validate_crcs=True)     # mcap's own CRC-32 (zlib's)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
        schemas = summary.schemas
        for channel in summary.channels.values():
            schema = schemas[channel.schema_id]
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert set(channel.metadata) >= {'offered_qos_profiles', 'topic_type_hash'}
            assert yaml.safe_load(channel.metadata['offered_qos_profiles'])[0]['reliability'] \
                == 'reliable'
            assert schema.name.count('/') == 2 and '/msg/' in schema.name
        text = next(s for s in schemas.values()
                    if s.name == 'dimopt_msgs/msg/TorqueProfile').data.decode()
        assert text.startswith('# The joint motion')
        assert f'\n{"=" * 80}\nMSG: std_msgs/Header\n' in text
        assert text.count('MSG: builtin_interfaces/Time') == 1
        assert summary.chunk_indexes and all(c.compression == 'zstd'
                                             for c in summary.chunk_indexes)
        f.seek(0)
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
        assert chunks and all(c.uncompressed_crc == zlib.crc32(zstandard.decompress(
            c.data, max_output_size=c.uncompressed_size)) for c in chunks)     # our CRC-32

        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        info = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
        bag = info['rosbag2_bagfile_information']
        assert bag['version'] == 9 and bag['storage_identifier'] == 'mcap'
        assert bag['message_count'] == sum(summary.statistics.channel_message_counts.values())
        assert metadata['dimopt.run']['run_id'] == 'rec'
        assert json.loads(metadata['dimopt.run']['settings'])['method'] == 'slsqp'
        assert metadata['dimopt.outcome']['outcome'] == 'succeeded'
        last = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            assert message.log_time > last.get(channel.id, -1)
            last[channel.id] = message.log_time
    for topic, infos in endpoints.items():   # the type hash DDS announces is the recorded one
        channel = next(c for c in summary.channels.values() if c.topic == topic)
        h = infos[0].topic_type_hash
        assert channel.metadata['topic_type_hash'] == f'RIHS0{h.version}_{h.value.hex()}'


def _kill_mid_run(procs, ros, sig, recorder_too: bool = False):
    """Kill the optimiser with ``sig`` mid-run (after its recorder process, with
    SIGKILL, if ``recorder_too``); the recording's path and the evaluations seen. The
    recorder process takes a run's frames every half second while it runs, or once a
    quarter of its ring has come: for ``recorder_too``, profiles of 500 kB (N = 2001)
    are that much every 8 evaluations, well before the run's end, however fast the
    machine."""
    start_path(procs, samples=2001 if recorder_too else 101)
    procs.start('dynamics_node', 'dyn')
    victim = procs.start('optimizer_node', 'optimizer_node', method='dfp')
    loop = Loop(ros)
    loop.start('killed')
    ros.spin_until(lambda: loop.evaluations('killed') >= 60, what='60 evaluations')
    path = str(procs.tmp / 'bags' / 'killed.mcap')
    if recorder_too:       # once it wrote chunks
        ros.spin_until(lambda: os.path.getsize(path) > 500_000, what='chunks on disk')
        recorder, = _children(victim.pid)
        os.kill(recorder, signal.SIGKILL)
    victim.send_signal(sig)
    victim.wait(timeout=WAIT)
    assert os.path.isfile(path)
    return path, loop.evaluations('killed')


def _children(pid: int) -> list:
    """The pids of the processes ``pid`` started (Linux /proc)."""
    out = []
    for task in glob.glob(f'/proc/{pid}/task/*/children'):
        with open(task) as f:
            out += [int(c) for c in f.read().split()]
    return out


def test_sigterm_mid_run_leaves_a_complete_file(procs, ros):
    path, seen = _kill_mid_run(procs, ros, signal.SIGTERM)
    bag = read_bag(path)
    meta = bag.run_metadata()
    assert meta['outcome'] == 'interrupted'
    assert len(bag.on('/dimopt/candidates')) >= seen
    messages, _ = rosbags_read(path)
    assert len(messages) == len(bag.messages)


def test_sigkill_of_the_optimiser_leaves_a_complete_file(procs, ros):
    """The recorder process outlives a SIGKILLed optimiser: it reads the rest of the
    pipe and finishes the file (only what the optimiser had not yet handed to the pipe,
    the last milliseconds, is lost)."""
    from dimopt_ros.recording.reader import is_finished
    path, seen = _kill_mid_run(procs, ros, signal.SIGKILL)
    ros.spin_until(lambda: is_finished(path), what=f'{path} to be finished')
    bag = read_bag(path)
    assert bag.run_metadata()['outcome'] == 'interrupted'
    assert len(bag.on('/dimopt/candidates')) >= 20
    feasible = sum(m.decoded.feasible for m in bag.on('/dimopt/torque_profiles'))
    assert 101 * (feasible - 1) <= len(bag.on('/dimopt/joint_states')) <= 101 * feasible
    messages, _ = rosbags_read(path)
    assert len(messages) == len(bag.messages)


def test_sigkill_of_the_recorder_leaves_recoverable_chunks(procs, ros, tmp_path):
    path, seen = _kill_mid_run(procs, ros, signal.SIGKILL, recorder_too=True)
    res = run_cli('inspect', path, check=False)
    assert res.returncode == 2 and 'dimopt recover' in res.stderr
    out = tmp_path / 'recovered.mcap'
    res = run_cli('recover', path, out)
    assert 'recovered' in res.stdout
    bag = read_bag(str(out))
    assert len(bag.on('/dimopt/candidates')) >= 20
    assert bag.run_metadata()['run_id'] == 'killed'
    messages, _ = rosbags_read(str(out))
    assert len(messages) == len(bag.messages)


def test_replay_republishes_field_for_field_in_order(recorded, ros):
    out, live, _, _ = recorded
    node = ros.node('replay_probe')
    got = []
    node.create_subscription(TorqueProfile, '/replayed/dimopt/torque_profiles', got.append,
                             WORK_QOS)
    proc = subprocess.Popen([executable('replay'), out['recording'], '--rate', '4',
                             '--topics', '/dimopt/torque_profiles', '--wait-for-subscribers',
                             '--ros-args', '-r',
                             '/dimopt/torque_profiles:=/replayed/dimopt/torque_profiles'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        ros.spin_until(lambda: len(got) >= len(live['profiles']), what='the replay')
    finally:
        proc.wait(timeout=WAIT)
    assert proc.returncode == 0
    assert [p.candidate_id for p in got] == [p.candidate_id for p in live['profiles']]
    assert all(a == b for a, b in zip(got, live['profiles']))


def test_replay_keeps_the_recorded_timing(tmp_path, ros):
    path = str(tmp_path / 'timed.mcap')
    gaps = [0.20, 0.35, 0.20, 0.50, 0.25, 0.30]
    t = time.time_ns()
    with RunRecorder(path, {'run_id': 'timed'}) as rec:
        for i, gap in enumerate([0.0] + gaps):
            t += int(gap * 1e9)
            rec.record('/dimopt/status', OptimizationStatus(run_id='timed', iteration=i),
                       STREAM_QOS, stamp_ns=t)
    node = ros.node('timing_probe')
    arrivals = []
    node.create_subscription(OptimizationStatus, TOPIC_STATUS,
                             lambda m: arrivals.append((time.monotonic(), m.iteration)),
                             STREAM_QOS)
    proc = subprocess.Popen([executable('replay'), path, '--wait-for-subscribers'])
    try:
        ros.spin_until(lambda: len(arrivals) == len(gaps) + 1, what='the timed replay')
    finally:
        proc.wait(timeout=WAIT)
    assert [i for _, i in arrivals] == list(range(len(gaps) + 1))
    measured = np.diff([a for a, _ in arrivals])
    np.testing.assert_allclose(measured, gaps, rtol=0.10)


def test_replay_start_offset_and_loop(tmp_path, ros):
    path = str(tmp_path / 'short.mcap')
    t = time.time_ns()
    with RunRecorder(path, {'run_id': 'short'}) as rec:
        for i in range(4):
            rec.record('/dimopt/status', OptimizationStatus(run_id='short', iteration=i),
                       STREAM_QOS, stamp_ns=t + i * 100_000_000)
    node = ros.node('offset_probe')
    got = []
    node.create_subscription(OptimizationStatus, TOPIC_STATUS,
                             lambda m: got.append(m.iteration), STREAM_QOS)
    proc = subprocess.Popen([executable('replay'), path, '--start-offset', '0.15',
                             '--wait-for-subscribers'])
    try:
        ros.spin_until(lambda: len(got) >= 2 and proc.poll() is not None,
                       what='the offset replay')
    finally:
        proc.wait(timeout=WAIT)
    assert got == [2, 3] and proc.returncode == 0
    got.clear()
    proc = subprocess.Popen([executable('replay'), path, '--loop', '--rate', '4',
                             '--wait-for-subscribers'])
    try:
        ros.spin_until(lambda: len(got) >= 10, what='a looped replay')
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=WAIT)
    assert got[:8] == [0, 1, 2, 3, 0, 1, 2, 3]


def test_inspect_summarises_and_rescores(recorded):
    out, live, _, _ = recorded
    s = json.loads(run_cli('inspect', out['recording'], '--json', '--objective',
                           'peak').stdout)
    assert s['run_id'] == 'rec' and s['outcome'] == 'succeeded'
    assert s['links'] == out['links'] and s['evaluations'] == out['evaluations']
    assert s['candidates'] == s['profiles'] == out['evaluations']
    assert s['infeasible'] == sum(not p.feasible for p in live['profiles'])
    assert s['history'][-1]['state'] == 'succeeded'
    feasible = [p for p in live['profiles'] if p.feasible]
    assert s['rescored']['designs'] == len(feasible)
    best_peak = min(float(np.max(np.abs(p.torques))) for p in feasible)
    assert s['rescored']['best']['value'] == pytest.approx(best_peak, rel=1e-12)
    runs = json.loads(run_cli('runs', os.path.dirname(out['recording']), '--json').stdout)
    assert [r['run_id'] for r in runs] == ['rec'] and runs[0]['outcome'] == 'succeeded'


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
    assert rep.stderr.strip().splitlines()[-1].startswith('replay: error:')


def test_committed_example_bags_read_back():
    files = sorted(glob.glob(os.path.join(ROOT, 'bags', '**', '*.mcap'), recursive=True))
    assert len(files) >= 2
    gravities = set()
    for path in files:
        bag = read_bag(path)
        messages, _ = rosbags_read(path)
        assert len(messages) == len(bag.messages) > 0
        meta = bag.run_metadata()
        assert meta['outcome'] == 'succeeded'
        gravities.add(meta['settings']['gravity'])
    assert {0.0, 9.81} <= gravities


def test_the_writer_thread_keeps_order_and_a_full_disk_is_reported(tmp_path):
    """Messages queued from two threads are written in queue order with monotonic log
    times per channel; a write that fails (the file's descriptor swapped for /dev/full:
    no space left) is reported by close() as a RecordingError, not lost in the thread."""
    import threading

    good = tmp_path / 'good.mcap'
    rec = RunRecorder(str(good), {'run_id': 'good'})
    cands = [candidate_to_msg('good', i, [1.0, 1.0, 0.9], Material()) for i in range(400)]
    workers = [threading.Thread(target=lambda part=part: [
        rec.record(f'/t{part}', c, STREAM_QOS) for c in cands[part::2]]) for part in (0, 1)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    rec.close({'outcome': 'finished'})
    seen = {'/t0': [], '/t1': []}
    with open(good, 'rb') as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            decoded = deserialize_message(message.data, DesignCandidate)
            seen[channel.topic].append((message.log_time, decoded.candidate_id))
    for part, got in enumerate(seen.values()):
        assert [cid for _, cid in got] == list(range(part, 400, 2))
        assert all(a < b for (a, _), (b, _) in zip(got, got[1:]))

    bad = RunRecorder(str(tmp_path / 'full.mcap'), {'run_id': 'full'}, chunk_size=1)
    full = os.open('/dev/full', os.O_WRONLY)
    os.dup2(full, bad._file.fileno())
    os.close(full)
    for c in cands[:5]:
        bad.record('/t', c, STREAM_QOS)
    with pytest.raises(RecordingError, match='No space left'):
        bad.close({'outcome': 'finished'})


def test_a_run_may_leave_the_joint_state_stream_out(tmp_path):
    """``dimopt run --no-joint-states``: the file holds the loop but not the per-sample
    stream (the torque profiles carry the same samples)."""
    out = json.loads(run_cli('run', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration',
                             1.0, '--samples', 21, '--method', 'slsqp', '--json',
                             '--no-joint-states', '--bag-dir', tmp_path, '--log-dir',
                             tmp_path).stdout)
    assert out['success'], out['message']
    with open(out['recording'], 'rb') as f:
        summary = make_reader(f).get_summary()
    counts = {summary.channels[c].topic: n
              for c, n in summary.statistics.channel_message_counts.items()}
    assert '/dimopt/joint_states' not in counts
    assert counts['/dimopt/torque_profiles'] >= out['evaluations']
    assert counts['/dimopt/candidates'] == counts['/dimopt/torque_profiles']


def test_a_global_run_records_every_sample_of_the_stream(tmp_path):
    """The global stage's grid answers hundreds of candidates in a burst, thousands of
    joint states: none may be lost (keep-all on both ends, and the run starts only once
    the dynamics node streams to the recorder), each candidate's stream complete."""
    out = json.loads(run_cli('run', '--start', 1.5, 0, 1, '--goal', 1.5, 1, 1, '--duration',
                             1.0, '--samples', 21, '--json', '--bag-dir', tmp_path,
                             '--log-dir', tmp_path).stdout)
    assert out['success'], out['message']
    frames, feasible = {}, set()
    with open(out['recording'], 'rb') as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            if channel.topic == '/dimopt/joint_states':
                frame = header_frame_id(message.data)
                frames[frame] = frames.get(frame, 0) + 1
            elif channel.topic == '/dimopt/torque_profiles':
                p = deserialize_message(message.data, TorqueProfile)
                if p.feasible:
                    feasible.add(f'{p.run_id}/{p.candidate_id}')
    assert len(feasible) >= 200
    assert set(frames) == feasible and set(frames.values()) == {21}


def test_a_stream_written_at_once_is_the_file_written_message_by_message(tmp_path):
    """The recorder writes a profile's joint-state stream as one block of records into
    the open chunk. The file must be what add_message, one message at a time, writes:
    the same messages, sequences and log times; statistics that count them; and every
    message index entry pointing at its record (checked in the decompressed chunks)."""
    import zstandard
    from mcap.records import Chunk, MessageIndex, Statistics
    from mcap.stream_reader import StreamReader

    from dimopt_ros import conversions as cv
    from dimopt_ros.core.evaluate import evaluate
    from dimopt_ros.core.trajectory import PathSpec, make_path
    from dimopt_ros.interfaces import LOOP_TOPICS
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=60))
    links = np.array([[1.0, 1.0, 0.9], [1.0, 1.1, 1.0], [1.0, 1.2, 0.8]] * 20)
    ev = evaluate(path, links)
    assert ev.feasible.all()
    total = len(links) * len(path.times)
    profiles = [cv.profile_data(ev, i, cv.CandidateData('blk', i, '', '', links[i], 1.0, 0.1,
                                                        0.0, 'up', False),
                                'p', '/dyn', 1.0, 1_700_000_000_123_456_789 + i)
                for i in range(len(links))]
    cls, topic, qos = LOOP_TOPICS['joint_states']
    pcls, ptopic, pqos = LOOP_TOPICS['profiles']
    files = {}
    for way in ('block', 'one by one'):
        files[way] = tmp_path / f'{way}.mcap'
        rec = RunRecorder(str(files[way]), {'run_id': way}, chunk_size=64 * 1024)
        with rec._lock:             # the writer waits: the queue fills, blocks get merged
            for k, p in enumerate(profiles):
                now = 10 ** 15 + k * 10 ** 6
                rec.record_raw(ptopic, pcls, cv.profile_to_cdr(p), pqos, now - 500)
                if way == 'block':
                    rec.record_stream(topic, cls, p, qos, now)
                else:
                    for j, data in enumerate(cv.joint_state_cdr(p)):
                        rec.record_raw(topic, cls, data, qos, now + j)
        rec.close({'outcome': 'finished'})
    read = {}
    total += len(profiles)
    for way, f in files.items():
        with open(f, 'rb') as fh:
            reader = make_reader(fh)
            read[way] = [(c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                         for _, c, m in reader.iter_messages()]
            stats = reader.get_summary().statistics
        assert stats.message_count == len(read[way]) == total
        assert stats.channel_message_counts == {1: len(profiles), 2: total - len(profiles)}
        assert (stats.message_start_time, stats.message_end_time) == (
            read[way][0][2], read[way][-1][2])
        checked = 0
        with open(f, 'rb') as fh:
            chunk = None
            for record in StreamReader(fh, skip_magic=False, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    chunk = zstandard.ZstdDecompressor().decompressobj().decompress(
                        record.data)
                elif isinstance(record, MessageIndex):
                    for log_time, offset in record.records:
                        assert chunk[offset] == 0x05
                        assert int.from_bytes(chunk[offset + 15:offset + 23],
                                              'little') == log_time
                        checked += 1
                assert not isinstance(record, Statistics) or record.message_count == checked
        assert checked == total
    assert read['block'] == read['one by one']
    for t in (topic, ptopic):
        assert [s for tp, s, *_ in read['block'] if tp == t] == list(range(
            len(profiles) if t == ptopic else total - len(profiles)))


def test_streams_of_interleaved_profiles_are_gathered_into_blocks():
    """The writer holds a stream back for the next profiles' streams to join it (up to
    16, of one row layout); other messages pass it; the sentinel, or a wait with nothing
    new, lets it go."""
    from dimopt_ros.conversions import ProfileData
    from dimopt_ros.recording.writer import _gathered, _Stream

    def stream(cid):
        p = ProfileData('g', cid, '', '', np.ones(3), np.zeros(2), *[np.zeros(6)] * 4,
                        np.zeros(0), np.zeros(0), 0.0, True, '', 0)
        return ('/js', None, _Stream(p, 0), None, 0)

    def sizes(out):
        return [len(i[2].profiles) if i is not None and isinstance(i[2], _Stream) else i
                for i in out]
    out, held = _gathered([stream(c) for c in range(20)] + [None], None)  # ids 0..19
    assert sizes(out) == [10, 10, None] and held is None     # 1 digit, 2 digits
    out, held = _gathered([stream(c) for c in range(10, 50)], None)
    assert sizes(out) == [16, 16] and sizes([held]) == [8]
    out, held = _gathered([], held)                         # nothing came: it goes
    assert sizes(out) == [8] and held is None
    items = []
    for c in range(10, 30):
        items += [('/p', None, b'profile', None, 0), stream(c)]
    out, held = _gathered(items, None)
    assert [i[2] if i[0] == '/p' else len(i[2].profiles) for i in out] == \
        [b'profile'] * 17 + [16] + [b'profile'] * 3
    assert len(held[2].profiles) == 4
    out, held = _gathered([('/p', None, b'x', None, 0), None], held)
    assert [i if i is None else i[0] for i in out] == ['/p', '/js', None] and held is None


def _profiles_cdr(n: int) -> list:
    from dimopt_ros import conversions as cv
    from dimopt_ros.core.evaluate import evaluate
    from dimopt_ros.core.trajectory import PathSpec, make_path
    path = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=31))
    links = np.array([[1.0, 1.0, 0.9], [1.0, 1.1, 1.0], [1.0, 1.2, 0.8]] * (n // 3 + 1))[:n]
    ev = evaluate(path, links)
    return [cv.profile_to_cdr(cv.profile_data(
        ev, i, cv.CandidateData('proc', i, '', '', links[i], 1.0, 0.1, 0.0, 'up', False),
        'p', '/dyn', 1.0, 1_700_000_000_000_000_000 + i)) for i in range(n)]


def _record_a_run(rec, profiles: list) -> None:
    from dimopt_ros.interfaces import LOOP_TOPICS
    pcls, ptopic, pqos = LOOP_TOPICS['profiles']
    jcls, jtopic, jqos = LOOP_TOPICS['joint_states']
    ptopic, jtopic = '/' + ptopic, '/' + jtopic
    for k, data in enumerate(profiles):
        now = 10 ** 15 + k * 10 ** 6
        rec.record('/dimopt/status', OptimizationStatus(run_id='proc', iteration=k),
                   STREAM_QOS, stamp_ns=now - 10)
        rec.record_raw(ptopic, pcls, data, pqos, now)
        # the bytes just recorded (sent by reference), or a copy (sent again)
        rec.record_stream(jtopic, jcls, data if k % 2 else bytes(bytearray(data)), jqos,
                          now + 1)


def _file_messages(path: str) -> list:
    """(topic, sequence, log time, data) of every message; status messages decoded
    (rclpy's serialisation leaves padding bytes as they were in memory)."""
    with open(path, 'rb') as f:
        return [(c.topic, m.sequence, m.log_time, deserialize_message(
            m.data, OptimizationStatus) if c.topic == '/dimopt/status' else m.data)
                for _, c, m in make_reader(f, validate_crcs=True).iter_messages()]


def test_the_recorder_process_writes_what_the_writer_thread_writes(tmp_path):
    """The optimiser records through its recorder process: the file holds what a
    RunRecorder in the same process writes from the same calls, streams included."""
    from dimopt_ros.recording.service import RecorderProcess
    profiles = _profiles_cdr(40)
    with RunRecorder(str(tmp_path / 'thread.mcap'), {'run_id': 'proc'}) as rec:
        _record_a_run(rec, profiles)
    process = RecorderProcess()
    try:
        with process.open(str(tmp_path / 'process.mcap'), {'run_id': 'proc'}) as rec:
            _record_a_run(rec, profiles)
        with pytest.raises(RecordingError, match='process.mcap.*exists'):   # at once
            process.open(str(tmp_path / 'process.mcap'), {'run_id': 'again'})
    finally:
        process.close()
    here, there = (_file_messages(str(tmp_path / f)) for f in ('thread.mcap', 'process.mcap'))
    assert len(here) == 40 * (1 + 1 + 31) and here == there
    assert read_bag(str(tmp_path / 'process.mcap')).run_metadata()['outcome'] == 'finished'
    messages, _ = rosbags_read(str(tmp_path / 'process.mcap'))
    assert len(messages) == len(there)


def test_a_batch_recorded_at_once_is_its_messages_recorded_one_by_one(tmp_path):
    """The loop records what it took or sent at once with one call (record_batch): the
    file must be that of a record_raw per message and a record_stream after each one
    streamed, through the recorder process and by the writer's own thread alike."""
    from dimopt_ros.interfaces import LOOP_TOPICS
    from dimopt_ros.recording.service import RecorderProcess
    pcls, ptopic, pqos = LOOP_TOPICS['profiles']
    jcls, jtopic, jqos = LOOP_TOPICS['joint_states']
    ptopic, stream = '/' + ptopic, ('/' + jtopic, jcls, jqos)
    items = [(data, 10 ** 15 + k * 10 ** 6, k % 3 != 0)
             for k, data in enumerate(_profiles_cdr(30))]
    with RunRecorder(str(tmp_path / 'one-by-one.mcap'), {'run_id': 'batch'}) as rec:
        for data, now, streamed in items:
            rec.record_raw(ptopic, pcls, data, pqos, now)
            if streamed:
                rec.record_stream(stream[0], jcls, data, jqos, now)
    process = RecorderProcess()
    try:
        for name in ('thread', 'process'):
            path = str(tmp_path / f'{name}.mcap')
            with (RunRecorder(path, {'run_id': 'batch'}) if name == 'thread' else
                  process.open(path, {'run_id': 'batch'})) as rec:
                for batch in (items[:1], items[1:17], items[17:]):
                    rec.record_batch(ptopic, pcls, batch, pqos, stream)
    finally:
        process.close()
    want = _file_messages(str(tmp_path / 'one-by-one.mcap'))
    assert len(want) == 30 + 20 * 31
    for name in ('thread', 'process'):
        assert _file_messages(str(tmp_path / f'{name}.mcap')) == want, name


def test_the_recorder_process_finishes_open_files_and_may_be_replaced(tmp_path):
    """The pipe's end (the optimiser gone) finishes every open recording, as
    interrupted; a recording whose process died fails with a clear error at close, and
    the next one starts a new process."""
    from dimopt_ros.recording.reader import is_finished
    from dimopt_ros.recording.service import RecorderProcess
    profiles = _profiles_cdr(10)
    process = RecorderProcess()
    rec = process.open(str(tmp_path / 'left-open.mcap'), {'run_id': 'left'})
    _record_a_run(rec, profiles)
    process.close()                   # the node ends without closing the recording
    path = str(tmp_path / 'left-open.mcap')
    assert is_finished(path)
    bag = read_bag(path)
    assert bag.run_metadata()['outcome'] == 'interrupted'
    assert len(bag.on('/dimopt/torque_profiles')) == 10
    assert len(bag.on('/dimopt/joint_states')) == 10 * 31
    process = RecorderProcess()
    try:
        rec = process.open(str(tmp_path / 'killed.mcap'), {'run_id': 'killed'})
        first = process.pid
        os.kill(first, signal.SIGKILL)
        _record_a_run(rec, profiles)
        with pytest.raises(RecordingError, match='killed.mcap.*recorder process'):
            rec.close()
        with process.open(str(tmp_path / 'next.mcap'), {'run_id': 'next'}) as rec:
            _record_a_run(rec, profiles)
        assert process.pid != first
        assert len(_file_messages(str(tmp_path / 'next.mcap'))) == 10 * 33
    finally:
        process.close()


def test_a_recording_closed_without_waiting_reports_once_its_file_is_finished(tmp_path):
    """The node goes on with its next run while the process finishes the file of the one
    before (close with ``on_done``): ``on_done`` is called once, with None once the file
    is finished, or with the error; the writer in one process keeps that interface."""
    import threading
    from dimopt_ros.recording.reader import is_finished
    from dimopt_ros.recording.service import RecorderProcess
    profiles = _profiles_cdr(20)
    answers: list = []
    done = threading.Event()

    def on_done(error) -> None:
        answers.append((error, is_finished(path)))
        done.set()
    process = RecorderProcess()
    try:
        for k in range(3):          # one after another, none waited for
            path = str(tmp_path / f'run{k}.mcap')
            rec = process.open(path, {'run_id': f'run{k}'})
            _record_a_run(rec, profiles)
            done.clear()
            rec.close({'outcome': 'finished'}, on_done=on_done)
            assert done.wait(WAIT)
        assert answers == [(None, True)] * 3
        rec = process.open(str(tmp_path / 'killed.mcap'), {'run_id': 'killed'})
        _record_a_run(rec, profiles)
        os.kill(process.pid, signal.SIGKILL)
        done.clear()
        try:
            rec.close({'outcome': 'finished'}, on_done=on_done)
            assert done.wait(WAIT)      # the process's end: the error comes to on_done
            error = answers[-1][0]
        except RecordingError as e:     # or its end was known already: at once
            error = str(e)
        assert 'killed.mcap' in error and 'recorder process' in error
    finally:
        process.close()
    for k in range(3):
        assert len(_file_messages(str(tmp_path / f'run{k}.mcap'))) == 20 * 33
    got = []
    RunRecorder(str(tmp_path / 'thread.mcap'), {'run_id': 'thread'}).close(
        {'outcome': 'finished'}, on_done=got.append)
    assert got == [None] and is_finished(str(tmp_path / 'thread.mcap'))


def test_the_recorder_process_keeps_out_of_the_loops_way_unless_behind():
    """In a process of its own (its scheduling is the process's): nice 10 under
    SCHED_OTHER from the start; SCHED_IDLE while messages come on time; back to nice 10
    once a second behind, or to finish a file, and SCHED_IDLE again once caught up. Where
    it could not come back from SCHED_IDLE (no CAP_SYS_NICE, RLIMIT_NICE too low), it
    never goes there."""
    import json
    import subprocess
    import sys
    script = (
        'import json, os, time\n'
        'from dimopt_ros.recording.priority import Priority, _may_leave_idle\n'
        'p = Priority(); p.start(); seen = [os.sched_getscheduler(0)]\n'
        'p.behind_by(time.time_ns()); seen.append(os.sched_getscheduler(0))\n'
        'p.behind_by(time.time_ns() - 3 * 10 ** 9); seen.append(os.sched_getscheduler(0))\n'
        'p.behind_by(time.time_ns()); seen.append(os.sched_getscheduler(0))\n'
        'p.urgent(); seen.append(os.sched_getscheduler(0))\n'
        'print(json.dumps({"seen": seen, "nice": os.nice(0), "can": _may_leave_idle(),\n'
        '                  "idle": os.SCHED_IDLE, "other": os.SCHED_OTHER}))\n')
    out = json.loads(subprocess.run([sys.executable, '-c', script], capture_output=True,
                                    text=True, check=True, timeout=60).stdout)
    idle, other = out['idle'], out['other']
    assert out['nice'] == 10
    if out['can']:
        assert out['seen'] == [other, idle, other, idle, other]
    else:
        assert out['seen'] == [other] * 5


def test_the_recorder_process_takes_messages_from_several_threads_at_once(tmp_path):
    """The loop records from three threads (candidates and status, profiles, the result):
    frames queued at the same time must reach the process whole, each thread's in order."""
    import sys
    import threading
    from dimopt_ros.interfaces import LOOP_TOPICS
    from dimopt_ros.recording.service import RecorderProcess
    cls, _, qos = LOOP_TOPICS['candidates']
    process = RecorderProcess()
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)      # threads take turns all the time
    try:
        rec = process.open(str(tmp_path / 'threads.mcap'), {'run_id': 'threads'})
        go = threading.Barrier(4)

        def send(k: int) -> None:
            go.wait()
            for i in range(3000):       # sizes of 0..2 kB: frames of every length
                rec.record_raw(f'/t{k}', cls, bytes([k]) * (i % 2000) + i.to_bytes(4, 'little'),
                               qos, 10 ** 15 + i)
        threads = [threading.Thread(target=send, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        rec.close({'outcome': 'finished'})
    finally:
        sys.setswitchinterval(interval)
        process.close()
    got = _file_messages(str(tmp_path / 'threads.mcap'))
    for k in range(4):
        mine = [(s, data) for topic, s, _, data in got if topic == f'/t{k}']
        assert [data for _, data in mine] == [bytes([k]) * (i % 2000) + i.to_bytes(4, 'little')
                                              for i in range(3000)]
        assert [s for s, _ in mine] == list(range(3000))


_RING_READER = """
import io, json, struct, sys
from dimopt_ros.recording.ring import RingReader
head = struct.Struct('<BII')
stream = io.BufferedReader(RingReader(int(sys.argv[1]), int(sys.argv[2]), 0), 1 << 12)
seen, bad = {}, []
while True:
    h = stream.read(head.size)
    if len(h) < head.size:
        break
    thread, seq, length = head.unpack(h)
    payload = stream.read(length)
    if payload != bytes([(7 * thread + seq) % 256]) * length or seq != seen.get(thread, 0):
        bad.append((thread, seq, length))
    seen[thread] = seq + 1
print(json.dumps({'seen': seen, 'bad': bad[:5], 'tail': len(h)}))
"""


def test_the_ring_carries_every_frame_whole_and_in_order_to_another_process():
    """The node's threads write their frames into shared memory that the recorder process
    reads (dimopt_ros.recording.ring): through a ring far smaller than what goes through
    (hundreds of laps, frames cut at its end, some larger than the whole ring), from
    three threads at once, every frame reaches the other process whole, each thread's
    in order; the end of the pipe, once all is read, is the end of the stream."""
    import random
    import struct
    import sys
    import threading
    from dimopt_ros.recording.ring import RingWriter
    size = 5003                         # bytes: not a power of two, smaller than frames
    reader = None
    ring = RingWriter(size, wake=lambda: os.write(reader.stdin.fileno(), b'\0'))
    assert not os.get_inheritable(ring.fd)     # only the reader it is passed to gets it
    reader = subprocess.Popen([sys.executable, '-c', _RING_READER, str(ring.fd), str(size)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              pass_fds=(ring.fd,), text=True)
    head = struct.Struct('<BII')
    count = 1500

    def send(thread: int) -> None:
        rng = random.Random(thread)
        for seq in range(count):
            length = rng.choice((0, 1, 40, 700, 3000, 12000))    # 12000: over 2 laps
            assert ring.write(head.pack(thread, seq, length) +
                              bytes([(7 * thread + seq) % 256]) * length,
                              lambda: reader.poll() is None)
    threads = [threading.Thread(target=send, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=WAIT)
    ring.close()
    out, _ = reader.communicate(timeout=WAIT)     # stdin closed: the node's end
    got = json.loads(out)
    assert got == {'seen': {str(k): count for k in range(3)}, 'bad': [], 'tail': 0}
    assert not ring.write(b'after the end', lambda: True)


def test_the_recorder_process_stops_at_a_pipe_out_of_step(tmp_path):
    """Bytes that cannot be a frame end the process's loop at once (the node then sees the
    process end, and does not wait for answers): the recording open is finished."""
    import io
    import json as _json
    from dimopt_ros.recording import service
    path = str(tmp_path / 'cut.mcap')
    service.create_recording(path)
    frames = bytearray()
    for kind, cid, payload in (
            (service.OPEN, 0, _json.dumps({'path': path, 'metadata': {'run_id': 'cut'},
                                           'chunk_size': 1024}).encode()),
            (service.CHANNEL, 1, _json.dumps({'topic': '/x', 'type': 'std_msgs/msg/String',
                                              'qos': '- depth: 1\n'}).encode()),
            (service.MESSAGE, 1, b'\x00\x01\x00\x00\x02\x00\x00\x00a\x00')):
        frames += service.FRAME.pack(kind, 7, cid, 0, 10 ** 15, len(payload)) + payload
    frames += b'\xee' * 64         # not a frame
    answers = []
    assert service.serve(io.BufferedReader(io.BytesIO(bytes(frames))), answers.append) is False
    assert answers == []
    bag = read_bag(path)
    assert bag.run_metadata()['outcome'] == 'interrupted' and len(bag.on('/x')) == 1
