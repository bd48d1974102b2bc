"""The nodes' own settings, declared once (:mod:`dimopt_ros.core.settings`): node
parameters, their descriptions, ranges and validation all come from here. ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..core.errors import InvalidParameterError
from ..core.settings import check_settings, setting
from ..core.trajectory import MAX_SAMPLES, PROFILES, PathSpec

CODECS = ('cdr', 'rclpy')
# the hot path's settings, the same on both ends of the loop (the benchmark's ablations)
HOT_PATH_THREAD: dict[str, Any] = dict(
    doc='serve the loop\'s hot subscription (candidates, answers) from a thread of its own '
        '(false: from the executor)')
WIRE_CODEC: dict[str, Any] = dict(
    doc='how candidates and answers are read and written: our CDR codec, or rclpy message '
        'objects', choices=CODECS)

JOINT_STREAMS = ('all', 'best', 'off')


@dataclass(frozen=True)
class TrajectorySettings:
    """trajectory_node: the straight-line path it publishes (0 = a timing value not given)."""

    start: tuple = setting((1.5, 0.0, 1.0), 'start point (x, y, z), base frame', unit='m',
                           lo=-1e6, hi=1e6)
    goal: tuple = setting((1.5, 1.0, 1.0), 'goal point (x, y, z), base frame', unit='m',
                          lo=-1e6, hi=1e6)
    profile: str = setting('triangular', 'speed profile', choices=PROFILES)
    duration: float = setting(1.0, 'task time T; 0 = not given', unit='s', lo=0.0, hi=1e6)
    peak_speed: float = setting(0.0, 'peak speed; 0 = not given', unit='m/s', lo=0.0, hi=1e6)
    acceleration: float = setting(0.0, 'acceleration of the profile; 0 = not given',
                                  unit='m/s^2', lo=0.0, hi=1e9)
    samples: int = setting(101, 'instants N (knots included)', lo=3, hi=MAX_SAMPLES)
    frame_id: str = setting('base_link', 'frame of the published paths')
    a1: float = setting(1.0, 'length of link 1: joint 2 is at (0, 0, a1)', unit='m',
                        lo=1e-6, hi=1e3)
    max_reach: float = setting(10.0, 'largest distance from joint 2 a design may reach',
                               unit='m', lo=1e-6, hi=1e6)

    def __post_init__(self) -> None:
        check_settings(self)
        for name in ('start', 'goal'):
            if len(getattr(self, name)) != 3:
                raise InvalidParameterError(name, list(getattr(self, name)),
                                            'must be 3 numbers x y z')
        if len(self.frame_id) > 256:
            raise InvalidParameterError('frame_id', self.frame_id[:80], 'too long')

    def spec(self) -> PathSpec:
        """The path spec; raises InvalidParameterError (a bad timing, an end point beyond
        max_reach)."""
        def given(v: float):
            return None if v == 0.0 else v
        spec = PathSpec(self.start, self.goal, duration=given(self.duration),
                        peak_speed=given(self.peak_speed),
                        acceleration=given(self.acceleration), samples=self.samples,
                        profile=self.profile)
        j2 = (0.0, 0.0, self.a1)
        for name in ('start', 'goal'):
            d = math.dist(getattr(spec, name), j2)
            if d > self.max_reach:
                raise InvalidParameterError(name, list(getattr(spec, name)),
                                            f'{d:.6g} m from joint 2, beyond max_reach '
                                            f'{self.max_reach:g} m')
        return spec


@dataclass(frozen=True)
class DynamicsSettings:
    """dynamics_node."""

    stream_joint_states: bool = setting(True, 'publish every row as sensor_msgs/JointState '
                                        '(only while someone subscribes)')
    max_paths: int = setting(16, 'paths kept for candidates to name', lo=1, hi=1000)
    memory_mb: float = setting(256.0, 'working arrays of an evaluation, at most; and apart '
                               'the per-row arrays kept for the answers of a group of designs',
                               unit='MB', lo=1.0, hi=1e6)
    hot_path_thread: bool = setting(True, **HOT_PATH_THREAD)
    wire_codec: str = setting('cdr', **WIRE_CODEC)
    gradients: bool = setting(True, 'answer gradients and jacobians when asked (false: '
                              'as an evaluator of another stack without them)')
    delay: float = setting(0.0, 'seconds to sleep per batch (a slow evaluator: benchmarks '
                           'only)', unit='s', lo=0.0, hi=60.0)

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass(frozen=True)
class LoopSettings:
    """optimizer_node: how runs go through the graph, are verified and recorded."""

    timeout: float = setting(5.0, 'seconds to wait for an answer before re-sending',
                             unit='s', lo=1e-3, hi=1e4)
    min_evaluators: int = setting(1, 'dynamics nodes a run waits for (up to timeout) before '
                                  'its first round', lo=1, hi=64)
    retries: int = setting(3, 're-sends of a missing or malformed answer before the run '
                           'fails', lo=0, hi=1000)
    path_timeout: float = setting(30.0, 'seconds to wait for the paths of a run', unit='s',
                                  lo=0.0, hi=1e5)
    autostart: bool = setting(False, 'start one run on start-up')
    run_id: str = setting('', 'id of the autostarted run; empty = generated')
    torque_limits: tuple = setting((0.0, 0.0, 0.0), 'motor torque limits |tau_i| per joint; '
                                   '0 = none on that joint', unit='N m', lo=0.0, hi=1e9)
    verify: str = setting('optimum', 'check of the evaluators\' optimum by the in-process '
                          'model: its objective there and no descent left from it '
                          '(optimum: by its quadratic model, a local search if it promises '
                          'any; search: a local search always), its objective only (value), '
                          'none (off: evaluators of another model)',
                          choices=('optimum', 'search', 'value', 'off'))
    verify_tolerance: float = setting(1e-9, 'relative difference of the objectives the '
                                      'check allows', lo=0.0, hi=1e6)
    verify_gain: float = setting(1e-9, 'relative decrease the optimum check allows a local '
                                 'search from the optimum', lo=0.0, hi=1.0)
    record: bool = setting(True, 'record every run to MCAP')
    bag_dir: str = setting('bags', 'folder of the recordings')
    record_joint_states: str = setting('all', 'joint-state streams recorded: of every '
                                       'distinct design, of the best only, or none',
                                       choices=JOINT_STREAMS)
    joint_states_max_rows: int = setting(50_000, 'joint states recorded per run, at most; '
                                         'the rest of the streams left out', lo=0,
                                         hi=10 ** 9)
    recorder: str = setting('process', 'where recordings are written: a process of their '
                            'own or this node\'s threads', choices=('process', 'inline'))
    max_paths: int = setting(64, 'paths kept (by id) for runs to name', lo=1, hi=10_000)
    max_queue: int = setting(100, 'runs waiting, at most', lo=1, hi=10_000)
    result_timeout: float = setting(
        900.0, 'seconds a finished goal of dimopt/optimize is kept for a client that asks '
        'for its result later (ROS\' default); every goal kept is in each status message the '
        'action\'s clients read (at 40 goals a message costs a client 2 ms): a client that '
        'sends many goals and asks for each result as its goal is accepted may lower it',
        unit='s', lo=0.1, hi=86_400.0)
    trajectory_node: str = setting('trajectory_node', 'the node whose current path a run '
                                   'without path ids uses (relative to this namespace)')
    feedback_period: float = setting(0.2, 'seconds between feedback messages of a run',
                                     unit='s', lo=0.0, hi=60.0)
    hot_path_thread: bool = setting(True, **HOT_PATH_THREAD)
    wire_codec: str = setting('cdr', **WIRE_CODEC)
    batches: bool = setting(True, 'send a round\'s candidates for one dynamics node and path '
                            'in one CandidateBatch, to nodes that take them (false: a '
                            'DesignCandidate each)')

    def __post_init__(self) -> None:
        check_settings(self)
        if len(self.torque_limits) != 3:
            raise InvalidParameterError('torque_limits', list(self.torque_limits),
                                        'must be 3 values (0 = none on that joint)')

    def limits(self):
        """The torque limits as the task takes them: None if there are none."""
        return None if not any(self.torque_limits) else tuple(
            v if v > 0 else math.inf for v in self.torque_limits)


def run_settings_fields() -> tuple:
    """The settings a run may set (a RunSettings field, an Optimize goal's, a command-line
    flag), as ``(settings class, field)``: declared once, here."""
    from ..core.evaluate import Material
    from ..core.search import SearchSettings
    search = ('method', 'objective', 'margin', 'a1', 'optimize_a1', 'seed', 'max_evaluations')
    material = ('elbow', 'gravity', 'mass_per_length', 'radius', 'payload_mass',
                'payload_inertia')
    return (tuple((SearchSettings, f) for f in search) + tuple((Material, f) for f in material)
            + ((LoopSettings, 'torque_limits'),))


MESSAGE_NAMES = {'objective': 'objective_name'}         # RunSettings names that differ
FLAG_NAMES = {'mass_per_length': '--density', 'payload_mass': '--payload'}
