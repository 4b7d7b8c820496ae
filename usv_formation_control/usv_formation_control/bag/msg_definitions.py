"""rosbag2 ``ros2msg`` schema text of a message type, built from the installed ``.msg`` files.

rosbag2's MCAP storage (Jazzy) stores one Schema per type, named like
``nav_msgs/msg/Odometry`` with encoding ``ros2msg``. Its data is the type's own ``.msg``
text followed, for each dependency (depth-first, sorted by name, each type once over the
whole text), by a newline, a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's
``.msg`` text. Foxglove, ``mcap_ros2`` and ``rosbags`` decode CDR messages from this text
alone, which is why a bag stays readable without any ROS installation.

The PyPI Jazzy wheels install the ``.msg`` files under ``<prefix>/share/<pkg>/msg/``; the
ament index finds them when ``AMENT_PREFIX_PATH`` is set, otherwise this module searches
``sys.prefix/share`` and the site-packages directories. No rclpy import.
"""

from __future__ import annotations

import functools
import json
import os
import re
import site
import sys
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
DELIMITER = "=" * 80

#: Field types that are not message dependencies (rosidl primitive types).
BUILTIN_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64",
    "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    "string", "wstring",
})

# A field line starts with its type: "pkg/Type[] name", "Type[<=3] name", "float64 x 0.0".
# Bounded strings ("string<=8") are builtins; the optional bound is part of the match.
_FIELD_TYPE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+\S")
_NAME_PART = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_2 = re.compile(rf"^({_NAME_PART})/({_NAME_PART})$")
_TYPE_3 = re.compile(rf"^({_NAME_PART})/({_NAME_PART})/({_NAME_PART})$")


class MessageDefinitionError(LookupError):
    """A type name is malformed or its ``.msg`` file cannot be found."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``"nav_msgs/msg/Odometry"`` or ``"nav_msgs/Odometry"`` -> ``("nav_msgs", "msg", "Odometry")``."""
    m = _TYPE_3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE_2.match(type_name)
    if m:
        return m.group(1), "msg", m.group(2)
    raise MessageDefinitionError(f"not a ROS message type name: {type_name!r}")


def default_share_dirs() -> tuple[Path, ...]:
    """Directories that may hold ``<pkg>/msg/<Type>.msg``, most specific first."""
    dirs: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    dirs.append(Path(sys.prefix) / "share")
    dirs.append(Path(sys.base_prefix) / "share")
    try:
        site_dirs = list(site.getsitepackages())
    except AttributeError:  # virtualenv's old site.py
        site_dirs = []
    site_dirs += [p for p in sys.path if p.endswith("site-packages")]
    for sp in site_dirs:
        dirs.append(Path(sp) / "share")
        dirs.append(Path(sp))
    seen: set[Path] = set()
    out: list[Path] = []
    for d in dirs:
        if d not in seen and d.is_dir():
            seen.add(d)
            out.append(d)
    return tuple(out)


def _ament_share_dir(package: str) -> Path | None:
    try:
        from ament_index_python.packages import (  # noqa: PLC0415 (optional dependency)
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, OSError, ValueError, LookupError):
        return None


@functools.lru_cache(maxsize=None)
def find_interface_file(type_name: str, suffix: str = ".msg",
                        share_dirs: tuple[Path, ...] | None = None) -> Path:
    """Path of the ``.msg`` (or ``.json`` type description) file of ``type_name``."""
    package, namespace, name = split_type_name(type_name)
    rel = Path(package) / namespace / f"{name}{suffix}"
    candidates: list[Path] = []
    if share_dirs is None:
        ament = _ament_share_dir(package)
        if ament is not None:
            candidates.append(ament / namespace / f"{name}{suffix}")
        share_dirs = default_share_dirs()
    candidates += [d / rel for d in share_dirs]
    for c in candidates:
        if c.is_file():
            return c
    raise MessageDefinitionError(
        f"no {suffix} file for {type_name} (looked for {rel} under "
        f"{', '.join(str(d) for d in share_dirs) or 'no directories'})")


def msg_dependencies(text: str, package: str) -> list[str]:
    """Message types used by the fields of a ``.msg`` text, as ``pkg/Type``, sorted.

    Comments and constants of builtin types are skipped; a type without a package
    belongs to ``package``; a bare ``Header`` is ``std_msgs/Header``.
    """
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        m = _FIELD_TYPE.match(line)
        if not m:
            continue
        ftype = m.group(1)
        if ftype in BUILTIN_TYPES:
            continue
        if "/" not in ftype:
            ftype = "std_msgs/Header" if ftype == "Header" else f"{package}/{ftype}"
        deps.add(ftype)
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _read_msg(type_name: str, share_dirs: tuple[Path, ...] | None) -> str:
    return find_interface_file(type_name, ".msg", share_dirs).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=None)
def schema_text(type_name: str, share_dirs: tuple[Path, ...] | None = None) -> str:
    """The rosbag2 ``ros2msg`` schema data for ``type_name`` (e.g. ``nav_msgs/msg/Odometry``).

    :param share_dirs: directories holding ``<pkg>/msg/*.msg``; default: the ament index,
        then :func:`default_share_dirs`.
    :raises MessageDefinitionError: unknown type or missing file.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f"recursive definition while resolving {type_name}")
        text = _read_msg(name, share_dirs)
        package = split_type_name(name)[0]
        out = [text]
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            out.append(f"\n{DELIMITER}\nMSG: {dep}\n")
            out.append(append(dep, depth - 1))
        return "".join(out)

    return append(type_name, 50)


def schema_types(text: str) -> list[str]:
    """Names after ``MSG:`` delimiters of a schema text, in order (the dependencies)."""
    return re.findall(rf"(?m)^{DELIMITER}\nMSG: (\S+)$", text)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str, share_dirs: tuple[Path, ...] | None = None) -> str:
    """``RIHS01_...`` hash of the type from the rosidl ``.json`` type description, or ``""``.

    This equals ``TopicEndpointInfo.topic_type_hash`` at run time for the same build of the
    interface package; it lets a ROS-free writer fill ``topic_type_hash``.
    """
    try:
        path = find_interface_file(type_name, ".json", share_dirs)
        data = json.loads(path.read_text(encoding="utf-8"))
    except (MessageDefinitionError, OSError, ValueError):
        return ""
    package, namespace, name = split_type_name(type_name)
    full = f"{package}/{namespace}/{name}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


def first_field_is_stamp(text: str) -> bool:
    """True if the first field of the root type is a ``std_msgs/Header`` or a
    ``builtin_interfaces/Time``: its CDR stamp then sits at bytes 4..12 (after the
    4-byte encapsulation header), which lets a recorder read ``header.stamp`` without
    deserialising."""
    root = text.split(f"\n{DELIMITER}\n", 1)[0]
    for line in root.splitlines():
        line = line.split("#", 1)[0]
        m = _FIELD_TYPE.match(line)
        if not m:
            continue
        if "=" in line:  # a constant: not part of the CDR layout
            continue
        if line[m.end(1):].startswith("["):
            return False
        return m.group(1) in {"std_msgs/Header", "Header", "std_msgs/msg/Header",
                              "builtin_interfaces/Time", "builtin_interfaces/msg/Time"}
    return False


def clear_cache() -> None:
    """Forget cached files and texts (after installing packages in a running process)."""
    for f in (find_interface_file, _read_msg, schema_text, type_hash):
        f.cache_clear()


__all__ = [
    "BUILTIN_TYPES", "DELIMITER", "MessageDefinitionError", "SCHEMA_ENCODING",
    "default_share_dirs", "find_interface_file", "first_field_is_stamp", "msg_dependencies",
    "schema_text", "schema_types", "split_type_name", "type_hash",
]
