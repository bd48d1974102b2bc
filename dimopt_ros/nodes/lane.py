"""The one module that uses rclpy's private API (``rclpy.impl``'s wait set and a
subscription handle's ``take_message``), for the loop's hot path. Tested against the rclpy
versions in :data:`KNOWN_RCLPY`: ``tests/test_lane.py`` fails on any other, so that an
upgrade is checked before it is trusted.

:class:`Lane` serves one raw subscription from a thread of its own instead of the
executor: rclpy's executor rebuilds its wait set from every entity of the node for each
wake-up (parameter services, events, ...), about 0.3 ms, twice per round trip of the
loop (``bench/bench_graph.py`` prints the ablation: parameter ``hot_path_thread``). The
thread waits on this subscription alone and hands its callback every message waiting
(CDR bytes) at once. For the graph it is an ordinary subscription (``ros2 topic info``,
matching, QoS).
"""
from __future__ import annotations

import threading
from typing import Any, Callable

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

KNOWN_RCLPY = ('7.1',)      # major.minor of the rclpy versions this module is tested with


def rclpy_version() -> str:
    """The installed rclpy's version, from its package.xml (as in a ROS workspace)."""
    import os
    import re

    from ament_index_python.packages import get_package_share_directory
    with open(os.path.join(get_package_share_directory('rclpy'), 'package.xml'),
              encoding='utf-8') as f:
        found = re.search(r'<version>([^<]+)</version>', f.read())
    return found.group(1).strip() if found else ''


def take_queued(sub, limit: int = 1000) -> list:
    """Messages already waiting on subscription ``sub`` (raw: CDR bytes), taken at once (at
    most ``limit``): the executor hands a callback one message per wake-up, which costs far
    more than the message, so a callback of a busy topic empties the queue itself."""
    out: list[Any] = []
    with sub.handle:
        while len(out) < limit:
            got = sub.handle.take_message(sub.msg_type, sub.raw)
            if got is None:
                break
            out.append(got[0])
    return out


class _Unscheduled(CallbackGroup):
    """A callback group no executor may execute: its entities are a Lane's."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class Lane:
    """A raw subscription served by a thread of its own (``thread=True``) or by the
    executor (``thread=False``: the ablation); ``callback(list of CDR bytes)`` either
    way. ``close()`` before the node is destroyed."""

    WAIT = 0.5      # [s] longest wait before the thread checks that it should go on

    def __init__(self, node: Node, msg_type, topic: str, qos,
                 callback: Callable[[list], None], thread: bool = True) -> None:
        self._node, self._callback, self._open = node, callback, True
        if not thread:
            self.sub = node.create_subscription(
                msg_type, topic, lambda data: self._serve_batch([data] + take_queued(self.sub)),
                qos, raw=True)
            self._thread = None
            return
        group = _Unscheduled()
        self.sub = node.create_subscription(msg_type, topic, lambda _: None, qos,
                                            callback_group=group, raw=True)
        self._wake = node.create_guard_condition(lambda: None, callback_group=group)
        self._thread = threading.Thread(target=self._serve, daemon=True,
                                        name=f'lane {self.sub.topic_name}')
        self._thread.start()

    def _serve_batch(self, batch: list) -> None:
        try:
            self._callback(batch)
        except Exception as e:     # noqa: BLE001 - the lane must go on serving
            self._node.get_logger().error(f'{self.sub.topic_name}: {type(e).__name__}: {e}')

    def _serve(self) -> None:
        context = self._node.context
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, 0, context.handle)
        try:
            while self._open and context.ok():
                with self.sub.handle, self._wake.handle:
                    wait_set.clear_entities()
                    wait_set.add_subscription(self.sub.handle)
                    wait_set.add_guard_condition(self._wake.handle)
                    wait_set.wait(int(self.WAIT * 1e9))
                batch = take_queued(self.sub) if self._open else []
                if batch:
                    self._serve_batch(batch)
        except Exception as e:     # noqa: BLE001 - shutdown under way: nothing to serve
            if self._open and context.ok():
                self._node.get_logger().error(f'{self.sub.topic_name}: lane ended: {e}')

    def close(self) -> None:
        if self._open:
            self._open = False
            if self._thread is not None:
                self._wake.trigger()
                self._thread.join(timeout=5.0)
