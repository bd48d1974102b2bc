"""The one ``main()`` of every node: Jazzy's shape, plus ``--help``.

``rclpy.init()``; spin; KeyboardInterrupt and ExternalShutdownException end quietly;
``finally: destroy_node(); rclpy.try_shutdown()``, further SIGINTs ignored. ``--help``
(before ``--ros-args``) prints the node's description and exits 0 without starting ROS.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from ..core.errors import DimoptError


def run_node(name: str, make: Callable[[], Node], doc: str,
             args: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        print(f'usage: ros2 run dimopt_ros {name} [--ros-args -p NAME:=VALUE ...]\n')
        print(doc.strip())
        return 0
    rclpy.init(args=argv)
    node = None
    try:
        node = make()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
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
