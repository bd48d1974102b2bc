"""dynamics_node: inverse dynamics of design candidates along the task's paths.

Subscribes to ``dimopt/path`` (dimopt_msgs/CartesianPath, latched; paths kept by id and
digest), ``dimopt/candidates`` and ``dimopt/candidate_batches``. For each candidate meant
for it (``evaluator`` empty or this node's name) it publishes one
``dimopt/torque_profiles`` answer (for a batch: one ``dimopt/profile_batches`` answer for
its designs, or one per group of them that fits the memory bound): the torques, the
candidate's objective, its gradient and per-row jacobians if asked, the peak torques,
feasibility and the reason; and, while someone subscribes, every row as
sensor_msgs/JointState on ``dimopt/joint_states``. Candidates that arrive together are
evaluated together, one vectorised call per path, material and request, in pieces that
keep the working memory under ``memory_mb``. Malformed input is answered as infeasible
with the reason (or, with no usable path, logged and counted); the node keeps serving.
"""
from __future__ import annotations

import sys
import threading
import time
from collections import Counter, OrderedDict

import numpy as np
from rclpy.node import Node

from ..core.errors import DimoptError
from ..core.score import evaluate_rows
from ..loop.config import DynamicsSettings
from ..wire import topics
from ..wire.batches import (Answers, BatchData, check_batch_ids, profile_batch_cdr,
                            read_batch, refused_batch_cdr)
from ..wire.candidates import candidate_values, check_ids
from ..wire.codec import codec
from ..wire.joint_states import joint_state_rows, row_stamps
from ..wire.paths import path_digest, path_from_msg
from ..wire.profiles import UNKNOWN_PATH, answer, infeasible
from .lane import Lane
from .main import run_node
from .params import accept, declare_settings, refuse, refuse_start_only, values


# per-row arrays in one ProfileBatch, at most (one design at least): at N = 100 000 a
# design's answer is 2.4 MB, and one message of many would hold the optimiser's GIL for
# seconds while it takes them
ANSWER_BYTES = 1 << 20
# settings the node's lanes and publishers are made with: refused when set at run time
START_ONLY = ('stream_joint_states', 'hot_path_thread', 'wire_codec')


class DynamicsNode(Node):
    def __init__(self) -> None:
        super().__init__('dynamics_node')
        self._names = declare_settings(self, DynamicsSettings)
        self.settings = DynamicsSettings(**values(self, DynamicsSettings, self._names))
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(lambda _: setattr(
            self, 'settings', DynamicsSettings(**values(self, DynamicsSettings, self._names))))
        self.name = self.get_fully_qualified_name()
        self.codec = codec(self.settings.wire_codec)
        self.paths: OrderedDict = OrderedDict()        # (path id, digest) -> Path
        self.served = 0
        self.rejected: Counter = Counter()
        self._lock = threading.Lock()
        self.create_subscription(topics.PATH.type, topics.PATH.name, self._on_path,
                                 topics.PATH.qos)
        self._profiles = self.create_publisher(topics.PROFILES.type, topics.PROFILES.name,
                                               topics.PROFILES.qos)
        self._states = self.create_publisher(
            topics.JOINT_STATES.type, topics.JOINT_STATES.name, topics.JOINT_STATES.qos) \
            if self.settings.stream_joint_states else None
        self._batches = self.create_publisher(topics.PROFILE_BATCHES.type,
                                              topics.PROFILE_BATCHES.name,
                                              topics.PROFILE_BATCHES.qos)
        self._lanes = [Lane(self, t.type, t.name, t.qos, serve, self.settings.hot_path_thread)
                       for t, serve in ((topics.CANDIDATES, self._on_candidates),
                                        (topics.CANDIDATE_BATCHES, self._on_batches))]

    def _validate(self, params):
        """A parameter set at run time: the settings it makes, checked; the ones the node's
        subscriptions and publishers are made with are refused (set them at start-up)."""
        fixed = refuse_start_only(params, START_ONLY)
        if fixed is not None:
            return fixed
        try:
            DynamicsSettings(**values(self, DynamicsSettings, self._names, params))
        except Exception as e:            # noqa: BLE001 - refused with the reason
            return refuse(str(e))
        return accept()

    def _reject(self, kind: str, reason: str) -> None:
        with self._lock:          # from the executor's thread and the lane's
            self.rejected[kind] += 1
            count = self.rejected[kind]
        self.get_logger().warning(f'rejected {kind} ({count} so far): {reason}')

    def _on_path(self, msg) -> None:
        try:
            path = path_from_msg(msg)
        except Exception as e:       # noqa: BLE001 - whatever a message holds, we go on
            self._reject('path', f'path {msg.path_id[:80]!r}: {e}')
            return
        with self._lock:
            key = (msg.path_id, path_digest(path))
            self.paths.pop(key, None)
            self.paths[key] = path
            while len(self.paths) > self.settings.max_paths:
                self.paths.popitem(last=False)

    def _path(self, path_id: str, digest: str):
        with self._lock:
            if digest:
                return self.paths.get((path_id, digest))
            found = [p for (i, _), p in self.paths.items() if i == path_id]
        return found[-1] if found else None

    def destroy_node(self) -> None:
        for lane in self._lanes:
            lane.close()
        super().destroy_node()

    def _held(self, c) -> str:
        """A ping's answer: 'ping' if this node holds the path it names."""
        held = not c.path_id or self._path(c.path_id, c.path_digest) is not None
        return 'ping' if held else f'{UNKNOWN_PATH} {c.path_id[:80]!r}'

    def _checked_path(self, c):
        check_ids(c)
        path = self._path(c.path_id, c.path_digest)
        if path is None:
            raise DimoptError(f'{UNKNOWN_PATH} {c.path_id!r}'
                              + (f' (digest {c.path_digest})' if c.path_digest else ''))
        return path

    def _on_batches(self, batch: list) -> None:
        """Every CandidateBatch waiting (CDR bytes) addressed to this node (a batch is
        always addressed: one for any node is refused): the pings answered first, then
        each batch evaluated as one group."""
        mine = []
        for data in batch:
            try:
                b = read_batch(data)
            except DimoptError as e:
                self._reject('candidate batch', str(e))
                continue
            if b.head.evaluator != self.name:
                if not b.head.evaluator:
                    self._reject('candidate batch', 'addressed to no node')
                continue
            if b.head.run_id.endswith('#ping'):
                self._batches.publish(refused_batch_cdr(b.head, b.ids, b.links, self.name,
                                                        self._held(b.head)))
            else:
                mine.append(b)
        if mine and self.settings.delay:
            time.sleep(self.settings.delay)      # a slow evaluator (benchmarks, tests)
        for b in mine:
            c = b.head
            try:
                path = self._checked_path(c)
                check_batch_ids(b)
                links, material = b.values()
            except Exception as e:       # noqa: BLE001 - answered with the reason
                self._reject('candidate batch', f'{c.run_id[:80]}: {e}')
                self._batches.publish(refused_batch_cdr(c, b.ids, b.links, self.name, str(e)))
                continue
            self._serve(path, material, c.want, list(zip(b.candidates(), links)), b)

    def _on_candidates(self, batch: list) -> None:
        """Every candidate waiting (CDR bytes), grouped and evaluated together."""
        groups: dict = {}
        for data in batch:
            try:
                c = self.codec.read_candidate(data)
            except DimoptError as e:
                self._reject('candidate', str(e))
                continue
            if c.evaluator and c.evaluator != self.name:
                continue
            if c.run_id.endswith('#ping'):       # the optimiser's handshake: ready?
                self._send(infeasible(c, self.name, self._held(c)))
                continue
            try:
                path = self._checked_path(c)
                links, material = candidate_values(c)
            except Exception as e:       # noqa: BLE001 - answered with the reason
                self._refuse(c, str(e))
                continue
            groups.setdefault((id(path), material, c.want), (path, []))[1].append((c, links))
        if groups and self.settings.delay:
            time.sleep(self.settings.delay)      # a slow evaluator (benchmarks, tests)
        for (_, material, want), (path, items) in groups.items():
            self._serve(path, material, want, items)

    def _send(self, profile) -> None:
        self._profiles.publish(self.codec.profile(profile))

    def _refuse(self, c, reason: str) -> None:
        self._reject('candidate', f'candidate {c.run_id[:80]}/{c.candidate_id}: {reason}')
        self._send(infeasible(c, self.name, reason))

    def _serve(self, path, material, want, items: list, batch=None) -> None:
        """Designs in groups whose per-row arrays kept for the answers (q, qd, qdd, tau and
        the jacobians asked for) stay under ``memory_mb`` too, each answered in turn (one
        ProfileBatch a group, for the designs of ``batch``: of at most ANSWER_BYTES of
        per-row arrays, so that long paths' answers go out while the next are computed)."""
        kept = path.samples * 8 * (12 + (18 if want.jacobians else 0))
        step = max(1, int(self.settings.memory_mb * 1e6 // kept))
        if batch is not None:
            per = path.samples * 8 * (3 + 9 * want.jacobians + 9 * want.motion
                                      + 3 * (want.objective == 'energy' and not want.motion))
            step = min(step, max(1, ANSWER_BYTES // per))
        for k in range(0, len(items), step):
            self._serve_group(path, material, want, items[k:k + step], batch)

    def _serve_group(self, path, material, want, items: list,
                     batch: BatchData | None = None) -> None:
        grad = self.settings.gradients
        try:
            ev, scores = evaluate_rows(path, np.array([links for _, links in items]),
                                       material, want.objective, want.gradient and grad,
                                       want.jacobians and grad, self.settings.memory_mb * 1e6)
        except Exception as e:           # noqa: BLE001 - every candidate still answered
            why = str(e) if isinstance(e, DimoptError) else f'{type(e).__name__}: {e}'
            if batch is not None:
                self._batches.publish(refused_batch_cdr(
                    batch.head, [c.candidate_id for c, _ in items],
                    [c.link_lengths for c, _ in items], self.name, why))
                return
            for c, _ in items:
                self._refuse(c, why)
            return
        stamp = self.get_clock().now().nanoseconds      # the streams start from it
        if batch is not None:
            self._batches.publish(profile_batch_cdr(
                batch.head, [c.candidate_id for c, _ in items],
                [c.link_lengths for c, _ in items], self.name, path.samples,
                Answers(scores.feasible, scores.reasons, scores.value, scores.peak,
                        scores.gradient, ev.tau, ev.q, ev.qd, ev.qdd, ev.dtau),
                path.times, stamp))
            with self._lock:
                self.served += len(items)
        for i, (c, _) in enumerate(items if batch is None else ()):
            self._send(answer(
                c, self.name, path.samples, ev.tau[i], scores.value[i],
                scores.gradient[i] if scores.gradient is not None else None,
                scores.peak[i], bool(scores.feasible[i]), scores.reasons[i], path.times,
                ev.q[i], ev.qd[i], ev.qdd[i], ev.dtau[i] if ev.dtau is not None else None,
                stamp))
            with self._lock:
                self.served += 1
        if self._states is None or self._states.get_subscription_count() == 0:
            return
        for i, (c, _) in enumerate(items):      # the group's answers first, then its stream
            if scores.feasible[i]:
                try:
                    for data in joint_state_rows(f'{c.run_id}/{c.candidate_id}',
                                                 row_stamps(stamp, path.times), ev.q[i],
                                                 ev.qd[i], ev.tau[i]):
                        self._states.publish(data)
                except Exception as e:    # noqa: BLE001 - the stream must not stop the loop
                    self._reject('stream', f'joint states of {c.run_id}/{c.candidate_id} '
                                 f'not published: {e}')
                    return


def main(args=None) -> int:
    return run_node('dynamics_node', DynamicsNode, __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
