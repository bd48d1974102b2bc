"""Before a run: have both ends of the loop's topics matched? Discovery alone does not mean
that, and what is sent before is lost; nor does a node's match on candidates mean it holds
the run's paths yet. Each dynamics node gets a ping per path of the run (a candidate of
run ``<run id>#ping`` addressed to it, candidate id = the path's index, naming the path and
its digest); it is ready once it answered every one of them with the reason ``ping`` (an
answer with another reason, e.g. an unknown path, is a node not ready yet: pinged again).
A node that takes candidate batches is also pinged by a batch of one design (again each
round of pings until it answers): once it answered that too, the batch route is matched
as well (:attr:`Handshake.batched`); a node that holds the paths but has not answered it
within :data:`Handshake.BATCH_GRACE` s is ready all the same, and sent a message per
design.
"""
from __future__ import annotations

import threading
import time
from typing import Callable, Collection, Optional, Sequence

import numpy as np

from ..core.evaluate import Material
from ..wire.batches import batch_cdr
from ..wire.candidates import candidate_cdr


def names(infos) -> set:
    return {f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos}


def dynamics_nodes(node, candidates_topic: str, profiles_topic: str) -> list:
    """Fully qualified names of the dynamics nodes ``node`` sees: those that listen to
    candidates and publish torque profiles (a mere listener, such as a recorder, is not
    one)."""
    return sorted(names(node.get_subscriptions_info_by_topic(candidates_topic))
                  & names(node.get_publishers_info_by_topic(profiles_topic)))


class Handshake:
    PING = np.array([1.0, 1.0, 1.0])     # [m] links of the ping (it is answered anyway)

    def __init__(self) -> None:
        self.run_id = ''
        self.answers: set = set()        # nodes that answered every ping 'ping'
        self._paths: list = []           # the run's (path id, digest)
        self._ready: dict = {}           # node -> indices of the paths it holds
        self.batched: set = set()        # nodes that answered a ping sent as a batch
        self._batch_pinged: set = set()  # nodes sent one (ready once they answered it too)
        self._held_at: dict = {}         # node -> when it held every path
        self.event = threading.Event()   # set by each answer

    def on_profile(self, run_id: str, evaluator: str, candidate_id: int = 0,
                   reason: str = 'ping', batch: bool = False) -> bool:
        """True if this answer (its run id, evaluator, candidate id, reason; ``batch``: of
        a ProfileBatch) is a ping's."""
        if not self.run_id or run_id != self.run_id:
            return False
        if reason == 'ping' and 0 <= candidate_id < max(1, len(self._paths)):
            if batch:      # (only a node sent a batch ping: a forged answer for another
                if evaluator in self._batch_pinged:      # would send it batches it ignores)
                    self.batched.add(evaluator)
            else:
                self._ready.setdefault(evaluator, set()).add(candidate_id)
            if len(self._ready.get(evaluator, ())) >= len(self._paths):
                self._held_at.setdefault(evaluator, time.monotonic())
                if evaluator not in self._batch_pinged or evaluator in self.batched:
                    self.answers.add(evaluator)
            self.event.set()      # only a node nearer to ready wakes the wait (not 'no')
        return True

    BATCH_GRACE = 0.5  # [s] a node holding the paths waits this for its batch route at most

    def _ready_without_batches(self) -> None:
        """A node that holds every path but has not answered its batch ping within
        :data:`BATCH_GRACE` s is ready all the same: it is sent a message per design."""
        now = time.monotonic()
        for name, at in list(self._held_at.items()):
            if name not in self.answers and now - at > self.BATCH_GRACE:
                self.answers.add(name)

    GRACE = 0.1      # [s] waited for the rest once ``at_least`` nodes have answered
    PING_AGAIN = 0.1  # [s] the nodes not ready yet are pinged again after this (and the
    #                  graph looked at again: a node may have come or gone)

    def _ping(self, seen: list, publish: Callable, publish_batch: Optional[Callable],
              batching: set) -> None:
        """A ping to each node of ``seen`` for every path it has not said it holds, and a
        batch ping to each node of ``batching`` that has not answered one."""
        todo = self._paths or [('', '')]
        for name in seen:
            held = self._ready.get(name, set())
            if name in batching and name not in self.batched:
                assert publish_batch is not None          # batching is empty otherwise
                self._batch_pinged.add(name)              # (before any answer)
                path_id, digest = todo[0]
                publish_batch(batch_cdr(self.run_id, [0], [self.PING], Material(), path_id,
                                        digest, name))
            for k, (path_id, digest) in enumerate(todo):
                if k not in held:
                    publish(candidate_cdr(self.run_id, k, self.PING, Material(), path_id,
                                          digest, evaluator=name))

    def wait(self, run_id: str, timeout: float, nodes: Callable[[], list],
             can_ping: Callable[[], bool], publish: Callable,
             cancelled: Callable[[], bool] = lambda: False,
             at_least: int = 1, paths: Sequence[tuple[str, str]] = (),
             batch_nodes: Callable[[], Collection[str]] = tuple,
             publish_batch: Optional[Callable] = None) -> Optional[list]:
        """Ping the dynamics nodes of ``nodes()`` for each of ``paths`` (path id, digest)
        until all of them (at least
        ``at_least``) answered, or ``timeout`` [s] has passed, or ``at_least`` answered and
        the others did not within :data:`GRACE` s: the nodes that answered (a node seen in
        the graph that does not answer is not sent candidates), or None if none did. The
        nodes of ``batch_nodes()`` are pinged by ``publish_batch`` (when given)."""
        start = time.monotonic()
        deadline, enough, pinged, seen = start + timeout, None, -1.0, []
        self._paths, self._ready = list(paths), {}
        self.run_id, self.answers, self.batched = f'{run_id}#ping', set(), set()
        self._batch_pinged, self._held_at = set(), {}
        try:
            while time.monotonic() < deadline and not cancelled():
                self.event.clear()        # before the answers are looked at: none is missed
                self._ready_without_batches()
                now = time.monotonic()
                again = now - pinged >= self.PING_AGAIN
                if again:
                    seen = nodes()
                if len(seen) >= at_least and set(seen) <= self.answers:
                    return seen
                if len(self.answers) >= at_least:
                    enough = enough or now
                    if now - enough > self.GRACE:
                        break
                if not (seen and can_ping()):
                    time.sleep(0.05)   # polling the graph; no event exists for discovery
                    pinged = -1.0
                    continue
                if again:
                    pinged = now
                    self._ping(seen, publish, publish_batch,
                               set(batch_nodes()) if publish_batch is not None else set())
                # woken by an answer, or when the nodes are to be pinged again
                self.event.wait(max(0.0, pinged + self.PING_AGAIN - time.monotonic()))
            return sorted(self.answers) or None
        finally:
            self.run_id = ''
