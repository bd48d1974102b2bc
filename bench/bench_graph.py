"""Benchmark of the design loop over ROS 2; prints ratios against baselines run in turn.

Every run through the graph is an Optimize action goal (dimopt/optimize) on the
trajectory node's path (N = 101, the default case), sent by a client of this process;
each starts once the one before has its action result (which comes once its recording
is finished). Variants that need node processes of their own run in loops of their own
(namespaces ``/bench_<pid>_<tag>``), started once and kept while their runs alternate,
round by round, with the baseline loop's. Medians; the change of a median with a 90 %
interval from resampling the rounds.

a. one optimisation through the graph (goal sent to action result; not recorded) vs the
   same in-process (Problem + optimize), for global (default) and slsqp: goal <= 3x; where
   the graph's time goes: the optimiser's run (the result's finished - started) and the
   same search run from this process over the dynamics node of another loop;
b. recording: the same global run not recorded, recorded without the joint-state streams
   (record_joint_states:=off) and with them (all), in a loop of its own, the same
   processes (parameters set between runs): goal <= +10 % a run (goal sent to the result
   on dimopt/result); bytes per evaluation of the file; how long after the result the
   file is finished (the action's result); goal sent to finished file against the
   baseline's;
c. ablations, each mechanism off in a loop of its own against the baseline loop: how
   much longer a run takes without it (the project keeps a speed mechanism only if it
   buys >= 5 %): the hot-path thread (hot_path_thread:=false on the dynamics node and the
   optimiser), candidate batches (batches:=false on the optimiser: a DesignCandidate and a
   TorqueProfile per design), our CDR codec (wire_codec:=rclpy on both), the optimum's check by its
   quadratic model (verify:=search: a local search from every optimum), the recorder process
   (recorder:=inline on the optimiser; recorded runs, with and without the streams, and
   4 goals sent at once), the allocator setting (DIMOPT_MALLOC_TUNING=0 for the node
   processes; at N = 101 and 1 001); and a second default loop against the baseline (what
   the placement of the processes alone gives: the noise floor of these comparisons);
d. a slow evaluator (2 dynamics nodes sleeping delay:=0.02 s a batch): wall time, rounds
   and evaluations of the default global search (action goal; and run from this process
   over the same nodes) against the former global search (bench_search.former_global,
   run from this process over the same nodes), with the former's estimate as its rounds
   x delay + its in-process time;
e. dynamics nodes that withhold gradients (gradients:=false): evaluations, rounds, wall
   time and gap to the exact optimum against the loop with gradients (goal: <= 150
   evaluations to 1e-6 of the optimum).
The client is a node of its own (no parameter services) spun by an executor of its own,
which asks for a result when its goal is accepted and waits for the run's visuals before
the next variant runs (untimed); the loops keep a finished goal 2 s (result_timeout).
Uses its own ROS_DOMAIN_ID (77 unless set) and discovery on this machine. If it fails,
the nodes' logs are kept (their folder named on stderr).
Run: make bench (or .venv/bin/python bench/bench_graph.py [--rounds R] [--parts abcde]).
"""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import common  # noqa: E402

common.ros_env('77')

import argparse  # noqa: E402
import itertools  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Optional  # noqa: E402

from bench_search import former_global  # noqa: E402
from common import change, median, ms  # noqa: E402
from dimopt_ros.core.evaluate import Material  # noqa: E402
from dimopt_ros.core.memory import tune_allocator  # noqa: E402
from dimopt_ros.core.score import InProcessEvaluator  # noqa: E402
from dimopt_ros.core.search import Problem, SearchSettings, optimize  # noqa: E402
from dimopt_ros.core.task import Task, TaskPath  # noqa: E402
from dimopt_ros.core.trajectory import PathSpec, make_path  # noqa: E402
from dimopt_ros.recording.reader import is_finished  # noqa: E402

TRAJ = dict(start=[1.5, 0.0, 1.0], goal=[1.5, 1.0, 1.0], duration=1.0, samples=101)
SPEC = PathSpec(tuple(TRAJ['start']), tuple(TRAJ['goal']), duration=1.0, samples=101)
WARM_UPS = 3        # runs of a new loop before it is timed (matching, first imports)
KEEP = 5.0          # [%] what a speed mechanism must buy to be kept
DELAY = 0.02        # [s] the slow evaluator's sleep per batch
GROUP = 4           # goals sent at once (what a study of runs one after another pays)
RUN_IDS = itertools.count(1)
# [s] the loops' result_timeout: this client asks for each result when its goal is
# accepted, and the hundreds of goals a benchmark sends would otherwise all be in every
# status message of the action (2-4 ms a goal at 60), which a user's run does not pay
RESULT_TIMEOUT = 2.0


def run_id(tag: str) -> str:
    return f'{tag}-{next(RUN_IDS)}'


def in_process(method: str = 'global', gradients: bool = True):
    """([s], SearchResult) of the same optimisation in this process."""
    task = Task((TaskPath(SPEC, 1.0),))
    evaluator = None if gradients else InProcessEvaluator(task.sampled(), gradients=False)
    t0 = time.perf_counter()
    result = optimize(Problem(task, Material(), SearchSettings(method=method), evaluator))
    return time.perf_counter() - t0, result


def same(out: dict, local, rel: float = 1e-9) -> bool:
    return abs(out['objective'] / local.objective - 1) <= rel and \
        max(abs(a - b) for a, b in zip(out['links'], local.links)) <= 1e-6


class Bench:
    def __init__(self, rounds: int) -> None:
        self.rounds = rounds
        self.tmp = Path(tempfile.mkdtemp(prefix='dimopt-bench-graph-'))
        self.bags = self.tmp / 'bags'
        self.ros = common.Ros()
        self.loops: list = []
        self.goals: list = []           # (what, goal, measured, met)
        self.rec: Optional[common.Loop] = None

    def loop(self, tag: str, optimizer=None, dynamics: int = 1, dynamics_params=None,
             env=None, warm: bool = True, samples: int = 101) -> common.Loop:
        """A loop of the default case (not recorded unless ``optimizer`` says), warmed up
        (``warm``: else only its processes started)."""
        opt = {'record': False, 'bag_dir': str(self.bags), 'result_timeout': RESULT_TIMEOUT,
               **(optimizer or {})}
        loop = common.Loop(self.ros, tag, self.tmp / 'log', dict(TRAJ, samples=samples),
                           opt, dynamics, dynamics_params, env)
        self.loops.append(loop)
        if warm:
            loop.warm(WARM_UPS)
        return loop

    def drop(self, loop: common.Loop) -> None:
        loop.stop()
        self.loops.remove(loop)

    def goal(self, what: str, target: str, measured: str, met: bool) -> None:
        self.goals.append((what, target, measured, met))

    def close(self, failed: bool = False) -> None:
        """Stop every loop; the nodes' logs are kept (and named) if the benchmark
        ``failed``, removed with the rest otherwise."""
        for loop in self.loops:
            loop.stop()
        self.ros.close()
        if failed and (self.tmp / 'log').is_dir():
            kept = Path(tempfile.gettempdir()) / f'dimopt-bench-graph-logs-{os.getpid()}'
            shutil.move(str(self.tmp / 'log'), kept)
            print(f'bench_graph: the nodes\' logs are kept in {kept}', file=sys.stderr)
        shutil.rmtree(self.tmp, ignore_errors=True)

    # -- a ------------------------------------------------------------------------------
    def part_a(self, base: common.Loop) -> None:
        rounds = max(10, self.rounds // 2)
        print(f'\na. one optimisation (N = 101), through the graph (goal to action result, '
              f'not recorded) vs in-process\n   (medians of {rounds} runs each, in turn); '
              'and the same search run from this process over a\n   dynamics node of '
              'another loop (no optimiser node: no goal, queue, checks, visuals, result)')
        here = self.loop('a-here')
        search = common.LocalSearch(here, make_path(SPEC), Material())
        try:
            for method in ('global', 'slsqp'):
                def run(way: str, i: int):
                    if way == 'in-process':
                        return in_process(method)
                    if way == 'from here':
                        t0 = time.perf_counter()
                        problem = search.problem(run_id('a-here'), SearchSettings(method=method))
                        result = optimize(problem)
                        return time.perf_counter() - t0, result
                    r = base.run(run_id(f'a-{method}'), method=method)
                    return r.to_done, r
                got = common.in_turn(rounds, dict.fromkeys(('in-process', 'graph',
                                                            'from here')), run)
                self.report_a(method, got)
        finally:
            search.close()
            self.drop(here)

    def report_a(self, method: str, got: dict) -> None:
        local_t = [t for t, _ in got['in-process']]
        graph_t = [t for t, _ in got['graph']]
        here_t = [t for t, _ in got['from here']]
        t_local, t_graph = median(local_t), median(graph_t)
        local, out = got['in-process'][-1][1], got['graph'][-1][1].result
        mine = {'objective': got['from here'][-1][1].objective,
                'links': got['from here'][-1][1].links}
        session = median([r.session for _, r in got['graph']])
        ratio = t_graph / t_local
        print(f'   {method:6s}: in-process {ms(t_local)}, graph {ms(t_graph)}: '
              f'{ratio:4.2f}x (goal <= 3x; {change(graph_t, local_t).strip()});\n'
              f'           {out["evaluations"]} evaluations, {out["rounds"]} rounds; same '
              f'optimum: {same(out, local)} (from here: {same(mine, local)});\n'
              f'           of the graph\'s time {ms(session).strip()} in the optimiser\'s '
              f'run (paths, handshake, search, check, visuals: '
              f'{(session - t_local) / out["rounds"] * 1e3:.2f} ms a round more than '
              f'in-process), {ms(t_graph - session).strip()} around it (goal, queue, '
              'result, action);\n'
              f'           from here {ms(median(here_t)).strip()} '
              f'({median(here_t) / t_local:.2f}x in-process; handshake and search): '
              f'{(median(here_t) - t_local) / out["rounds"] * 1e3:.2f} ms a round more '
              'than in-process')
        self.goal(f'{method} through the graph vs in-process', '<= 3x', f'{ratio:.2f}x',
                  ratio <= 3)

    def recording_loop(self) -> common.Loop:
        """The loop of the recorded runs (b, and the recorder process's side in c): of
        its own, so that no other loop has a recorder process (which looks at its pipe
        every half second) or has written files."""
        if self.rec is None:
            self.rec = self.loop('rec', {'record': True})
        return self.rec

    def part_b(self) -> None:
        base = self.recording_loop()
        ways = {'not recorded (the baseline)': dict(record=False, record_joint_states='off'),
                'recorded, without the streams (off)': dict(record=True,
                                                            record_joint_states='off'),
                'recorded, with the streams (all)': dict(record=True,
                                                         record_joint_states='all')}
        print(f'\nb. recording (global, N = 101; a loop of its own, the same processes, '
              f'parameters set between runs;\n   medians of {self.rounds} runs each, in turn)')

        def run(way: str, i: int):
            base.set('optimizer_node', **ways[way])
            r = base.run(run_id('b'))
            size = 0
            if r.result['recording']:
                path = r.result['recording']
                if not is_finished(path):
                    raise RuntimeError(f'{path}: not finished at the action result')
                size = os.path.getsize(path)
                os.unlink(path)
            return r, size
        got = common.in_turn(self.rounds, ways, run)
        names = list(ways)
        zero = [r.to_result for r, _ in got[names[0]]]
        zero_done = [r.to_done for r, _ in got[names[0]]]
        print(f'   {names[0]:36s}: {ms(median(zero))} to the result')
        for way in names[1:]:
            t = [r.to_result for r, _ in got[way]]
            done = [r.to_done for r, _ in got[way]]
            after = [r.to_done - r.to_result for r, _ in got[way]]
            per_eval = median([s / r.result['evaluations'] for r, s in got[way]])
            print(f'   {way:36s}: {ms(median(t))} to the result, {change(t, zero)} '
                  f'(goal <= +10 %)\n   {"":36s}  {per_eval / 1e3:7.1f} kB per evaluation; '
                  f'file finished {median(after) * 1e3:.1f} ms after the result; goal to '
                  f'finished file {change(done, zero_done)}')
            self.goal(f'recording, {way[10:]}', '<= +10 % a run',
                      f'{(median(t) / median(zero) - 1) * 100:+.1f} %',
                      median(t) / median(zero) - 1 <= 0.10)

    # -- c ------------------------------------------------------------------------------
    def part_c(self, base: common.Loop) -> None:
        print(f'\nc. ablations (global, N = 101 unless said): a run without the mechanism '
              f'against the baseline loop\n   with it, each in a loop of its own, '
              f'{self.rounds} rounds in turn (goal sent to action result; not recorded\n'
              f'   unless said). A mechanism is kept if it buys >= {KEEP:g} % (a run without '
              'it takes that much longer).')
        # (what, optimiser and dynamics node parameters, environment, N)
        cases = [
            ('placement alone (a second default loop: the A/A control)', {}, None, None, 101),
            ('hot-path thread (hot_path_thread:=false on both)',
             {'hot_path_thread': False}, {'hot_path_thread': False}, None, 101),
            ('candidate batches (batches:=false: a message per design each way)',
             {'batches': False}, None, None, 101),
            ('CDR codec (wire_codec:=rclpy on both)', {'wire_codec': 'rclpy'},
             {'wire_codec': 'rclpy'}, None, 101),
            ('optimum check by the quadratic model (verify:=search: a local search always)',
             {'verify': 'search'}, None, None, 101),
            ('allocator setting (DIMOPT_MALLOC_TUNING=0)', {}, None,
             {'DIMOPT_MALLOC_TUNING': '0'}, 101),
            ('allocator setting at N = 1 001 (against a default loop at N = 1 001)', {}, None,
             {'DIMOPT_MALLOC_TUNING': '0'}, 1001)]
        self.verdicts = []
        # all variants' processes start at once (idle until their turn)
        variants = [self.loop(f'c{k}', opt, 1, dyn, env, warm=False, samples=n)
                    for k, (_, opt, dyn, env, n) in enumerate(cases)]
        base_1001 = self.loop('c-base-1001', warm=False, samples=1001)
        inline = self.loop('c-inline', {'recorder': 'inline', 'record': True}, warm=False)
        for k, ((what, *_, n), variant) in enumerate(zip(cases, variants)):
            variant.warm(WARM_UPS)
            with_ = base if n == 101 else base_1001
            if n != 101:
                with_.warm(WARM_UPS)
            loops = {'with': with_, 'without': variant}

            def run(way: str, i: int, loops=loops, k=k) -> float:
                return loops[way].run(run_id(f'c{k}')).to_done
            try:
                got = common.in_turn(self.rounds if n == 101 else max(5, self.rounds // 3),
                                     loops, run)
            finally:
                self.drop(variant)
                if n != 101:
                    self.drop(with_)
            self.verdict(what, got['without'], got['with'], control=(k == 0))
        # the recorder process: recorded runs, with and without the streams, against the
        # recording loop of part b
        rec = self.recording_loop()
        inline.warm(WARM_UPS)
        sides = (('process', rec), ('inline', inline))
        ways = {f'{name} {js}': (loop, js) for name, loop in sides for js in ('all', 'off')}

        def run_recorded(way: str, i: int):
            loop, js = ways[way]
            loop.set('optimizer_node', record=True, record_joint_states=js)
            r = loop.run(run_id('c-rec'))
            os.unlink(r.result['recording'])
            return r

        def group(way: str, i: int):
            loop = dict(sides)[way]
            loop.set('optimizer_node', record=True, record_joint_states='all')
            out = common.run_many(loop, [run_id('c-group') for _ in range(GROUP)])
            for r in out[2]:
                os.unlink(r['recording'])
            return out
        try:
            got = common.in_turn(self.rounds, ways, run_recorded)
            groups = common.in_turn(max(5, self.rounds // 3), dict(sides), group)
        finally:
            self.drop(inline)
        for js, label in (('all', 'with the streams'), ('off', 'without the streams')):
            proc, inline_runs = got[f'process {js}'], got[f'inline {js}']
            self.verdict(f'recorder process (recorder:=inline; recorded, {label}): to the '
                         'result', [r.to_result for r in inline_runs],
                         [r.to_result for r in proc], short=f'recorder process, {label}')
            self.verdict(f'{"":16s}goal to action result (file finished)',
                         [r.to_done for r in inline_runs], [r.to_done for r in proc],
                         short='(to the action result {gain})')
        self.verdict(f'{"":16s}{GROUP} goals at once (with the streams), a run\'s share of '
                     'first goal to last action result',
                     [t for _, t, _ in groups['inline']], [t for _, t, _ in groups['process']],
                     short=f'recorder process, {GROUP} goals at once')
        print('   verdicts:\n' + '\n'.join(f'      {v}' for v in self.verdicts))

    def verdict(self, what: str, without: list, with_: list, control: bool = False,
                short: str = '') -> None:
        lo, hi = common.interval(without, with_)
        gain = (median(without) / median(with_) - 1) * 100
        print(f'   {what}\n      with {ms(median(with_))}, without {ms(median(without))}: '
              f'{change(without, with_)}', end='')
        if control:
            print('  (no mechanism: the noise of a comparison between loops)')
            return
        keep = 'earns its keep' if gain >= KEEP else f'buys < {KEEP:g} %'
        sure = '' if (lo * 100 >= KEEP or hi * 100 < KEEP) else ' (the interval spans ' \
            f'{KEEP:g} %)'
        print(f'  -> {keep}{sure}')
        if '{gain}' in short:         # a second measure of the verdict before
            self.verdicts[-1] += ' ' + short.format(gain=f'{gain:+.1f} %')
        else:
            self.verdicts.append(f'{short or what.split(" (")[0]}: {gain:+.1f} % {keep}')

    # -- d ------------------------------------------------------------------------------
    def part_d(self) -> None:
        rounds = max(3, self.rounds // 8)
        print(f'\nd. a slow evaluator: 2 dynamics nodes with delay:={DELAY:g} s a batch '
              f'(global, N = 101; medians of {rounds} runs each, in turn)')
        slow = self.loop('d-slow', {}, 2, {'delay': DELAY})
        search = common.LocalSearch(slow, make_path(SPEC), Material())
        stats: dict = {}

        def run(way: str, i: int):
            if way == 'global (action goal)':
                r = slow.run(run_id('d'))
                stats[way] = (r.result['evaluations'], r.result['rounds'])
                return r.to_done
            t0 = time.perf_counter()
            problem = search.problem(run_id('d-local'), SearchSettings())
            if way == 'former global (from here)':
                former_global(problem)
            else:
                optimize(problem)
            stats[way] = (problem.evaluations, problem.batches)
            return time.perf_counter() - t0
        ways = ('global (action goal)', 'global (from here)', 'former global (from here)')
        try:
            got = common.in_turn(rounds, dict.fromkeys(ways), run)
        finally:
            search.close()
            self.drop(slow)
        t_new, _ = in_process()
        former_local = []
        for _ in range(5):
            t0 = time.perf_counter()
            problem = Problem(Task((TaskPath(SPEC, 1.0),)), Material(), SearchSettings())
            former_global(problem)
            former_local.append(time.perf_counter() - t0)
        for way in ways:
            e, r = stats[way]
            print(f'   {way:27s}: {ms(median(got[way]))} a run, {e:4d} evaluations, '
                  f'{r:3d} rounds' + (f'; {change(got[way], got[ways[0]])} against the '
                                      'action goal' if way != ways[0] else ''))
        e, r = stats[ways[2]]
        estimate = r * DELAY + median(former_local)
        print(f'   former, estimated as rounds x delay + in-process time: {r} x '
              f'{DELAY * 1e3:.0f} ms + {median(former_local) * 1e3:.1f} ms = '
              f'{estimate * 1e3:.1f} ms')
        print(f'   former / default (both from here): '
              f'{median(got[ways[2]]) / median(got[ways[1]]):.2f}x the wall time, '
              f'{stats[ways[2]][0] / stats[ways[1]][0]:.1f}x the evaluations, '
              f'{stats[ways[2]][1] / stats[ways[1]][1]:.2f}x the rounds')

    # -- e ------------------------------------------------------------------------------
    def part_e(self, base: common.Loop) -> None:
        rounds = max(5, self.rounds // 4)
        print(f'\ne. dynamics nodes without gradients (gradients:=false; global, N = 101; '
              f'medians of {rounds} runs each, in turn)')
        blind = self.loop('e-nograd', {}, 1, {'gradients': False})
        try:
            loops = {'with gradients': base, 'without': blind}
            got = common.in_turn(rounds, loops, lambda way, i: loops[way].run(run_id('e')))
        finally:
            self.drop(blind)
        _, exact = in_process()
        _, fd = in_process(gradients=False)
        for way, runs in got.items():
            out = runs[-1].result
            gap = out['objective'] / exact.objective - 1
            print(f'   {way:15s}: {ms(median([r.to_done for r in runs]))} a run, '
                  f'{out["evaluations"]:4d} evaluations, {out["rounds"]:3d} rounds, gradient '
                  f'{out["gradient"] or "?"}, U - U* = {gap:.1e} U*')
        out = got['without'][-1].result
        gap = out['objective'] / exact.objective - 1
        print(f'   without gradients vs with: '
              f'{change([r.to_done for r in got["without"]], [r.to_done for r in got["with gradients"]])}; '  # noqa: E501
              f'in-process without gradients: {fd.evaluations} evaluations, {fd.rounds} '
              f'rounds, the same result as the graph: {same(out, fd)}')
        self.goal('no gradients: evaluations to 1e-6 of the optimum', '<= 150',
                  f'{out["evaluations"]} (gap {gap:.1e})',
                  out['evaluations'] <= 150 and abs(gap) <= 1e-6)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rounds', type=int, default=30, help='rounds of parts b and c '
                    '(a: half, d: an eighth, e: a quarter)')
    ap.add_argument('--parts', default='abcde', help='which parts to run (default abcde)')
    a = ap.parse_args()
    tune_allocator()
    t0 = time.perf_counter()
    print(f'bench_graph: {common.load()} at the start')
    bench = Bench(a.rounds)
    failed = True
    try:
        base = bench.loop('base')
        parts = {'a': lambda: bench.part_a(base), 'b': bench.part_b,
                 'c': lambda: bench.part_c(base), 'd': bench.part_d,
                 'e': lambda: bench.part_e(base)}
        for name, part in parts.items():
            if name in a.parts:
                t = time.perf_counter()
                part()
                print(f'   ({time.perf_counter() - t:.0f} s)', flush=True)
        failed = False
    finally:
        bench.close(failed)
    if bench.goals:
        print('\ngoals:')
        for what, target, measured, met in bench.goals:
            print(f'   {what:52s} {target:16s} {measured:22s} {"met" if met else "NOT MET"}')
    print(f'({time.perf_counter() - t0:.0f} s; {common.load()} at the end)')


if __name__ == '__main__':
    main()
