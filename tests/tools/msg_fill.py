"""Fill any ROS 2 message with seeded random values (every field, nested and sequences).

Used by both sides of the interface round-trip test: the peer fills service responses and
action results from a seed derived from the request bytes, so the test can predict them.
"""
from __future__ import annotations

import importlib
from pathlib import Path
import string
import zlib

import numpy as np
from rosidl_parser import definition as d

MSGS_SRC = Path(__file__).resolve().parents[2] / 'ros2_ws' / 'src' / 'latent_policy_msgs'

_INT_RANGES = {
    'int8': (-128, 127), 'uint8': (0, 255), 'char': (0, 255), 'octet': (0, 255),
    'int16': (-2 ** 15, 2 ** 15 - 1), 'uint16': (0, 2 ** 16 - 1),
    'int32': (-2 ** 31, 2 ** 31 - 1), 'uint32': (0, 2 ** 32 - 1),
    'int64': (-2 ** 63, 2 ** 63 - 1), 'uint64': (0, 2 ** 64 - 1),
}


def interface_names(kind: str) -> list[str]:
    """Names of the package's interfaces of one kind ('msg', 'srv', 'action')."""
    return sorted(p.stem for p in (MSGS_SRC / kind).glob(f'*.{kind}'))


def interface_class(kind: str, name: str):
    return getattr(importlib.import_module(f'latent_policy_msgs.{kind}'), name)


def seed_of(data: bytes) -> int:
    return zlib.crc32(data)


def _value(t, rng: np.random.Generator):
    if isinstance(t, d.BasicType):
        tn = t.typename
        if tn == 'boolean':
            return bool(rng.integers(0, 2))
        if tn == 'float':
            return float(np.float32(rng.normal() * 10))
        if tn in ('double', 'long double'):
            return float(rng.normal() * 1e3)
        lo, hi = _INT_RANGES[{'octet': 'octet'}.get(tn, tn)]
        v = int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if lo < 0 or hi < 2 ** 63
                             else np.uint64))
        return bytes([v]) if tn == 'octet' else v
    if isinstance(t, (d.UnboundedString, d.BoundedString, d.UnboundedWString)):
        n = int(rng.integers(0, 12))
        return ''.join(rng.choice(list(string.ascii_letters + string.digits + '_/ '), n))
    if isinstance(t, d.NamespacedType):
        cls = getattr(importlib.import_module('.'.join(t.namespaces)), t.name)
        return fill(cls(), rng)
    if isinstance(t, d.Array):
        return [_value(t.value_type, rng) for _ in range(t.size)]
    if isinstance(t, (d.UnboundedSequence, d.BoundedSequence)):
        n = int(rng.integers(0, 6))
        if isinstance(t, d.BoundedSequence):
            n = min(n, t.maximum_size)
        return [_value(t.value_type, rng) for _ in range(n)]
    raise TypeError(f'unhandled field type {t!r}')


def fill(msg, rng: np.random.Generator):
    """Set every field of ``msg`` to a random value; returns ``msg``."""
    for name, t in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES):
        setattr(msg, name, _value(t, rng))
    return msg


def filled(cls, seed: int):
    return fill(cls(), np.random.default_rng(seed))
