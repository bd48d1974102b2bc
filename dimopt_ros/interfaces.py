"""Topic names and QoS profiles of the design loop, as named constants.

Topic names are relative, under one namespace ``dimopt/``: start the nodes in a ROS
namespace (``--ros-args -r __ns:=/robot1``) to run several loops side by side.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

TOPIC_PATH = 'dimopt/path'                    # dimopt_msgs/CartesianPath
TOPIC_PATH_VIZ = 'dimopt/path_viz'            # nav_msgs/Path (RViz / Foxglove)
TOPIC_PATH_INPUT = 'dimopt/path_input'        # nav_msgs/Path from another planner
TOPIC_CANDIDATES = 'dimopt/candidates'        # dimopt_msgs/DesignCandidate
TOPIC_PROFILES = 'dimopt/torque_profiles'     # dimopt_msgs/TorqueProfile
TOPIC_JOINT_STATES = 'dimopt/joint_states'    # sensor_msgs/JointState, one per sample
TOPIC_STATUS = 'dimopt/status'                # dimopt_msgs/OptimizationStatus
TOPIC_RESULT = 'dimopt/result'                # dimopt_msgs/OptimizationResult
TOPIC_RUN_REQUEST = 'dimopt/run_request'      # dimopt_msgs/RunRequest

# a path and a result are states: late joiners get the last one
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# requests and answers of the loop: reliable, deep enough for a whole batch
WORK_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
# what a recorder takes: reliable, keep-all and deep (a batch's joint-state stream comes
# in one burst of thousands of samples: a reader whose history is full refuses samples,
# and their repair waits for the writer's next heartbeat, seconds later)
RECORD_QOS = QoSProfile(depth=20_000, history=HistoryPolicy.KEEP_ALL,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# the joint-state stream and status: reliable, volatile, deep: a burst of the stream (a
# batch of answers is tens of thousands of samples) must not overwrite samples a recorder
# that keeps up has not acknowledged yet; keep-last, not keep-all, so that a listener
# that stops taking costs itself samples and never blocks or fails the publisher
STREAM_QOS = QoSProfile(depth=20_000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def loop_topics() -> dict:
    """The loop's topics as ``key: (message class, topic, QoS)``, what the optimiser
    records."""
    from dimopt_msgs.msg import (CartesianPath, DesignCandidate, OptimizationResult,
                                 OptimizationStatus, TorqueProfile)
    from sensor_msgs.msg import JointState
    return {'path': (CartesianPath, TOPIC_PATH, LATCHED_QOS),
            'candidates': (DesignCandidate, TOPIC_CANDIDATES, WORK_QOS),
            'profiles': (TorqueProfile, TOPIC_PROFILES, WORK_QOS),
            'joint_states': (JointState, TOPIC_JOINT_STATES, STREAM_QOS),
            'status': (OptimizationStatus, TOPIC_STATUS, STREAM_QOS),
            'result': (OptimizationResult, TOPIC_RESULT, LATCHED_QOS)}


LOOP_TOPICS = loop_topics()
