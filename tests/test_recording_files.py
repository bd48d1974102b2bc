"""Recordings without a graph: where files may be written, the writer on mcap's public
API (read back by rosbags from the file's own schemas), the recorder in this process and
in a process of its own, a full disk, corrupt and cut files, and recover."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from dimopt_ros.core.evaluate import Material, evaluate
from dimopt_ros.core.errors import InvalidParameterError
from dimopt_ros.core.trajectory import PathSpec, make_path
from dimopt_ros.recording.errors import BagError, RecordingError
from dimopt_ros.recording.files import create_exclusive, recording_path
from dimopt_ros.recording.process import RecorderProcess, Recorders
from dimopt_ros.recording.qos import qos_yaml
from dimopt_ros.recording.reader import is_finished, read_bag
from dimopt_ros.recording.recover import recover
from dimopt_ros.wire import topics as T
from dimopt_ros.wire.candidates import CandidateData, Want
from dimopt_ros.wire.paths import path_to_msg
from dimopt_ros.wire.profiles import answer, profile_cdr

PATH = make_path(PathSpec((1.5, 0, 1), (1.5, 1, 1), duration=1.0, samples=21))


def _topic(t):
    return (f'/{t.name}', f'{t.type.__module__.split(".")[0]}/msg/{t.type.__name__}',
            qos_yaml(t.qos))


def record_run(recorders, path: str, designs=((1.0, 1.0, 0.9),), twice: bool = False,
               max_rows: int = 0, reserve: int = 1 << 20) -> tuple:
    """A small run through ``recorders``: the path, one answer per design (each twice if
    ``twice``) with its stream; ``(error, profiles)``."""
    os.close(create_exclusive(path, reserve=reserve))
    rec = recorders.open(path, {'run_id': 'r', 'settings': {'material': {'elbow': 'up'}}},
                         max_rows)
    rec.record(*_topic(T.PATH), serialize_message(path_to_msg(PATH, 'p1')), time.time_ns())
    profiles = []
    for k, links in enumerate(designs * (2 if twice else 1)):
        ev = evaluate(PATH, links, Material())
        c = CandidateData('r', k, 'p1', '', '', np.array(links), 1.0, 0.1, 0.0, 'up', 0.0,
                          np.zeros(3), Want())
        p = answer(c, '/dyn', PATH.samples, ev.tau[0], 1.0, None, np.abs(ev.tau[0]).max(0),
                   True, stamp_ns=1_000_000_000 * (k + 1))
        profiles.append(p)
        rec.record(*_topic(T.PROFILES), profile_cdr(p), time.time_ns())
        rec.record_stream(*_topic(T.JOINT_STATES), f'/{T.PROFILES.name}', 'p1', 'up',
                          time.time_ns())
    box, done = [], threading.Event()
    rec.close({'outcome': 'succeeded'}, lambda e: (box.append(e), done.set()))
    assert done.wait(30), 'the recording was not finished'
    return box[0], profiles


@pytest.mark.parametrize('run_id', ['../../escape', '/abs/x', 'a/b', '..', '.', 'a\nb',
                                    'a\x00b', '', 'x' * 65])
def test_a_run_id_never_puts_a_file_outside_bag_dir(tmp_path, run_id):
    with pytest.raises(InvalidParameterError, match='run_id'):
        recording_path(str(tmp_path), run_id)
    assert list(tmp_path.iterdir()) == []


def test_recordings_are_created_exclusively_never_through_a_link(tmp_path):
    path = recording_path(str(tmp_path / 'bags'), 'run-1')
    assert os.path.dirname(path) == os.path.realpath(tmp_path / 'bags')
    os.close(create_exclusive(path))
    with pytest.raises(RecordingError, match='exists'):
        create_exclusive(path)
    target = tmp_path / 'elsewhere.mcap'
    os.symlink(target, recording_path(str(tmp_path / 'bags'), 'run-2'))
    with pytest.raises(RecordingError):
        create_exclusive(recording_path(str(tmp_path / 'bags'), 'run-2'))
    assert not target.exists()
    (tmp_path / 'file').write_text('')
    with pytest.raises(RecordingError):
        create_exclusive(recording_path(str(tmp_path / 'file'), 'run-3'))


@pytest.mark.parametrize('impl', [Recorders, RecorderProcess])
def test_a_recording_reads_back_with_rosbags_from_its_own_schemas(tmp_path, impl):
    from rosbags.rosbag2.storage_mcap import McapReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    recorders = impl()
    try:
        error, profiles = record_run(recorders, str(tmp_path / 'r.mcap'),
                                     designs=((1, 1, .9), (1, 1.2, .8)), twice=True)
    finally:
        recorders.close()
    assert error is None
    reader = McapReader(tmp_path / 'r.mcap')
    reader.open()
    store = get_typestore(Stores.EMPTY)
    for c in reader.connections:
        store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
    got = {}
    for c, _, raw in reader.messages(reader.connections):
        got.setdefault(c.topic, []).append(store.deserialize_cdr(raw, c.msgtype))
    reader.close()
    assert len(got['/dimopt/torque_profiles']) == 4
    # the stream of every distinct design, once: 2 designs x 22 rows
    states = got['/dimopt/joint_states']
    assert len(states) == 2 * PATH.samples
    ev = evaluate(PATH, [1, 1, .9], Material())
    first = [s for s in states if s.header.frame_id == 'r/0']
    np.testing.assert_array_equal([s.position for s in first], ev.q[0])
    np.testing.assert_array_equal([s.effort for s in first], ev.tau[0])
    assert first[0].header.stamp.sec == 1 and first[-1].header.stamp.sec == 2
    meta = read_bag(str(tmp_path / 'r.mcap')).run_metadata()
    assert meta['outcome'] == 'succeeded' and meta['joint_state_rows'] == 2 * PATH.samples


def test_streams_beyond_the_row_limit_are_left_out_and_said(tmp_path):
    recorders = Recorders()
    error, _ = record_run(recorders, str(tmp_path / 'r.mcap'),
                          designs=((1, 1, .9), (1, 1.2, .8), (1, 1.1, .9)),
                          max_rows=2 * PATH.samples)
    assert error is None
    bag = read_bag(str(tmp_path / 'r.mcap'))
    assert len(bag.ending('joint_states')) == 2 * PATH.samples
    assert bag.run_metadata()['joint_state_streams_left_out'] == 1


def test_the_process_finishes_files_its_node_left_open(tmp_path):
    """The node (this process's recorder object) gone without closing: the recorder
    process takes what the pipe holds and finishes the file as interrupted."""
    code = f'''
import os, time, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_recording_files import PATH, _topic
from dimopt_ros.recording.files import create_exclusive
from dimopt_ros.recording.process import RecorderProcess
from dimopt_ros.wire import topics as T
from dimopt_ros.wire.paths import path_to_msg
from rclpy.serialization import serialize_message
p = {str(tmp_path / "cut.mcap")!r}
os.close(create_exclusive(p, 1 << 20))
r = RecorderProcess().open(p, {{'run_id': 'cut'}})
for k in range(50):
    r.record(*_topic(T.PATH), serialize_message(path_to_msg(PATH, 'p%d' % k)), time.time_ns())
print(r._process.pid, flush=True)
time.sleep(60)
'''
    node = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    recorder_pid = int(node.stdout.readline())
    node.send_signal(signal.SIGKILL)
    node.wait()
    deadline = time.monotonic() + 30
    while not is_finished(str(tmp_path / 'cut.mcap')):
        assert time.monotonic() < deadline, 'the recorder process did not finish the file'
        time.sleep(0.05)
    bag = read_bag(str(tmp_path / 'cut.mcap'))
    assert len(bag.ending('dimopt/path')) == 50
    assert bag.run_metadata()['outcome'] == 'interrupted'
    for _ in range(600):
        try:
            os.kill(recorder_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail('the recorder process outlived its node')


def _limited(tmp_path, limit: int) -> subprocess.CompletedProcess:
    """A recording in a process whose files may not grow beyond ``limit`` bytes (a full
    disk, as RLIMIT_FSIZE makes writes fail with EFBIG)."""
    code = f'''
import resource, signal, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from test_recording_files import record_run
from dimopt_ros.recording.errors import RecordingError
from dimopt_ros.recording.process import Recorders
try:
    error, _ = record_run(Recorders(), {str(tmp_path / "full.mcap")!r},
                          designs=tuple((1, 1 + 0.01 * k, .9) for k in range(40)))
    print('ERROR', error)
except RecordingError as e:
    print('REFUSED', e)
'''
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)


def test_a_disk_too_small_for_the_run_is_found_before_it(tmp_path):
    out = _limited(tmp_path, 200_000)
    assert 'REFUSED' in out.stdout and 'reserving' in out.stdout, out.stdout + out.stderr


def test_a_write_error_mid_run_is_reported_not_hidden(tmp_path):
    """No room reserved (a file system without fallocate), the disk full mid-run: the
    recorder's answer says so."""
    out = subprocess.run([sys.executable, '-c', f'''
import resource, signal, sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
from test_recording_files import record_run
from dimopt_ros.recording.process import Recorders
resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
error, _ = record_run(Recorders(), {str(tmp_path / "mid.mcap")!r}, reserve=0,
                      designs=tuple((1, 1 + 0.003 * k, .9) for k in range(120)))
print('ERROR', error)
'''], capture_output=True, text=True, timeout=120)
    assert 'ERROR recording to' in out.stdout and 'File too large' in out.stdout, \
        out.stdout + out.stderr


def _good(tmp_path) -> str:
    path = str(tmp_path / 'good.mcap')
    error, _ = record_run(Recorders(), path, designs=tuple((1, 1 + 0.005 * k, .9)
                                                           for k in range(150)))
    assert error is None
    return path


def test_a_chunk_with_a_bad_crc_is_named_and_recover_leaves_it_out(tmp_path):
    path = _good(tmp_path)
    data = bytearray(Path(path).read_bytes())
    data[data.find(b'zstd') + 60] ^= 0x55           # inside the first chunk's data
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r'chunk 1 at byte \d+ is corrupt'):
        read_bag(str(bad))
    kept = recover(str(bad), str(tmp_path / 'fixed.mcap'))
    assert kept['dropped_chunks'] and kept['dropped_chunks'][0].startswith('chunk 1 at byte')
    fixed = read_bag(str(tmp_path / 'fixed.mcap'))
    assert 0 < len(fixed.messages) < len(read_bag(path).messages)


def test_recover_reads_before_it_writes_and_never_overwrites(tmp_path):
    path = _good(tmp_path)
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(Path(path).read_bytes()[:len(Path(path).read_bytes()) // 2])
    with pytest.raises(BagError, match='not finished|corrupt|unreadable'):
        read_bag(str(cut))
    before = cut.read_bytes()
    with pytest.raises(BagError, match='is the file to recover'):
        recover(str(cut), str(cut))
    assert cut.read_bytes() == before
    out = tmp_path / 'out.mcap'
    out.write_text('keep me')
    with pytest.raises(BagError, match='--force'):
        recover(str(cut), str(out))
    assert out.read_text() == 'keep me'
    with pytest.raises(BagError, match='folder'):
        recover(str(cut), str(tmp_path))
    with pytest.raises(BagError, match='no folder'):
        recover(str(cut), str(tmp_path / 'missing' / 'x.mcap'))
    kept = recover(str(cut), str(out), force=True)
    assert kept['messages'] > 0 and is_finished(str(out))
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.recover-')] == []
