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
PARAMETERS_TOPIC = "/precision_stage/parameters"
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
PER_SAMPLE_TOPICS = (CLOCK_TOPIC, ENCODER, STATE, COMMAND, ESTIMATES, STATUS)
# The topics a namespace moves (the others are absolute).
RELATIVE_TOPICS = (ENCODER, STATE, DONE, COMMAND, ESTIMATES, STATUS)


def namespace_of(topic: str) -> str | None:
    """The namespace that puts one of RELATIVE_TOPICS at ``topic`` ("" for none), or
    None when ``topic`` is not one of them in any namespace."""
    for relative in RELATIVE_TOPICS:
        if topic == relative:
            return ""
        if topic.endswith(relative) and topic.startswith("/") and len(topic) > len(relative):
            return topic[: -len(relative)]
    return None


TYPES = {
    CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    ENCODER: "sensor_msgs/msg/JointState",
    STATE: "sensor_msgs/msg/JointState",
    COMMAND: "sensor_msgs/msg/JointState",
    ESTIMATES: "sensor_msgs/msg/JointState",
    STATUS: "sensor_msgs/msg/JointState",
    DONE: "std_msgs/msg/UInt64",
    PARAMETERS_TOPIC: "rcl_interfaces/msg/ParameterEvent",
}

# History depth of the data topics (reliable, keep-last; see ros/common.py):
# a reader would have to fall this many samples behind to lose one.
DATA_DEPTH = 20_000

# The joint name in every JointState this package publishes.
JOINT_NAME = "stage_x"

# controller/status is a named vector; this is its layout.
STATUS_FIELDS: tuple[str, ...] = (
    "sample_index",
    "error_m",
    "sliding_error_m_per_s",
    "unsaturated_force_n",
    "force_n",
    "reference_m",
    "velocity_estimate_m_per_s",
    "saturated",
    "adaptation_active",
    "fault",
    "fault_count",
    "fault_latched",
    "last_change_sample",
    # What happened before this sample, between samples; 1 on the one sample that
    # follows it. With the applied changes on PARAMETERS_TOPIC, they let replay
    # re-run a live-tuned, reset or restarted run exactly.
    "controller_started",
    "estimates_reset",
    "fault_reset",
    "watchdog_expired",
)

NS_PER_S = 1_000_000_000


def sample_time_ns(k: int, sample_rate_hz: float) -> int:
    """t_k in integer nanoseconds (exact for rates that divide 1 GHz)."""
    return int(round(k * NS_PER_S / sample_rate_hz))


def sample_index(t_ns: int, sample_rate_hz: float) -> int:
    return int(round(t_ns * sample_rate_hz / NS_PER_S))


def status_vector(
    k: int,
    error_m: float,
    sliding_error_m_per_s: float,
    unsaturated_force_n: float,
    force_n: float,
    reference_m: float,
    velocity_estimate_m_per_s: float,
    saturated: bool,
    adaptation_active: bool,
    fault: int = 0,
    fault_count: int = 0,
    fault_latched: bool = False,
    last_change_sample: int = -1,
    *,
    controller_started: bool = False,
    estimates_reset: bool = False,
    fault_reset: bool = False,
    watchdog_expired: bool = False,
) -> tuple[float, ...]:
    """controller/status ``position``, in STATUS_FIELDS order.

    ``fault`` is a :class:`precision_stage_ros.safety.Fault` code (0: none);
    ``last_change_sample`` is the sample at which the last accepted parameter
    change took effect (-1: none yet). The last four flags say what happened
    just before this sample: it is the first this controller process answers, θ̂
    was reset to θ₀, a latched fault was cleared, the encoder watchdog latched.
    """
    return (
        float(k),
        error_m,
        sliding_error_m_per_s,
        unsaturated_force_n,
        force_n,
        reference_m,
        velocity_estimate_m_per_s,
        float(saturated),
        float(adaptation_active),
        float(fault),
        float(fault_count),
        float(fault_latched),
        float(last_change_sample),
        float(controller_started),
        float(estimates_reset),
        float(fault_reset),
        float(watchdog_expired),
    )
