"""YAML files: load with a clear error for unreadable or malformed files, save atomically."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from mirrorstereo.check import ConfigError
from mirrorstereo.io.atomic import atomic_write_text


def load_yaml(path: str | os.PathLike) -> Any:
    """Parse a YAML file; raise :class:`ConfigError` naming the file if it is missing or malformed."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read ({err.__class__.__name__})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: malformed YAML{where}") from None
    if data is None:
        raise ConfigError(f"{path}: empty file")
    return data


def save_yaml(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as YAML (block style, keys in insertion order), atomically."""
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False, default_flow_style=None))
