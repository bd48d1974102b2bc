"""Topic names, message types and QoS profiles of the design loop, as typed constants.

Names are relative, under one namespace ``dimopt/``: start the nodes in a ROS namespace
(``--ros-args -r __ns:=/robot1``) to run several loops side by side.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dimopt_msgs.msg import (CandidateBatch, CartesianPath, DesignCandidate,
                             OptimizationResult, OptimizationStatus, PathIndex, ProfileBatch,
                             RunRequest, TorqueProfile)
from nav_msgs.msg import Path as NavPath
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray


def _qos(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    # rclpy's QoSProfile.__init__ takes untyped **kwargs
    return QoSProfile(  # type: ignore[no-untyped-call]
        depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
        durability=durability)


# every profile is reliable and keep-last: a listener that stops taking costs itself
# samples and never blocks the publisher
LATCHED_QOS = _qos(1, DurabilityPolicy.TRANSIENT_LOCAL)     # states: late joiners get it
PATHS_QOS = _qos(32, DurabilityPolicy.TRANSIENT_LOCAL)      # a task's paths side by side
WORK_QOS = _qos(1000, DurabilityPolicy.VOLATILE)            # a whole round of the loop
REQUEST_QOS = _qos(100, DurabilityPolicy.VOLATILE)          # a burst of run requests
# the joint-state stream and status: deep (a round's answers are thousands of samples)
STREAM_QOS = _qos(20_000, DurabilityPolicy.VOLATILE)
RECORD_QOS = STREAM_QOS                                     # what the optimiser takes
# the results: every one of a burst (refused requests are answered at once; a writer or a
# reader of depth 1 keeps only the last), the last 100 to a late joiner
RESULTS_QOS = _qos(100, DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class Topic:
    """One topic of the loop: its relative name, message type and QoS profile."""

    name: str
    type: Any
    qos: QoSProfile


# the task's paths: ours, for viewers, from other planners, and the index of them
PATH = Topic('dimopt/path', CartesianPath, PATHS_QOS)
PATH_VIZ = Topic('dimopt/path_viz', NavPath, LATCHED_QOS)
PATH_INPUT = Topic('dimopt/path_input', NavPath, REQUEST_QOS)
PATHS = Topic('dimopt/paths', PathIndex, LATCHED_QOS)
TASK_TOPICS = (PATH, PATH_VIZ, PATH_INPUT, PATHS)
# the loop's hot path, and the joint-state stream of its answers
CANDIDATES = Topic('dimopt/candidates', DesignCandidate, WORK_QOS)
PROFILES = Topic('dimopt/torque_profiles', TorqueProfile, WORK_QOS)
CANDIDATE_BATCHES = Topic('dimopt/candidate_batches', CandidateBatch, WORK_QOS)
PROFILE_BATCHES = Topic('dimopt/profile_batches', ProfileBatch, WORK_QOS)
JOINT_STATES = Topic('dimopt/joint_states', JointState, STREAM_QOS)
LOOP_TOPICS = (CANDIDATES, PROFILES, CANDIDATE_BATCHES, PROFILE_BATCHES, JOINT_STATES)
# runs asked for and answered (and the action, below)
STATUS = Topic('dimopt/status', OptimizationStatus, STREAM_QOS)
RESULT = Topic('dimopt/result', OptimizationResult, RESULTS_QOS)
RUN_REQUEST = Topic('dimopt/run_request', RunRequest, REQUEST_QOS)
RUN_TOPICS = (STATUS, RESULT, RUN_REQUEST)
# the design, for RViz and Foxglove
ROBOT_DESCRIPTION = Topic('dimopt/robot_description', String, LATCHED_QOS)
MARKERS = Topic('dimopt/arm_markers', MarkerArray, LATCHED_QOS)
TRAJECTORY = Topic('dimopt/joint_trajectory', JointTrajectory, LATCHED_QOS)
ARM_MOTION = Topic('dimopt/arm_motion', MarkerArray, WORK_QOS)     # recorded only
VISUAL_TOPICS = (ROBOT_DESCRIPTION, MARKERS, TRAJECTORY, ARM_MOTION)
ACTION = 'dimopt/optimize'               # dimopt_msgs/action/Optimize
