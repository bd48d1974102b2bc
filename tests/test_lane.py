"""The one module on rclpy's private API (nodes/lane.py): known to work with this rclpy,
and serving its subscription from its own thread, outside the executor."""
from __future__ import annotations

import threading

from std_msgs.msg import String

from dimopt_ros.nodes.lane import KNOWN_RCLPY, Lane, rclpy_version


def test_the_installed_rclpy_is_one_the_lane_is_tested_with():
    """Fails on an rclpy version not in KNOWN_RCLPY: check lane.py's private calls (the
    wait set, take_message) against it, then add it."""
    version = rclpy_version()
    assert '.'.join(version.split('.')[:2]) in KNOWN_RCLPY, (
        f'rclpy {version}: not one nodes/lane.py is tested with ({KNOWN_RCLPY})')


def test_the_version_check_can_fail(monkeypatch):
    import dimopt_ros.nodes.lane as lane
    monkeypatch.setattr(lane, 'rclpy_version', lambda: '99.0.0')
    assert '.'.join(lane.rclpy_version().split('.')[:2]) not in KNOWN_RCLPY


def test_a_lane_serves_its_subscription_outside_the_executor(ros):
    node = ros.node('lane_test')
    pub = node.create_publisher(String, 'lane_topic', 10)
    got, threads = [], set()
    done = threading.Event()

    def take(batch):
        threads.add(threading.current_thread().name)
        got.extend(batch)
        if len(got) >= 3:
            done.set()
    lane = Lane(node, String, 'lane_topic', 10, take)
    try:
        ros.spin_until(lambda: pub.get_subscription_count() > 0, what='the lane to match')
        ros.resend_until(lambda: pub.publish(String(data='x')), done.is_set, 'three messages')
        assert all(isinstance(m, bytes) for m in got)         # raw CDR bytes
        assert threads == {f'lane {lane.sub.topic_name}'}
    finally:
        lane.close()
