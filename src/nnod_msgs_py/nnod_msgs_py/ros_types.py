"""ROS 2 message types without a ROS graph: what a bag records of a type and its messages.

The .msg definition with its dependency closure (``message_definition``, the ``ros2msg``
schema rosbag2 writes), the RIHS01 type hash from the type-description JSON installed next to
the .msg (``type_hash``), the rclpy class of a type name (``message_class``), exact-length CDR
bytes of a message (``serialize``) and the offered-QoS YAML of rosbag2's metadata
(``qos_yaml``). Definitions are found under $AMENT_PREFIX_PATH, then sys.prefix.
"""
from __future__ import annotations

import importlib
import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Sequence

import yaml

from .topics import QosSpec

_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_TYPE_RE = re.compile(r"([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)")
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE, as Jazzy reports it


class BagError(ValueError):
    """A bag that cannot be read or written (missing, not MCAP, corrupt, misuse), or a message
    type it names that cannot be found."""


def _prefixes() -> list[Path]:
    """Install prefixes to search for share/<pkg>/...: AMENT_PREFIX_PATH, then sys.prefix."""
    env = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return list(dict.fromkeys(Path(p) for p in [*env, sys.prefix]))


def split_type(ros_type: str) -> tuple[str, str, str]:
    m = _TYPE_RE.fullmatch(ros_type)
    if not m:
        raise BagError(f"not a ROS type name (pkg/msg/Type): {ros_type!r}")
    return m.group(1), m.group(2) or "msg", m.group(3)


def _interface_file(ros_type: str, suffix: str) -> Path | None:
    pkg, ns, name = split_type(ros_type)
    for prefix in _prefixes():
        path = prefix / "share" / pkg / ns / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def _dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text, as written (``pkg/Type``; bare = same package)."""
    deps = set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        base = line.split()[0].split("[")[0].split("<=")[0]
        if base in _PRIMITIVES:
            continue
        deps.add(base if "/" in base else f"{package}/{base}")
    return deps


@lru_cache(maxsize=None)
def message_definition(ros_type: str) -> str:
    """Full ``ros2msg`` schema text of ``ros_type``, built like rosbag2's MCAP plugin: the
    type's .msg text, then for each not-yet-seen dependency (sorted, depth first)
    ``\\n====(80)\\nMSG: pkg/Type\\n`` and its text. Reads share/<pkg>/msg/*.msg."""
    seen: set[str] = set()

    def text_of(type_name: str) -> str:
        path = _interface_file(type_name, ".msg")
        if path is None:
            raise BagError(f"no .msg definition for {type_name} under {[str(p) for p in _prefixes()]}")
        text = path.read_text(encoding="utf-8")
        out = text
        for dep in sorted(_dependencies(text, split_type(type_name)[0])):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{_SEPARATOR}\nMSG: {dep}\n" + text_of(dep)
        return out

    return text_of(ros_type)


@lru_cache(maxsize=None)
def type_hash(ros_type: str) -> str | None:
    """RIHS01 type hash from the installed type-description JSON, or None if not installed."""
    path = _interface_file(ros_type, ".json")
    if path is None:
        return None
    pkg, ns, name = split_type(ros_type)
    full = f"{pkg}/{ns}/{name}"
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return entry.get("hash_string")
    return None


def qos_dict(q: QosSpec) -> dict:
    return {"history": q.history, "depth": q.depth, "reliability": q.reliability,
            "durability": q.durability, "deadline": dict(_INFINITE), "lifespan": dict(_INFINITE),
            "liveliness": "automatic", "liveliness_lease_duration": dict(_INFINITE),
            "avoid_ros_namespace_conventions": False}


def qos_yaml(profiles: Sequence[QosSpec]) -> str:
    """``offered_qos_profiles`` as rosbag2 (metadata v9) writes it: a YAML list of profiles."""
    return yaml.safe_dump([qos_dict(q) for q in profiles], sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def ros_type_of(msg: Any) -> str | None:
    cls = type(msg)
    parts = cls.__module__.split(".")
    if (len(parts) >= 2 and parts[1] in ("msg", "srv", "action")
            and hasattr(cls, "get_fields_and_field_types")):
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return None


@lru_cache(maxsize=None)
def message_class(ros_type: str) -> type:
    """The rclpy message class of ``pkg/msg/Type``."""
    pkg, ns, name = split_type(ros_type)
    try:
        from rosidl_runtime_py.utilities import get_message  # not in the PyPI wheels
        return get_message(f"{pkg}/{ns}/{name}")
    except ImportError:
        pass
    except (AttributeError, ValueError) as exc:
        raise BagError(f"cannot import message type {ros_type}: {exc}") from None
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"cannot import message type {ros_type}: {exc}") from None


_PRIM_SIZE = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2,
              "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}
_ARRAY_RE = re.compile(r"(.+)\[(\d+)\]")


def _cdr_end(value: Any, typ: str, pos: int) -> int:
    """Offset just past ``value`` (IDL type string as in ``get_fields_and_field_types``)
    serialised in classic little-endian CDR at payload offset ``pos``."""
    if typ in _PRIM_SIZE:
        n = _PRIM_SIZE[typ]
        return -(-pos // n) * n + n
    if typ == "string" or typ.startswith("string<"):
        return -(-pos // 4) * 4 + 4 + len(value.encode("utf-8")) + 1
    if typ.startswith("sequence<"):
        inner = typ[len("sequence<"):-1]
        head, _, bound = inner.rpartition(",")
        inner = head.strip() if head and bound.strip().isdigit() else inner
        return _cdr_items(value, inner, -(-pos // 4) * 4 + 4)
    m = _ARRAY_RE.fullmatch(typ)
    if m:
        return _cdr_items(value, m.group(1), pos)
    if "/" in typ:
        fields = value.get_fields_and_field_types()
        if not fields:  # empty structs carry one dummy uint8
            return pos + 1
        for name, ftyp in fields.items():
            pos = _cdr_end(getattr(value, name), ftyp, pos)
        return pos
    raise NotImplementedError(typ)  # wstring and friends


def _cdr_items(values: Any, typ: str, pos: int) -> int:
    n = _PRIM_SIZE.get(typ)
    if n is not None:  # aligned once, then packed
        return -(-pos // n) * n + n * len(values) if len(values) else pos
    for v in values:
        pos = _cdr_end(v, typ, pos)
    return pos


def serialize(msg: Any) -> bytes:
    """CDR bytes of an rclpy message, exactly as long as the payload.

    ``rclpy.serialization.serialize_message`` returns rmw_fastrtps' *estimated* size, which can
    exceed the payload by a few uninitialised bytes (e.g. 8 for a JointState with empty
    velocity/effort); strict readers (rosbags) reject that, so the excess is cut off.
    """
    from rclpy.serialization import serialize_message  # ROS only here: definitions and hashes need none
    data = serialize_message(msg)
    try:
        end = 4 + _cdr_end(msg, "x/" + type(msg).__name__, 0)
    except NotImplementedError:
        return data
    return data[:end] if end <= len(data) else data
