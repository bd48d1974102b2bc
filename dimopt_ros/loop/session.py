"""One run of the optimiser: its paths, the search through the graph, the check of the
optimum against the in-process model, status, feedback, result and visuals, and its
recording. ROS-aware but not a node: the node hands it its ports (publish functions, the
graph, the paths it knows, the recorders) and forwards every torque profile it takes.

The recording holds what this node published (candidates, status, result, visuals) and
what it took (the paths of the run, the answers it accepted, without their per-row
jacobians: derived data), and the joint-state stream of every distinct design answered
(built by the recorder from the answers; of the best design only, or none, if the run
says so or the streams would exceed ``joint_states_max_rows``).

Over 300 lines: one run from its request to its finished file is one story, told in the
order it happens (paths, recording, handshake, search, check, result, visuals, close).
"""
from __future__ import annotations

import json
import math
import threading
import time
import traceback
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Callable, Optional

import numpy as np

from .. import __version__
from ..core.errors import DimoptError, EvaluationError
from ..core.search import Problem, descent_gap, optimize
from ..core.task import Task, TaskPath
from ..recording.files import create_exclusive, recording_path
from ..wire.codec import codec
from ..wire.profiles import profile_cdr
from ..wire.results import result_msg, status_msg
from .evaluator import GraphEvaluator
from .jobs import Job
from .paths import KnownPath, PathBook

if TYPE_CHECKING:
    from ..recording.process import Recorders, RemoteRecorder

# a status not sent yet: (state, stage, rounds, evaluations, best links, best objective,
# message), the arguments of status_msg after the run id
Status = tuple[str, str, int, int, Any, Any, str]

RESERVE_PER_ROW = 100        # bytes of a recording per path row and design, about
RESERVE_DESIGNS = 150        # designs a run is reserved room for, without a budget
RESERVE_MAX = 256 << 20      # bytes reserved at most (beyond: write errors are reported)
DELIVERY_WAIT = 1.0          # [s] the visuals wait at most this for the result to be taken
KINKED = ('peak', 'energy')  # objectives with kinks (max over rows, |tau . qd|)
KINKED_GAIN = 1e-6           # what a local search may still gain at their optimum, relative


@dataclass
class Ports:
    """What a run uses of its node."""

    publish: dict                        # key -> callable(msg or bytes)
    topics: dict                         # key -> (absolute name, type name, qos yaml)
    evaluators: Callable[[], list]
    handshake: Callable                  # (run id, cancelled, paths) -> nodes or None
    batched: Callable[[], set]           # the nodes of the last handshake sent batches
    paths: PathBook
    trajectory_paths: Callable           # (timeout) -> (path ids, weights)
    recorders: Recorders
    log: Any                             # the node's logger
    now: Callable[[], float]             # [s] the node's clock
    exact: Callable                      # msg -> its CDR bytes (no padding)
    urdf: Callable                       # (design, material) -> its URDF
    visuals: Callable                    # (design, entries, material, stamp, frame, urdf,
    #                                      motion) -> {key: msg, 'motion': [(t [s], CDR)]}


class RunSession:
    def __init__(self, job: Job, ports: Ports) -> None:
        assert job.config is not None        # a job that runs has its config
        self.job, self.cfg, self.ports = job, job.config, ports
        self.run_id = self.cfg.run_id
        self.started = time.time()
        self.evaluator: Optional[GraphEvaluator] = None
        self.recorder: Optional[RemoteRecorder] = None
        self.problem: Optional[Problem] = None
        self._checker: Optional[Problem] = None    # the in-process model (verify)
        self.frame_id = ''
        self._status: Optional[Status] = None      # a status not sent yet
        self._feedback_at = 0.0
        self._closed = threading.Event()
        self.stage = 'queued'

    # -- from other threads -----------------------------------------------------------
    def cancel(self, why: str) -> None:
        self.job.cancelled.set()
        if self.evaluator is not None:
            self.evaluator.cancel()

    def on_profiles(self, profiles: list) -> None:
        """Answers taken from DDS (ProfileData), from the lane's thread."""
        evaluator = self.evaluator
        if evaluator is not None:
            evaluator.on_profiles(profiles)

    # -- recording -----------------------------------------------------------------------
    def _record(self, key: str, data: bytes) -> None:
        if self.recorder is not None:
            topic, type_name, qos = self.ports.topics[key]
            self.recorder.record(topic, type_name, qos, data, time.time_ns())

    def _accepted(self, p) -> None:
        """An answer taken (ProfileData): recorded as its TorqueProfile, without the
        jacobians (derived data); one of a ProfileBatch as the TorqueProfile it stands for."""
        if self.recorder is None:
            return
        raw = p.raw
        if p.torque_jacobian.size or not raw:
            raw = profile_cdr(p._replace(torque_jacobian=np.zeros(0)))
        self._record('profiles', raw)
        if p.feasible and self.cfg.loop.record_joint_states == 'all':
            self._stream(p.path_id)

    def _stream(self, path_id: str) -> None:
        assert self.recorder is not None     # called when recording
        topic, type_name, qos = self.ports.topics['joint_states']
        self.recorder.record_stream(topic, type_name, qos, self.ports.topics['profiles'][0],
                                    path_id, self.cfg.material.elbow, time.time_ns())

    def _open_recording(self, entries: list) -> None:
        loop = self.cfg.loop
        path = recording_path(loop.bag_dir, self.run_id)
        designs = self.cfg.search.max_evaluations or RESERVE_DESIGNS
        rows = sum(e.path.samples for e in entries)
        stream = min(rows * designs, loop.joint_states_max_rows) \
            if loop.record_joint_states != 'off' else 0
        reserve = min(1_000_000 + RESERVE_PER_ROW * rows * designs + 250 * stream,
                      RESERVE_MAX)
        import os
        os.close(create_exclusive(path, reserve))
        self.recorder = self.ports.recorders.open(path, {
            'run_id': self.run_id, 'settings': self.cfg.settings_json(),
            'task': self._task_json(entries), 'seed': self.cfg.search.seed,
            'package_version': __version__, 'started_ns': time.time_ns(),
            'outcome': 'running'}, loop.joint_states_max_rows)
        for e in entries:
            self._record('path', e.raw)

    # -- the run -----------------------------------------------------------------------
    def _entries(self) -> tuple[list, tuple]:
        cfg, ports = self.cfg, self.ports
        ids, weights = cfg.path_ids, cfg.weights
        for pid, _, _ in cfg.goal_paths:
            ids = ids + (pid,)
        if not ids:
            self.stage = 'waiting'
            ids, weights = ports.trajectory_paths(cfg.loop.path_timeout)
        entries = ports.paths.wait(ids, cfg.loop.path_timeout, self.job.cancelled.is_set)
        return entries, tuple(weights) if weights else (1.0,) * len(entries)

    def _task_json(self, entries: list, weights=None) -> list:
        weights = weights or (1.0,) * len(entries)
        return [{'path_id': e.path_id, 'source': e.source, 'frame_id': e.frame_id,
                 'start': e.path.positions[0].tolist(), 'goal': e.path.positions[-1].tolist(),
                 'duration': e.path.duration, 'rows': e.path.samples,
                 'profile': e.path.spec.profile if e.path.spec else '', 'weight': w}
                for e, w in zip(entries, weights)]

    def run(self) -> None:
        cfg, ports = self.cfg, self.ports
        entries: list[KnownPath]
        weights: tuple[float, ...]
        result, message, outcome, entries, weights = None, '', 'failed', [], ()
        try:
            entries, weights = self._entries()
            self.frame_id = entries[0].frame_id
            if cfg.loop.record:
                self._open_recording(entries)
            self.stage = 'handshake'
            nodes = ports.handshake(self.run_id, self.job.cancelled.is_set,
                                    [(e.path_id, e.digest) for e in entries])
            self.evaluator = GraphEvaluator(
                self.run_id, [(e.path_id, e.digest, e.path) for e in entries], cfg.material,
                cfg.search.objective, self._send_candidate, ports.evaluators,
                cfg.loop.timeout, cfg.loop.retries, nodes, self._accepted, self._flush_status,
                codec(cfg.loop.wire_codec), self._send_batch, ports.batched())
            task = Task(tuple(TaskPath(e.path, w) for e, w in zip(entries, weights)),
                        torque_limits=cfg.loop.limits())
            if cfg.loop.verify != 'off':
                self._checker = Problem(task, cfg.material, cfg.search)
            self.problem = Problem(task, cfg.material, cfg.search, self.evaluator,
                                   observer=self._observe)
            if self.job.cancelled.is_set():
                raise EvaluationError('run cancelled')
            result = optimize(self.problem)
            self._verify(task, result)
            message, outcome = result.message, 'succeeded'
        except (DimoptError, OSError) as e:
            message = f'run failed: {e}'
            if self.job.cancelled.is_set():
                outcome = getattr(self.job, 'outcome', 'cancelled')
                message = f'run {outcome}: {getattr(self.job, "why", "")}'
            result = None
        except Exception as e:      # noqa: BLE001 - the node keeps serving
            message = f'run failed: {type(e).__name__}: {e}'
            ports.log.error(f'run {self.run_id}: {traceback.format_exc()}')
            result = None
        self._finish(result, message, outcome, entries, weights)

    def _verify(self, task, result) -> None:
        """Trust but verify: by the in-process model, every design's objective must be the
        evaluators' (every design answered re-scored without gradients: a forged or faulty
        answer that hid a basin or made one up shows there, not only one at the optimum),
        and no descent may be left from the optimum (a forged gradient shows there): the
        quadratic model at the optimum in the tangent space of the constraints that bind
        there (:func:`~dimopt_ros.core.search.descent_gap`, one round of 1 + n designs)
        must promise less than ``verify_gain``; if it does not (or with torque limits, or
        the kinked ``peak`` and ``energy``, where a local search may gain up to
        :data:`KINKED_GAIN`), a local search from the optimum decides."""
        loop = self.cfg.loop
        tol, how, gain = loop.verify_tolerance, loop.verify, loop.verify_gain
        if how == 'off':
            return
        search = self.cfg.search
        x = np.asarray(result.links if search.optimize_a1 else result.links[1:])
        self._check_answers()
        problem = self._checker
        assert problem is not None           # made for every run that verifies
        kinked = search.objective in KINKED
        smooth = task.torque_limits is None and not kinked
        if kinked:                   # a local search finds crumbs at a kink's optimum
            gain = max(gain, KINKED_GAIN)
        if how == 'optimum' and result.converged and smooth:
            local, gap = descent_gap(problem, x)
        else:
            local, gap = problem.objective_at(result.links), math.inf
        how = 'optimum' if how == 'search' else how
        scale = max(abs(local), 1e-300)
        if not abs(local - result.objective) <= tol * scale:
            raise DimoptError(
                f'the evaluators\' {result.objective_name} at the optimum, '
                f'{result.objective:.10g}, differs from the in-process model\'s, '
                f'{local:.10g}, by more than verify_tolerance {tol:g} (a faulty dynamics '
                'node, or one of another model: set verify:=off)')
        if how != 'optimum' or not result.converged or gap <= gain * scale:
            return
        polished = optimize(Problem(task, self.cfg.material, replace(
            search, method='slsqp', initial=tuple(x), max_evaluations=0)))
        if polished.objective < local - gain * scale:
            raise DimoptError(
                f'the in-process model finds a better design than the evaluators\' '
                f'optimum: {result.objective_name} {polished.objective:.10g} at '
                f'{[round(v, 6) for v in polished.links]} against {local:.10g} (answers '
                'that misled the search: a faulty or forged dynamics node)')

    def _check_answers(self) -> None:
        """Raise DimoptError if the in-process model's objective of a design of the
        search's history differs from the evaluators' by more than ``verify_tolerance``
        (relative), or one of them says the design cannot follow the paths and the other
        does not (one round of every design, without gradients; re-scoring each round
        while the next is out bought less than 5 %: the README's benchmarks)."""
        problem, checker = self.problem, self._checker
        assert problem is not None and checker is not None   # called when verifying
        history = problem.history
        if not history:
            return
        tol = self.cfg.loop.verify_tolerance
        links = np.array([r.links for r in history])
        theirs = np.array([math.inf if r.objective is None else r.objective
                           for r in history])
        mine = checker.objectives_at(links)
        same = np.where(np.isinf(mine) | np.isinf(theirs), mine == theirs,
                        np.abs(mine - theirs) <= tol * np.maximum(np.abs(mine), 1e-300))
        if same.all():
            return
        k = int(np.flatnonzero(~same)[0])
        raise DimoptError(
            f'the evaluators\' {self.cfg.search.objective} of design '
            f'{[round(v, 6) for v in links[k]]}, {theirs[k]:.10g}, differs from the '
            f'in-process model\'s, {mine[k]:.10g}, by more than verify_tolerance {tol:g} '
            f'({int((~same).sum())} of {len(history)} designs: a faulty or forged dynamics '
            'node, or one of another model: set verify:=off)')

    def _send_candidate(self, out) -> None:
        """Publish a candidate (CDR bytes, or a message with ``wire_codec:=rclpy``)."""
        self.ports.publish['candidates'](out)
        if self.recorder is not None:
            self._record('candidates', out if isinstance(out, bytes) else self.ports.exact(out))

    def _send_batch(self, data: bytes, singles) -> None:
        """Publish a CandidateBatch (CDR bytes); recorded as its designs' candidates."""
        self.ports.publish['candidate_batches'](data)
        if self.recorder is not None:
            for one in singles():
                self._record('candidates', one if isinstance(one, bytes) else
                             self.ports.exact(one))

    def _observe(self, problem) -> None:
        """After each round: its status, sent once the next round is out (while the
        dynamics nodes work on it) or when the run ends; feedback, throttled."""
        best = problem.best()
        self.stage = problem.stage if hasattr(problem, 'stage') else 'search'
        self._status = ('running', self.stage, problem.batches, problem.evaluations,
                        best.links if best else None, best.objective if best else 0.0, '')
        now = time.monotonic()
        if self.job.on_feedback is not None and \
                now - self._feedback_at >= self.cfg.loop.feedback_period:
            self._feedback_at = now
            self.job.on_feedback(self._status)

    def _flush_status(self) -> None:
        pending, self._status = self._status, None
        if pending is not None:
            msg = status_msg(self.run_id, *pending, stamp=self.ports.now(),
                             frame_id=self.frame_id)
            self.ports.publish['status'](msg)
            if self.recorder is not None:      # (its exact bytes cost 0.1 ms)
                self._record('status', self.ports.exact(msg))

    def _finish(self, result, message: str, outcome: str, entries: list, weights) -> None:
        """The run's end: final status and result (published at once), then the visuals
        of the optimum, the recording closed (the requester told once it is finished)."""
        ports, problem, ev = self.ports, self.problem, self.evaluator
        counts = dict(ev.counts) if ev else {}
        self._flush_status()
        early = self.recorder.error if self.recorder is not None else None
        if early and result is not None:
            result, message, outcome = None, f'run failed: {early}', 'failed'
        urdf = ports.urdf(result.links, self.cfg.material) if result is not None else ''
        best = problem.best() if problem is not None else None
        self._status = (outcome, 'final', problem.batches if problem else 0,
                        problem.evaluations if problem else 0,
                        best.links if best else None, best.objective if best else 0.0, message)
        self._flush_status()
        msg = result_msg(self.run_id, result, outcome, message, counts,
                         json.dumps(self.cfg.settings_json()),
                         json.dumps(self._task_json(entries, weights)), urdf,
                         self.started, time.time(), ports.now(), self.frame_id,
                         self.recorder.path if self.recorder is not None else '')
        ports.publish['result'](msg)
        done = (f'run {self.run_id} ({self.cfg.search.method} on '
                f'{", ".join(e.path_id for e in entries) or "-"}) {outcome}: {message}')
        if self.recorder is None:         # the requester is told now; the visuals follow
            self.job.on_done(msg)
            # once the requester's thread has taken the result: this one would hold the GIL
            self.job.delivered.wait(DELIVERY_WAIT)
            ports.log.info(done)          # (0.5-1 ms: after the result is delivered)
            self._visuals(result, entries, urdf)
            return
        ports.log.info(done)
        shown = self._visuals(result, entries, urdf)
        motion = shown.pop('motion', [])
        for key, vmsg in shown.items():
            self._record(key, ports.exact(vmsg))
        topic, type_name, qos = ports.topics['motion']
        now = time.time_ns()
        for t, frame in motion:           # the arm moving, at its path's times from now
            self.recorder.record(topic, type_name, qos, frame, now + int(t * 1e9))
        if result is not None and self.cfg.loop.record_joint_states == 'best':
            self._record_best_stream(result.links, entries[0])
        self._record('result', ports.exact(msg))
        self.recorder.close({
            'outcome': outcome, 'message': message, 'finished_ns': time.time_ns(),
            'evaluations': problem.evaluations if problem else 0,
            'links': list(result.links) if result else None,
            'objective': result.objective if result else None,
            'evaluations_per_node': counts,
            'ignored_profiles': dict(ev.ignored) if ev else {}},
            lambda error: self._recorded(error, msg, self.job.on_done))

    def _visuals(self, result, entries: list, urdf: str) -> dict:
        """The optimum's visuals, published (after the result: nobody waits for them), and
        returned with the arm's motion (CDR frames) when recording."""
        if result is None:
            return {}
        try:
            out = self.ports.visuals(result.links, entries, self.cfg.material, self.ports.now(),
                                     self.frame_id, urdf, self.recorder is not None)
        except DimoptError as e:
            self.ports.log.warning(f'run {self.run_id}: no visuals: {e}')
            return {}
        for key, vmsg in out.items():
            if key != 'motion':
                self.ports.publish[key](vmsg)
        return out

    def _record_best_stream(self, links, entry) -> None:
        """``record_joint_states:=best``: the joint-state stream of the optimum only (on
        the task's first path, by the in-process model the optimum was checked with)."""
        from ..core.evaluate import evaluate
        from ..wire.joint_states import joint_state_rows, row_stamps
        ev = evaluate(entry.path, links, self.cfg.material)
        assert self.recorder is not None     # called when recording
        topic, type_name, qos = self.ports.topics['joint_states']
        now = time.time_ns()
        for k, data in enumerate(joint_state_rows(f'{self.run_id}/best',
                                                  row_stamps(now, entry.path.times),
                                                  ev.q[0], ev.qd[0], ev.tau[0])):
            self.recorder.record(topic, type_name, qos, data, now + k)

    def _recorded(self, error: Optional[str], msg, done) -> None:
        """The recording is finished (``error`` None) or failed: then the requester's
        result says so, and a status on dimopt/status (the result topic had it first)."""
        if error is not None:
            self.ports.log.error(f'run {self.run_id}: {error}')
            self.ports.publish['status'](status_msg(
                self.run_id, 'failed', 'recording', 0, 0, None, 0.0,
                f'recording failed: {error}', stamp=self.ports.now(), frame_id=self.frame_id))
            msg.success = False
            msg.outcome = 'failed'
            msg.message = f'recording failed: {error}'
        done(msg)
