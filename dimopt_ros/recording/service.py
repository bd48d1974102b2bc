"""The recorder process's work: the frames of its node turned into finished MCAP files
(:class:`~dimopt_ros.recording.writer.RunWriter`), and the joint-state stream of every
distinct design built from the answers recorded (the torques of the answer; the joint
motion from the answer if it holds it, else from the closed-form IK of the recorded path:
the same numbers the dynamics node streams).
"""
from __future__ import annotations

import os
import pickle
import stat
from typing import Callable, Optional

import numpy as np

from ..core.errors import DimoptError
from .process import CHANNEL, CLOSE, FRAME, MESSAGE, OPEN, STREAM
from .writer import RunWriter

PATH_TYPE = 'dimopt_msgs/msg/CartesianPath'


class _Run:
    """One open recording in the process."""

    def __init__(self, spec: dict) -> None:
        path = spec['path']
        fd = os.open(path, os.O_RDWR | os.O_NOFOLLOW | getattr(os, 'O_CLOEXEC', 0))
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OSError(f'{path}: not a regular file')
        self.writer = RunWriter(fd, path, spec['metadata'])
        self.channels: dict = {}          # channel id -> (topic, type name, qos text)
        self.last: dict = {}              # channel id -> its last message's bytes
        self.paths: dict = {}             # path id -> core Path
        self.max_rows = int(spec.get('max_stream_rows') or 0)
        self.streamed: set = set()        # (path id, links bytes) of the streams written
        self.rows = 0
        self.left_out = 0

    def message(self, cid: int, stamp: int, data: bytes) -> None:
        topic, type_name, qos = self.channels[cid]
        self.writer.write(topic, type_name, qos, data, stamp)
        self.last[cid] = data
        if type_name == PATH_TYPE:
            from ..wire.paths import path_from_msg, read_path
            try:
                msg = read_path(data)
                self.paths[msg.path_id] = path_from_msg(msg)
            except DimoptError:
                pass                      # recorded as it came; no stream on it

    def stream(self, cid: int, stamp: int, ref: int, path_id: str, elbow: str) -> None:
        from ..core.evaluate import Material, evaluate
        from ..wire.joint_states import joint_state_rows, row_stamps
        from ..wire.profiles import read_profile
        profile = read_profile(self.last[ref])
        path = self.paths.get(path_id)
        key = (path_id, np.asarray(profile.link_lengths).tobytes())
        if not profile.feasible or path is None or key in self.streamed:
            return
        n = path.samples
        if self.max_rows and self.rows + n > self.max_rows:
            self.left_out += 1
            return
        self.streamed.add(key)
        self.rows += n
        if profile.positions.size == 3 * n and profile.velocities.size == 3 * n:
            q, qd = profile.positions.reshape(n, 3), profile.velocities.reshape(n, 3)
        else:
            ev = evaluate(path, profile.link_lengths, Material(elbow=elbow))
            q, qd = ev.q[0], ev.qd[0]
        topic, type_name, qos = self.channels[cid]
        frame = f'{profile.run_id}/{profile.candidate_id}'
        stamps = row_stamps(profile.stamp_ns, path.times)
        rows = joint_state_rows(frame, stamps, q, qd, profile.torques.reshape(n, 3))
        for k, data in enumerate(rows):
            self.writer.write(topic, type_name, qos, data, stamp + k)

    def close(self, outcome: dict) -> Optional[str]:
        outcome = dict(outcome)
        outcome['joint_state_rows'] = self.rows
        if self.left_out:
            outcome['joint_state_streams_left_out'] = self.left_out
        try:
            self.writer.close(outcome)
        except DimoptError as e:
            return str(e)
        return None


class Service:
    """Frames in, files out; ``reply(recorder id, error or None, final)``."""

    def __init__(self, reply: Callable[[int, Optional[str], bool], None]) -> None:
        self.reply = reply
        self.runs: dict = {}
        self.failed: dict = {}            # recorder id -> first error

    def _fail(self, rid: int, error: str) -> None:
        if rid not in self.failed:
            self.failed[rid] = error
            self.reply(rid, error, False)

    def frames(self, buf) -> int:
        """Handle the whole frames at the start of ``buf``; the bytes used."""
        pos, end = 0, len(buf)
        while end - pos >= FRAME.size:
            kind, rid, cid, stamp, length = FRAME.unpack_from(buf, pos)
            if end - pos - FRAME.size < length:
                break
            payload = bytes(buf[pos + FRAME.size:pos + FRAME.size + length])
            pos += FRAME.size + length
            self.frame(kind, rid, cid, stamp, payload)
        return pos

    def frame(self, kind: int, rid: int, cid: int, stamp: int, payload: bytes) -> None:
        run = self.runs.get(rid)
        try:
            if kind == OPEN:
                self.runs[rid] = _Run(pickle.loads(payload))
            elif kind == CLOSE:
                self.runs.pop(rid, None)
                error = run.close(pickle.loads(payload)) if run is not None else None
                self.reply(rid, self.failed.pop(rid, None) or error, True)
            elif run is None:
                return                    # its opening failed: reported
            elif kind == CHANNEL:
                run.channels[cid] = pickle.loads(payload)
            elif kind == MESSAGE:
                run.message(cid, stamp, payload)
            elif kind == STREAM:
                run.stream(cid, stamp, *pickle.loads(payload))
            if run is not None and run.writer.error is not None:
                self._fail(rid, f'recording to {run.writer.path} failed: {run.writer.error}')
        except Exception as e:      # noqa: BLE001 - a bad frame spoils its run's file only
            self._fail(rid, f'recording failed: {type(e).__name__}: {e}')

    def finish_all(self) -> None:
        """The node ended without closing these: finished as interrupted."""
        for rid, run in list(self.runs.items()):
            error = run.close({'outcome': 'interrupted',
                               'message': 'the optimiser ended before the run did'})
            self.reply(rid, error, True)
        self.runs.clear()
