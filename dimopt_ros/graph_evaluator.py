"""Evaluations through the ROS graph: the search's evaluator, served by dynamics nodes.

:class:`GraphEvaluator` is called by the core's search from a worker thread with a batch
of designs; it publishes one DesignCandidate per design, spreading them over the dynamics
nodes it sees subscribed to the candidates topic, and blocks until every answer is in.
Answers are correlated by run id and candidate id; stale, duplicate and foreign profiles
are ignored and counted. A missing answer is re-sent (to another node when there is one)
after ``timeout`` seconds; after ``retries`` re-sends the batch fails with
:class:`~dimopt_ros.core.errors.EvaluationError`.
"""
from __future__ import annotations

import threading
import time
from collections import Counter
from typing import Callable, Optional

import numpy as np
from dimopt_msgs.msg import DesignCandidate, TorqueProfile

from .conversions import candidate_to_cdr, candidates_to_cdr, evaluation_from_profiles
from .core.errors import DimoptError, EvaluationError
from .core.evaluate import Evaluation, Material

NAMES_TTL = 0.5      # [s] how long a graph query of the dynamics nodes is reused


def _names(infos) -> set:
    return {f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos}


def publishers(node, topic: str) -> set:
    """Fully qualified names of the nodes ``node`` sees publishing on ``topic``."""
    return _names(node.get_publishers_info_by_topic(topic))


def dynamics_nodes(node, candidates_topic: str, profiles_topic: str) -> list:
    """Fully qualified names of the dynamics nodes ``node`` sees: those that listen to
    candidates and publish torque profiles (a mere listener, such as a recorder or a
    bridge, is not one)."""
    return sorted(_names(node.get_subscriptions_info_by_topic(candidates_topic))
                  & publishers(node, profiles_topic))


class Handshake:
    """Before a run: have both ends of the loop's topics matched? Discovery alone does not
    mean that, and what is sent before is lost. Each dynamics node gets a ping (a
    candidate of run ``<run id>#ping`` addressed to it); it is ready once its answer came
    back."""

    PING = [1.0, 1.0, 1.0]     # [m] links of the ping (feasible or not, it is answered)

    def __init__(self) -> None:
        self.run_id = ''
        self.answers: set = set()        # nodes that answered the ping
        self.event = threading.Event()   # set by each answer

    def on_profile(self, msg) -> bool:
        """True if ``msg`` answers the ping (and so is no run's)."""
        if not self.run_id or msg.run_id != self.run_id:
            return False
        self.answers.add(msg.evaluator)
        self.event.set()
        return True

    def wait(self, run_id: str, timeout: float, nodes: Callable[[], list],
             can_ping: Callable[[], bool], publish: Callable) -> Optional[list]:
        """Ping until every node of ``nodes()`` answered, or ``timeout`` [s]; the nodes
        that answered (None if not all did)."""
        deadline = time.monotonic() + timeout
        self.run_id, self.answers = f'{run_id}#ping', set()
        while time.monotonic() < deadline:
            seen = nodes()
            if seen and set(seen) <= self.answers:
                return seen
            if seen and can_ping():
                self.event.clear()
                for i, name in enumerate(seen):
                    publish(DesignCandidate(run_id=self.run_id, candidate_id=i,
                                            evaluator=name, link_lengths=self.PING,
                                            mass_per_length=1.0, radius=0.1, elbow='up'))
                self.event.wait(0.1)
                if set(seen) <= self.answers:   # all answered: no second graph query
                    return seen
            else:
                time.sleep(0.05)   # polling the graph; no event exists for discovery
        return None


class GraphEvaluator:
    def __init__(self, run_id: str, path_id: str, material: Material,
                 publish: Callable, evaluators: Callable[[], list],
                 timeout: float, retries: int, nodes: Optional[list] = None,
                 idle: Callable[[], None] = lambda: None) -> None:
        """``nodes``: the dynamics nodes just seen (the handshake's), if known; ``idle``:
        work to do once a batch is sent, while the dynamics nodes evaluate it."""
        self.run_id, self.path_id, self.material = run_id, path_id, material
        self._publish = publish                # DesignCandidate -> None
        self._evaluators = evaluators          # () -> names of live dynamics nodes
        self.timeout, self.retries = timeout, retries
        self._cond = threading.Condition()
        self._pending: dict = {}               # candidate id -> its Evaluation or None
        self._sent: dict = {}                  # candidate id -> (links, gradient)
        self._next_id = 0
        self._rr = 0
        self._suspect: set = set()
        self._missing = 0                      # answers the batch in flight still lacks
        # (monotonic time, names of the dynamics nodes seen)
        self._seen: Optional[tuple] = (time.monotonic(), sorted(nodes)) if nodes else None
        self.counts: Counter = Counter()       # answers per dynamics node
        self.ignored: Counter = Counter()      # stale / duplicate / foreign / malformed
        self.cancelled = False
        self._idle = idle

    # called from the executor thread
    def on_profile(self, msg: TorqueProfile) -> None:
        with self._cond:
            if msg.run_id != self.run_id:
                self.ignored['foreign'] += 1
                return
            if msg.candidate_id not in self._pending:
                self.ignored['stale'] += 1
                return
            if self._pending[msg.candidate_id] is not None:
                self.ignored['duplicate'] += 1
                return
            links, gradient = self._sent[msg.candidate_id]
            if np.asarray(msg.link_lengths, dtype=float).tobytes() != links.tobytes():
                self.ignored['mismatched'] += 1
                return
            self._pending[msg.candidate_id] = msg    # checked with its batch, at once
            self.counts[msg.evaluator] += 1
            self._suspect.discard(msg.evaluator)
            self._missing -= 1
            if self._missing == 0:       # wake the search once, not once per answer
                self._cond.notify_all()

    def cancel(self) -> None:
        with self._cond:
            self.cancelled = True
            self._cond.notify_all()

    def _names(self, fresh: bool = False) -> list:
        """The dynamics nodes seen: a graph query, made at most every NAMES_TTL seconds
        (and whenever an answer went missing)."""
        now = time.monotonic()
        if fresh or self._seen is None or now - self._seen[0] > NAMES_TTL:
            self._seen = (now, sorted(self._evaluators()))
        return self._seen[1]

    def _assign(self, names: list, avoid: str = '') -> str:
        live = [n for n in names if n not in self._suspect] or names
        choices = [n for n in live if n != avoid] or live
        if not choices:
            return ''
        self._rr += 1
        return choices[self._rr % len(choices)]

    def __call__(self, links, gradient: bool) -> Evaluation:
        """Evaluate designs ``links`` (D x 3) through the graph; one batch at a time."""
        links = np.atleast_2d(np.asarray(links, dtype=float))
        ids = list(range(self._next_id, self._next_id + links.shape[0]))
        self._next_id += links.shape[0]
        with self._cond:
            for cid, L in zip(ids, links):
                self._pending[cid] = None
                self._sent[cid] = (L.copy(), gradient)
            self._missing = len(ids)
        try:
            for attempt in range(self.retries + 1):
                answers = self._collect(ids, links, gradient)
                try:
                    return evaluation_from_profiles(links, answers, gradient)
                except DimoptError as e:
                    if not self._malformed(ids, links, answers, gradient):
                        raise EvaluationError(
                            f'torque profiles of one batch disagree: {e}') from e
                    error = e
            raise EvaluationError(f'malformed torque profiles after {self.retries} '
                                  f're-sends: {error}')
        finally:                # answers that come late are stale, whatever happened
            with self._cond:
                for c in ids:
                    self._pending.pop(c, None)
                    self._sent.pop(c, None)

    def _malformed(self, ids: list, links, answers: list, gradient: bool) -> int:
        """Forget (and count) the answers that are malformed on their own, so that they
        are asked again; how many there were."""
        bad = []
        for c, L, p in zip(ids, links, answers):
            try:
                evaluation_from_profiles(L[None, :], [p], gradient)
            except DimoptError:
                bad.append(c)
        with self._cond:
            for c in bad:
                self._pending[c] = None
                self.ignored['malformed'] += 1
            self._missing = len(bad)
        return len(bad)

    def _collect(self, ids: list, links, gradient: bool) -> list:
        names = self._names()
        todo = [i for i, c in enumerate(ids) if self._pending[c] is None]   # no answer yet
        sent = {ids[i]: self._assign(names) for i in todo}
        for name in set(sent.values()):          # one template per dynamics node
            mine = [i for i in todo if sent[ids[i]] == name]
            for data in candidates_to_cdr(self.run_id, [ids[i] for i in mine], links[mine],
                                          self.material, self.path_id, name, gradient):
                self._publish(data)
        self._idle()           # e.g. the last batch's status, while the nodes work
        for attempt in range(self.retries + 1):
            deadline = time.monotonic() + self.timeout
            with self._cond:
                while not self.cancelled and self._missing > 0:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                if self.cancelled:
                    raise EvaluationError('run cancelled')
                missing = [c for c in ids if self._pending[c] is None]
                if not missing:
                    return [self._pending[c] for c in ids]
            for c in missing:
                if sent[c]:
                    self._suspect.add(sent[c])
            if attempt == self.retries:
                raise EvaluationError(
                    f'no answer for {len(missing)} of {len(ids)} candidates after '
                    f'{self.retries} re-sends ({self.timeout:g} s timeout each): is a '
                    f'dynamics_node running on this ROS_DOMAIN_ID?')
            names = self._names(fresh=True)
            for c in missing:
                sent[c] = self._send(c, links[ids.index(c)], gradient, names, sent[c])
        raise AssertionError('unreachable')

    def _send(self, cid: int, links, gradient: bool, names: list, avoid: str) -> str:
        name = self._assign(names, avoid)
        self._publish(candidate_to_cdr(self.run_id, cid, links, self.material, self.path_id,
                                       name, gradient))
        return name
