"""Hypothesis mutations of one field of a valid ROS message, for fuzzing the nodes' callbacks.

A mutation is a path to a leaf field (attributes and sequence indices) and a value chosen for the
field's type among the ones that break things: NaN, infinities, 1e-300, the integer limits,
names that are not topic names, truncated or lengthened sequences.
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Iterator

from hypothesis import strategies as st

_INT_LIMITS = {
    "uint8": (0, 255), "octet": (0, 255), "int8": (-128, 127), "uint16": (0, 65535),
    "int16": (-32768, 32767), "uint32": (0, 2**32 - 1), "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1), "int64": (-(2**63), 2**63 - 1),
}  # fmt: skip
_FLOATS = st.sampled_from(
    [math.nan, math.inf, -math.inf, 0.0, -0.0, 1e-300, -1e-300, 1e300, -1.0, 5000.0]
)
_STRINGS = st.sampled_from(["", "cam 01", "1cam", "cam00", "cam01", "world", "mono8", "32FC1"])
_RESIZE = st.sampled_from(["empty", "drop_last", "repeat_first"])


def leaf_paths(msg, prefix: tuple = ()) -> Iterator[tuple[tuple, str]]:
    """(path, type) of every field of ``msg`` worth mutating: primitives, whole sequences and
    the first element of a sequence or array (of a sequence of messages: its fields)."""
    for name, type_str in msg.get_fields_and_field_types().items():
        path, value = (*prefix, name), getattr(msg, name)
        element = re.fullmatch(r"(?:sequence<(.+?)(?:, \d+)?>|(.+)\[\d+\])", type_str)
        if element:
            inner = element.group(1) or element.group(2)
            if type_str.startswith("sequence"):
                yield path, "sequence"
            if len(value):
                if "/" in inner:
                    yield from leaf_paths(value[0], (*path, 0))
                else:
                    yield (*path, 0), inner
        elif "/" in type_str:
            yield from leaf_paths(value, path)
        else:
            yield path, type_str


def _value(type_str: str) -> st.SearchStrategy:
    if type_str in ("float", "double"):
        return _FLOATS
    if type_str in _INT_LIMITS:
        lo, hi = _INT_LIMITS[type_str]
        return st.sampled_from([lo, hi, 0, 1, 3]) | st.integers(lo, hi)
    if type_str == "boolean":
        return st.booleans()
    if type_str == "string":
        return _STRINGS
    if type_str == "sequence":
        return _RESIZE
    raise AssertionError(f"no strategy for {type_str!r}")


@st.composite
def mutations(draw, msg) -> tuple[tuple, object]:
    """One (path, value) for ``msg``; apply it with :func:`mutate`."""
    path, type_str = draw(st.sampled_from(sorted(leaf_paths(msg), key=repr)))
    return path, draw(_value(type_str))


def mutate(msg, mutation: tuple[tuple, object]):
    """``msg`` with the mutation applied (in place; returned for convenience)."""
    path, value = mutation
    *head, last = path
    holder = msg
    for step in head:
        holder = holder[step] if isinstance(step, int) else getattr(holder, step)
    if value in ("empty", "drop_last", "repeat_first") and not isinstance(last, int):
        seq = getattr(holder, last)
        items = list(seq)
        resized = {"empty": [], "drop_last": items[:-1], "repeat_first": items[:1] + items}
        new = resized[value]
        setattr(holder, last, bytes(new) if isinstance(seq, bytes | bytearray) else new)
    elif isinstance(last, int):
        holder[last] = value
    else:
        setattr(holder, last, value)
    return msg


#: A MessageInfo (rclpy.subscription) of a middleware that numbers nothing.
_NO_SEQUENCE_INFO = {
    "source_timestamp": 0, "received_timestamp": 0, "publication_sequence_number": None,
    "reception_sequence_number": None, "publisher_gid": None,
}  # fmt: skip


def subscription_callback(node, topic: str):
    """The callback rclpy calls for ``topic`` on ``node`` (the guarded one, as the executor),
    taking the message only: a callback that wants the MessageInfo too (rclpy tells by its
    signature, as here) gets one without sequence numbers, as a middleware without them gives."""
    (sub,) = [s for s in node.subscriptions if s.topic_name.lstrip("/") == topic]
    try:
        inspect.signature(sub.callback).bind(object())
    except TypeError:
        return lambda msg: sub.callback(msg, dict(_NO_SEQUENCE_INFO))
    return sub.callback


def unforeseen_failures(node) -> dict[str, int]:
    """The causes the node's guard caught: failures that no check of the callback named."""
    return {k: n for k, n in node.problems.counts.items() if k.startswith("failed:")}
