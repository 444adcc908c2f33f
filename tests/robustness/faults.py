"""A Lightning callback that lets a test kill a training run at a known point (used by test_training_faults)."""

from __future__ import annotations

import time
from pathlib import Path

import pytorch_lightning as pl


class PauseAt(pl.Callback):
    """At global step ``step`` (before its batch), touch ``marker`` and sleep, so a test can kill the run there.

    Args:
        step: the global step to stop at.
        marker: file created when the run reaches it.
        seconds: how long to wait for the kill.
    """

    def __init__(self, step: int, marker: str, seconds: float = 120.0) -> None:
        self.step = step
        self.marker = marker
        self.seconds = seconds

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if trainer.global_step == self.step:
            Path(self.marker).write_text(f"{trainer.current_epoch} {batch_idx}\n")
            time.sleep(self.seconds)
