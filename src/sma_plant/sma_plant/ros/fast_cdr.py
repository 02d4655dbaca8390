"""Fast decoding of the loop's serialised messages into rclpy message objects (issue 16).

rclpy builds a received message by calling the message class (its ``__init__`` makes a
default value for every field, a Header and its Time included) and then setting every
field again through the Python property setters; for the loop's messages that is 30-130
us per message on this machine (``sma_msgs/EstimatedState``, with its float64[81]
covariance, the dearest), paid once per subscription: 15 receptions per lockstep tick in
the separate-process graph. :func:`decoder` compiles, once per message type, a function
that reads the CDR bytes DDS delivers (what a ``raw`` subscription takes) with
:func:`struct.unpack_from` and fills a message made with ``__new__`` slot by slot: the
same class, the same field values (the float64 fields bitwise: they are copied, not
converted), without the setters. :func:`subscription` makes a node's subscription take the
raw bytes and hand the decoded message to the callback; seen from outside, it is the
same subscription (topic, type, QoS).

Covered: messages whose fields are basic numeric types (float32/64, [u]int8..64, boolean),
strings, nested messages of such fields and fixed-size numeric arrays (numpy arrays, as
rclpy gives them), in little-endian CDR (the encapsulation rclpy/Fast DDS write on x86
and ARM). Anything else (sequences, wide strings, char/octet fields, big-endian data)
has no fast decoder (:func:`decoder` returns None) and goes through rclpy's own
deserialisation. ``test_fast_cdr.py`` compares the result with
:func:`rclpy.serialization.deserialize_message` field by field on random messages.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message

#: rosidl basic type name -> (struct code, size, python conversion or None)
_BASIC = {
    "double": ("d", 8, None), "float": ("f", 4, None),
    "int8": ("b", 1, None), "uint8": ("B", 1, None),
    "int16": ("h", 2, None), "uint16": ("H", 2, None),
    "int32": ("i", 4, None), "uint32": ("I", 4, None),
    "int64": ("q", 8, None), "uint64": ("Q", 8, None),
    "boolean": ("B", 1, "bool"),
}
_NUMPY = {"double": "<f8", "float": "<f4", "int8": "<i1", "uint8": "<u1", "int16": "<i2",
          "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8"}
#: CDR encapsulation of little-endian plain CDR (the 4 bytes before the payload)
_CDR_LE = b"\x00\x01"

_cache: dict[type, Callable[[bytes, int], tuple[Any, int]] | None] = {}


class _Unsupported(Exception):
    pass


def _msg_class(namespaced: Any) -> type:
    import importlib

    module = importlib.import_module(".".join(namespaced.namespaces))
    return getattr(module, namespaced.name)


def _compile(msg_type: type) -> Callable[[bytes, int], tuple[Any, int]]:
    """The ``decode(data, offset) -> (message, offset)`` of ``msg_type`` (offsets from
    the start of the CDR payload, i.e. after the encapsulation header)."""
    from rosidl_parser import definition as d

    names = list(msg_type.get_fields_and_field_types())
    env: dict[str, Any] = {"unpack_from": struct.unpack_from, "np": np, "cls": msg_type,
                           "new": object.__new__}
    check = getattr(__import__(msg_type.__module__, fromlist=["_"]),
                    "ros_python_check_fields", "") == "1"
    lines = ["def decode(b, o):", "    m = new(cls)", f"    m._check_fields = {check!r}"]
    for i, (name, slot) in enumerate(zip(names, msg_type.SLOT_TYPES)):
        if isinstance(slot, d.BasicType):
            if slot.typename not in _BASIC:
                raise _Unsupported(slot.typename)
            code, size, conv = _BASIC[slot.typename]
            if size > 1:
                lines.append(f"    o = (o + {size - 1}) & -{size}")
            value = f"unpack_from('<{code}', b, o)[0]"
            if conv == "bool":
                value = f"{value} != 0"
            lines.append(f"    m._{name} = {value}")
            lines.append(f"    o += {size}")
        elif isinstance(slot, d.UnboundedString) or isinstance(slot, d.BoundedString):
            lines.append("    o = (o + 3) & -4")
            lines.append("    n = unpack_from('<I', b, o)[0]")
            lines.append(f"    m._{name} = b[o + 4:o + 3 + n].decode('utf-8') if n else ''")
            lines.append("    o += 4 + n")
        elif isinstance(slot, d.NamespacedType):
            env[f"dec{i}"] = decoder_of(_msg_class(slot))
            lines.append(f"    m._{name}, o = dec{i}(b, o)")
        elif isinstance(slot, d.Array) and isinstance(slot.value_type, d.BasicType) \
                and slot.value_type.typename in _NUMPY:
            dtype = _NUMPY[slot.value_type.typename]
            size = int(dtype[-1])
            if size > 1:
                lines.append(f"    o = (o + {size - 1}) & -{size}")
            lines.append(f"    m._{name} = np.frombuffer(b, {dtype!r}, {slot.size}, o).copy()")
            lines.append(f"    o += {size * slot.size}")
        else:
            raise _Unsupported(type(slot).__name__)
    lines.append("    return m, o")
    exec("\n".join(lines), env)  # noqa: S102 - generated from the message definition
    return env["decode"]


def decoder_of(msg_type: type) -> Callable[[bytes, int], tuple[Any, int]]:
    """The compiled decoder of ``msg_type`` (raises _Unsupported)."""
    if msg_type not in _cache:
        try:
            _cache[msg_type] = _compile(msg_type)
        except _Unsupported:
            _cache[msg_type] = None
    dec = _cache[msg_type]
    if dec is None:
        raise _Unsupported(msg_type.__name__)
    return dec


def decoder(msg_type: type) -> Callable[[bytes], Any] | None:
    """A function ``data -> message`` for the serialised messages of ``msg_type`` (what
    :func:`rclpy.serialization.deserialize_message` gives), or None when the type has a
    field this module does not cover (module docstring). Data that is not little-endian
    CDR is handed to rclpy's deserialisation."""
    try:
        dec = decoder_of(msg_type)
    except _Unsupported:
        return None

    def decode(data: bytes) -> Any:
        if data[:2] == _CDR_LE:
            return dec(data[4:], 0)[0]
        return deserialize_message(data, msg_type)

    return decode


def subscription(node: Any, msg_type: type, topic: str, callback: Callable[[Any], None],
                 qos: Any, **kwargs: Any) -> Any:
    """``node.create_subscription(msg_type, topic, callback, qos, **kwargs)``, taking the
    serialised bytes and decoding them with :func:`decoder` (rclpy's own way when the type
    has no fast decoder). The same subscription seen from outside."""
    decode = decoder(msg_type)
    if decode is None:
        return node.create_subscription(msg_type, topic, callback, qos, **kwargs)

    def on_raw(data: bytes) -> None:
        callback(decode(data))

    return node.create_subscription(msg_type, topic, on_raw, qos, raw=True, **kwargs)


def adopt_clock(node: Any, make: Callable[..., Any] | None = None) -> bool:
    """Remake ``node``'s /clock subscription (rclpy's TimeSource, with ``use_sim_time``)
    as a :func:`subscription` (or with ``make``, same arguments: e.g. the intra-process
    bus's; same topic, type and QoS, the TimeSource's callback). Returns True if there was
    one. Toggling ``use_sim_time`` later works as before (the TimeSource destroys and
    makes its own)."""
    ts = getattr(node, "_time_source", None)
    sub = getattr(ts, "_clock_sub", None)
    if sub is None:
        return False
    topic, msg_type, qos = sub.topic_name, sub.msg_type, sub.qos_profile
    node.destroy_subscription(sub)
    ts._clock_sub = (make or subscription)(node, msg_type, topic, ts.clock_callback, qos)
    return True
