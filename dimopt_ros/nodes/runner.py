"""The one ``main()`` of every node: Jazzy's shape, plus ``--help``.

``rclpy.init()``; spin (until the context is shut down, looked at every :data:`SPIN_LOOK`
seconds); KeyboardInterrupt and ExternalShutdownException end quietly;
``finally: destroy_node(); rclpy.try_shutdown()``, further SIGINTs ignored. ``--help``
(before ``--ros-args``) prints the node's description and exits 0 without starting ROS.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.callback_groups import CallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from ..core.errors import DimoptError

# [s] the longest the executor waits before it looks whether the context is shut down.
# Executor.spin() waits with no timeout, and can miss a SIGTERM's shutdown: seen once in a
# fresh clone's tests, the optimiser still waiting in the executor 60 s after SIGTERM (the
# context shut down: its worker thread had died of "publisher's context is invalid"; the
# wake-up of the shutdown taken, it seems, by a wait that returned just before). A look a
# second costs nothing measurable.
SPIN_LOOK = 1.0


def run_node(name: str, make: Callable[[], Node], doc: str,
             args: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        print(f'usage: ros2 run dimopt_ros {name} [--ros-args -p NAME:=VALUE ...]\n')
        print(doc.strip())
        return 0
    use_dds_profile()
    rclpy.init(args=argv)
    node = None
    try:
        node = make()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_LOOK)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except DimoptError as e:
        print(f'{name}: error: {e}', file=sys.stderr)
        return 2
    finally:
        # a second Ctrl-C (launch forwards one, a terminal sends another) must not cut
        # the clean-up short: it is what finishes a recording
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def serve_jobs(node: Node, jobs, run: Callable) -> threading.Thread:
    """A daemon thread calling ``run(*job)`` for each job taken from the queue ``jobs``,
    one after another. Once the node's context is shut down (Ctrl-C, SIGTERM), a job's
    exception ends the thread quietly: its publishes fail then ("publisher's context is
    invalid"), while the main thread cleans up."""
    def serve() -> None:
        while True:
            job = jobs.get()
            try:
                run(*job)
            except Exception:
                if node.context.ok():
                    raise
                return
    thread = threading.Thread(target=serve, daemon=True, name=f'{node.get_name()} jobs')
    thread.start()
    return thread


def use_dds_profile() -> Optional[str]:
    """Before ``rclpy.init()``, if the RMW is Fast DDS: synchronous publication unless
    ``RMW_FASTRTPS_PUBLICATION_MODE`` says otherwise (rmw_fastrtps's default hands every
    sample to a writer thread: one more thread wake-up per message, 20-30 % of a run of
    the loop when wake-ups are slow), and our Fast DDS profile
    (``config/fastdds_profiles.xml``, a larger shared-memory segment for the bursts of
    torque profiles) unless a profile file is set already; the profile used, or None."""
    if os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    os.environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')
    for key in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE'):
        if os.environ.get(key):
            return os.environ[key]
    try:
        from ament_index_python.packages import get_package_share_directory
        path = os.path.join(get_package_share_directory('dimopt_ros'), 'config',
                            'fastdds_profiles.xml')
    except (ImportError, LookupError, ValueError):
        return None
    if os.path.isfile(path):
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
        return path
    return None


def take_queued(sub, limit: int = 1000) -> list:
    """Messages already waiting on subscription ``sub``, taken at once (at most
    ``limit``): the executor hands a callback one message per wake-up, which costs far
    more than the message, so a callback of a busy topic empties the queue itself."""
    out = []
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
    """A raw subscription of the loop's hot path, served by a thread of its own instead of
    the executor: rclpy's executor rebuilds its wait set from every entity of the node
    for each wake-up (parameter services, events, ...), about 0.3 ms, twice per round
    trip of the loop. The thread waits on this subscription alone and hands
    ``callback`` every message waiting (CDR bytes), from that thread. It is an ordinary
    subscription for the graph (``ros2 topic info``, matching, QoS). ``close()`` before
    the node is destroyed."""

    WAIT = 0.5      # [s] longest wait before the thread checks that it should go on

    def __init__(self, node: Node, msg_type, topic: str, qos,
                 callback: Callable[[list], None]) -> None:
        group = _Unscheduled()
        self.sub = node.create_subscription(msg_type, topic, lambda _: None, qos,
                                            callback_group=group, raw=True)
        self._wake = node.create_guard_condition(lambda: None, callback_group=group)
        self._node, self._callback, self._open = node, callback, True
        self._thread = threading.Thread(target=self._serve, daemon=True,
                                        name=f'lane {self.sub.topic_name}')
        self._thread.start()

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
                    try:
                        self._callback(batch)
                    except Exception as e:     # noqa: BLE001 - the lane must go on serving
                        self._node.get_logger().error(
                            f'{self.sub.topic_name}: {type(e).__name__}: {e}')
        except Exception as e:     # noqa: BLE001 - shutdown under way: nothing to serve
            if self._open and context.ok():
                self._node.get_logger().error(f'{self.sub.topic_name}: lane ended: {e}')

    def close(self) -> None:
        if self._open:
            self._open = False
            self._wake.trigger()
            self._thread.join(timeout=5.0)
