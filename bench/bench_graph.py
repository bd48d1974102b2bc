"""Benchmark of the design loop over ROS 2; prints ratios against in-process runs.

1. wall time of one optimisation through the graph (request to result) vs the same
   optimisation in-process (goal: <= 3x), for slsqp and global; the probe listens to
   the results only (a listener of every torque profile takes its share of the 2 cores);
2. torque-profile round trips per second (candidate out, profile back), one at a time
   and in batches of 100;
3. the same global run not recorded, recorded without and with the joint-state stream
   (the same processes, run by run in turn, 60 rounds, with a 90 % interval of the
   ratio; goal: <= 10 % slower), the recording's bytes per evaluation, how long after
   the result its file is finished, with the ratio of request to finished file against
   the baseline's request to result; and, in the same rounds, 4 runs requested at once
   (the optimiser takes each as soon as the one before has its result, while the
   recorder finishes that one's file: what a study of runs one after another pays),
   time a run from the first request to the last result.
Each run (each group of 4) starts once the one before is over: its result in, its file
finished (polled every half millisecond: at the executor's 10 ms, the run after a
recorded one started after an idle gap of up to 10 ms the baseline did not have, and
cold: 1-3 ms slower).
Uses its own ROS_DOMAIN_ID (77 unless set). Run: make bench.
"""
from __future__ import annotations

import contextlib
import itertools
import os
import random
import shutil
import statistics
import subprocess
import tempfile
import time

os.environ.setdefault('ROS_DOMAIN_ID', '77')

import rclpy  # noqa: E402
from dimopt_msgs.msg import (DesignCandidate, OptimizationResult, RunRequest,  # noqa: E402
                             TorqueProfile)
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dimopt_ros.bringup import executable, ros_args, stop_processes  # noqa: E402
from dimopt_ros.conversions import candidate_to_msg  # noqa: E402
from dimopt_ros.core.case import Case  # noqa: E402
from dimopt_ros.core.evaluate import Material  # noqa: E402
from dimopt_ros.core.search import SearchSettings  # noqa: E402
from dimopt_ros.core.trajectory import PathSpec  # noqa: E402
from dimopt_ros.interfaces import (LATCHED_QOS, TOPIC_CANDIDATES, TOPIC_PROFILES,  # noqa
                                   TOPIC_RESULT, TOPIC_RUN_REQUEST, WORK_QOS)
from dimopt_ros.recording.reader import is_finished  # noqa: E402

PATH = dict(start=[1.5, 0.0, 1.0], goal=[1.5, 1.0, 1.0], duration=1.0, samples=100)
WARM_UPS = itertools.count()
REPEAT = 5
ROUNDS = 60         # recorded or not, run by run in turn
BACK_TO_BACK = 4    # runs requested at once, each round
FILE_POLL = 0.0005  # [s] between looks at whether a run's file is finished


class Probe:
    def __init__(self) -> None:
        self.node = rclpy.create_node('bench_graph')
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.results, self.answers, self.params = {}, [], {}
        self.finished_after = 0.0   # [s] from the last run's result to its finished file
        self.node.create_subscription(OptimizationResult, TOPIC_RESULT,
                                      lambda m: self.results.setdefault(m.run_id, m),
                                      LATCHED_QOS)
        self.answering = None     # a listener of the profiles: only while it counts them
        self.request = self.node.create_publisher(RunRequest, TOPIC_RUN_REQUEST, 10)
        self.cands = self.node.create_publisher(DesignCandidate, TOPIC_CANDIDATES, WORK_QOS)

    def set_parameter(self, node: str, name: str, value) -> None:
        client = self.params.get(node) or self.node.create_client(
            SetParameters, f'/{node}/set_parameters')
        self.params[node] = client
        self.spin_until(lambda: client.service_is_ready())
        future = client.call_async(SetParameters.Request(
            parameters=[Parameter(name, value=value).to_parameter_msg()]))
        self.spin_until(future.done)
        if not future.result().results[0].successful:
            raise RuntimeError(f'{node}: {name} := {value} refused')

    def spin_until(self, cond, timeout=120.0, step=0.01) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise RuntimeError('benchmark timed out')
            self.ex.spin_once(timeout_sec=step)

    def run(self, run_id: str, method: str) -> tuple[float, OptimizationResult]:
        t0 = time.perf_counter()
        self.request.publish(RunRequest(run_id=run_id, method=method, gravity=-1.0,
                                        margin=-1.0))
        self.spin_until(lambda: run_id in self.results)
        elapsed = time.perf_counter() - t0
        result = self.results[run_id]
        if result.recording:    # the optimiser is ready again once the file is finished
            self.spin_until(lambda: is_finished(result.recording), step=FILE_POLL)
        self.finished_after = time.perf_counter() - t0 - elapsed
        return elapsed, result

    def back_to_back(self, run_ids: list, method: str) -> float:
        """[s] a run of ``run_ids`` requested at once: first request to last result over
        their number (the results are latched, one deep: the optimiser's runs go in
        order, so the last one's says that all are over); then its file finished."""
        t0 = time.perf_counter()
        for run_id in run_ids:
            self.request.publish(RunRequest(run_id=run_id, method=method, gravity=-1.0,
                                            margin=-1.0))
        self.spin_until(lambda: run_ids[-1] in self.results, step=FILE_POLL)
        elapsed = (time.perf_counter() - t0) / len(run_ids)
        last = self.results[run_ids[-1]]
        if last.recording:
            self.spin_until(lambda: is_finished(last.recording), step=FILE_POLL)
        return elapsed


@contextlib.contextmanager
def graph(probe: Probe, stream: bool = True, **optimizer):
    procs = [subprocess.Popen([executable(exe)] + ros_args(name, params),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for exe, name, params in (('trajectory_node', 'trajectory_node', PATH),
                                       ('dynamics_node', 'dyn',
                                        {'stream_joint_states': stream}),
                                       ('optimizer_node', 'optimizer_node', optimizer))]
    try:
        probe.spin_until(lambda: probe.request.get_subscription_count() and
                         probe.cands.get_subscription_count() >= 1)
        probe.run(f'warm-up-{next(WARM_UPS)}', 'slsqp')   # first matching, first imports
        yield
    finally:
        stop_processes(procs)


def walls(runs: list) -> list:
    """[s] the wall times of ``runs`` ((time, result) each)."""
    return [t for t, _ in runs]


def cycles(runs: list, after: list) -> list:
    """[s] request to finished file, run by run: what runs one after another take."""
    return [t + f for (t, _), f in zip(runs, after)]


def interval(a: list, b: list, draws: int = 1000) -> tuple:
    """90 % interval of median(a) / median(b) - 1 for runs taken in rounds (a[i] and b[i]
    in round i), by resampling the rounds (seeded)."""
    rng = random.Random(0)
    k = range(len(a))
    ratios = sorted(statistics.median(a[i] for i in pick) /
                    statistics.median(b[i] for i in pick) - 1
                    for pick in ([rng.choice(k) for _ in k] for _ in range(draws)))
    return ratios[int(0.05 * draws)], ratios[int(0.95 * draws)]


def main() -> None:
    rclpy.init()
    probe = Probe()
    spec = PathSpec(tuple(PATH['start']), tuple(PATH['goal']), duration=1.0, samples=100)
    bags = tempfile.mkdtemp(prefix='dimopt-bench-')
    try:
        with graph(probe, record=False):
            print('one optimisation (N = 100), through the graph (not recorded) vs in-process')
            print(f'  (median of {3 * REPEAT} runs each, in turn, after a warm-up run)')
            for method in ('slsqp', 'global'):
                case = Case(spec, Material(), SearchSettings(method=method))
                local, times, runs = None, [], []
                for i in range(3 * REPEAT):     # in turn: the machine's moods hit both
                    t0 = time.perf_counter()
                    local = case.solve()
                    times.append(time.perf_counter() - t0)
                    runs.append(probe.run(f'bench-{method}-{i}', method))
                t_local = statistics.median(times)
                t_graph, r = statistics.median(t for t, _ in runs), runs[-1][1]
                same = max(abs(a - b) for a, b in zip(r.links, local.links)) < 1e-6
                print(f'  {method:6s}: in-process {t_local * 1e3:8.1f} ms, graph '
                      f'{t_graph * 1e3:8.1f} ms, ratio {t_graph / t_local:6.1f}x '
                      f'(goal <= 3x); {r.evaluations} evaluations, same optimum: {same}')
            mat = Material()
            probe.answering = probe.node.create_subscription(     # not there in the runs
                TorqueProfile, TOPIC_PROFILES, probe.answers.append, WORK_QOS)
            probe.spin_until(lambda: probe.answering.get_publisher_count() >= 1)
            for batch in (1, 100):
                probe.answers.clear()
                total = 300
                t0 = time.perf_counter()
                for start in range(0, total, batch):
                    for cid in range(start, start + batch):
                        probe.cands.publish(candidate_to_msg('bench', cid, [1.0, 1.0, 0.9],
                                                             mat))
                    probe.spin_until(lambda: len(probe.answers) >= start + batch)
                dt = time.perf_counter() - t0
                print(f'  torque-profile round trips, batches of {batch:3d}: '
                      f'{total / dt:8.0f} /s')
            probe.node.destroy_subscription(probe.answering)
        print(f'\nrecording (global, N = 100; median of {ROUNDS} runs each, after a '
              f'warm-up; 90 % interval of the median ratio by resampling the rounds)')
        # the same processes record or not, run by run in turn (the optimiser reads
        # `record` and `record_joint_states` at the start of each run): no difference
        # between process placements, which alone move medians by 20 %
        ways = {'not recorded (the baseline)': (False, False),
                'recorded, without the joint-state stream': (True, False),
                'recorded, with the joint-state stream': (True, True)}
        runs: dict = {way: [] for way in ways}
        after: dict = {way: [] for way in ways}     # [s] result to finished file
        group: dict = {way: [] for way in ways}     # [s] a run of runs requested at once
        with graph(probe, record=True, bag_dir=bags):
            for i in range(ROUNDS):          # the order turned round each round
                order = list(ways.items())[::1 if i % 2 else -1]
                for way, (record, stream) in order + order[::-1]:
                    probe.set_parameter('optimizer_node', 'record', record)
                    probe.set_parameter('optimizer_node', 'record_joint_states', stream)
                    tag = f'rec-{record}-{stream}-{i}'
                    if len(runs[way]) == i:
                        runs[way].append(probe.run(tag, 'global'))
                        after[way].append(probe.finished_after)
                    else:
                        group[way].append(probe.back_to_back(
                            [f'{tag}-{k}' for k in range(BACK_TO_BACK)], 'global'))
        baseline = 'not recorded (the baseline)'
        base = statistics.median(walls(runs[baseline]))
        cycle_base = statistics.median(cycles(runs[baseline], after[baseline]))
        group_base = statistics.median(group[baseline])
        for way, got in runs.items():
            t, r = statistics.median(walls(got)), got[-1][1]
            g = statistics.median(group[way])
            if not r.recording:
                print(f'  {way:42s}: {t * 1e3:7.1f} ms; {BACK_TO_BACK} requested at once: '
                      f'{g * 1e3:.1f} ms a run')
                continue
            low, high = interval(walls(got), walls(runs[baseline]))
            g_low, g_high = interval(group[way], group[baseline])
            print(f'  {way:42s}: {t * 1e3:7.1f} ms, {(t / base - 1) * 100:+6.1f} % '
                  f'({low * 100:+.1f} to {high * 100:+.1f} %; goal <= +10 %); '
                  f'{os.path.getsize(r.recording) / r.evaluations:7.0f} bytes per evaluation;'
                  f'\n  {"":42s}  file finished {statistics.median(after[way]) * 1e3:.1f} ms '
                  f'after the result; request to finished file '
                  f'{(statistics.median(cycles(got, after[way])) / cycle_base - 1) * 100:+.1f} %;'
                  f'\n  {"":42s}  {BACK_TO_BACK} requested at once: {g * 1e3:.1f} ms a run, '
                  f'{(g / group_base - 1) * 100:+.1f} % ({g_low * 100:+.1f} to '
                  f'{g_high * 100:+.1f} %)')
    finally:
        probe.ex.shutdown()
        probe.node.destroy_node()
        rclpy.try_shutdown()
        shutil.rmtree(bags, ignore_errors=True)     # 300 MB of recordings


if __name__ == '__main__':
    main()
