"""Fill any generated ROS message with distinct, exactly representable values (for round trips)."""

from __future__ import annotations

import array
import importlib
import itertools

import numpy as np
from rosidl_parser import definition as d

_counter = itertools.count(1)


def message_class(type_name: str):
    """``pkg/msg/Name`` (or ``pkg/srv/Name_Request``) to its Python class."""
    pkg, kind, name = type_name.split("/")
    module = importlib.import_module(f"{pkg}.{kind}")
    if kind in ("srv", "action") and "_" in name:
        base, part = name.rsplit("_", 1)
        return getattr(getattr(module, base), part)
    return getattr(module, name)


def _basic(t: d.BasicType):
    n = next(_counter)
    name = t.typename
    if name == "boolean":
        return n % 2 == 0
    if name in ("float", "double"):
        return n * 0.25
    if name in ("octet", "char"):
        return bytes([n % 256]) if name == "octet" else chr(65 + n % 26)
    bits = int("".join(c for c in name if c.isdigit()) or 8)
    return n % (2 ** (bits - 1))


def _value(t, length: int):
    if isinstance(t, d.BasicType):
        return _basic(t)
    if isinstance(t, (d.UnboundedString, d.BoundedString)):
        return f"s{next(_counter)}"
    if isinstance(t, d.NamespacedType):
        cls = getattr(importlib.import_module(".".join(t.namespaces)), t.name)
        return fill(cls(), length)
    raise TypeError(f"unsupported type {t}")


def fill(msg, length: int = 3):
    """Set every field of ``msg`` to a distinct value; sequences get ``length`` items."""
    for field, t in zip(msg.__slots__, msg.SLOT_TYPES):
        name = field.lstrip("_")
        if isinstance(t, d.Array) or isinstance(t, d.AbstractSequence):
            n = t.size if isinstance(t, d.Array) else length
            items = [_value(t.value_type, length) for _ in range(n)]
            if isinstance(t.value_type, d.BasicType) and t.value_type.typename in ("float", "double"):
                items = np.array(items, dtype=np.float32 if t.value_type.typename == "float" else np.float64)
                if isinstance(t, d.AbstractSequence):
                    items = array.array("f" if t.value_type.typename == "float" else "d", items)
            setattr(msg, name, items)
        else:
            setattr(msg, name, _value(t, length))
    return msg
