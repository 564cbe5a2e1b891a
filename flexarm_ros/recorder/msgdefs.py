"""ROS 2 ``.msg`` definitions: lookup, rosbag2-style concatenated text, and exact CDR sizes.

Two jobs need the ``.msg`` files of a type and of everything it contains:

* **Schema text.** An MCAP ``ros2msg`` schema must hold the *full* definition, built the way
  rosbag2's ``LocalMessageDefinitionSource::get_full_text`` (Jazzy) builds it: the top-level
  ``.msg`` text, then for every nested type, depth first, each child list sorted by name and each
  type only once, a line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's ``.msg`` text.
  Readers (``mcap_ros2``, Foxglove, rosbags) parse messages from this text alone, so it has to be
  complete; we produce the same bytes rosbag2 writes.
* **Exact CDR length.** :meth:`DefinitionStore.cdr_size` walks a serialized message along its
  definition and returns how many bytes the CDR stream really occupies. The writer uses it to
  cut the trailing bytes that ``rclpy.serialization.serialize_message`` appends (see the
  ``flexarm_ros.recorder.writer`` module docstring for that trap).

The ``.msg`` files are found like rosbag2 finds them: ``<share>/<pkg>/msg/<Type>.msg`` where the
share directory comes from ``ament_index_python`` if it is importable, and otherwise from each
entry of ``AMENT_PREFIX_PATH`` (``<prefix>/share/<pkg>``). Parsed definitions are cached per
:class:`DefinitionStore`.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import struct
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

__all__ = [
    "DEFAULT_STORE",
    "SEPARATOR",
    "DefinitionError",
    "DefinitionStore",
    "Field",
    "MsgSpec",
]

#: The line rosbag2 puts between the definitions of a concatenated ``ros2msg`` schema.
SEPARATOR = "=" * 80

#: Size (= CDR alignment) of each primitive type in bytes.
PRIMITIVE_SIZES: dict[str, int] = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
}
STRING_TYPES = frozenset({"string", "wstring"})

_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_FULL_TYPE = re.compile(rf"^({_NAME})/({_NAME})/({_NAME})$")
_SHORT_TYPE = re.compile(rf"^({_NAME})/({_NAME})$")
_CONSTANT = re.compile(rf"^(\S+)\s+({_NAME})\s*=")
_FIELD = re.compile(rf"^(\S+)\s+({_NAME})(?:\s+.*)?$")
_ARRAY = re.compile(r"^(.+?)\[(<=)?(\d*)\]$")
_BOUNDED_STRING = re.compile(r"^(w?string)<=(\d+)$")


class DefinitionError(Exception):
    """A message definition is missing, malformed, or does not match serialized data."""


@dataclass(frozen=True)
class Field:
    """One field of a ``.msg`` definition, reduced to what the CDR layout depends on.

    Attributes:
        name: Field name.
        base: ``bool``..``float64``, ``string``, ``wstring``, or a nested ``pkg/msg/Type``.
        array: ``None`` for a scalar, ``"fixed"`` for ``T[N]``, ``"sequence"`` for ``T[]``
            and ``T[<=N]``.
        length: N of ``T[N]`` / ``T[<=N]``; ``None`` for scalars and unbounded sequences.
        bounded: True for ``T[<=N]`` (a bounded sequence), False otherwise.
        string_capacity: N of ``string<=N`` / ``wstring<=N``; 0 for unbounded strings and
            non-strings.
    """

    name: str
    base: str
    array: Literal["fixed", "sequence"] | None = None
    length: int | None = None
    bounded: bool = False
    string_capacity: int = 0


@dataclass(frozen=True)
class MsgSpec:
    """A parsed ``.msg`` file.

    Attributes:
        name: Full type name ``pkg/msg/Type``.
        text: The file's text, verbatim (it goes into the schema unchanged).
        fields: Fields in declaration order (constants and comments dropped).
        dependencies: Nested types as ``pkg/Type`` (the spelling used after ``MSG:``), sorted
            and unique, like the ``std::set`` rosbag2 keeps.
    """

    name: str
    text: str
    fields: tuple[Field, ...]
    dependencies: tuple[str, ...]


def split_type(msg_type: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``, meaning ``pkg/msg/Type``) into its three parts.

    Raises:
        DefinitionError: The name has neither form.
    """
    if match := _FULL_TYPE.match(msg_type):
        return match.group(1), match.group(2), match.group(3)
    if match := _SHORT_TYPE.match(msg_type):
        return match.group(1), "msg", match.group(2)
    msg = (
        f"message type {msg_type!r} is not of the form 'pkg/msg/Type' "
        "(e.g. 'trajectory_msgs/msg/JointTrajectory')"
    )
    raise DefinitionError(msg)


def _short_name(full: str) -> str:
    pkg, _, name = split_type(full)
    return f"{pkg}/{name}"


def _parse_type(token: str, package: str, exists: dict[str, bool]) -> Field:
    """Turn a field's type token (``float64[<=3]``, ``Header``, ``pkg/Type[]``...) into a Field.

    ``exists`` answers whether ``package/msg/Header`` exists, for the ``Header`` shorthand.
    """
    array: Literal["fixed", "sequence"] | None = None
    length: int | None = None
    bounded = False
    string_capacity = 0
    if match := _ARRAY.match(token):
        token, bound, digits = match.group(1), match.group(2), match.group(3)
        if bound or not digits:
            array = "sequence"
            length = int(digits) if digits else None
            bounded = bool(bound)
        else:
            array, length = "fixed", int(digits)
    if match := _BOUNDED_STRING.match(token):
        token, string_capacity = match.group(1), int(match.group(2))
    if token in PRIMITIVE_SIZES or token in STRING_TYPES:
        base = token
    elif "/" in token:
        pkg, _, name = split_type(token)
        base = f"{pkg}/msg/{name}"
    elif token == "Header" and not exists.get(f"{package}/msg/Header", False):
        # ROS 1 habit kept alive in some packages: a bare ``Header`` means std_msgs/Header.
        base = "std_msgs/msg/Header"
    else:
        base = f"{package}/msg/{token}"
    return Field(name="", base=base, array=array, length=length, bounded=bounded,
                 string_capacity=string_capacity)


BUNDLED_PREFIX = Path(__file__).resolve().parent / "interfaces"
"""Definitions shipped with the package for types the PyPI wheels lack (``tf2_msgs``)."""


class DefinitionStore:
    """Finds, parses and caches ``.msg`` definitions; builds schema text; sizes CDR data.

    Args:
        prefixes: Install prefixes to search (``<prefix>/share/<pkg>/msg``). ``None`` means:
            ask ``ament_index_python`` first, then the entries of ``AMENT_PREFIX_PATH`` as they
            are at lookup time.
    """

    def __init__(self, prefixes: list[str | Path] | None = None) -> None:
        self._prefixes = None if prefixes is None else [Path(p) for p in prefixes]
        self._specs: dict[str, MsgSpec] = {}
        self._full_texts: dict[str, str] = {}
        self._hashes: dict[str, str] = {}
        #: Compiled CDR walk plans per type, filled by ``_CdrWalker``.
        self._plans: dict[str, tuple[_Step, ...]] = {}

    # -- lookup -----------------------------------------------------------------------------

    def _share_dirs(self, package: str) -> list[Path]:
        """Candidate share directories of ``package``, in search order, without duplicates."""
        dirs: list[Path] = []
        if self._prefixes is None:
            try:
                from ament_index_python.packages import get_package_share_directory
            except ImportError:
                pass
            else:
                try:
                    dirs.append(Path(get_package_share_directory(package)))
                except (LookupError, ValueError, OSError):
                    # not installed, a bad name, or no AMENT_PREFIX_PATH (ament raises
                    # EnvironmentError): the bundled definitions below may still have it
                    pass
            paths = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
            prefixes = [Path(p) for p in paths if p]  # "" is no prefix, not the working dir
            prefixes.append(BUNDLED_PREFIX)  # last: a real ROS install's definitions win
        else:
            prefixes = self._prefixes
        dirs += [prefix / "share" / package for prefix in prefixes if str(prefix)]
        unique: list[Path] = []
        for path in dirs:
            if path not in unique:
                unique.append(path)
        return unique

    def find_file(self, msg_type: str, suffix: str = ".msg") -> Path:
        """Path of the ``.msg`` (or ``.json``, ...) file of ``msg_type``.

        Raises:
            DefinitionError: No candidate directory has the file; the message lists where it
                looked and how to make the package visible.
        """
        pkg, interface, name = split_type(msg_type)
        candidates = [d / interface / f"{name}{suffix}" for d in self._share_dirs(pkg)]
        for candidate in candidates:
            if candidate.is_file():
                return candidate
        looked = ", ".join(str(c) for c in candidates) or "nowhere (AMENT_PREFIX_PATH is empty)"
        msg = (
            f"no definition file {pkg}/{interface}/{name}{suffix} for message type "
            f"{msg_type!r}; looked in: {looked}. Fix: check the spelling, and source the "
            f"workspace that installs package {pkg!r} (e.g. 'source /opt/ros/jazzy/setup.bash' "
            "or 'source install/setup.bash') so that AMENT_PREFIX_PATH contains its prefix"
        )
        raise DefinitionError(msg)

    def spec(self, msg_type: str) -> MsgSpec:
        """The parsed definition of ``msg_type`` (``pkg/msg/Type``), cached."""
        pkg, interface, name = split_type(msg_type)
        full = f"{pkg}/{interface}/{name}"
        if (cached := self._specs.get(full)) is not None:
            return cached
        path = self.find_file(full)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            reason = err.strerror if isinstance(err, OSError) else f"not UTF-8: {err.reason}"
            msg = (
                f"cannot read the definition of {full!r} from {path} ({reason}); fix: make it a "
                "readable UTF-8 .msg file (reinstall its package)"
            )
            raise DefinitionError(msg) from None
        header_here = (path.parent / "Header.msg").is_file()
        fields: list[Field] = []
        for lineno, raw_line in enumerate(text.splitlines(), start=1):
            line = raw_line.split("#", 1)[0].strip()
            if not line or _CONSTANT.match(line):
                continue
            if not (match := _FIELD.match(line)):
                msg = f"{path}:{lineno}: cannot parse field line {raw_line!r}"
                raise DefinitionError(msg)
            try:
                parsed = _parse_type(match.group(1), pkg, {f"{pkg}/msg/Header": header_here})
            except DefinitionError as err:
                msg = f"{path}:{lineno}: {err}"
                raise DefinitionError(msg) from None
            fields.append(
                replace(parsed, name=match.group(2)),
            )
        deps = sorted(
            {
                _short_name(f.base)
                for f in fields
                if f.base not in PRIMITIVE_SIZES and f.base not in STRING_TYPES
            },
        )
        spec = MsgSpec(full, text, tuple(fields), tuple(deps))
        self._specs[full] = spec
        return spec

    # -- schema text ------------------------------------------------------------------------

    def full_text(self, msg_type: str) -> str:
        """The concatenated ``ros2msg`` definition of ``msg_type``, byte-identical to rosbag2's.

        Raises:
            DefinitionError: The type or one of its nested types cannot be found or parsed.
        """
        pkg, interface, name = split_type(msg_type)
        full = f"{pkg}/{interface}/{name}"
        if (cached := self._full_texts.get(full)) is not None:
            return cached
        seen: set[str] = set()

        def append(type_name: str, depth: int) -> str:
            if depth <= 0:
                msg = f"nesting too deep (cyclic?) while resolving the definition of {full!r}"
                raise DefinitionError(msg)
            spec = self.spec(type_name)
            parts = [spec.text]
            for dep in spec.dependencies:
                if dep not in seen:
                    seen.add(dep)
                    parts.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
                    parts.append(append(dep, depth - 1))
            return "".join(parts)

        text = append(full, 50)
        self._full_texts[full] = text
        return text

    def type_hash(self, msg_type: str) -> str:
        """The ``RIHS01_...`` type description hash of ``msg_type`` (REP 2011).

        Taken from ``<share>/<pkg>/msg/<Type>.json`` (what ``rosidl_generator_type_description``
        installed next to the ``.msg``) when that file exists, else computed from the ``.msg``
        definitions by :meth:`type_description_hash`, the same algorithm (e.g. for the
        ``tf2_msgs/msg/TFMessage`` we ship without a ``.json``).

        Raises:
            DefinitionError: No ``.json`` and the definitions cannot be found or parsed.
        """
        pkg, interface, name = split_type(msg_type)
        full = f"{pkg}/{interface}/{name}"
        if (cached := self._hashes.get(full)) is not None:
            return cached
        value = ""
        try:
            path = self.find_file(full, ".json")
            hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
            value = next((h["hash_string"] for h in hashes if h.get("type_name") == full), "")
        except (DefinitionError, OSError, ValueError, KeyError, TypeError, AttributeError):
            value = ""
        if not value:
            value = self.type_description_hash(full)
        self._hashes[full] = value
        return value

    def type_description(self, msg_type: str) -> dict[str, Any]:
        """The type description of ``msg_type`` as rosidl builds it for hashing.

        ``{"type_description": {...}, "referenced_type_descriptions": [...]}`` with, per type,
        ``type_name`` and ``fields`` (``name`` and ``type``: ``type_id``, ``capacity``,
        ``string_capacity``, ``nested_type_name``), referenced types sorted by name: the layout
        of ``type_description_interfaces/msg/TypeDescription`` that
        ``rosidl_generator_type_description.calculate_type_hash`` serializes (default values
        removed, as it removes them before hashing).
        """
        pkg, interface, name = split_type(msg_type)
        root = f"{pkg}/{interface}/{name}"
        individual: dict[str, dict[str, Any]] = {}
        queue = [root]
        while queue:
            type_name = queue.pop()
            if type_name in individual:
                continue
            spec = self.spec(type_name)
            fields = [
                {"name": f.name, "type": _field_type(f)}
                for f in spec.fields
            ] or [_EMPTY_MEMBER]
            individual[type_name] = {"type_name": type_name, "fields": fields}
            queue += [f.base for f in spec.fields if f.base not in _VALUE_TYPE_IDS]
        return {
            "type_description": individual[root],
            "referenced_type_descriptions": [
                individual[t] for t in sorted(individual) if t != root
            ],
        }

    def type_description_hash(self, msg_type: str) -> str:
        """``RIHS01_`` + SHA-256 of :meth:`type_description` as rosidl serializes it to JSON
        (``separators=(", ", ": ")``, ASCII, keys in layout order), REP 2011."""
        text = json.dumps(self.type_description(msg_type), ensure_ascii=True, allow_nan=False,
                          indent=None, separators=(", ", ": "), sort_keys=False)
        return "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()

    # -- exact CDR size ---------------------------------------------------------------------

    def cdr_size(self, msg_type: str, data: bytes | bytearray | memoryview) -> int:
        """Number of bytes the CDR-serialized ``msg_type`` at the start of ``data`` occupies.

        ``data`` starts with the 4-byte encapsulation header (``00 01 00 00`` for little
        endian plain CDR, ``00 00 00 00`` for big endian), which is included in the result.
        Alignment follows plain CDR (XCDR1) as Fast DDS and rosbags use it: every primitive
        aligned to its own size, counted from the end of the header; sequences and strings
        carry a ``uint32`` length; a message without fields is one ``uint8``.

        Raises:
            DefinitionError: Unsupported encapsulation, a ``wstring`` field (its wire format
                varies between typesupports, so it is refused rather than guessed), or data
                shorter than the definition requires.
        """
        return _CdrWalker(self, msg_type, data).run()

    def exact_cdr(self, msg_type: str, data: bytes | bytearray | memoryview, *,
                  strict: bool = False) -> bytes:
        """``data`` cut to :meth:`cdr_size`, with every alignment padding byte set to zero.

        Fast CDR leaves padding bytes uninitialised (they carry stale heap memory), so zeroing
        them makes the output deterministic and equal to what rosbags' ``serialize_cdr``
        produces for the same message. ``strict``: also refuse strings that strict readers
        refuse (not NUL-terminated, not UTF-8), for bytes received from the network.

        Raises:
            DefinitionError: As :meth:`cdr_size`, and (``strict``) for such a string.
        """
        walker = _CdrWalker(self, msg_type, data, strict=strict)
        size = walker.run()
        out = bytearray(memoryview(data).cast("B")[:size])
        for start, stop in walker.padding:
            out[4 + start : 4 + stop] = bytes(stop - start)
        return bytes(out)


#: ``type_description_interfaces/msg/FieldType`` ids of the ``.msg`` value types (a ``.msg``
#: ``char`` is an IDL ``uint8`` and ``byte`` an ``octet``, as rosidl_adapter maps them).
_VALUE_TYPE_IDS: dict[str, int] = {
    "int8": 2, "uint8": 3, "char": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7,
    "int64": 8, "uint64": 9, "float32": 10, "float64": 11, "bool": 15, "byte": 16,
    "string": 17, "wstring": 18,
}
_NESTED_TYPE_ID = 1
_BOUNDED_STRING_OFFSET = 4  # string 17 -> bounded string 21, wstring 18 -> 22
_ARRAY_OFFSET, _BOUNDED_SEQUENCE_OFFSET, _UNBOUNDED_SEQUENCE_OFFSET = 48, 96, 144
#: What rosidl gives a message without fields.
_EMPTY_MEMBER: dict[str, Any] = {
    "name": "structure_needs_at_least_one_member",
    "type": {"type_id": 3, "capacity": 0, "string_capacity": 0, "nested_type_name": ""},
}


def _field_type(f: Field) -> dict[str, Any]:
    """The ``FieldType`` of one field, as ``rosidl_generator_type_description`` fills it."""
    type_id = _VALUE_TYPE_IDS.get(f.base, _NESTED_TYPE_ID)
    if f.string_capacity:
        type_id += _BOUNDED_STRING_OFFSET
    if f.array == "fixed":
        type_id += _ARRAY_OFFSET
    elif f.array == "sequence":
        type_id += _BOUNDED_SEQUENCE_OFFSET if f.bounded else _UNBOUNDED_SEQUENCE_OFFSET
    return {
        "type_id": type_id,
        "capacity": f.length if f.array == "fixed" or f.bounded else 0,
        "string_capacity": f.string_capacity,
        "nested_type_name": "" if f.base in _VALUE_TYPE_IDS else f.base,
    }


#: One field of a compiled walk plan: (is_sequence, fixed_count, primitive_size, element).
#: ``primitive_size`` is 0 for non-primitives; ``element`` is the field's base type name
#: (``string``, ``wstring`` or ``pkg/msg/Type``) for those, else ``None``.
_Step = tuple[bool, int, int, str | None]


class _StrictError(Exception):
    """A string a strict reader would refuse (no final NUL, not UTF-8)."""


class _CdrWalker:
    """One pass over a serialized message, following its definition field by field.

    Each type is compiled once into a tuple of :data:`_Step` so that the walk is a tight loop:
    a ``float64[]`` costs one length read however long it is; only sequences of strings and
    of messages are visited element by element.
    """

    def __init__(
        self,
        store: DefinitionStore,
        msg_type: str,
        data: bytes | bytearray | memoryview,
        *,
        strict: bool = False,
    ) -> None:
        self.strict = strict
        view = memoryview(data).cast("B")
        if len(view) < 4 or view[0] != 0 or view[1] not in (0, 1):
            head = bytes(view[:4]).hex(" ")
            msg = (
                f"{msg_type}: serialized data does not start with a plain CDR encapsulation "
                f"header (00 00 or 00 01), got {head!r}"
            )
            raise DefinitionError(msg)
        self.store = store
        self.root = msg_type
        self.unpack = struct.Struct("<I" if view[1] == 1 else ">I").unpack_from
        self.body = view[4:]
        #: ``(start, stop)`` body offsets of alignment padding, filled by :meth:`run`.
        self.padding: list[tuple[int, int]] = []
        self.plans = store._plans

    def run(self) -> int:
        """Walk the whole message; return its size including the 4-byte header."""
        try:
            end = self._message(self.store.spec(self.root).name, 0)
        except struct.error:
            end = len(self.body) + 4  # a length field lies beyond the end
        except _StrictError as err:
            msg = f"{self.root}: {err}; the bytes are not a valid {self.root}"
            raise DefinitionError(msg) from None
        if end > len(self.body):
            msg = (
                f"{self.root}: serialized data ends after {4 + len(self.body)} bytes but the "
                f"definition needs more; the bytes are not a {self.root}"
            )
            raise DefinitionError(msg)
        return 4 + end

    def _plan(self, type_name: str) -> tuple[_Step, ...]:
        if (plan := self.plans.get(type_name)) is not None:
            return plan
        spec = self.store.spec(type_name)
        steps: list[_Step] = []
        for field in spec.fields:
            if field.base == "wstring":
                msg = (
                    f"{self.root}: field {field.name!r} of {type_name} is a wstring, whose CDR "
                    "layout this recorder does not size; serialize the message yourself and "
                    "use BagRecorder.write()"
                )
                raise DefinitionError(msg)
            size = PRIMITIVE_SIZES.get(field.base, 0)
            steps.append(
                (
                    field.array == "sequence",
                    field.length if field.array == "fixed" and field.length is not None else 1,
                    size,
                    None if size else field.base,
                ),
            )
        if not steps:  # rosidl gives an empty message one uint8 member
            steps.append((False, 1, 1, None))
        plan = tuple(steps)
        self.plans[type_name] = plan
        return plan

    def _message(self, type_name: str, pos: int) -> int:
        body, unpack, padding = self.body, self.unpack, self.padding
        for is_sequence, count, size, element in self._plan(type_name):
            if is_sequence:
                if pos & 3:
                    aligned = (pos + 3) & ~3
                    padding.append((pos, aligned))
                    pos = aligned
                (count,) = unpack(body, pos)
                pos += 4
                if not count:
                    continue
            if size:
                if pos % size:
                    aligned = pos + size - pos % size
                    padding.append((pos, aligned))
                    pos = aligned
                pos += size * count
            elif count > len(body) - pos:
                # every string takes >= 4 bytes and every message >= 1: a count beyond what
                # is left (e.g. 4e9 in a 60-byte sample) is refused before looping over it
                raise struct.error(f"sequence count {count} exceeds the data")
            elif element == "string":
                for _ in range(count):
                    if pos & 3:
                        aligned = (pos + 3) & ~3
                        padding.append((pos, aligned))
                        pos = aligned
                    (length,) = unpack(body, pos)
                    if self.strict:
                        self._check_string(pos + 4, length)
                    pos += 4 + length
            else:
                assert element is not None
                for _ in range(count):
                    pos = self._message(element, pos)
        return pos

    def _check_string(self, start: int, length: int) -> None:
        """A CDR string: ``length`` bytes including a final NUL, UTF-8 (what strict readers
        such as rosbags and mcap_ros2 decode)."""
        raw = bytes(self.body[start:start + length])
        if length < 1 or len(raw) < length or raw[-1] != 0:
            raise _StrictError(f"a string at byte {4 + start} is not NUL-terminated")
        try:
            raw[:-1].decode("utf-8")
        except UnicodeDecodeError as err:
            raise _StrictError(f"a string at byte {4 + start} is not UTF-8 ({err.reason})") from None


#: The store the recorder uses: ``ament_index_python`` / ``AMENT_PREFIX_PATH`` lookup.
DEFAULT_STORE = DefinitionStore()
