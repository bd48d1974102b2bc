"""replay: republish a recorded run with its original timing.

    ros2 run dimopt_ros replay FILE.mcap [--rate R] [--loop] [--topics T [T ...]]
                                          [--start-offset S] [--wait-for-subscribers]

Every recorded topic (or those named) is published again with the QoS it was recorded
with, the CDR bytes unchanged, at the recorded log times divided by ``--rate`` and
starting ``--start-offset`` seconds into the recording. Ends after the last message
unless ``--loop``. With ``--wait-for-subscribers`` it starts once every topic named by
``--topics`` has a subscriber (without ``--topics``: once any replayed topic has one), and
half a second more for the subscribers to discover it (as a test or a pipeline that must
not miss the first message wants); after ``--wait-timeout`` seconds it starts anyway.
A missing, truncated or corrupt file is one clear error line, exit 2.
"""
from __future__ import annotations

import argparse
import importlib
import math
import re
import sys
import threading
import time

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from ..core.errors import InvalidParameterError
from ..recording.qos import qos_from_yaml
from ..recording.reader import read_bag
from .main import run_node


ACK_TIMEOUT = 5.0   # [s] how long the end waits for subscribers to acknowledge the data
# [s] after every topic has a subscriber: discovery goes both ways, and a message sent
# before the subscriber knows the replayer reaches it only by a later repair, out of time
SETTLE = 0.5


TYPE_NAME = re.compile(r'([a-z][a-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)')


def message_class(type_name: str):
    """The message class of a recorded ``pkg/msg/Type`` (only names of that form)."""
    found = TYPE_NAME.fullmatch(type_name)
    if found is None:
        raise InvalidParameterError('type', type_name, 'not a ROS message type name')
    try:
        return getattr(importlib.import_module(f'{found.group(1)}.msg'), found.group(2))
    except (ImportError, AttributeError):
        raise InvalidParameterError('type', type_name, 'not installed here') from None


class ReplayNode(Node):
    def __init__(self, args) -> None:
        super().__init__('replay')
        if not (math.isfinite(args.rate) and args.rate > 0):
            raise InvalidParameterError('--rate', args.rate, 'must be finite and > 0')
        if not (math.isfinite(args.start_offset) and args.start_offset >= 0):
            raise InvalidParameterError('--start-offset', args.start_offset,
                                        'must be finite and >= 0')
        if not (math.isfinite(args.wait_timeout) and args.wait_timeout >= 0):
            raise InvalidParameterError('--wait-timeout', args.wait_timeout,
                                        'must be finite and >= 0')
        bag = read_bag(args.file, decode=False)
        topics = set(args.topics or bag.channels)
        unknown = topics - set(bag.channels)
        if unknown:
            raise InvalidParameterError('topics', sorted(unknown),
                                        f'not in the recording ({", ".join(bag.channels)})')
        self.messages = [m for m in bag.messages if m.topic in topics]
        self.pubs = {t: self.create_publisher(message_class(bag.channels[t][0]), t,
                                              qos_from_yaml(bag.channels[t][1].get(
                                                  'offered_qos_profiles', '')))
                     for t in topics}
        self.args = args
        self.done = threading.Event()
        self.published = 0
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()

    def _play(self) -> None:
        msgs = self.messages
        if not msgs:
            self.done.set()
            return
        if self.args.wait_for_subscribers:
            every = all if self.args.topics else any
            deadline = time.monotonic() + self.args.wait_timeout
            while not every(p.get_subscription_count() for p in self.pubs.values()):
                if time.monotonic() > deadline:
                    self.get_logger().warning('no subscriber came: replaying anyway')
                    break
                if self.done.wait(0.05):
                    return
            if self.done.wait(SETTLE):
                return
        t0 = msgs[0].log_time + int(self.args.start_offset * 1e9)
        msgs = [m for m in msgs if m.log_time >= t0]
        while not self.done.is_set():
            start = time.monotonic()
            for m in msgs:
                due = start + (m.log_time - t0) * 1e-9 / self.args.rate
                if self.done.wait(max(0.0, due - time.monotonic())):
                    return
                self.pubs[m.topic].publish(m.data)
                self.published += 1
            if not self.args.loop:
                break
        for pub in self.pubs.values():  # reliable data is delivered before we go
            pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))
        self.get_logger().info(f'replayed {self.published} messages')
        self.done.set()
        rclpy.try_shutdown(context=self.context)   # ends the spin: nothing more to do

    def destroy_node(self) -> None:
        self.done.set()
        super().destroy_node()


def parse(argv):
    p = argparse.ArgumentParser(prog='ros2 run dimopt_ros replay',
                                description='republish a recorded run with its timing')
    p.add_argument('file', help='MCAP file recorded by optimizer_node')
    p.add_argument('--rate', type=float, default=1.0, help='speed factor')
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument('--topics', nargs='+', help='only these topics (absolute names)')
    p.add_argument('--start-offset', type=float, default=0.0,
                   help='seconds into the recording to start at')
    p.add_argument('--wait-for-subscribers', action='store_true',
                   help='start once the replayed topics have subscribers')
    p.add_argument('--wait-timeout', type=float, default=60.0,
                   help='seconds to wait for subscribers at most')
    return p.parse_args(argv)


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    own = remove_ros_args(argv)[1:]
    try:
        parsed = parse(own)
    except SystemExit as e:
        return int(e.code or 0)
    return run_node('replay', lambda: ReplayNode(parsed), __doc__, argv)


if __name__ == '__main__':
    sys.exit(main())
