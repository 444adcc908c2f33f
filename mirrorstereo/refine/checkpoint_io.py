"""Checkpoints written all or nothing: a Lightning ``CheckpointIO`` that saves to a temporary name beside the
target, flushes it to disk and renames it into place.

Lightning's own :class:`~pytorch_lightning.plugins.io.TorchCheckpointIO` writes through fsspec; a run killed
in the middle of that write can leave a partial ``last.ckpt`` that a resume then fails to read. With this
plugin a kill leaves the previous complete checkpoint (and at worst a hidden ``.NAME.*.tmp`` file, never a
partial ``NAME``).

Enable it in a training config (``configs/train/*.yaml``)::

    trainer:
      plugins:
        - class_path: mirrorstereo.refine.checkpoint_io.AtomicCheckpointIO

or on the command line: ``--trainer.plugins+=mirrorstereo.refine.checkpoint_io.AtomicCheckpointIO``.

Example:
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "last.ckpt"
    >>> AtomicCheckpointIO().save_checkpoint({"step": 3}, path)
    >>> AtomicCheckpointIO().load_checkpoint(path)["step"], [p.name for p in path.parent.iterdir()]
    (3, ['last.ckpt'])
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

import torch
from pytorch_lightning.plugins.io import TorchCheckpointIO

from mirrorstereo.io.atomic import atomic_path


class AtomicCheckpointIO(TorchCheckpointIO):
    """:class:`TorchCheckpointIO` whose local saves are atomic and durable (fsync of the file and its folder).

    Paths with a URL scheme (``s3://``, ...) go to Lightning's own implementation.
    """

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | os.PathLike,
                        storage_options: Any | None = None) -> None:
        """Write ``checkpoint`` to ``path``: the old file stays whole until the new one is complete on disk."""
        if "://" in str(path):
            return super().save_checkpoint(checkpoint, path, storage_options)
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # ".tmp", not ".ckpt": a file left by a kill is never taken for a checkpoint
        with atomic_path(path, suffix=".tmp") as tmp:
            with open(tmp, "wb") as handle:
                torch.save(checkpoint, handle)
                handle.flush()
                os.fsync(handle.fileno())
        _fsync_folder(path.parent)  # the rename itself survives a power cut


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some file systems do not open folders; the rename is atomic all the same
        return
    try:
        with contextlib.suppress(OSError):  # nor fsync them
            os.fsync(fd)
    finally:
        os.close(fd)
