"""Dataclass configurations loadable from TOML, with errors that name the file and field.

Every configurable piece of the package is a dataclass whose field defaults are its documented
defaults; :func:`from_dict` builds one from a (nested) mapping, rejecting unknown keys and
wrong types, so that a typo in a suite file is an error instead of a silent default.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from .errors import ConfigError

T = TypeVar("T")


def from_dict(cls: type[T], data: dict[str, Any], where: str = "<config>") -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields take nested tables."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table for {cls.__name__}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {', '.join(unknown)} for {cls.__name__}; known: {', '.join(sorted(names))}")
    kwargs = {}
    for key, value in data.items():
        kwargs[key] = _coerce(hints[key], value, f"{where}: field '{key}'")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # a dataclass's own checks (__post_init__) do not know the file: name it here
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _coerce(tp, value, where: str):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{where}: {value!r} is not one of {typing.get_args(tp)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(a, v, where) for a, v in zip(args, value))
        inner = args[0] if args else Any
        items = [_coerce(inner, v, where) for v in value]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if tp is Any:
        return value
    if tp is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if tp in (int, float, str, bool):
        if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):
            raise ConfigError(f"{where}: expected {tp.__name__}, got {value!r}")
        return value
    return value


def to_dict(obj) -> dict[str, Any]:
    """The plain-data form of a config dataclass (for checkpoints and reports)."""
    return dataclasses.asdict(obj)


def read_toml(path: str | Path) -> dict[str, Any]:
    """The parsed TOML file, with errors that name it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text (byte {exc.start}); TOML files are UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_toml(cls: type[T], path: str | Path, table: str | None = None, optional_table: bool = False) -> T:
    """Read ``path`` (optionally one top-level ``table`` of it) into dataclass ``cls``.

    With ``optional_table`` the file's top level is used when ``table`` is absent.
    """
    data = read_toml(path)
    if table is not None:
        if table in data:
            data = data[table]
        elif not optional_table:
            raise ConfigError(f"{path}: table [{table}] missing")
    return from_dict(cls, data, str(path))


def parse_key_values(items: list[str], flag: str = "--option") -> dict[str, Any]:
    """``["a=1", "gyro=uncalibrated", "x=true"]`` -> ``{"a": 1, "gyro": "uncalibrated", "x": True}``.

    Values are read as JSON where they parse (numbers, true/false, lists) and kept as text
    otherwise; ``yes``/``no`` are booleans too. The one parser behind every ``KEY=VALUE`` flag.
    """
    import json

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise ConfigError(f"{flag}: expected KEY=VALUE, got {item!r}")
        if value.lower() in ("yes", "no", "true", "false"):
            out[key] = value.lower() in ("yes", "true")
            continue
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out
