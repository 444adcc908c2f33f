"""Atomic checkpoints: AtomicCheckpointIO, enabled in the shipped training configs' ``trainer.plugins``, is the
trainer's checkpoint writer, and a save that fails half-way leaves the previous checkpoint whole."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.refine.checkpoint_io import AtomicCheckpointIO
from mirrorstereo.refine.lightning import main

TINY = CONFIG_ROOT / "train" / "tiny.yaml"
PLUGIN = "mirrorstereo.refine.checkpoint_io.AtomicCheckpointIO"


@pytest.mark.parametrize("name", ["tiny", "default"])
def test_the_shipped_configs_enable_the_plugin(name):
    import yaml

    config = yaml.safe_load((CONFIG_ROOT / "train" / f"{name}.yaml").read_text())
    assert {"class_path": PLUGIN} in config["trainer"]["plugins"]


def test_the_plugin_is_used_by_a_training_run(tmp_path, monkeypatch):
    monkeypatch.setattr("sys.argv", ["train"])
    cli = main(["fit", "--config", str(TINY), f"--trainer.default_root_dir={tmp_path}",
                f"--trainer.logger.init_args.save_dir={tmp_path}", f"--data.cache_dir={tmp_path / 'cache'}",
                "--data.cache_workers=1", "--trainer.enable_progress_bar=false", "--data.train_pairs=4",
                "--data.val_pairs=2", "--data.batch_size=2", "--trainer.max_epochs=1",
                "--trainer.check_val_every_n_epoch=1", "--trainer.log_every_n_steps=1"])
    assert isinstance(cli.trainer.strategy.checkpoint_io, AtomicCheckpointIO)
    (last,) = Path(cli.trainer.log_dir).rglob("last.ckpt")
    assert torch.load(last, weights_only=True)["global_step"] == 2
    assert not [p for p in Path(tmp_path).rglob(".*") if p.is_file()]  # no temporary file left


def test_a_save_that_fails_half_way_keeps_the_old_checkpoint(tmp_path, monkeypatch):
    io = AtomicCheckpointIO()
    path = tmp_path / "checkpoints" / "last.ckpt"
    io.save_checkpoint({"step": 1, "weights": torch.arange(1000.0)}, path)
    old = path.read_bytes()

    def write_some_then_die(obj, handle, *args, **kwargs):
        handle.write(b"PK\x03\x04 half a checkpoint")
        raise KeyboardInterrupt  # a Ctrl-C (or a full disk) in the middle of the write

    monkeypatch.setattr(torch, "save", write_some_then_die)
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint({"step": 2, "weights": torch.zeros(1000)}, path)
    monkeypatch.undo()
    assert path.read_bytes() == old and io.load_checkpoint(path, weights_only=True)["step"] == 1
    assert [p.name for p in path.parent.iterdir()] == ["last.ckpt"]
