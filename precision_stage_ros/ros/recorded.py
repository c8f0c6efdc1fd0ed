"""What the logger records: every topic with its message type, its QoS, whether it is stamped
and whether it comes once per sample (``RECORDED``), and a QoS as the log describes it."""

from __future__ import annotations

from typing import Any, NamedTuple

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log, ParameterEvent
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import UInt64

from ..io.mcap_log import QosDescription
from ..io.topics import (
    CLOCK,
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_TIMING_TOPIC,
    DIAGNOSTIC_ARRAY,
    DIAGNOSTICS,
    DONE_TOPIC,
    ENCODER_TOPIC,
    ESTIMATES_TOPIC,
    JOINT_STATE,
    PARAMETER_EVENT,
    PARAMETERS_TOPIC,
    STAGE_TIMING_TOPIC,
    STATE_TOPIC,
    STATUS_TOPIC,
    UINT64,
)
from .parameters import (
    SNAPSHOT_QOS,
)
from .qos import DATA_QOS, DIAGNOSTICS_QOS, DONE_QOS, ROSOUT_QOS


class Recorded(NamedTuple):
    topic: str
    msg_type: Any
    type_name: str
    qos: QoSProfile
    stamped: bool
    """The serialized message opens with a builtin_interfaces/Time."""
    per_sample: bool
    """Exactly one message per sample: the run is complete when all have arrived."""


TIMING = (STAGE_TIMING_TOPIC, CONTROLLER_TIMING_TOPIC)

# The per-sample topics the stage publishes itself: one message each per sample,
# whatever the controller does.
STAGE_SAMPLE_TOPICS = (CLOCK_TOPIC, ENCODER_TOPIC, STATE_TOPIC)

RECORDED: tuple[Recorded, ...] = (
    Recorded(CLOCK_TOPIC, Clock, CLOCK, DATA_QOS, True, True),
    Recorded(ENCODER_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, True),
    Recorded(STATE_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, True),
    Recorded(COMMAND_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, True),
    Recorded(ESTIMATES_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, True),
    Recorded(STATUS_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, True),
    # Measurements of the run, one per sample but not its data: a log without them
    # (an older node, play of a simulated log) is still whole.
    Recorded(STAGE_TIMING_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, False),
    Recorded(CONTROLLER_TIMING_TOPIC, JointState, JOINT_STATE, DATA_QOS, True, False),
    Recorded(DONE_TOPIC, UInt64, UINT64, DONE_QOS, False, False),
    Recorded(
        "/parameter_events",
        ParameterEvent,
        PARAMETER_EVENT,
        qos_profile_parameter_events,
        True,
        False,
    ),
    Recorded("/rosout", Log, "rcl_interfaces/msg/Log", ROSOUT_QOS, True, False),
    # The nodes' 1 Hz health reports, stamped with their clocks: logged at the latest
    # sample's time, as ros2 bag record -a would keep them (issue 27).
    Recorded(DIAGNOSTICS, DiagnosticArray, DIAGNOSTIC_ARRAY, DIAGNOSTICS_QOS, False, False),
    Recorded(
        PARAMETERS_TOPIC,
        ParameterEvent,
        PARAMETER_EVENT,
        SNAPSHOT_QOS,
        True,
        False,
    ),
)


def describe(qos: QoSProfile) -> QosDescription:
    return QosDescription(
        history="keep_all" if qos.history == HistoryPolicy.KEEP_ALL else "keep_last",
        depth=0 if qos.history == HistoryPolicy.KEEP_ALL else int(qos.depth),
        reliability="reliable" if qos.reliability == ReliabilityPolicy.RELIABLE else "best_effort",
        durability="transient_local"
        if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else "volatile",
    )
