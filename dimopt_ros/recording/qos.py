"""QoS profiles as rosbag2 (Jazzy, metadata version 9) serialises them in MCAP channels."""
from __future__ import annotations

import json
from functools import lru_cache

import yaml
from rclpy.duration import Infinite
from rclpy.qos import QoSProfile

INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def _duration(d) -> dict:
    if d == Infinite or d.nanoseconds >= Infinite.nanoseconds or d.nanoseconds == 0:
        return dict(INFINITE)
    sec, nsec = divmod(d.nanoseconds, 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_dict(qos: QoSProfile) -> dict:
    return {'history': qos.history.name.lower(), 'depth': qos.depth,
            'reliability': qos.reliability.name.lower(),
            'durability': qos.durability.name.lower(),
            'deadline': _duration(qos.deadline), 'lifespan': _duration(qos.lifespan),
            'liveliness': qos.liveliness.name.lower(),
            'liveliness_lease_duration': _duration(qos.liveliness_lease_duration),
            'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions)}


def qos_yaml(qos: QoSProfile) -> str:
    """The ``offered_qos_profiles`` string of one publisher with ``qos``."""
    return _qos_yaml(json.dumps(qos_dict(qos)))


@lru_cache(maxsize=64)
def _qos_yaml(key: str) -> str:       # yaml.safe_dump costs ~0.5 ms: once per profile
    return yaml.safe_dump([json.loads(key)], sort_keys=False)


def qos_from_yaml(text: str) -> QoSProfile:
    """The first profile of an ``offered_qos_profiles`` string (defaults where absent)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    try:
        items = yaml.safe_load(text) or [{}]
    except yaml.YAMLError:
        items = [{}]
    item = items[0] if isinstance(items, list) and items and isinstance(items[0], dict) \
        else {}

    def policy(enum, key, default):
        value = item.get(key, default)
        if isinstance(value, int) and not isinstance(value, bool):
            try:
                return enum(value)
            except ValueError:
                return enum[default.upper()]
        return enum[str(value).upper()] if str(value).upper() in enum.__members__ else \
            enum[default.upper()]

    history = policy(HistoryPolicy, 'history', 'keep_last')
    if history == HistoryPolicy.KEEP_ALL:
        history = HistoryPolicy.KEEP_LAST
    try:
        depth = min(max(1, int(item.get('depth', 10) or 10)), 100_000)
    except (TypeError, ValueError):
        depth = 10
    return QoSProfile(history=history, depth=depth,
                      reliability=policy(ReliabilityPolicy, 'reliability', 'reliable'),
                      durability=policy(DurabilityPolicy, 'durability', 'volatile'))
