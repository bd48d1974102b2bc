"""The one ``main()`` of every node: Jazzy's shape, plus ``--help``.

``rclpy.init()``; spin (until the context is shut down, looked at every :data:`SPIN_LOOK`
seconds); KeyboardInterrupt and ExternalShutdownException end quietly; a
:class:`~dimopt_ros.core.errors.DimoptError` while the node starts (bad parameters) is one
line on stderr and exit code 2; ``finally: destroy_node(); rclpy.try_shutdown()``, further
SIGINTs ignored. ``--help`` (before ``--ros-args``) prints the node's description and
exits 0 without starting ROS.
"""
from __future__ import annotations

import os
import signal
import sys
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, \
    SingleThreadedExecutor
from rclpy.node import Node

from ..core.errors import DimoptError
from ..core.memory import tune_allocator_unless_disabled

# [s] the longest the executor waits before it looks whether the context is shut down
# (Executor.spin() waits with no timeout and was seen to miss a SIGTERM's shutdown)
SPIN_LOOK = 1.0


def run_node(name: str, make: Callable[[], Node], doc: str,
             args: Optional[Sequence[str]] = None, threads: int = 1) -> int:
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        print(f'usage: ros2 run dimopt_ros {name} [--ros-args -p NAME:=VALUE ...]\n')
        print(doc.strip())
        return 0
    tune_allocator_unless_disabled()
    use_dds_profile()
    rclpy.init(args=argv)
    node = None
    try:
        node = make()
        executor = SingleThreadedExecutor() if threads == 1 else \
            MultiThreadedExecutor(num_threads=threads)
        executor.add_node(node)
        while rclpy.ok():
            try:
                executor.spin_once(timeout_sec=SPIN_LOOK)
            except Exception:
                if node.context.ok():
                    raise
                break       # a callback cut short by the shutdown (SIGTERM): it is that
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (DimoptError, ParameterException, NameValidationException) as e:
        text = ' '.join(str(e).split())       # a bad parameter or name: one line
        print(f'{name}: error: {text}', file=sys.stderr, flush=True)
        return 2
    finally:
        # a second Ctrl-C (launch forwards one, a terminal sends another) must not cut
        # the clean-up short: it is what finishes a recording
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def use_dds_profile() -> Optional[str]:
    """Before ``rclpy.init()``, if the RMW is Fast DDS: synchronous publication unless
    ``RMW_FASTRTPS_PUBLICATION_MODE`` says otherwise (rmw_fastrtps's default hands every
    sample to a writer thread: one more thread wake-up per message), and our Fast DDS
    profile (``config/fastdds_profiles.xml``: a larger shared-memory segment for the
    bursts of torque profiles) unless a profile file is set already; the profile used."""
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
