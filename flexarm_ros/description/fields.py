"""Reading YAML mappings field by field: every value checked where it enters, every error one
line naming the field (as a dotted path), the value and the fix.

Used by the robot spec, the motion files and the tasks in space alike, so one rule holds for all
of them: keys are strings, numbers are finite (an integer too large for a float is refused, not
an ``OverflowError``), unknown keys are named with the allowed ones.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml

from flexarm_ros.errors import ConfigError

QUOTE_CHARS = 80
"""Characters of an offending value quoted in an error (the rest is elided)."""


def shown(value: Any, limit: int = QUOTE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (a peer may send a megabyte of digits)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond sys.get_int_max_str_digits()
        text = f"<an integer of more than {limit} digits>"
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def finite_number(value: Any, where: str) -> float:
    """``value`` as a finite float: an int, a float, or a string PyYAML left unparsed (``2.1e11``
    without a dot). Booleans, integers beyond the float range, NaN and infinities are refused with
    one :class:`ConfigError` line naming ``where``."""
    v = value
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            pass
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: {shown(value)} is not a finite number")
    try:
        f = float(v)
    except OverflowError:
        raise ConfigError(f"{where}: {shown(value)} is beyond the range of a float; give a finite "
                          "number") from None
    if not math.isfinite(f):
        raise ConfigError(f"{where}: {shown(value)} is not a finite number")
    return f


def key_names(data: dict, path: str) -> None:
    """Refuse a mapping whose keys are not all strings (YAML allows ``1: a``; a field name is text)."""
    for k in data:
        if not isinstance(k, str):
            raise ConfigError(f"{path}: key {shown(k)} is not a name; keys are text (field, "
                              "drive or joint names)")


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


def unknown_keys(unknown: list[str], count: int, *, top_level: bool) -> str:
    """The error's account of ``unknown`` keys out of ``count``, without echoing another file.

    A parameter may name any YAML file on the host (``manipulator_config``): when not one key at
    its top level is a field, the file is not of this kind and none of its keys is quoted
    (``/etc/shadow``'s lines would be); else the keys that look like misspelt field names are,
    the others counted.
    """
    if top_level and len(unknown) == count:
        return (f"not this kind of file: none of its {count} top-level key(s) is a field "
                "(keys not quoted)")
    names = [k for k in unknown if _NAME.fullmatch(k)][:8]
    rest = len(unknown) - len(names)
    return f"unknown key(s) {names}" + (f" and {rest} more that are not field names" if rest else "")


class Fields:
    """A YAML mapping read field by field, remembering the dotted path for error messages.

    ``allowed``: the field names; None accepts any string key (a mapping keyed by joint names);
    ``top``: the mapping is a whole file's (see :func:`unknown_keys`: a file of another kind is
    refused without quoting it).
    """

    def __init__(self, data: Any, path: str, allowed: tuple[str, ...] | None, *,
                 top: bool = False) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping, got {shown(data)}")
        key_names(data, path)
        if allowed is not None:
            unknown = sorted(set(data) - set(allowed))
            if unknown:
                account = unknown_keys(unknown, len(data), top_level=top)
                raise ConfigError(f"{path}: {account}; allowed keys are {list(allowed)}")
        self.data, self.path = data, path

    def has(self, key: str) -> bool:
        return key in self.data

    def sub(self, key: str) -> Any:
        return self.data.get(key, {})

    def number(self, key: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False) -> float:
        """The finite number ``key`` (``default`` when absent; absent without one is an error)."""
        where = f"{self.path}.{key}"
        if key not in self.data:
            if default is None:
                raise ConfigError(f"{where}: missing; give a number")
            return default
        v = finite_number(self.data[key], where)
        if positive and v <= 0:
            raise ConfigError(f"{where}: {v!r} must be > 0")
        if nonneg and v < 0:
            raise ConfigError(f"{where}: {v!r} must be >= 0")
        return v

    def optional_number(self, key: str, *, positive: bool = False,
                        nonneg: bool = False) -> float | None:
        """The finite number ``key``, or None when it is absent."""
        if key not in self.data:
            return None
        return self.number(key, positive=positive, nonneg=nonneg)

    def numbers(self, key: str, size: int, example: str = "") -> tuple[float, ...] | None:
        """``size`` finite numbers (a YAML list), or None when ``key`` is absent."""
        if key not in self.data:
            return None
        v = self.data[key]
        where = f"{self.path}.{key}"
        if not isinstance(v, (list, tuple)) or len(v) != size:
            raise ConfigError(f"{where}: {shown(v)} must be a list of {size} finite numbers"
                              + (f", e.g. {example}" if example else ""))
        return tuple(finite_number(x, f"{where}.{i}") for i, x in enumerate(v))

    def vector(self, key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
        """Three finite numbers (a list in YAML), e.g. the gravity vector; ``default`` if absent."""
        v = self.numbers(key, 3, "[0, 0, -9.81]")
        return default if v is None else (v[0], v[1], v[2])

    def integer(self, key: str, default: int, *, minimum: int) -> int:
        where = f"{self.path}.{key}"
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f"{where}: {shown(v)} is not an integer")
        if v < minimum:
            raise ConfigError(f"{where}: {shown(v)} must be >= {minimum}")
        return v

    def choice(self, key: str, default: str, options: tuple[str, ...]) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str) or v not in options:
            raise ConfigError(f"{self.path}.{key}: {shown(v)} is not one of {list(options)}")
        return v


def read_yaml(path: str | Path, what: str) -> dict[str, Any]:
    """The mapping at the top of the YAML file ``path``; ``what`` names the file in errors."""
    p = Path(path)
    if not p.is_file():
        state = "is a directory" if p.is_dir() else "is not a regular file" if p.exists() \
            else "does not exist"
        raise ConfigError(f"{what}: {str(p)!r} {state}; give the path of a YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what}: {p} is not a UTF-8 text file (byte {exc.start}); give the "
                          "path of a YAML file") from exc
    except OSError as exc:
        raise ConfigError(f"{what}: cannot read {p} ({exc.strerror or exc}); give the path of a "
                          "readable YAML file") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what}: {p} is not valid YAML ({exc})".replace("\n", " ")) from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{what}: {p} must hold a mapping at top level, got {type(data).__name__}")
    return data
