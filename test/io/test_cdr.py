"""The struct-based JointState reader agrees with rclpy's serializer."""

from __future__ import annotations

import pytest

rclpy_serialization = pytest.importorskip("rclpy.serialization")
pytestmark = pytest.mark.rclpy  # run again on Kilted (make test-kilted)
from sensor_msgs.msg import JointState  # noqa: E402

from precision_stage_ros.errors import LogError  # noqa: E402
from precision_stage_ros.io.cdr import JointStateEncoder, decode_joint_state, stamp_ns  # noqa: E402


@pytest.mark.parametrize(
    ("names", "position", "velocity", "effort", "frame"),
    [
        (["stage_x"], [1.25e-6], [], [], ""),
        (["stage_x"], [1e-3], [2e-3], [0.5], "base"),
        (["a", "bb", "ccc"], [1.0, 2.0, 3.0], [], [4.0, 5.0, 6.0], "odd"),
        ([], [], [], [-2.5], "x" * 7),
        (["mass_kg", "damping_n_s_per_m"], [0.45, 10.0], [], [], ""),
    ],
)
def test_round_trip(names, position, velocity, effort, frame):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 999_900_000
    msg.header.frame_id = frame
    msg.name, msg.position, msg.velocity, msg.effort = names, position, velocity, effort
    data = rclpy_serialization.serialize_message(msg)
    rec = decode_joint_state(data)
    assert rec.stamp_ns == 1_999_900_000 == stamp_ns(data)
    assert rec.name == tuple(names)
    assert rec.position == tuple(position)
    assert rec.velocity == tuple(velocity)
    assert rec.effort == tuple(effort)


def test_truncated_message_is_a_log_error():
    msg = JointState()
    msg.name, msg.position = ["stage_x"], [1.0, 2.0]
    data = rclpy_serialization.serialize_message(msg)
    with pytest.raises(LogError, match="truncated"):
        decode_joint_state(data[: len(data) - 14])


def test_a_stamp_in_either_byte_order_and_a_short_message():
    import struct

    little = b"\x00\x01\x00\x00" + struct.pack("<iI", 12, 345) + b"rest"
    big = b"\x00\x00\x00\x00" + struct.pack(">iI", 12, 345) + b"rest"
    assert stamp_ns(little) == stamp_ns(big) == 12_000_000_345
    assert stamp_ns(little[:12]) == 12_000_000_345  # a bare Time (rosgraph_msgs/Clock)
    with pytest.raises(LogError, match="too short for its stamp"):
        stamp_ns(little[:11])
    with pytest.raises(LogError, match="unsupported CDR encapsulation"):
        stamp_ns(b"\x00\x07" + little[2:])


@pytest.mark.parametrize(
    ("names", "p", "v", "e", "frame"),
    [
        (["stage_x"], 1, 0, 0, ""),
        (["stage_x"], 1, 1, 1, ""),
        (["stage_x"], 0, 0, 1, ""),
        (
            [
                "mass_kg",
                "damping_n_s_per_m",
                "stiffness_n_per_m",
                "coulomb_friction_n",
                "ripple_sin_1_n",
                "ripple_cos_1_n",
            ],
            6,
            0,
            0,
            "",
        ),
        (["a", "bb", "ccc", "dddd", "eeeee"], 5, 2, 3, "frame"),
    ],
)
def test_encoder_output_is_what_rclpy_reads(names, p, v, e, frame):
    from precision_stage_ros.io.cdr import JointStateEncoder

    enc = JointStateEncoder(name=names, positions=p, velocities=v, efforts=e, frame_id=frame)
    pos, vel, eff = (
        [0.1 * i for i in range(p)],
        [-1.5 * i for i in range(v)],
        [2.5e-3 * i for i in range(e)],
    )
    # rclpy leaves its padding bytes uninitialised, so compare what it reads back.
    msg = rclpy_serialization.deserialize_message(
        enc.encode(12_345_600_000, pos, vel, eff), JointState
    )
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 345_600_000)
    assert msg.header.frame_id == frame
    assert list(msg.name) == names
    assert list(msg.position) == pos and list(msg.velocity) == vel and list(msg.effort) == eff


def test_clock_and_uint64():
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import UInt64

    from precision_stage_ros.io.cdr import decode_uint64, encode_time_only, encode_uint64

    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 3, 100_000
    assert encode_time_only(3_000_100_000) == rclpy_serialization.serialize_message(clock)[:12]
    back = rclpy_serialization.deserialize_message(encode_time_only(3_000_100_000), Clock)
    assert (back.clock.sec, back.clock.nanosec) == (3, 100_000)
    assert decode_uint64(rclpy_serialization.serialize_message(UInt64(data=20_000))) == 20_000
    assert rclpy_serialization.deserialize_message(encode_uint64(20_000), UInt64).data == 20_000


def _parameter(name, **value):
    from rcl_interfaces.msg import Parameter, ParameterValue

    return Parameter(name=name, value=ParameterValue(**value))


def test_parameter_event_round_trip():
    from rcl_interfaces.msg import ParameterEvent
    from rcl_interfaces.msg import ParameterType as T

    from precision_stage_ros.io.cdr import decode_parameter_event

    event = ParameterEvent(node="/ns/controller")
    event.stamp.sec, event.stamp.nanosec = 3, 100_000
    event.new_parameters = [
        _parameter("not_set"),
        _parameter("flag", type=T.PARAMETER_BOOL, bool_value=True),
        _parameter("count", type=T.PARAMETER_INTEGER, integer_value=-7),
        _parameter("gain", type=T.PARAMETER_DOUBLE, double_value=1.5),
        _parameter("mode", type=T.PARAMETER_STRING, string_value="adaptïve"),
        _parameter("raw", type=T.PARAMETER_BYTE_ARRAY, byte_array_value=[b"\x01", b"\xff"]),
        _parameter("flags", type=T.PARAMETER_BOOL_ARRAY, bool_array_value=[True, False]),
        _parameter("counts", type=T.PARAMETER_INTEGER_ARRAY, integer_array_value=[1, -2, 3]),
        _parameter("bounds", type=T.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.25, 1e-9]),
        _parameter("names", type=T.PARAMETER_STRING_ARRAY, string_array_value=["a", "bc"]),
    ]
    event.changed_parameters = [
        _parameter("ks_n_s_per_m", type=T.PARAMETER_DOUBLE, double_value=70.0)
    ]
    event.deleted_parameters = [_parameter("old")]
    data = rclpy_serialization.serialize_message(event)
    rec = decode_parameter_event(data)
    assert rec.stamp_ns == 3_000_100_000 == stamp_ns(data)
    assert rec.node == "/ns/controller"
    assert rec.new_parameters == {
        "not_set": None,
        "flag": True,
        "count": -7,
        "gain": 1.5,
        "mode": "adaptïve",
        "raw": b"\x01\xff",
        "flags": [True, False],
        "counts": [1, -2, 3],
        "bounds": [0.25, 1e-9],
        "names": ["a", "bc"],
    }
    assert rec.changed_parameters == {"ks_n_s_per_m": 70.0}
    assert rec.deleted_parameters == ("old",)
    with pytest.raises(LogError, match="ParameterEvent"):
        decode_parameter_event(data[:60])


SHAPES = [  # (names, positions, velocities, efforts): the loop's, and others near them
    (["stage_x"], 1, 0, 0),
    (["stage_x"], 0, 0, 1),
    (["stage_x"], 1, 1, 1),
    (["stage_y"], 1, 0, 0),
    (["stage_x"], 0, 1, 0),
    (["a", "bb"], 2, 0, 0),
]


def _message(names, p, v, e, stamp, values, frame=""):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position, msg.velocity, msg.effort = (
        values[:p],
        values[p : p + v],
        values[p + v : p + v + e],
    )
    return rclpy_serialization.serialize_message(msg)


def test_a_shaped_read_is_the_general_read_of_any_message():
    """``JointStateEncoder.read`` takes its one-step path only for its own shape, and
    gives what ``decode_joint_state`` gives for every message, of its shape or not
    (another name, other lengths, a frame id, rclpy's own serialisation)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from precision_stage_ros.io.cdr import JointStateEncoder

    readers = [
        JointStateEncoder(name=n, positions=p, velocities=v, efforts=e) for n, p, v, e in SHAPES
    ]
    floats = st.floats(allow_nan=False)

    @settings(max_examples=400, deadline=None)
    @given(
        st.sampled_from(SHAPES),
        st.integers(0, 2**40),
        st.lists(floats, min_size=6, max_size=6),
        st.sampled_from(["", "f"]),
    )
    def check(shape, stamp, values, frame):
        data = _message(*shape, stamp, values, frame)
        expected = decode_joint_state(data, with_names=False)
        for reader in readers:
            assert reader.read(data) == expected

    check()
    # and the encoder's own bytes, which the loop sends
    for reader, (_names, p, v, e) in zip(readers, SHAPES):
        data = reader.encode(7_000_123, [0.5] * p, [-1.0] * v, [2.0] * e)
        assert reader.read(data) == decode_joint_state(data, with_names=False)


def test_a_status_record_is_written_as_the_doubles_of_its_fields():
    """controller/status is its record's fields as doubles: ints, bools and a fault
    code written as float() gives them, whether or not converted first."""
    from precision_stage_ros.io.messages import STATUS_FIELDS, StatusRecord, message_shapes
    from precision_stage_ros.model.safety import Fault

    record = StatusRecord(
        *(0.25 * i for i in range(7)),
        saturated=True,
        adaptation_active=False,
        fault=Fault.POSITION_JUMP,
        fault_count=2**53 + 1,  # past a double's integers: rounded as float() rounds it
        fault_latched=True,
        last_change_sample=-1,
        excitation_n=-0.5,
    )
    encode = message_shapes(("a",)).status
    data = encode(5, record.vector())
    assert data == encode(5, tuple(float(v) for v in record))
    assert decode_joint_state(data).position == tuple(float(v) for v in record)
    assert decode_joint_state(data).name == STATUS_FIELDS


def test_a_diagnostic_array_decodes_as_rclpy_serialises_it():
    # The logger records /diagnostics (issue 27); analyze reads its levels back.
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    from precision_stage_ros.io.cdr import decode_diagnostic_array

    array = DiagnosticArray(
        status=[
            DiagnosticStatus(
                level=b"\x01",
                name="precision_stage: controller",
                message="late",
                hardware_id="precision_stage",
                values=[KeyValue(key="p99 (us)", value="81.0")],
            ),
            DiagnosticStatus(level=b"\x00", name="n2", message="", hardware_id="", values=[]),
        ]
    )
    array.header.stamp.sec, array.header.stamp.nanosec = 12, 500
    (first, second) = decode_diagnostic_array(serialize_message(array))
    assert first.stamp_ns == 12_000_000_500 and first.level == 1 and first.message == "late"
    assert first.values == (("p99 (us)", "81.0"),)
    assert second.level == 0 and second.name == "n2" and second.values == ()


def test_encode_many_is_encode_row_by_row():
    import numpy as np

    from precision_stage_ros.io.cdr import encode_time_only, encode_time_only_many

    encoder = JointStateEncoder(name=["a", "bb", "ccc"], positions=3, velocities=1, efforts=2)
    # Whole seconds, the last nanosecond of one, negative stamps, and large ones.
    stamps = np.array([0, 1, 999_999_999, 1_000_000_000, -1, -1_500_000_000, 2**31 * 10**9 - 1])
    rng = np.random.default_rng(7)
    p, v, e = rng.standard_normal((7, 3)), rng.standard_normal((7, 1)), rng.standard_normal((7, 2))
    p[0] = (np.nan, np.inf, -0.0)
    rows = encoder.encode_many(stamps, p, v, e)
    for k, t in enumerate(stamps.tolist()):
        assert bytes(rows[k]) == encoder.encode(t, tuple(p[k]), tuple(v[k]), tuple(e[k]))
        assert bytes(encode_time_only_many(stamps)[k]) == encode_time_only(t)
    # ints and bools are the doubles float() makes of them, as encode's struct writes them
    counts = JointStateEncoder(name=["n", "flag"], positions=2)
    ints = np.array([[3, True], [2**53, False]])
    assert [bytes(r) for r in counts.encode_many([5, 6], ints)] == [
        counts.encode(5, (3, True)),
        counts.encode(6, (2**53, False)),
    ]
    with pytest.raises(ValueError, match="int32"):
        encoder.encode_many([2**31 * 10**9], [[0.0] * 3], [[0.0]], [[0.0] * 2])
    with pytest.raises(ValueError, match="shape"):
        encoder.encode_many([0], [[0.0] * 2], [[0.0]], [[0.0] * 2])
