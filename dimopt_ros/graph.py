"""Starting the design loop's nodes as processes, as ``ros2 run`` does: for ``dimopt run``,
graph sweeps, the benchmarks and the tests. ROS-free (the nodes are other processes).

Each node runs its executable ``<prefix>/lib/dimopt_ros/<exe>`` (the ament index prefix
of dimopt_ros) with ``--ros-args -r __node:=<name> -p ...``, logs to ``<log dir>/<name>.log``
and gets SIGTERM if this process dies (Linux's parent-death signal), so no node outlives
the program that started it. :meth:`Graph.failed` names a node that ended early with
the last line of its log: its reason.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

PR_SET_PDEATHSIG = 1


def executable(name: str) -> str:
    """``<prefix>/lib/dimopt_ros/<name>`` as ``ros2 run dimopt_ros <name>`` finds it."""
    from ament_index_python.packages import get_package_prefix
    path = os.path.join(get_package_prefix('dimopt_ros'), 'lib', 'dimopt_ros', name)
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f'{path} is not an executable: run make setup')
    return path


def ros_value(v) -> str:
    """A parameter value as ``-p name:=value`` takes it (YAML)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v) if v == v and abs(v) != float('inf') else \
            ('.nan' if v != v else ('.inf' if v > 0 else '-.inf'))
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(ros_value(x) for x in v) + ']'
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    return str(v)


def ros_args(node_name: str, params: dict, namespace: str = '') -> list[str]:
    out = ['--ros-args', '-r', f'__node:={node_name}']
    if namespace:
        out += ['-r', f'__ns:={namespace}']
    for k, v in params.items():
        out += ['-p', f'{k}:={ros_value(v)}']
    return out


def die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent ends (Linux)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def spawn(args: list, log_path: Optional[Path] = None, env: Optional[dict] = None,
          stdout=None) -> subprocess.Popen:
    """A child process that ends with this one (its log: ``log_path``)."""
    log = open(log_path, 'w') if log_path is not None else None
    try:
        return subprocess.Popen(args, stdout=log if log is not None else stdout,
                                stderr=subprocess.STDOUT if log is not None else None,
                                stdin=subprocess.DEVNULL, env=env,
                                preexec_fn=die_with_parent if sys.platform == 'linux'
                                else None)
    finally:
        if log is not None:
            log.close()


def stop_processes(procs, timeout: float = 10.0) -> None:
    """SIGINT every running process (a node's clean shutdown), then wait; kill what is
    still running after ``timeout`` seconds."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@dataclass
class NodeSpec:
    exe: str                  # trajectory_node, dynamics_node, optimizer_node
    name: str
    params: dict = field(default_factory=dict)


def loop_specs(trajectory: dict, optimizer: dict, dynamics: int,
               dynamics_params: Optional[dict] = None) -> list[NodeSpec]:
    """The loop: one trajectory node, ``dynamics`` dynamics nodes, one optimiser."""
    return ([NodeSpec('trajectory_node', 'trajectory_node', trajectory)]
            + [NodeSpec('dynamics_node', f'dynamics_node_{i + 1}', dict(dynamics_params or {}))
               for i in range(dynamics)]
            + [NodeSpec('optimizer_node', 'optimizer_node', optimizer)])


class Graph:
    """Node processes; a context manager that always stops them."""

    def __init__(self, specs: list, log_dir: Path, namespace: str = '',
                 env: Optional[dict] = None) -> None:
        """``env``: variables added to this process's environment for the nodes."""
        self.specs, self.log_dir, self.namespace = specs, Path(log_dir), namespace
        self.env = dict(os.environ, **env) if env else None
        self.procs: dict = {}

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        p = spawn([executable(spec.exe)] + ros_args(spec.name, spec.params, self.namespace),
                  self.log_dir / f'{spec.name}.log', env=self.env)
        self.procs[spec.name] = p
        return p

    def __enter__(self) -> 'Graph':
        try:
            for spec in self.specs:
                self.start(spec)
        except BaseException:
            self.stop()
            raise
        return self

    def log(self, name: str) -> str:
        try:
            return (self.log_dir / f'{name}.log').read_text(errors='replace')
        except OSError:
            return ''

    def failed(self) -> Optional[str]:
        """A node that has ended, with its exit code and the last line of its log (its
        reason), or None while all run."""
        for name, p in self.procs.items():
            if p.poll() is not None:
                lines = [ln for ln in self.log(name).splitlines() if ln.strip()]
                return (f'{name} exited with code {p.returncode}'
                        + (f': {lines[-1].strip()}' if lines else ''))
        return None

    def stop(self) -> None:
        stop_processes(self.procs.values())

    def __exit__(self, *exc) -> None:
        self.stop()
