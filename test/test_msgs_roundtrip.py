"""sma_msgs: the contract of the seven messages (GRAPH.md, MODEL.md section 1).

- each type imports, has exactly the agreed fields (a std_msgs/Header first) and zone
  constants, and round-trips through rclpy publish/subscribe with every field compared;
- every numeric field line of every installed .msg file carries a unit comment ``# [...]``.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

import sma_msgs.msg as sm

STATE9 = ["t1", "t2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h"]

# name -> [(field, rosidl type)], in .msg order. The agreed interface: change only with the
# nodes that use it.
EXPECTED_FIELDS = {
    "StrainMeasurement": [("tick", "uint64"), ("strain", "double"),
                          ("voltage_applied", "double"), ("current", "double"),
                          ("resistance", "double"), ("resistance_variance", "double")],
    "VoltageCommand": [("tick", "uint64"), ("voltage", "double")],
    "ActuatorState": [("tick", "uint64")]
    + [(f, "double") for f in ["t1", "t2", "xi_s", "xi_t", "xi", "strain",
                               "strain_measured", "r_el", "sigma", "h", "voltage", "power"]]
    + [("zone", "uint8")],
    "EstimatedState": [("tick", "uint64")] + [(f, "double") for f in STATE9]
    + [("covariance", "double[81]"), ("estimator_zone", "uint8"), ("innovation", "double"),
       ("nis", "double"), ("stale", "boolean"), ("nis_resistance", "double"),
       ("eps_l_correction", "double"), ("rho_correction", "double"), ("dt_correction", "double"),
       ("mismatch", "uint8"), ("dt_a_correction", "double"), ("dt_m_correction", "double"),
       ("t_inf_correction", "double")]
    + [(f"{c}_correction_std", "double") for c in ("eps_l", "rho", "dt", "dt_a", "dt_m",
                                                     "t_inf")]
    # the thermal scales (session 7), appended after the stds above
    + [("c2_correction", "double"), ("p_in_correction", "double"),
       ("c2_correction_std", "double"), ("p_in_correction_std", "double")],
    "ControlZone": [("tick", "uint64"), ("zone", "uint8"), ("transformation_zone", "uint8"),
                    ("held", "boolean")],
    "StrainReference": [("tick", "uint64"), ("strain", "double"), ("step_index", "uint32"),
                        ("active", "boolean")],
    "ControllerStatus": [("tick", "uint64"), ("controller", "string"), ("zone", "uint8")]
    + [(f, "double") for f in ["reference", "strain", "error", "kp", "ki", "kd", "integral",
                               "integral_term", "voltage", "power"]]
    + [("saturated", "boolean")],
}

EXPECTED_CONSTANTS = {
    "ActuatorState": {"ZONE_NONE": 0, "ZONE_AUSTENITE": 1, "ZONE_STRESS_MARTENSITE": 2,
                      "ZONE_THERMAL_MARTENSITE": 3, "ZONE_CONSTANT_STRESS_MARTENSITE": 4,
                      "ZONE_OVERLAP_COOLING_LOADING": 5, "ZONE_OVERLAP_HEATING_LOADING": 6,
                      "ZONE_OVERLAP_COOLING_UNLOADING": 7},
    "EstimatedState": {"EST_ZONE_NONE": 0, "EST_ZONE_A": 1, "EST_ZONE_B": 2, "EST_ZONE_C": 3},
    "ControlZone": {"ZONE_UNKNOWN": 0, "ZONE_A_AUSTENITE_HEATING": 1,
                    "ZONE_B_STRESS_MARTENSITE_COOLING": 2,
                    "ZONE_C_THERMAL_MARTENSITE_COOLING": 3, "ZONE_D_FREE_HEATING": 4,
                    "ZONE_E_FREE_COOLING": 5, "ZONE_F_FULL_AUSTENITE": 6,
                    "ZONE_G_FULL_MARTENSITE": 7, "ZONE_H_AUSTENITE_HOLDING": 8},
}

NUMERIC_TYPES = {"byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                 "int32", "uint32", "int64", "uint64"}
FIELD_RE = re.compile(r"^(?P<type>[A-Za-z][\w/]*)(?P<array>\[[^\]]*\])?\s+(?P<name>\w+)"
                      r"(?P<const>\s*=\s*[^#]*)?\s*(?:#(?P<comment>.*))?$")
UNIT_RE = re.compile(r"^\s*\[[^\]]+\]")


def msg_dir() -> Path:
    return Path(get_package_share_directory("sma_msgs")) / "msg"


def unit_violations(text: str) -> list[str]:
    """Numeric field lines of a .msg text without a ``# [unit]`` comment (constants exempt)."""
    bad = []
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        m = FIELD_RE.match(line)
        if m is None:
            bad.append(f"unparsed line: {raw!r}")
            continue
        if m.group("const") or m.group("type") not in NUMERIC_TYPES:
            continue
        if not (m.group("comment") and UNIT_RE.match(m.group("comment"))):
            bad.append(raw)
    return bad


# --- the .msg files -------------------------------------------------------------------


def test_installed_msg_files_are_the_seven():
    assert sorted(p.stem for p in msg_dir().glob("*.msg")) == sorted(EXPECTED_FIELDS)


@pytest.mark.parametrize("name", sorted(EXPECTED_FIELDS))
def test_every_numeric_field_has_a_unit_comment(name):
    text = (msg_dir() / f"{name}.msg").read_text()
    assert unit_violations(text) == []
    first_field = next(ln for ln in (x.strip() for x in text.splitlines())
                       if ln and not ln.startswith("#") and "=" not in ln)
    assert first_field.split()[:2] == ["std_msgs/Header", "header"]


def test_unit_checker_catches_missing_units():
    text = ("uint8 ZONE_X = 1  # a constant needs no unit\nstd_msgs/Header header\n"
            "float64 ok  # [V] fine\nfloat64 no_comment\nuint64 tick  # tick index\n"
            "float64[81] cov  # [unit(i) * unit(j)]\nbool flag\nstring s\n")
    assert unit_violations(text) == ["float64 no_comment", "uint64 tick  # tick index"]


# --- the Python types -------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(EXPECTED_FIELDS))
def test_fields_are_the_agreed_ones(name):
    cls = getattr(sm, name)
    fields = list(cls.get_fields_and_field_types().items())
    assert fields[0] == ("header", "std_msgs/Header")
    assert fields[1:] == EXPECTED_FIELDS[name]


@pytest.mark.parametrize("name", sorted(EXPECTED_CONSTANTS))
def test_zone_constants(name):
    cls = getattr(sm, name)
    for const, value in EXPECTED_CONSTANTS[name].items():
        assert getattr(cls, const) == value, const


def test_estimated_state_covariance_is_9x9():
    msg = sm.EstimatedState(check_fields=True)
    assert len(msg.covariance) == 81
    msg.covariance = np.eye(9).ravel()
    with pytest.raises(AssertionError):
        msg.covariance = [0.0] * 80


# --- publish / subscribe ----------------------------------------------------------------


def sample(name: str, seed: int):
    """A message of type ``name`` with a distinct, non-default value in every field."""
    cls = getattr(sm, name)
    msg = cls()
    msg.header.stamp.sec = 1000 + seed
    msg.header.stamp.nanosec = 5_000_000 * (seed + 1)
    msg.header.frame_id = f"wire_{seed}"
    for i, (field, typ) in enumerate(EXPECTED_FIELDS[name], start=1):
        if typ == "double":
            value = (seed + 1) * 0.1 + i * 1e-3 + 1e-12
        elif typ == "double[81]":
            value = np.arange(81, dtype=np.float64) * 1e-4 + seed
        elif typ in ("uint64", "uint32"):
            value = 2**31 + 7 * i + seed if typ == "uint32" else 2**40 + 7 * i + seed
        elif typ == "uint8":
            value = (i + seed) % 4 + 1
        elif typ == "boolean":
            value = True
        elif typ == "string":
            value = "variable"
        else:  # pragma: no cover - a new type needs a value here
            raise AssertionError(f"no sample value for {typ}")
        setattr(msg, field, value)
    if name == "StrainMeasurement":
        msg.current = math.nan  # "NaN when not measured" must survive the wire
    return msg


def same(a, b) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    return a == b


@pytest.fixture(scope="module")
def ros_node():
    context = rclpy.context.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("sma_msgs_roundtrip_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("name", sorted(EXPECTED_FIELDS))
def test_roundtrip_publish_subscribe(ros_node, name):
    node, executor = ros_node
    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    cls = getattr(sm, name)
    topic = f"/sma_test/roundtrip_{name.lower()}"
    received = []
    sub = node.create_subscription(cls, topic, received.append, qos)
    pub = node.create_publisher(cls, topic, qos)
    sent = sample(name, seed=len(name))
    try:
        deadline = time.monotonic() + 15.0
        while not received and time.monotonic() < deadline:
            if pub.get_subscription_count() > 0:
                pub.publish(sent)
            executor.spin_once(timeout_sec=0.05)
        assert received, f"{name}: nothing received within 15 s"
        got = received[0]
        assert type(got) is cls
        assert got.header == sent.header
        for field, _ in EXPECTED_FIELDS[name]:
            assert same(getattr(sent, field), getattr(got, field)), field
        assert got is not sent
    finally:
        node.destroy_publisher(pub)
        node.destroy_subscription(sub)
