"""Names and layouts of the topics, shared by the nodes, the offline log writer
and the analysis (ROS-free)."""

from __future__ import annotations

# Relative names, as the nodes create them (a namespace or a remap moves them).
CLOCK_TOPIC = "/clock"
ENCODER_TOPIC = "stage/encoder"
STATE_TOPIC = "stage/state"
DONE_TOPIC = "stage/done"
COMMAND_TOPIC = "controller/command"
ESTIMATES_TOPIC = "controller/estimates"
STATUS_TOPIC = "controller/status"
# Execution time per sample (io/messages.py's timing records), logged beside the data.
STAGE_TIMING_TOPIC = "stage/timing"
CONTROLLER_TIMING_TOPIC = "controller/timing"
# Batched telemetry (telemetry_batch_samples > 1, see io/batch.py): the logger-only
# messages of many samples in one; the logger writes them to their own topics.
STAGE_TELEMETRY_TOPIC = "stage/telemetry"
CONTROLLER_TELEMETRY_TOPIC = "controller/telemetry"
PARAMETERS_TOPIC = "/precision_stage/parameters"
# The nodes' health reports (diagnostic_msgs/DiagnosticArray, 1 Hz, wall clock): in
# the log, as ros2 bag record -a keeps them, but not in the run's figures or replay.
DIAGNOSTICS = "/diagnostics"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
# Flow control, not recorded: how many samples the logger holds on every per-sample
# topic, and whether the stage is holding for it (back-pressure).
LOGGER_PROGRESS_TOPIC = "logger/progress"
STAGE_PAUSED_TOPIC = "stage/paused"

# As they appear in a log of nodes started without a namespace.
ENCODER = "/" + ENCODER_TOPIC
STATE = "/" + STATE_TOPIC
DONE = "/" + DONE_TOPIC
COMMAND = "/" + COMMAND_TOPIC
ESTIMATES = "/" + ESTIMATES_TOPIC
STATUS = "/" + STATUS_TOPIC
STAGE_TIMING = "/" + STAGE_TIMING_TOPIC
CONTROLLER_TIMING = "/" + CONTROLLER_TIMING_TOPIC
PER_SAMPLE_TOPICS = (CLOCK_TOPIC, ENCODER, STATE, COMMAND, ESTIMATES, STATUS)
"""The run's data: a whole run has the scenario's count on each. (The timing topics
are measurements of the run, not its data: a simulated run has none.)"""
TIMING_TOPICS = (STAGE_TIMING, CONTROLLER_TIMING)
# The topics a namespace moves (the others are absolute).
RELATIVE_TOPICS = (ENCODER, STATE, DONE, COMMAND, ESTIMATES, STATUS, *TIMING_TOPICS)


def namespace_of(topic: str) -> str | None:
    """The namespace that puts one of RELATIVE_TOPICS at ``topic`` ("" for none), or
    None when ``topic`` is not one of them in any namespace."""
    for relative in RELATIVE_TOPICS:
        if topic == relative:
            return ""
        if topic.endswith(relative) and topic.startswith("/") and len(topic) > len(relative):
            return topic[: -len(relative)]
    return None


JOINT_STATE = "sensor_msgs/msg/JointState"
CLOCK = "rosgraph_msgs/msg/Clock"
UINT64 = "std_msgs/msg/UInt64"
UINT8_MULTI_ARRAY = "std_msgs/msg/UInt8MultiArray"
PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"

TYPES = {
    CLOCK_TOPIC: CLOCK,
    ENCODER: JOINT_STATE,
    STATE: JOINT_STATE,
    COMMAND: JOINT_STATE,
    ESTIMATES: JOINT_STATE,
    STATUS: JOINT_STATE,
    STAGE_TIMING: JOINT_STATE,
    CONTROLLER_TIMING: JOINT_STATE,
    DONE: UINT64,
    PARAMETERS_TOPIC: PARAMETER_EVENT,
}

# History depth of the data topics (reliable, keep-last; see ros/qos.py):
# a reader would have to fall this many samples behind to lose one.
DATA_DEPTH = 20_000

# The node of `precision-stage play`: it publishes a log's topics, and the parameter
# snapshots of the nodes that recorded it (under their names, not its own).
PLAYER_NODE = "precision_stage_play"

# The joint name in every JointState this package publishes.
JOINT_NAME = "stage_x"

NS_PER_S = 1_000_000_000


def sample_time_ns(k: int, sample_rate_hz: float) -> int:
    """t_k in integer nanoseconds (exact for rates that divide 1 GHz)."""
    return int(round(k * NS_PER_S / sample_rate_hz))


def sample_index(t_ns: int, sample_rate_hz: float) -> int:
    return int(round(t_ns * sample_rate_hz / NS_PER_S))
