"""fast_cdr: the decoded message equals rclpy's deserialisation field by field (the same
types, floats bitwise, NaN and infinities included, numpy arrays of the same dtype),
on random messages of every type the loop's nodes subscribe; the encoded bytes are
rclpy's serialisation but the padding (zeros) on random messages of every type the loop's
nodes publish; a type it does not cover has no decoder nor encoder; a fast subscription
and a raw publisher are the same subscription and publication seen from outside."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sma_msgs.msg import (
    ActuatorState,
    ControllerStatus,
    ControlZone,
    EstimatedState,
    StrainMeasurement,
    StrainReference,
    VoltageCommand,
)

from sma_plant.ros import fast_cdr, testing
from sma_plant.ros.node_util import control_qos

ctx = testing.ctx
LOOP_TYPES = (StrainMeasurement, EstimatedState, ControlZone, StrainReference,
              VoltageCommand, Clock)
#: what the loop's nodes publish (the plant's ground truth and the controller's status too)
PUBLISHED_TYPES = (*LOOP_TYPES, ActuatorState, ControllerStatus)


def same(a, b) -> bool:
    """Equal field by field: same types, floats bitwise, arrays by dtype and bytes."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if hasattr(a, "get_fields_and_field_types"):
        return all(same(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    return a == b


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


#: strings a ROS message carries: no NUL (a C string on the wire; a NUL ends it, below)
TEXT = st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)),
               max_size=12)


@st.composite
def messages(draw, msg_type):
    m = msg_type()
    if hasattr(m, "header"):
        m.header.stamp.sec = draw(st.integers(-2 ** 31, 2 ** 31 - 1))
        m.header.stamp.nanosec = draw(st.integers(0, 2 ** 32 - 1))
        m.header.frame_id = draw(TEXT)
    for name, typ in msg_type.get_fields_and_field_types().items():
        if name == "header":
            continue
        if typ == "double":
            setattr(m, name, draw(floats))
        elif typ == "uint64":
            setattr(m, name, draw(st.integers(0, 2 ** 64 - 1)))
        elif typ == "uint32":
            setattr(m, name, draw(st.integers(0, 2 ** 32 - 1)))
        elif typ == "uint8":
            setattr(m, name, draw(st.integers(0, 255)))
        elif typ == "boolean":
            setattr(m, name, draw(st.booleans()))
        elif typ == "string":
            setattr(m, name, draw(TEXT))
        elif typ == "double[81]":
            setattr(m, name, np.array(draw(st.lists(floats, min_size=81, max_size=81))))
        elif typ == "builtin_interfaces/Time":
            getattr(m, name).sec = draw(st.integers(-2 ** 31, 2 ** 31 - 1))
            getattr(m, name).nanosec = draw(st.integers(0, 2 ** 32 - 1))
        else:
            raise AssertionError(f"add {typ} to the test")
    return m


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(LOOP_TYPES).flatmap(messages))
def test_decoded_message_equals_rclpy_deserialisation(msg):
    data = serialize_message(msg)
    ours = fast_cdr.decoder(type(msg))(data)
    theirs = deserialize_message(data, type(msg))
    assert same(ours, theirs)
    # and it serialises back to the same message (not the same bytes: CDR padding
    # bytes are whatever the serialiser's buffer held)
    assert same(deserialize_message(serialize_message(ours), type(msg)), theirs)


#: EstimatedState's parameter corrections and their standard deviations (issue 14): the
#: ones after ``mismatch`` (a uint8) start on padding
CORRECTIONS = ("eps_l_correction", "rho_correction", "dt_correction", "dt_a_correction",
               "dt_m_correction", "t_inf_correction", "c2_correction", "p_in_correction")


def test_estimated_state_corrections_decode_as_rclpy():
    fields = EstimatedState.get_fields_and_field_types()
    names = [*CORRECTIONS, *(f"{c}_std" for c in CORRECTIONS)]
    assert all(fields[n] == "double" for n in names)
    values = [math.nan, -0.0, 1.5e-3, -2.25, math.inf, 3.0, 0.08, -0.04,
              1e-300, math.nan, 0.5, 7.0, -math.inf, 2.0 ** -1074, math.nan, 1e-3]
    m = EstimatedState(tick=2 ** 63 + 5, mismatch=3, stale=True, nis=4.0)
    for n, v in zip(names, values):
        setattr(m, n, v)
    data = serialize_message(m)
    ours = fast_cdr.decoder(EstimatedState)(data)
    assert same(ours, deserialize_message(data, EstimatedState))
    for n, v in zip(names, values):
        assert struct.pack("<d", getattr(ours, n)) == struct.pack("<d", v), n
    assert (ours.mismatch, ours.stale, ours.nis, ours.tick) == (3, True, 4.0, 2 ** 63 + 5)


def test_the_decoded_message_is_an_ordinary_message():
    m = StrainMeasurement(tick=7, strain=0.01)
    ours = fast_cdr.decoder(StrainMeasurement)(serialize_message(m))
    ours.strain = 0.02  # setters work
    ours.header.frame_id = "x"
    assert ours.tick == 7 and ours.strain == 0.02 and isinstance(ours.header.stamp.sec, int)
    e = fast_cdr.decoder(EstimatedState)(serialize_message(EstimatedState()))
    e.covariance[0] = 1.0  # a writeable array of its own
    assert e.covariance.dtype == np.float64 and math.isclose(e.covariance[0], 1.0)


def test_a_type_with_a_sequence_has_no_fast_decoder():
    assert fast_cdr.decoder(DiagnosticArray) is None


def padding_only_differs(ours: bytes, theirs: bytes) -> bool:
    """Same length, and every byte that differs is a zero of ours (rclpy's CDR padding
    holds whatever its buffer held: that rclpy decodes ours to the same message is
    checked apart)."""
    return len(ours) == len(theirs) and all(
        a == b or a == 0 for a, b in zip(ours, theirs))


@settings(max_examples=80, deadline=None)
@given(st.sampled_from(PUBLISHED_TYPES).flatmap(messages))
def test_encoded_bytes_are_rclpy_serialisation(msg):
    ours = fast_cdr.encoder(type(msg))(msg)
    assert padding_only_differs(ours, serialize_message(msg))
    assert same(deserialize_message(ours, type(msg)), msg)
    assert same(fast_cdr.decoder(type(msg))(ours), msg)


def test_encoding_reads_what_the_setters_stored():
    # a covariance given as a list is stored by rclpy as a numpy array; a header stamp
    # replaced as a whole; a frame id with a multi-byte character (its UTF-8 length)
    m = EstimatedState(tick=9, stale=True, estimator_zone=3, mismatch=2)
    m.covariance = [float(i) for i in range(81)]
    m.header.stamp = Clock(clock=m.header.stamp).clock
    m.header.stamp.sec = 12
    m.header.frame_id = "dra\u0308ht"
    ours = fast_cdr.encoder(EstimatedState)(m)
    assert padding_only_differs(ours, serialize_message(m))
    assert same(deserialize_message(ours, EstimatedState), m)


def test_a_string_ends_at_its_first_nul_as_in_rclpy():
    # found by the property test: rclpy writes a string as a C string, up to its first NUL
    m = ControlZone(tick=1)
    m.header.frame_id = "ab\x00cd"
    ours = fast_cdr.encoder(ControlZone)(m)
    assert padding_only_differs(ours, serialize_message(m))
    assert fast_cdr.decoder(ControlZone)(ours).header.frame_id == "ab"


def test_a_type_with_a_sequence_or_float32_has_no_encoder():
    from geometry_msgs.msg import Vector3Stamped  # float64 only: encodable
    from std_msgs.msg import Float32

    assert fast_cdr.encoder(DiagnosticArray) is None
    assert fast_cdr.encoder(Float32) is None
    assert fast_cdr.encoder(Vector3Stamped) is not None


@pytest.fixture
def node_ex(ctx):
    """A node in namespace /t spun by its own single-threaded executor."""
    node = rclpy.create_node("f", namespace="/t", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        node.destroy_node()


def test_a_raw_publisher_is_the_same_publication(node_ex):
    node, ex = node_ex
    got = []
    plain = node.create_publisher(EstimatedState, "e", control_qos())
    pub = fast_cdr.publisher(plain)
    assert isinstance(pub, fast_cdr.RawPublisher) and pub.pub is plain
    assert pub.topic_name == "/t/e" and pub.msg_type is EstimatedState
    assert pub.qos_profile == plain.qos_profile
    node.create_subscription(EstimatedState, "e", got.append, control_qos())
    assert testing.spin_until(ex, lambda: pub.get_subscription_count() == 1, 5.0)
    m = EstimatedState(tick=4, t1=math.nan, sigma=-0.0, stale=True)
    m.covariance[80] = math.inf
    m.header.frame_id = "sma_wire"
    pub.publish(m)
    pub.publish(serialize_message(EstimatedState(tick=5)))  # bytes: as they are
    assert testing.spin_until(ex, lambda: len(got) == 2, 5.0)
    assert same(got[0], m) and got[1].tick == 5
    diag = node.create_publisher(DiagnosticArray, "d", 10)
    assert fast_cdr.publisher(diag) is diag  # no encoder: rclpy's own publisher


def test_a_fast_subscription_is_the_same_subscription(node_ex):
    node, ex = node_ex
    got = []
    sub = fast_cdr.subscription(node, StrainMeasurement, "s", got.append, control_qos())
    assert sub.msg_type is StrainMeasurement and sub.topic_name == "/t/s"
    pub = node.create_publisher(StrainMeasurement, "s", control_qos())
    assert testing.spin_until(ex, lambda: pub.get_subscription_count() == 1, 5.0)
    info = node.get_subscriptions_info_by_topic("/t/s")
    assert len(info) == 1 and info[0].topic_type == "sma_msgs/msg/StrainMeasurement"
    pub.publish(StrainMeasurement(tick=3, strain=0.5))
    assert testing.spin_until(ex, lambda: got, 5.0)
    assert isinstance(got[0], StrainMeasurement) and got[0].tick == 3


def test_a_constructed_message_is_a_default_message_of_its_own():
    for msg_type in PUBLISHED_TYPES:
        make = fast_cdr.constructor(msg_type)
        a, b = make(), make()
        assert same(a, msg_type()), msg_type
        if hasattr(a, "header"):  # nested messages of its own
            a.header.stamp.sec = 5
            a.header.frame_id = "x"
            assert b.header.stamp.sec == 0 and b.header.frame_id == ""
    e1, e2 = (fast_cdr.constructor(EstimatedState)() for _ in range(2))
    e1.covariance[3] = 2.0  # an array of its own
    e1.t1 = 1.5  # setters work
    assert e2.covariance[3] == 0.0 and e1.t1 == 1.5
    assert fast_cdr.constructor(DiagnosticArray) is DiagnosticArray  # a sequence: __init__
