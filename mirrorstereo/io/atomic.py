"""Atomic writes: every output goes to a temporary name beside its target and is renamed into place.

An interrupted run therefore leaves either the old complete file or none, never a half-written one.

Example:
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "note.txt"
    >>> atomic_write_text(target, "hello")
    >>> target.read_text()
    'hello'
"""

from __future__ import annotations

import contextlib
import os
import secrets
import tempfile
from collections.abc import Iterator
from pathlib import Path

from mirrorstereo.check import InputError


def check_writable(path: str | os.PathLike, folder: bool = False) -> None:
    """Raise :class:`InputError` unless ``path`` can be written, creating nothing.

    Commands call it before their work, so that an output path that cannot be written fails at once
    rather than after minutes of computation.

    Args:
        path: the output file, or with ``folder`` the output folder.
        folder: ``path`` is a folder that will receive the outputs (it may exist).
    """
    path = Path(path)
    try:
        _check_writable(path, folder)
    except OSError as err:  # e.g. a name too long for the file system
        raise InputError(f"{path}: cannot write there ({err.strerror or err.__class__.__name__})") from None


def _check_writable(path: Path, folder: bool) -> None:
    if path.exists():
        if folder and not path.is_dir():
            raise InputError(f"{path}: cannot write the outputs there, it is a file")
        if not folder and path.is_dir():
            raise InputError(f"{path}: cannot write, it is a folder")
    ancestor = path if folder else path.parent
    missing = [] if folder else [path.name]
    while not ancestor.exists() and ancestor != ancestor.parent:
        missing.append(ancestor.name)
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{path}: cannot write, {ancestor} is a file, not a folder")
    try:
        longest = os.pathconf(ancestor, "PC_NAME_MAX")
    except (OSError, ValueError):
        longest = 255
    if any(len(os.fsencode(name)) > longest for name in missing):
        raise InputError(f"{path}: cannot write, a name is longer than {longest} bytes")
    # the only portable test of permission (os.access says yes to root even on read-only file systems)
    with tempfile.TemporaryFile(dir=ancestor):
        pass


def _check_parent(path: Path) -> None:
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise InputError(f"{path}: cannot write, {parent} is a file, not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{path}: cannot write there ({err.strerror or err.__class__.__name__})") from None
    if path.is_dir():
        raise InputError(f"{path}: cannot write, it is a folder")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    ``suffix`` defaults to the target's own suffix, so writers that pick a format from the extension
    (``cv2.imwrite``) still work.
    """
    path = Path(path)
    _check_parent(path)
    tmp_path = None
    try:
        # the name is known before the file exists, so that an interrupt (Ctrl-C) arriving while the file is
        # being created still leaves a name for the cleanup below (tempfile.mkstemp returns it only after the
        # file exists: an interrupt in between left a stray temporary file)
        for _ in range(100):
            tmp_path = path.parent / f".{path.name}.{secrets.token_hex(4)}{suffix or path.suffix or '.tmp'}"
            try:
                os.close(os.open(tmp_path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
                break
            except FileExistsError:  # another writer's file: never ours to remove
                tmp_path = None
            except OSError as err:
                tmp_path = None
                raise InputError(f"{path}: cannot write there ({err.strerror or err.__class__.__name__})") from None
        else:
            raise InputError(f"{path}: cannot write there (no free temporary name beside it)")
        yield tmp_path
        # the file was created private (0600); give it the permissions a plain open() would
        os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))
