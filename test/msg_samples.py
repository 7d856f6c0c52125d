"""Deterministic, fully populated samples of every vgd_msgs type, and a deep field comparison.

Every field gets a non-default value derived from a seeded generator, so a field that is lost or
altered anywhere (DDS, a bag, another serializer) makes the comparison fail.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import numpy as np

MSG_DIR = Path(__file__).resolve().parents[1] / "msg_defs" / "msg"
VGD_TYPES = tuple(sorted(p.stem for p in MSG_DIR.glob("*.msg")))

_INT_RANGES = {
    "octet": (0, 255), "uint8": (0, 255), "char": (0, 255), "int8": (-128, 127),
    "uint16": (0, 65535), "int16": (-32768, 32767), "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1), "uint64": (0, 2**62), "int64": (-(2**62), 2**62),
}  # fmt: skip


def message_type(name: str) -> type:
    """rclpy class of ``pkg/Name`` or ``pkg/msg/Name``."""
    package, _, type_name = name.replace("/msg/", "/").partition("/")
    return getattr(importlib.import_module(f"{package}.msg"), type_name)


def _value(type_str: str, rng: np.random.Generator):
    if m := re.fullmatch(r"sequence<(.+?)(?:, \d+)?>", type_str):
        return [_value(m.group(1), rng) for _ in range(int(rng.integers(1, 4)))]
    if m := re.fullmatch(r"(.+)\[(\d+)\]", type_str):
        return [_value(m.group(1), rng) for _ in range(int(m.group(2)))]
    if type_str in _INT_RANGES:
        lo, hi = _INT_RANGES[type_str]
        return int(rng.integers(lo, hi, endpoint=True))
    if type_str == "boolean":
        return True
    if type_str in ("float", "double"):
        # Representable in float32 so float fields compare exactly after a round trip.
        return float(np.float32(rng.normal() * 10))
    if type_str == "string":
        return f"s{int(rng.integers(0, 10**6))}"
    return sample(type_str, rng)


def sample(name: str, rng: np.random.Generator | None = None):
    """A populated instance of message type ``name`` (seeded, so reproducible)."""
    rng = np.random.default_rng(sum(map(ord, name))) if rng is None else rng
    cls = message_type(name)
    msg = cls()
    for field, type_str in cls.get_fields_and_field_types().items():
        value = _value(type_str, rng)
        if type_str == "sequence<uint8>" or type_str == "sequence<octet>":
            value = bytes(value)
        setattr(msg, field, value)
    return msg


def assert_same_fields(expected, actual, path: str = "msg") -> None:
    """Deep comparison of two messages by field name (rclpy, rosbags or mcap objects alike)."""
    fields = getattr(type(expected), "get_fields_and_field_types", None)
    if fields is None:
        _assert_same_value(expected, actual, path)
        return
    for field in fields():
        _assert_same_value(getattr(expected, field), getattr(actual, field), f"{path}.{field}")


def _assert_same_value(expected, actual, path: str) -> None:
    if hasattr(type(expected), "get_fields_and_field_types"):
        assert_same_fields(expected, actual, path)
    elif isinstance(expected, str):
        assert expected == actual, f"{path}: {expected!r} != {actual!r}"
    elif isinstance(expected, (bytes, bytearray)) or (
        hasattr(expected, "typecode") and expected.typecode in "bB"
    ):
        assert bytes(expected) == bytes(actual), f"{path}: bytes differ"
    elif isinstance(expected, (list, tuple)) or hasattr(expected, "__len__"):
        assert len(expected) == len(actual), f"{path}: length {len(expected)} != {len(actual)}"
        for i, (e, a) in enumerate(zip(expected, actual, strict=True)):
            _assert_same_value(e, a, f"{path}[{i}]")
    else:
        assert expected == actual, f"{path}: {expected!r} != {actual!r}"
