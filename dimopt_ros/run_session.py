"""One optimisation run of the optimiser node: the search, its evaluator over the graph,
its status and result, and its recording. ROS-aware but not a node: the node hands it
publish functions and forwards every message its raw subscriptions take from DDS.

The recording holds the loop's messages as DDS carried them, filtered to this run: what
the node receives (path, torque profiles, and its own result, heard back) as the raw
bytes its subscriptions took; what it sends (candidates, status) as the bytes it
publishes; and the joint-state stream of every feasible profile (``frame_id`` =
``<run id>/<candidate id>``), built from the profile as the dynamics node builds the
stream it publishes (the same bytes: the stamps come from the profile's header), so the
file holds the stream without the optimiser taking 100 DDS messages per evaluation.
"""
from __future__ import annotations

import json
import os
import threading
import time
from typing import Callable, Optional

from . import __version__
from .conversions import path_from_msg, result_to_msg, status_to_msg
from .core.errors import DimoptError
from .core.evaluate import Material
from .core.search import Problem, SearchSettings, optimize
from .graph_evaluator import GraphEvaluator
from .interfaces import LOOP_TOPICS
from .recording.errors import RecordingError
from .recording.writer import RunRecorder

SEARCH = ('method', 'objective', 'margin', 'a1', 'optimize_a1', 'seed')
MATERIAL = ('mass_per_length', 'radius', 'gravity', 'elbow')
# the optimiser node's parameters: (name, default, description, low, high)
PARAMETERS = (
    ('method', 'global', 'search: global, slsqp or dfp', None, None),
    ('objective', 'effort', 'effort, peak, rms or energy', None, None),
    ('margin', 0.0, 'fraction of reach kept clear of singularities', 0.0, 0.5),
    ('a1', 1.0, 'length of link 1 [m]', 1e-6, 1e3),
    ('optimize_a1', False, 'optimise a1 too (slsqp, dfp)', None, None),
    ('seed', 0, 'seed of the search', -2 ** 63, 2 ** 63 - 1),
    ('mass_per_length', 1.0, 'link mass per length [kg/m]', 1e-9, 1e9),
    ('radius', 0.1, 'link radius [m]', 1e-9, 1e3),
    ('gravity', 0.0, 'gravity along -z0 [m/s^2]; 0 = off', 0.0, 1e3),
    ('elbow', 'up', 'inverse-kinematics branch: up or down', None, None),
    ('timeout', 5.0, 'seconds to wait for an answer before re-sending', 1e-3, 1e4),
    ('retries', 3, 're-sends of a missing answer before the run fails', 0, 1000),
    ('path_timeout', 30.0, 'seconds to wait for the path', 0.0, 1e5),
    ('autostart', False, 'start one run as soon as the path is in', None, None),
    ('run_id', '', 'id of the autostarted run; empty = generated', None, None),
    ('record', True, 'record every run to MCAP', None, None),
    ('record_joint_states', True, 'record the joint-state stream of every feasible torque '
     'profile too (built from the profile, as the dynamics node streams it)', None, None),
    ('bag_dir', 'bags', 'folder of the recordings', None, None))


class RunSession:
    """``run()`` is called in a worker thread; ``on_message`` from the executor."""

    def __init__(self, run_id: str, settings: dict, topics: dict, publish: dict,
                 evaluators: Callable[[], list], timeout: float, retries: int,
                 bag_dir: Optional[str], log, record_stream: bool = True,
                 open_recorder: Callable = RunRecorder) -> None:
        self.run_id, self.settings, self.topics = run_id, settings, topics
        self.record_stream = record_stream
        self.publish, self.log = publish, log
        self.evaluators, self.timeout, self.retries = evaluators, timeout, retries
        self.started = time.time()
        self.evaluator: Optional[GraphEvaluator] = None
        self.recorder = None      # a RunRecorder, or a RemoteRecorder of the node's process
        self._result_heard = threading.Event()
        self._outcome: Optional[dict] = None      # set once the result is out
        self._cancelled = False
        self._pending: Optional[tuple] = None     # a status not sent yet
        self._unrecorded: list = []               # candidates sent, to record
        self.path = os.path.join(bag_dir, f'{run_id}.mcap') if bag_dir else ''
        if self.path:
            self.recorder = open_recorder(self.path, {
                'run_id': run_id, 'settings': settings, 'seed': settings.get('seed'),
                'package_version': __version__, 'started_ns': time.time_ns(),
                'outcome': 'running'})

    def _ours(self, key: str, msg) -> bool:
        return getattr(msg, 'run_id', None) == self.run_id   # the path: see run()

    def on_messages(self, key: str, spec, items: list) -> None:
        """Messages of topic ``key`` (``spec`` = (class, topic, qos)) as DDS gave them,
        taken at once: ``[(CDR bytes, message)]``; recorded with one call."""
        if key == 'profiles' and self.evaluator is not None:
            for _, msg in items:
                self.evaluator.on_profile(msg)
        if self.recorder is None or not items:
            return
        streamed = key == 'profiles' and self.record_stream
        ours = [(data, time.time_ns(), streamed and bool(msg.feasible))
                for data, msg in items if self._ours(key, msg)]
        if ours:
            js = LOOP_TOPICS['joint_states']     # the stream a feasible profile stands for
            self.recorder.record_batch(self.topics[key], spec[0], ours, spec[2],
                                       (self.topics['joint_states'], js[0], js[2]))
            if key == 'result':
                self._result_heard.set()

    def cancel(self, why: str) -> None:
        """Stop the run (e.g. the node is shutting down); the recording is finished, as
        interrupted unless the run had ended already."""
        self._cancelled = True      # first: the search, stopped, must not say it ended
        if self.evaluator is not None:
            self.evaluator.cancel()
        if self.recorder is not None:
            self._close({'outcome': 'interrupted', 'message': why})

    def _close(self, outcome: dict, wait: bool = True) -> None:
        """Finish the recording; unless ``wait``, the recorder finishes the file while
        the node goes on (the next run), and an error is logged once it is known."""
        def done(error: Optional[str]) -> None:
            if error is not None:
                self.log.error(f'run {self.run_id}: {error}')
        try:
            self.recorder.close(self._outcome or outcome, on_done=None if wait else done)
        except RecordingError as e:
            done(str(e))

    # -- the worker -----------------------------------------------------------------
    def _send(self, key: str, msg) -> None:
        """Publish ``msg`` (a message) on ``key`` and record it."""
        self.publish[key](msg)
        if self.recorder is not None:
            self.recorder.record(self.topics[key], msg, LOOP_TOPICS[key][2])

    def _send_candidate(self, data: bytes) -> None:
        """Publish a candidate's CDR bytes; recorded with its batch (:meth:`_idle`)."""
        self.publish['candidates'](data)
        if self.recorder is not None:
            self._unrecorded.append((data, time.time_ns(), False))

    def _idle(self) -> None:
        """Once a batch is out, while the dynamics nodes work on it (and at the end): its
        candidates recorded with one call, the last batch's status sent."""
        if self._unrecorded:
            items, self._unrecorded = self._unrecorded, []
            spec = LOOP_TOPICS['candidates']
            self.recorder.record_batch(self.topics['candidates'], spec[0], items, spec[2])
        self._flush_status()

    def _status(self, state: str, problem: Optional[Problem], message: str = '') -> None:
        self._observe(problem, state, message)
        self._flush_status()

    def _observe(self, problem: Optional[Problem], state: str = 'running',
                 message: str = '') -> None:
        """After each batch: its status, sent by :meth:`_flush_status` once the next
        batch is out (while the dynamics nodes work on it) or when the run ends."""
        best = problem.best() if problem is not None else None
        self._pending = (state, problem.batches if problem else 0,
                         problem.evaluations if problem else 0, best.links if best else None,
                         best.objective if best else 0.0, message)

    def _flush_status(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            self._send('status', status_to_msg(self.run_id, *pending))

    def _drain(self, limit: float = 5.0) -> None:
        """Until our result came back through DDS (to be recorded), at most ``limit``."""
        self._result_heard.wait(limit)

    def run(self, path_msg, path_spec, path_raw: bytes, nodes: Optional[list] = None) -> None:
        """The run on ``path_msg`` (recorded once, as the bytes ``path_raw``), served by
        the dynamics nodes ``nodes`` (the handshake's; None: looked up)."""
        s, result, problem, message = self.settings, None, None, ''
        try:
            material = Material(**{k: s[k] for k in MATERIAL})
            search = SearchSettings(**{k: s[k] for k in SEARCH})
            if path_msg is None:
                raise DimoptError('no path received on dimopt/path within path_timeout')
            if self.recorder is not None:
                self.recorder.record_raw(self.topics['path'], path_spec[0], path_raw,
                                         path_spec[2])
            path = path_from_msg(path_msg)
            self.evaluator = GraphEvaluator(
                self.run_id, path_msg.path_id, material,
                self._send_candidate, self.evaluators, self.timeout, self.retries, nodes,
                self._idle)
            problem = Problem(path, material, search, self.evaluator, self._observe)
            result = optimize(problem)
            message = result.message
        except DimoptError as e:
            message = f'run failed: {e}'
            self.log.error(f'run {self.run_id}: {message}')
        counts = dict(self.evaluator.counts) if self.evaluator else {}
        self._idle()              # the last batch's status (and re-sent candidates)
        state = 'succeeded' if result is not None else 'failed'
        self._status(state, problem, message)
        outcome = {
            'outcome': state, 'message': message,
            'finished_ns': time.time_ns(),     # the run's end, not the file's
            'evaluations': problem.evaluations if problem else 0,
            'links': list(result.links) if result else None,
            'objective': result.objective if result else None,
            'evaluations_per_node': counts,
            'ignored_profiles': dict(self.evaluator.ignored) if self.evaluator else {}}
        if not self._cancelled:      # else the file says interrupted (cancel() closes it)
            self._outcome = outcome
        self.publish['result'](result_to_msg(
            self.run_id, result, message, counts,
            json.dumps(result.settings if result else s), self.started, time.time(),
            self.path, result.history if result is not None else ()))
        if self.recorder is not None:
            self._drain()
            self._close(self._outcome or outcome, wait=False)    # not waited for
        # one line a run, once it is over (rclpy's logger costs 0.2 ms a line)
        self.log.info(f'run {self.run_id} ({s.get("method")} on path '
                      f'{path_msg.path_id if path_msg is not None else "-"}) {state}: {message}')
