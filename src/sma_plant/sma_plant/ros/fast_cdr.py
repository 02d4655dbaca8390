"""Fast decoding of the loop's serialised messages into rclpy message objects, and fast
encoding of the messages a node publishes (issue 16).

rclpy builds a received message by calling the message class (its ``__init__`` makes a
default value for every field, a Header and its Time included) and then setting every
field again through the Python property setters; for the loop's messages that is 30-130
us per message on this machine (``sma_msgs/EstimatedState``, with its float64[81]
covariance, the dearest), paid once per subscription: 15 receptions per lockstep tick in
the separate-process graph. :func:`decoder` compiles, once per message type, a function
that reads the CDR bytes DDS delivers (what a ``raw`` subscription takes) with
:func:`struct.unpack_from` and fills a message made with ``__new__`` slot by slot: the
same class, the same field values (the float64 fields bitwise: they are copied, not
converted), without the setters (one ``unpack_from`` per run of consecutive basic fields, its layout
compiled for each start offset modulo 8). :func:`subscription` makes a node's
subscription take the raw bytes and hand the decoded message to the callback; seen from
outside, it is the same subscription (topic, type, QoS). :func:`constructor` makes a
new default message the same way (a composed graph's nodes build a new output message
every tick).

The other way, rclpy's ``publish`` of a message converts every field into a C message
(the getters, a check per field) and serialises that (6-13 us per loop message here,
against 1-4 us for :func:`encoder`, which packs the message's slots with
:func:`struct.pack`, one call per run of basic fields). :class:`RawPublisher` publishes
those bytes (rclpy publishes ``bytes`` raw): the same sample for every reader; only the
CDR padding bytes differ (zeros here, whatever the serialiser's buffer held in rclpy's).

Covered: messages whose fields are basic numeric types (float32/64, [u]int8..64, boolean),
strings, nested messages of such fields and fixed-size numeric arrays (numpy arrays, as
rclpy gives them), in little-endian CDR (the encapsulation rclpy/Fast DDS write on x86
and ARM). Anything else (sequences, wide strings, char/octet fields, big-endian data)
has no fast decoder (:func:`decoder` returns None) and goes through rclpy's own
deserialisation; nor has it an :func:`encoder` (float32 neither: rclpy's rounding and
overflow are left to rclpy), and its messages are published by rclpy. ``test_fast_cdr.py``
compares the decoded message with :func:`rclpy.serialization.deserialize_message` and the
encoded bytes with :func:`rclpy.serialization.serialize_message` on random messages.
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
    run: list[tuple[str, str, int]] = []  # consecutive basic fields: (slot, code, size)

    def flush() -> None:
        # one unpack_from per run of basic fields, its layout per start offset mod 8
        if run:
            env[f"R{i}"] = _run_layout([("basic", slot, code, size)
                                        for slot, code, size in run])
            lines.append(f"    f, n = R{i}[o & 7]")
            lines.append("    " + ", ".join(f"m._{slot}" for slot, _c, _s in run)
                         + ", = unpack_from(f, b, o)")
            lines.append("    o += n")
            run.clear()

    for i, (name, slot) in enumerate(zip(names, msg_type.SLOT_TYPES)):
        if isinstance(slot, d.BasicType):
            if slot.typename not in _BASIC:
                raise _Unsupported(slot.typename)
            code, size, conv = _BASIC[slot.typename]
            run.append((name, "?" if conv == "bool" else code, size))
            continue
        flush()
        if isinstance(slot, d.UnboundedString) or isinstance(slot, d.BoundedString):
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
    i = len(names)
    flush()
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


# -------------------------------------------------------------------------------------
# A new message without the generated __init__


_constructors: dict[type, Callable[[], Any]] = {}


def constructor(msg_type: type) -> Callable[[], Any]:
    """A function returning a new message of ``msg_type`` equal to ``msg_type()`` (every
    field its default, nested messages and arrays of its own), made as :func:`decoder`
    makes one: ``__new__`` and the slots filled, without the generated ``__init__``
    (which sets every field through its property and builds every nested message through
    its own ``__init__``: 7 us for an EstimatedState here, against 1-2 us)."""
    make = _constructors.get(msg_type)
    if make is None:
        from rosidl_parser import definition as d

        template = msg_type()
        env: dict[str, Any] = {"new": object.__new__, "cls": msg_type}
        lines = ["def make():", "    m = new(cls)",
                 f"    m._check_fields = {template._check_fields!r}"]
        names = list(msg_type.get_fields_and_field_types())
        for i, (name, slot) in enumerate(zip(names, msg_type.SLOT_TYPES)):
            value = getattr(template, f"_{name}")
            if isinstance(slot, d.NamespacedType):
                env[f"make{i}"] = constructor(type(value))
                lines.append(f"    m._{name} = make{i}()")
            elif isinstance(value, (bool, int, float, str, bytes)):
                env[f"v{i}"] = value  # immutable: shared
                lines.append(f"    m._{name} = v{i}")
            elif isinstance(value, np.ndarray):
                env[f"v{i}"] = value
                lines.append(f"    m._{name} = v{i}.copy()")
            else:  # sequences and the like: the generated __init__
                make = msg_type
                break
        else:
            lines.append("    return m")
            exec("\n".join(lines), env)  # noqa: S102 - generated from the message definition
            make = env["make"]
        _constructors[msg_type] = make
    return make


# -------------------------------------------------------------------------------------
# Encoding: a message object to the CDR bytes a raw publication takes

#: the encodable basic types (float32 is left to rclpy: its rounding and overflow rules)
_ENCODE = {k: v for k, v in _BASIC.items() if k != "float"}
_PAD = tuple(b"\x00" * n for n in range(8))


def _flatten(msg_type: type, path: str, out: list[tuple]) -> None:
    """The fields of ``msg_type`` in CDR order, nested messages expanded: ``("basic",
    access, code, size)``, ``("string", access)``, ``("array", access, dtype, count,
    size)``; ``access`` reads the slot behind the property (``m._header._stamp._sec``)."""
    from rosidl_parser import definition as d

    names = list(msg_type.get_fields_and_field_types())
    for name, slot in zip(names, msg_type.SLOT_TYPES):
        access = f"{path}._{name}"
        if isinstance(slot, d.BasicType):
            if slot.typename not in _ENCODE:
                raise _Unsupported(slot.typename)
            code, size, _conv = _ENCODE[slot.typename]
            out.append(("basic", access, "?" if slot.typename == "boolean" else code, size))
        elif isinstance(slot, d.UnboundedString) or isinstance(slot, d.BoundedString):
            out.append(("string", access))
        elif isinstance(slot, d.NamespacedType):
            _flatten(_msg_class(slot), access, out)
        elif isinstance(slot, d.Array) and isinstance(slot.value_type, d.BasicType) \
                and slot.value_type.typename in _NUMPY and slot.value_type.typename != "float":
            dtype = _NUMPY[slot.value_type.typename]
            out.append(("array", access, dtype, slot.size, int(dtype[-1])))
        else:
            raise _Unsupported(type(slot).__name__)


def _run_layout(fields: list[tuple]) -> tuple[tuple[str, int], ...]:
    """For a run of basic fields: per start offset modulo 8, the struct format (with the
    CDR alignment padding as pad bytes) and the run's length in bytes."""
    table = []
    for start in range(8):
        o = start
        fmt = "<"
        for _kind, _access, code, size in fields:
            pad = -o & (size - 1)
            fmt += f"{pad}x{code}" if pad else code
            o += pad + size
        table.append((fmt, o - start))
    return tuple(table)


def _compile_encoder(msg_type: type) -> Callable[[Any], bytes]:
    """The ``encode(message) -> bytes`` of ``msg_type``: encapsulation header and
    little-endian CDR payload, every value read from the message's slots; padding bytes
    are zeros."""
    items: list[tuple] = []
    _flatten(msg_type, "m", items)
    env: dict[str, Any] = {"pack": struct.pack, "PAD": _PAD, "np": np,
                           "asarray": np.asarray, "ndarray": np.ndarray}
    lines = ["def encode(m):", "    parts = [b'\\x00\\x01\\x00\\x00']", "    o = 0"]
    runs = 0
    i = 0
    while i < len(items):
        kind = items[i][0]
        if kind == "basic":
            j = i
            while j < len(items) and items[j][0] == "basic":
                j += 1
            env[f"R{runs}"] = _run_layout(items[i:j])
            args = ", ".join(it[1] for it in items[i:j])
            lines += [f"    f, n = R{runs}[o & 7]", f"    parts.append(pack(f, {args}))",
                      "    o += n"]
            runs += 1
            i = j
            continue
        if kind == "string":
            access = items[i][1]
            # a C string, as rclpy's serialisation writes it: up to the first NUL
            lines += [f"    s = {access}.encode('utf-8')",
                      "    if b'\\x00' in s:", "        s = s[:s.index(b'\\x00')]",
                      "    p = -o & 3",
                      "    parts.append(PAD[p])",
                      "    parts.append(pack('<I', len(s) + 1))", "    parts.append(s)",
                      "    parts.append(b'\\x00')", "    o += p + 5 + len(s)"]
        else:  # a fixed-size numeric array
            _kind, access, dtype, count, size = items[i]
            lines += [f"    a = {access}",
                      f"    if type(a) is not ndarray or a.dtype != {dtype!r} "
                      f"or a.shape != ({count},):",
                      f"        a = asarray(a, {dtype!r}).reshape({count})",
                      f"    p = -o & {size - 1}", "    parts.append(PAD[p])",
                      "    parts.append(a.tobytes())", f"    o += p + {size * count}"]
        i += 1
    lines.append("    return b''.join(parts)")
    exec("\n".join(lines), env)  # noqa: S102 - generated from the message definition
    return env["encode"]


_encoders: dict[type, Callable[[Any], bytes] | None] = {}


def encoder(msg_type: type) -> Callable[[Any], bytes] | None:
    """A function ``message -> bytes`` giving the serialised form of a message of
    ``msg_type`` that :func:`rclpy.serialization.serialize_message` gives (the same bytes
    but the CDR padding, zeros here), or None when the type has a field this module does
    not encode (sequences, wide strings, char/octet, float32)."""
    if msg_type not in _encoders:
        try:
            _encoders[msg_type] = _compile_encoder(msg_type)
        except _Unsupported:
            _encoders[msg_type] = None
    return _encoders[msg_type]


class RawPublisher:
    """A publisher whose ``publish(msg)`` serialises a message of its type with
    :func:`encoder` and publishes the bytes (rclpy's ``publish`` of bytes); the same
    publication seen from outside (topic, type, QoS, bytes but the padding). Bytes and
    messages of another class go to rclpy's ``publish`` as they are. Every other
    attribute is the wrapped publisher's."""

    __slots__ = ("pub", "_type", "_encode", "_publish", "get_subscription_count")

    def __init__(self, pub: Any, encode: Callable[[Any], bytes]) -> None:
        self.pub = pub
        self._type = pub.msg_type
        self._encode = encode
        self._publish = pub.publish
        self.get_subscription_count = pub.get_subscription_count  # asked every tick

    def publish(self, msg: Any) -> None:
        self._publish(self._encode(msg) if type(msg) is self._type else msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pub, name)


def publisher(pub: Any) -> Any:
    """``pub`` as a :class:`RawPublisher` when its type has an :func:`encoder` (else
    ``pub`` itself)."""
    encode = encoder(pub.msg_type)
    return pub if encode is None else RawPublisher(pub, encode)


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
