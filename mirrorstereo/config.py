"""One config system: typed, frozen dataclasses are the schema of every YAML file.

:func:`from_mapping` builds a dataclass from a parsed YAML mapping, checking every key against the
dataclass fields (unknown and missing keys, wrong types, NaN) and naming the file and the field path in
the error, e.g. ``configs/rig/default.yaml: mirrors[1].radius_mm: expected a number, got 'big'``.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Window:
    ...     size_px: int
    ...     weight: float = 1.0
    >>> from_mapping(Window, {"size_px": 5}, "demo.yaml")
    Window(size_px=5, weight=1.0)
    >>> from_mapping(Window, {"size_px": 5, "wieght": 2}, "demo.yaml")
    Traceback (most recent call last):
    ...
    mirrorstereo.check.ConfigError: demo.yaml: wieght: unknown key (expected one of: size_px, weight)
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from mirrorstereo.check import ConfigError

T = TypeVar("T")

# YAML spellings of infinity that a rig file may use for a planar mirror's radius.
_INF_WORDS = {"inf", "+inf", "infinity", ".inf"}


def _fail(source: str, path: str, message: str) -> typing.NoReturn:
    where = f"{source}: {path}: " if path else f"{source}: "
    raise ConfigError(where + message)


def _convert(tp: Any, value: Any, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(arg, value, source, path)
            except ConfigError as err:
                errors.append(str(err))
        _fail(source, path, f"expected {_type_name(tp)}, got {value!r}")
    if dataclasses.is_dataclass(tp):
        return from_mapping(tp, value, source, path)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            _fail(source, path, f"expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                _fail(source, path, f"expected {len(args)} items, got {len(value)}")
            items = [_convert(a, v, source, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, source, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            _fail(source, path, f"expected a mapping, got {value!r}")
        key_tp, val_tp = args or (Any, Any)
        return {k: _convert(val_tp, v, source, f"{path}.{k}") for k, v in value.items()}
    if origin is typing.Literal:
        if value not in args:
            _fail(source, path, f"expected one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and value.strip().lower() in _INF_WORDS:
            return math.inf
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(source, path, f"expected a number, got {value!r}")
        if math.isnan(value):
            _fail(source, path, "expected a number, got NaN")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(source, path, f"expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            _fail(source, path, f"expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            _fail(source, path, f"expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            _fail(source, path, f"expected a path, got {value!r}")
        return Path(value)
    raise TypeError(f"config schema uses an unsupported type {tp!r} at {path}")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def from_mapping(cls: type[T], data: Any, source: str = "<config>", path: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a parsed mapping, validating keys and types.

    Args:
        cls: a dataclass whose field type hints are the schema.
        data: the parsed YAML value (a dict).
        source: the file the data came from, for messages.
        path: the field path of ``data`` inside the file, for messages.

    Raises:
        ConfigError: naming the file, the field path and the problem.
    """
    if not isinstance(data, dict):
        _fail(source, path, f"expected a mapping for {cls.__name__}, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in data:
        if key not in fields:
            _fail(source, f"{path}.{key}" if path else str(key),
                  f"unknown key (expected one of: {', '.join(fields)})")
    kwargs = {}
    for name, field in fields.items():
        sub = f"{path}.{name}" if path else name
        if name not in data:
            if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                _fail(source, sub, "missing required field")
            continue
        kwargs[name] = _convert(hints[name], data[name], source, sub)
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as err:  # __post_init__ range checks
        _fail(source, path, str(err))


def to_mapping(obj: Any) -> Any:
    """The inverse of :func:`from_mapping`: a dataclass tree as plain YAML-ready values.

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass(frozen=True)
        ... class P:
        ...     radius_mm: float
        ...     xy: tuple[float, float]
        >>> to_mapping(P(math.inf, (1.0, 2.0)))
        {'radius_mm': 'inf', 'xy': [1.0, 2.0]}
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_mapping(v) for k, v in obj.items()}
    if isinstance(obj, float) and math.isinf(obj):
        return "inf" if obj > 0 else "-inf"
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


CONFIG_ROOT = Path(__file__).resolve().parents[1] / "configs"


def resolve_config(name_or_path: str | os.PathLike, kind: str) -> Path:
    """A shipped config by name (``default`` -> ``configs/<kind>/default.yaml``) or an existing path.

    Example:
        >>> resolve_config("planar", "rig").name
        'planar.yaml'
    """
    path = Path(name_or_path)
    if path.exists() or path.suffix in (".yaml", ".yml"):
        return path
    return CONFIG_ROOT / kind / f"{name_or_path}.yaml"
