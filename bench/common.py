"""What the graph benchmarks share: the ROS environment (set before rclpy is imported),
loops of node processes in namespaces of their own, a client that sends Optimize goals
and times them, a search run from this process over a loop's dynamics nodes, and the
statistics of runs taken in turn (medians, the ratio's interval by resampling rounds).

Call :func:`ros_env` before anything imports rclpy.
"""
from __future__ import annotations

import math
import os
import random
import statistics
import sys
import time
from pathlib import Path
from typing import Callable, Optional

WAIT = 120.0        # [s] longest wait for any one thing (a node, a run)
RESEND = 3.0        # [s] before a service request or a goal not answered is sent again
# [s] the longest a client's spin waits before it looks again at what it waits for (an
# answer wakes it at once; a short step only polls: at 2 ms the client took CPU the loop's
# nodes needed, and runs through the graph were 4-12 ms longer)
STEP = 0.1
SETTLE = 2.0        # [s] longest wait for a run's visuals (after its result, untimed)


def ros_env(domain: str) -> None:
    """A ROS_DOMAIN_ID of the benchmark's own (unless set), discovery on this machine
    (unless set), the venv as the ament prefix; before rclpy is imported."""
    os.environ.setdefault('ROS_DOMAIN_ID', domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)


def load() -> str:
    """The machine's load averages (1, 5, 15 min) and cores: other work on it shows."""
    a, b, c = os.getloadavg()
    return f'load average {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} cores'


# -- statistics of runs taken in turn ----------------------------------------------------
def median(xs) -> float:
    return statistics.median(xs)


def interval(a: list, b: list, draws: int = 2000, seed: int = 0) -> tuple:
    """90 % interval of median(a) / median(b) - 1 for runs taken in rounds (a[i] and b[i]
    in round i), by resampling the rounds (seeded)."""
    rng = random.Random(seed)
    k = range(len(a))
    ratios = sorted(statistics.median(a[i] for i in pick) /
                    statistics.median(b[i] for i in pick) - 1
                    for pick in ([rng.choice(k) for _ in k] for _ in range(draws)))
    return ratios[int(0.05 * draws)], ratios[int(0.95 * draws)]


def change(a: list, b: list) -> str:
    """``+x.x % (lo to hi %)``: median(a) against median(b), runs in rounds."""
    lo, hi = interval(a, b)
    return (f'{(median(a) / median(b) - 1) * 100:+6.1f} % ({lo * 100:+.1f} to '
            f'{hi * 100:+.1f} %)')


def ms(t: float) -> str:
    return f'{t * 1e3:7.1f} ms'


def in_turn(rounds: int, variants: dict, run: Callable) -> dict:
    """``{name: [run(name, i) for each round i]}``, the variants run one after another in
    each round, the order turned round every round (the machine's moods hit all)."""
    names = list(variants)
    out = {n: [] for n in names}
    for i in range(rounds):
        for n in (names if i % 2 == 0 else names[::-1]):
            out[n].append(run(n, i))
    return out


# -- node processes -----------------------------------------------------------------------
def children(pid: int) -> list:
    """Pids of the processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', 'rb') as f:
                stat = f.read().decode(errors='replace')
        except OSError:
            continue
        fields = stat[stat.rfind(')') + 2:].split()
        if len(fields) > 1 and int(fields[1]) == pid:
            out.append(int(entry))
    return out


def peak_rss_mb(pid: int) -> float:
    """VmHWM (peak resident set) of a running process [MB]; NaN once it is gone."""
    try:
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return math.nan


class Loop:
    """A loop of node processes (a trajectory node, ``dynamics`` dynamics nodes, an
    optimiser) in the namespace ``/bench_<pid>_<tag>``, with environment ``env`` added
    (e.g. DIMOPT_MALLOC_TUNING=0), and a client node of ours in the same namespace."""

    def __init__(self, ros: 'Ros', tag: str, log_root: Path, trajectory: dict,
                 optimizer: dict, dynamics: int = 1, dynamics_params: Optional[dict] = None,
                 env: Optional[dict] = None) -> None:
        from dimopt_ros.graph import Graph, loop_specs
        self.tag, self.ros = tag, ros
        self.namespace = f'/bench_{os.getpid()}_{tag.replace("-", "_")}'
        specs = loop_specs(trajectory, dict(optimizer, min_evaluators=dynamics), dynamics,
                           dynamics_params)
        self.graph = Graph(specs, log_root / tag, self.namespace, env)
        self.graph.__enter__()
        self._client: Optional[Client] = None
        self._path_ids: list = []

    @property
    def client(self) -> 'Client':
        """Our client of the loop, once its optimiser's action server is ready (the
        processes start in the background meanwhile: several loops can start at once)."""
        if self._client is None:
            try:
                self._client = Client(self.ros, self.namespace, self.graph.failed)
                self._path_ids = self._client.path_ids()
            except BaseException:
                self.graph.stop()
                raise
        return self._client

    @property
    def path_ids(self) -> list:
        return self._path_ids if self.client is not None else []

    def pids(self) -> dict:
        """``{name: pid}`` of the node processes and their children (the recorder)."""
        out = {}
        for name, p in self.graph.procs.items():
            out[name] = p.pid
            for k, c in enumerate(children(p.pid)):
                out[f'{name}/child{k + 1}'] = c
        return out

    def peak_rss(self) -> dict:
        return {name: peak_rss_mb(pid) for name, pid in self.pids().items()}

    def run(self, run_id: str, **settings) -> 'Timed':
        return self.client.run(run_id, self.path_ids, **settings)

    def warm(self, runs: int, tag: str = 'warm') -> None:
        """``runs`` runs not timed (matching, first imports), the last one's result heard
        on the topic too; a first goal lost while the action is still matching is sent
        again under a new run id."""
        done, attempt = 0, 0
        while done < runs:
            attempt += 1
            if attempt > runs + 10:
                raise TimeoutError(f'{self.namespace}: the loop does not answer goals')
            try:
                self.client.run(f'{tag}-{self.tag}-{attempt}', self.path_ids,
                                accept_timeout=RESEND, topic_timeout=RESEND)
                done += 1
            except NotAccepted:
                continue
            except NotHeard:
                done = min(done + 1, runs - 1)     # one more, until the topic is heard

    def set(self, node: str, **values) -> None:
        self.client.set_params(node, **values)

    def stop(self) -> None:
        self.graph.stop()


class Ros:
    """One rclpy context of this process, its executor, spun from the calling thread."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executors = [self.executor]
        self.nodes: list = []

    def node(self, name: str, namespace: str):
        import rclpy
        n = rclpy.create_node(name, namespace=namespace, context=self.context)
        self.executor.add_node(n)
        self.nodes.append(n)
        return n

    def lean_node(self, name: str, namespace: str):
        """``(node, executor)``: a node without parameter services, spun by an executor of
        its own (a client as lean as ``ros2 action send_goal``'s: the timed waits do not
        go through this process's other nodes)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        n = rclpy.create_node(name, namespace=namespace, context=self.context,
                              start_parameter_services=False, parameter_overrides=[
                                  Parameter('start_type_description_service', value=False)])
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(n)
        self.nodes.append(n)
        self.executors.append(executor)
        return n, executor

    def spin_until(self, cond, timeout: float = WAIT, what: str = 'a condition',
                   failed: Callable[[], Optional[str]] = lambda: None,
                   step: float = STEP, executor=None) -> None:
        executor = executor or self.executor
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out after {timeout:g} s waiting for {what}')
            why = failed()
            if why:
                raise RuntimeError(f'{why} (waiting for {what})')
            executor.spin_once(timeout_sec=step)

    def close(self) -> None:
        import rclpy
        for executor in self.executors:
            executor.shutdown()
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Timed:
    """One run through the graph: ``result`` (the dict of result_from_msg), ``to_result``
    [s] from the goal sent to the result on ``dimopt/result``, ``to_done`` [s] to the
    action's result (which comes once the recording is finished), ``session`` [s] the
    run in the optimiser from its start to its end (the result's ``finished - started``:
    paths, handshake, search, check of the optimum; not the visuals, not the queue)."""

    __slots__ = ('result', 'to_result', 'to_done', 'session')

    def __init__(self, result: dict, to_result: float, to_done: float,
                 session: float) -> None:
        self.result, self.to_result, self.to_done = result, to_result, to_done
        self.session = session


class NotAccepted(TimeoutError):
    """A goal not accepted in time (its request may have been lost while matching)."""


class NotHeard(TimeoutError):
    """A run's result not heard on dimopt/result (the subscription still matching)."""


class Client:
    """Optimize goals to one loop's optimiser (timed), its parameters."""

    def __init__(self, ros: Ros, namespace: str, failed) -> None:
        from dimopt_msgs.action import Optimize
        from rclpy.action import ActionClient

        from dimopt_ros.wire import topics as T
        self.ros, self.failed = ros, failed
        self.node, self.executor = ros.lean_node('bench_client', namespace)
        self.params_node = ros.node('bench_params', namespace)     # its parameter clients
        self.result_at: dict = {}           # run id -> perf_counter when its result came
        self.node.create_subscription(T.RESULT.type, T.RESULT.name, self._on_result,
                                      T.RESULT.qos)
        # joint trajectories heard (a run's last visual; on the other node: reading one
        # costs 2 ms, which the timed waits would pay when it comes before the result)
        self.visuals = 0
        self.params_node.create_subscription(T.TRAJECTORY.type, T.TRAJECTORY.name,
                                             self._on_visual, T.TRAJECTORY.qos)
        self.action = ActionClient(self.node, Optimize, T.ACTION)
        self._params: dict = {}
        self.spin_until(self.action.server_is_ready, what=f'{namespace}/{T.ACTION}')

    def spin_until(self, cond, timeout: float = WAIT, what: str = 'a condition') -> None:
        """Spin this client's own executor until ``cond()``."""
        self.ros.spin_until(cond, timeout, what, self.failed, executor=self.executor)

    def _on_result(self, msg) -> None:
        self.result_at.setdefault(msg.run_id, time.perf_counter())

    def _on_visual(self, msg) -> None:
        self.visuals += 1

    def settle(self, seen: int) -> None:
        """Until the optimiser has published a run's visuals (its last work, after the
        result; untimed), so that they do not slow down the variant timed next: at most
        :data:`SETTLE` s (a run whose optimum has no visuals)."""
        try:
            self.ros.spin_until(lambda: self.visuals > seen, timeout=SETTLE,
                                what='the visuals', failed=self.failed)
        except TimeoutError:
            pass

    def _param_client(self, node: str):
        from rclpy.parameter_client import AsyncParameterClient
        if node not in self._params:
            pc = AsyncParameterClient(self.params_node, node)
            self.ros.spin_until(pc.services_are_ready, what=f'{node} parameter services',
                                failed=self.failed)
            self._params[node] = pc
        return self._params[node]

    def _call(self, node: str, ask: Callable, what: str):
        """The answer of a parameter service of ``node``; asked again every
        :data:`RESEND` seconds (a request sent while the service is still matching may be
        lost: it is then never answered)."""
        pc = self._param_client(node)
        deadline = time.monotonic() + WAIT
        while True:
            future = ask(pc)
            try:
                self.ros.spin_until(future.done, timeout=RESEND, what=what,
                                    failed=self.failed)
                return future.result()
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise

    def path_ids(self) -> list:
        """The trajectory node's current path ids (runs name them: no query each run)."""
        deadline = time.monotonic() + WAIT
        while True:
            got = self._call('trajectory_node', lambda pc: pc.get_parameters(['path_ids']),
                             'path_ids')
            ids = list(got.values[0].string_array_value)
            if ids:
                return ids
            if time.monotonic() > deadline:
                raise TimeoutError('the trajectory node published no path')
            time.sleep(0.1)

    def set_params(self, node: str, **values) -> None:
        from rclpy.parameter import Parameter
        got = self._call(node, lambda pc: pc.set_parameters(
            [Parameter(k, value=v) for k, v in values.items()]), f'{node} parameters')
        for k, r in zip(values, got.results):
            if not r.successful:
                raise RuntimeError(f'{node}: {k} := {values[k]!r} refused: {r.reason}')

    def run(self, run_id: str, path_ids, accept_timeout: float = WAIT,
            topic_timeout: float = WAIT, **settings) -> Timed:
        """One Optimize goal on ``path_ids`` with RunSettings ``settings``, timed; raises
        NotAccepted if it is not accepted within ``accept_timeout`` seconds, NotHeard if
        its result is not heard on the topic within ``topic_timeout`` seconds of the
        action's result."""
        from dimopt_ros.wire.goals import goal, run_settings
        from dimopt_ros.wire.results import result_from_msg
        g = goal(run_id, path_ids=path_ids, settings=run_settings(**settings))
        seen = self.visuals
        t0 = time.perf_counter()
        sent = self.action.send_goal_async(g)
        try:
            self.spin_until(sent.done, timeout=accept_timeout, what=f'{run_id} accepted')
        except TimeoutError:
            raise NotAccepted(run_id) from None
        done = sent.result().get_result_async()
        self.spin_until(done.done, what=f'the result of {run_id}')
        t_done = time.perf_counter()
        msg = done.result().result.result
        try:
            self.spin_until(lambda: run_id in self.result_at, timeout=topic_timeout,
                            what=f'{run_id} on the topic')
        except TimeoutError:
            raise NotHeard(run_id) from None
        out = result_from_msg(msg)
        if not out['success']:
            raise RuntimeError(f'run {run_id} failed: {out["message"]}')
        self.settle(seen)
        session = (msg.finished.sec - msg.started.sec) + \
            (msg.finished.nanosec - msg.started.nanosec) * 1e-9
        return Timed(out, self.result_at.pop(run_id) - t0, t_done - t0, session)


def run_many(loop: 'Loop', run_ids: list, **settings) -> tuple:
    """``run_ids`` sent as goals at once (queued by the optimiser, which takes each run as
    soon as the one before has its result, while the recorder finishes that one's file):
    ([s] first goal to last result on the topic, [s] to the last action result) over
    their number (a run's share), and the results."""
    from dimopt_ros.wire.goals import goal, run_settings
    from dimopt_ros.wire.results import result_from_msg
    client = loop.client
    goals = [goal(r, path_ids=loop.path_ids, settings=run_settings(**settings))
             for r in run_ids]
    t0 = time.perf_counter()
    sent = [client.action.send_goal_async(g) for g in goals]
    client.spin_until(lambda: all(f.done() for f in sent), what='the goals accepted')
    done = [f.result().get_result_async() for f in sent]
    client.spin_until(lambda: all(f.done() for f in done), what='the results of the goals')
    t_done = time.perf_counter()
    # the result topic is latched one deep: the last run's result (the runs go in order)
    client.spin_until(lambda: run_ids[-1] in client.result_at,
                      what='the last result on the topic')
    last = client.result_at.pop(run_ids[-1])
    for r in run_ids:
        client.result_at.pop(r, None)
    results = [result_from_msg(f.result().result.result) for f in done]
    for r in results:
        if not r['success']:
            raise RuntimeError(f'run {r["run_id"]} failed: {r["message"]}')
    n = len(run_ids)
    return (last - t0) / n, (t_done - t0) / n, results


class LocalSearch:
    """The core's search run in this process over a loop's dynamics nodes: a
    GraphEvaluator of ours publishing candidates, a lane thread taking the answers (as the
    optimiser node does, without its recording, visuals and checks). Lets a search the
    optimiser cannot select (the former global search) run through the graph."""

    def __init__(self, loop: Loop, path, material) -> None:
        from dimopt_ros.loop.handshake import Handshake, dynamics_nodes
        from dimopt_ros.nodes.lane import Lane
        from dimopt_ros.wire import topics as T
        from dimopt_ros.wire.codec import CdrCodec
        from dimopt_ros.wire.paths import path_digest
        self.loop, self.path, self.material = loop, path, material
        self.digest = path_digest(path)
        node = self.node = loop.ros.node('bench_search', loop.namespace)
        self.pub = node.create_publisher(T.CANDIDATES.type, T.CANDIDATES.name, T.CANDIDATES.qos)
        self.batch_pub = node.create_publisher(T.CANDIDATE_BATCHES.type,
                                               T.CANDIDATE_BATCHES.name, T.CANDIDATE_BATCHES.qos)
        cands = node.resolve_topic_name(T.CANDIDATES.name)
        profiles = node.resolve_topic_name(T.PROFILES.name)
        self.nodes = lambda: dynamics_nodes(node, cands, profiles)
        self.batch_nodes = lambda: dynamics_nodes(
            node, node.resolve_topic_name(T.CANDIDATE_BATCHES.name),
            node.resolve_topic_name(T.PROFILE_BATCHES.name))
        self.handshake = Handshake()
        self.evaluator = None
        self.codec = CdrCodec
        from dimopt_ros.wire.batches import read_profile_batch
        self.lanes = [Lane(node, T.PROFILES.type, T.PROFILES.name, T.RECORD_QOS,
                           lambda b: self._on_profiles(b, lambda d: [CdrCodec.read_profile(d)],
                                                       False), True),
                      Lane(node, T.PROFILE_BATCHES.type, T.PROFILE_BATCHES.name, T.RECORD_QOS,
                           lambda b: self._on_profiles(b, read_profile_batch, True), True)]
        self.lane = self.lanes[0]

    def _on_profiles(self, batch: list, read, batched: bool) -> None:
        for data in batch:
            taken = [p for p in read(data) if not self.handshake.on_profile(
                p.run_id, p.evaluator, p.candidate_id, p.reason, batched)]
            if taken and self.evaluator is not None:
                self.evaluator.on_profiles(taken)

    def problem(self, run_id: str, settings, observer=None):
        """A Problem whose evaluator is the loop's dynamics nodes (after a handshake)."""
        from dimopt_ros.core.search import Problem
        from dimopt_ros.core.task import Task, TaskPath
        from dimopt_ros.loop.evaluator import GraphEvaluator
        want = len(self.loop.graph.procs) - 2
        nodes = self.handshake.wait(run_id, 30.0, self.nodes,
                                    lambda: self.lane.sub.get_publisher_count() > 0,
                                    self.pub.publish, at_least=want,
                                    paths=[(self.loop.path_ids[0], self.digest)],
                                    batch_nodes=self.batch_nodes,
                                    publish_batch=self.batch_pub.publish)
        if nodes is None:
            raise RuntimeError(f'{self.loop.namespace}: no dynamics node answered the ping')
        self.evaluator = GraphEvaluator(run_id, [(self.loop.path_ids[0], self.digest,
                                                  self.path)], self.material,
                                        settings.objective, self.pub.publish, self.nodes,
                                        5.0, 3, nodes,
                                        publish_batch=lambda data, _: self.batch_pub.publish(data),
                                        batched=self.handshake.batched)
        return Problem(Task((TaskPath(self.path, 1.0),)), self.material, settings,
                       self.evaluator, observer=observer)

    def close(self) -> None:
        for lane in self.lanes:
            lane.close()
