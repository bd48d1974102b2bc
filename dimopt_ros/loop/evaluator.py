"""Evaluations through the ROS graph: the search's evaluator, served by dynamics nodes.

:class:`GraphEvaluator` is called by the core's search (from the run's worker thread) with
a round of designs; it publishes one DesignCandidate per design and path of the task,
spread over the dynamics nodes it sees (to a node that answered the handshake's batch
ping: one CandidateBatch per path for the designs it is given, when more than one; re-sends
go one by one), and blocks until every answer is in. An answer
is taken only if it is for a candidate of this round (run id, candidate id), from the
node it was addressed to, for the same design and path, of the sizes the path needs,
finite, and with an objective that its own torques give; anything else is counted and
ignored (a malformed answer also makes its node avoided, like a silent one, and its
candidate is asked again elsewhere). A missing answer is re-sent (to another node when
there is one) after ``timeout`` seconds; after ``retries`` re-sends the round fails with
:class:`~dimopt_ros.core.errors.EvaluationError`, as it does at once when a node answers
that it does not hold the path (it lost it: a dynamics node keeps its latest paths). The
objective is recomputed from the torques by the core; the gradient is the answers' own
(None if an evaluator gives none: the search then goes on without).

A malformed answer does not end its candidate: it is counted, its node avoided, and the
candidate is also sent to another node; a valid answer from any node it was sent to
completes it (a node answering garbage under another's name - DDS does not tell rclpy
who sent a message - then delays a round but does not fail it).
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Callable, Optional

import numpy as np

from ..core.errors import DimoptError, EvaluationError
from ..core.objective import objective
from ..core.score import PathScores
from ..wire.batches import MAX_DESIGNS, batch_cdr
from ..wire.candidates import Want
from ..wire.codec import CdrCodec
from ..wire.profiles import UNKNOWN_PATH, check_profile, stack

NAMES_TTL = 0.5      # [s] how long a graph query of the dynamics nodes is reused
MATCH = 1e-9         # relative: an answer's objective must be what its torques give


class _Sent:
    """One candidate of the round in flight: the nodes it was sent to (the last one is
    ``node``)."""

    __slots__ = ('k', 'i', 'links', 'node', 'nodes', 'answer')

    def __init__(self, k: int, i: int, links, node: str) -> None:
        self.k, self.i, self.links, self.answer = k, i, links, None
        self.node, self.nodes = node, {node}


class GraphEvaluator:
    _malformed: list[int]                  # candidate ids answered malformed (this round)

    def __init__(self, run_id: str, paths: list, material, objective_name: str,
                 publish: Callable[[bytes], None], evaluators: Callable[[], list],
                 timeout: float, retries: int, nodes: Optional[list] = None,
                 accepted: Callable = lambda p: None,
                 idle: Callable[[], None] = lambda: None, codec=CdrCodec,
                 publish_batch: Optional[Callable] = None, batched=()) -> None:
        """``paths``: the task's ``[(path id, digest, Path)]``; ``nodes``: the dynamics
        nodes just seen (the handshake's), if known; ``accepted(ProfileData)``: each
        answer taken (to record it); ``idle()``: work to do once a round is out;
        ``batched``: the nodes sent CandidateBatches, by ``publish_batch(bytes, singles)``
        (``singles()``: the batch's designs as DesignCandidate bytes, to record them)."""
        self.run_id, self.paths, self.material = run_id, paths, material
        self.objective_name = objective_name
        self._publish, self._evaluators = publish, evaluators
        self.timeout, self.retries = timeout, retries
        self._accepted, self._idle, self._codec = accepted, idle, codec
        self._publish_batch = publish_batch
        self._batched = set(batched) if publish_batch is not None else set()
        self._cond = threading.Condition()
        self._sent: dict = {}                  # candidate id -> _Sent (this round)
        self._missing = 0
        self._next_id = 0
        self._rr = 0
        self._suspect: set = set()
        self._seen: Optional[tuple] = (time.monotonic(), sorted(nodes)) if nodes else None
        self._pinged = bool(nodes)
        self._want = Want(objective_name)
        self.counts: Counter = Counter()       # answers taken per dynamics node
        self.ignored: Counter = Counter()      # foreign / stale / duplicate / forged / ...
        self.cancelled = False
        self.gradient_missing = False
        self._lost: Optional[tuple] = None     # (node, path id): a node lost a path

    # -- from the lane's thread ------------------------------------------------------
    def on_profile(self, p) -> bool:
        """Take or ignore one answer (ProfileData); True if taken."""
        return bool(self.on_profiles([p]))

    def on_profiles(self, answers: list) -> list:
        """Take or ignore answers (ProfileData, e.g. a ProfileBatch's); the ones taken.
        Their objectives are checked against their torques together, path by path."""
        with self._cond:
            ok = []
            for p in answers:
                why = self._check(p)
                if why:
                    self.ignored[why] += 1
                    continue
                ok.append(p)
            # the first valid answer of a candidate is taken (a forged one ahead of it in
            # the same call, failing its objective, does not make the true one a duplicate)
            valid = {id(p) for p in self._objectives_match(ok)}
            taken, seen = [], set()
            for p in ok:
                if id(p) not in valid:
                    continue
                if p.candidate_id in seen:
                    self.ignored['duplicate'] += 1
                    continue
                seen.add(p.candidate_id)
                taken.append(p)
            for p in taken:
                self._sent[p.candidate_id].answer = p
                self.counts[p.evaluator] += 1
                self._suspect.discard(p.evaluator)
                self._missing -= 1
            if taken and self._missing == 0:    # wake the search once, not once per answer
                self._cond.notify_all()
        for p in taken:
            self._accepted(p)
        return taken

    def _check(self, p) -> str:
        """Why answer ``p`` is not taken ('' if it may be, its objective aside)."""
        if p.run_id != self.run_id:
            return 'foreign'
        sent = self._sent.get(p.candidate_id)
        if sent is None:
            return 'stale'
        if sent.answer is not None:
            return 'duplicate'
        if all(sent.nodes) and p.evaluator not in sent.nodes:
            return 'not addressed to its evaluator'
        path_id, _, path = self.paths[sent.k]
        if p.path_id != path_id or np.asarray(p.link_lengths).tobytes() != \
                sent.links.tobytes():
            return 'mismatched'
        if not p.feasible and p.reason.startswith(UNKNOWN_PATH):
            self._lost = (p.evaluator, path_id)
            self._cond.notify_all()
            return UNKNOWN_PATH
        try:
            check_profile(p, path.samples, self._want_now)
        except DimoptError:
            self._malformed_answer(p)
            return 'malformed'
        return ''

    def _malformed_answer(self, p) -> None:
        self._suspect.add(p.evaluator)
        self._malformed.append(p.candidate_id)
        self._cond.notify_all()

    def _objectives_match(self, answers: list) -> list:
        """The answers whose objective is what their own torques give (the others are
        counted malformed), the feasible ones of a path checked in one call."""
        out = [p for p in answers if not p.feasible]
        for k in {self._sent[p.candidate_id].k for p in answers}:
            path = self.paths[k][2]
            mine = [p for p in answers if p.feasible and self._sent[p.candidate_id].k == k]
            if not mine:
                continue
            n = path.samples
            tau = stack(mine, 'torques', n, 3)
            qd = stack(mine, 'velocities', n, 3) if self.objective_name == 'energy' else None
            assert tau is not None          # check_profile: every feasible answer has them
            v, _ = objective(self.objective_name, path.times, tau, qd)
            for p, value in zip(mine, v):
                if abs(float(value) - p.objective) <= MATCH * max(1.0, abs(float(value))):
                    out.append(p)
                else:
                    self.ignored['malformed'] += 1
                    self._malformed_answer(p)
        return out

    def cancel(self) -> None:
        with self._cond:
            self.cancelled = True
            self._cond.notify_all()

    # -- from the search's thread ----------------------------------------------------
    def _names(self, fresh: bool = False) -> list:
        """The dynamics nodes to send to: those of the handshake (a node that did not
        answer it is not sent to), or all those seen in the graph (looked up at most every
        NAMES_TTL seconds) when there was none, or a candidate went unanswered."""
        now = time.monotonic()
        stale = self._seen is None or (not self._pinged and now - self._seen[0] > NAMES_TTL)
        if fresh or stale:
            known = set(self._seen[1]) if self._seen else set()
            self._seen = (now, sorted(set(self._evaluators()) | known))
        assert self._seen is not None           # not stale
        return self._seen[1]

    def _assign(self, names: list, avoid: str = '') -> str:
        live = [n for n in names if n not in self._suspect] or names
        choices = [n for n in live if n != avoid] or live
        if not choices:
            return ''
        self._rr += 1
        return choices[self._rr % len(choices)]

    def _encode(self, cid: int, sent: _Sent):
        path_id, digest, _ = self.paths[sent.k]
        return self._codec.candidate(self.run_id, cid, sent.links, self.material,
                                     path_id, digest, sent.node, self._want_now)

    def _send(self, cid: int, sent: _Sent) -> None:
        self._publish(self._encode(cid, sent))

    def _send_batch(self, node: str, k: int, items: list) -> None:
        """Candidates ``items`` [(id, _Sent)] of path ``k`` as one batch to ``node``."""
        assert self._publish_batch is not None      # a node is batched only then
        path_id, digest, _ = self.paths[k]
        self._publish_batch(
            batch_cdr(self.run_id, [c for c, _ in items], np.array([s.links for _, s in items]),
                      self.material, path_id, digest, node, self._want_now),
            lambda: [self._encode(c, s) for c, s in items])

    def __call__(self, links, request) -> list:
        """One round: designs ``links`` (D x 3) on every path of the task; one PathScores
        per path."""
        links = np.atleast_2d(np.asarray(links, dtype=float))
        self._want_now = Want(request.objective, bool(request.gradient),
                              bool(request.jacobians))
        names = self._names()
        with self._cond:
            self._sent, self._malformed = {}, []
            for k in range(len(self.paths)):
                for i, L in enumerate(links):
                    self._sent[self._next_id] = _Sent(k, i, L.copy(), self._assign(names))
                    self._next_id += 1
            self._missing = len(self._sent)
            order = list(self._sent.items())
        try:
            groups: dict = {}           # (node, path) -> its candidates, sent as a batch
            for cid, sent in order:
                if sent.node in self._batched:
                    groups.setdefault((sent.node, sent.k), []).append((cid, sent))
                else:
                    self._send(cid, sent)
            for (node, k), items in groups.items():
                if len(items) == 1:      # one design: its own message is as quick
                    self._send(*items[0])
                    continue
                for j in range(0, len(items), MAX_DESIGNS):
                    self._send_batch(node, k, items[j:j + MAX_DESIGNS])
            self._idle()           # e.g. the last round's status, while the nodes work
            self._wait(names)
            return [self._scores(k, links, request) for k in range(len(self.paths))]
        finally:                # answers that come late are stale, whatever happened
            with self._cond:
                self._sent = {}

    def _wait(self, names: list) -> None:
        """Until every candidate of the round has a valid answer: a candidate answered
        malformed is also sent to a node it was not sent to yet (no retry counted); one
        without an answer after ``timeout`` is re-sent to another node (a retry)."""
        tries: Counter = Counter()
        deadline = time.monotonic() + self.timeout
        while True:
            with self._cond:
                while not self.cancelled and self._missing > 0 and not self._malformed \
                        and self._lost is None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                if self.cancelled:
                    raise EvaluationError('run cancelled')
                if self._lost is not None:
                    node, path_id = self._lost
                    raise EvaluationError(
                        f'dynamics node {node} answered that it does not hold path '
                        f'{path_id!r} (any more: a dynamics node keeps its max_paths latest '
                        'paths); publish the path again, or raise the node\'s max_paths')
                if self._missing == 0:
                    return
                bad = [c for c in dict.fromkeys(self._malformed) if c in self._sent
                       and self._sent[c].answer is None]
                self._malformed = []
                late = [c for c, s in self._sent.items() if s.answer is None] \
                    if time.monotonic() >= deadline else []
            for c in bad:                  # also to a node it was not sent to yet
                sent = self._sent[c]
                others = [n for n in names if n not in sent.nodes]
                if others:
                    sent.node = self._assign(others)
                    sent.nodes.add(sent.node)
                    self._send(c, sent)
            if not late:
                continue
            for c in late:
                self._suspect.add(self._sent[c].node)
                tries[c] += 1
                if tries[c] > self.retries:
                    raise EvaluationError(
                        f'no valid answer for candidate {c} of {self.run_id} after '
                        f'{self.retries} re-sends ({self.timeout:g} s timeout each): is a '
                        f'dynamics_node running on this ROS_DOMAIN_ID? (answers ignored: '
                        f'{dict(self.ignored)})')
            names = self._names(fresh=True)
            deadline = time.monotonic() + self.timeout
            for c in late:
                sent = self._sent[c]
                sent.node = self._assign(names, sent.node)
                sent.nodes.add(sent.node)
                self._send(c, sent)

    def _scores(self, k: int, links, request) -> PathScores:
        _, _, path = self.paths[k]
        n, D = path.samples, links.shape[0]
        answers = [s.answer for s in self._sent.values() if s.k == k]   # in design order
        feasible = np.array([p.feasible for p in answers], dtype=bool)
        ok = [p for p in answers if p.feasible]
        tau = np.zeros((D, n, 3))
        if ok:
            tau[feasible] = stack(ok, 'torques', n, 3)
        qd = None
        if self.objective_name == 'energy' and ok:
            qd = np.zeros((D, n, 3))
            qd[feasible] = stack(ok, 'velocities', n, 3)
        value, _ = objective(self.objective_name, path.times, tau, qd)
        value = np.where(feasible, value, np.inf)
        gradient = None
        if request.gradient:
            if all(p.gradient.size == 3 for p in ok):
                gradient = np.zeros((D, 3))
                if ok:
                    gradient[feasible] = np.stack([p.gradient for p in ok])
            else:
                self.gradient_missing = True
        dtau = None
        if request.jacobians and gradient is not None and ok and \
                all(p.torque_jacobian.size == 9 * n for p in ok):
            dtau = np.zeros((D, n, 3, 3))
            dtau[feasible] = stack(ok, 'torque_jacobian', n, 9)
        peak = np.where(feasible[:, None], np.abs(tau).max(axis=1), np.inf)
        return PathScores(value=value, gradient=gradient, peak=peak,
                          feasible=feasible, reasons=tuple(p.reason for p in answers),
                          tau=tau if request.jacobians else None, dtau=dtau)
