"""Training RefineNet with PyTorch Lightning: the DataModule, the LightningModule and the LightningCLI.

The type hints of each ``__init__`` are the schema of ``configs/train/*.yaml`` (LightningCLI style): the
network and the optimiser are injected (``class_path`` / ``init_args`` in YAML), the matcher settings are
the project's own :class:`~mirrorstereo.match.MatcherConfig`. Run it as::

    python -m train fit --config configs/train/tiny.yaml
    python -m train fit --config configs/train/default.yaml --print_config

Validation reports, per held-out pair and averaged: ``val/epe`` and ``val/bad2`` of the refined dense
map, ``val/epe_occluded`` over occluded pixels only, and the same for the classical input
(``val/input_*``: the matcher's measured pixels, holes counted as errors in bad-2; ``val/init_*``: after
hole filling), all computed by :mod:`mirrorstereo.eval.metrics`.

Note on layering: this module is the training layer, so it imports ``sim``, ``match`` and
``eval.metrics`` (numpy-only leaves); the network itself (:mod:`mirrorstereo.refine.net`) needs torch only.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import pytorch_lightning as pl
import torch
from pytorch_lightning.cli import LightningArgumentParser, LightningCLI, LRSchedulerCallable, OptimizerCallable
from torch.utils.data import DataLoader

from mirrorstereo.check import ConfigError, MirrorStereoError, ValueRangeError
from mirrorstereo.eval.metrics import bad, density, epe
from mirrorstereo.match import MatcherConfig
from mirrorstereo.refine.data import Fill, PairDataset, RefineSample
from mirrorstereo.refine.loss import choice_loss, keep_loss, refine_loss
from mirrorstereo.refine.net import MASKED_LOGIT, RefineNet

BAD_THRESHOLD_PX = 2.0  # the project's headline bad-N metric


def _quiet_worker(_: int) -> None:
    # Each DataLoader worker is one process on a 2-core machine: OpenCV's own thread pool would only
    # oversubscribe the cores that the training step needs.
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


class RefineDataModule(pl.LightningDataModule):
    """Simulated pairs and their classical disparity: generated on the fly in the DataLoader workers,
    or once into an npz cache (``cache_dir``) that is then read from memory.

    Args:
        size: (w, h) of the simulated views, px.
        max_disparity_px: the simulator's disparity bound, px; the matcher must search at least as far.
        matcher: the classical matcher whose output the network refines (default: SGM).
        fill: how the matcher's holes are filled before the network (``scanline``, ``wls``, ``none``).
        photometric: simulate camera effects (gain, gamma, blur, noise, vignetting).
        rig: a rig config name whose ray-traced, calibrated and rectified pairs are mixed in, or None.
        rig_fraction: the fraction of training and validation pairs that are rig pairs, in [0, 1].
        train_seed: seed of the first training pair; pairs use ``train_seed .. train_seed + train_pairs - 1``.
        train_pairs: number of training pairs (one epoch).
        val_seed: seed of the first validation pair; the validation seeds must not overlap the training ones.
        val_pairs: number of held-out validation pairs.
        batch_size: pairs per training batch.
        num_workers: DataLoader worker processes (0: generate in the training process).
        cache_dir: None: generate on the fly every epoch; a folder: generate once into npz shards there
            (``prepare_data``, with a progress bar) and read them back. About 1 MB per 320 x 240 pair,
            held in memory per process once read: use it with ``num_workers: 0``.
        cache_workers: processes that generate the cache side by side.
    """

    def __init__(self, size: tuple[int, int] = (320, 240), max_disparity_px: int = 64,
                 matcher: MatcherConfig = MatcherConfig(name="sgm", max_disparity_px=64),
                 fill: Fill = "scanline", photometric: bool = True, rig: str | None = None,
                 rig_fraction: float = 0.0, train_seed: int = 0, train_pairs: int = 2000,
                 val_seed: int = 1_000_000, val_pairs: int = 32, batch_size: int = 8, num_workers: int = 1,
                 cache_dir: Path | None = None, cache_workers: int = 2) -> None:
        super().__init__()
        if train_seed <= val_seed < train_seed + train_pairs or val_seed <= train_seed < val_seed + val_pairs:
            raise ConfigError(f"data.val_seed: validation seeds {val_seed}..{val_seed + val_pairs - 1} overlap the "
                              f"training seeds {train_seed}..{train_seed + train_pairs - 1}")
        if batch_size < 1 or num_workers < 0:
            raise ConfigError(f"data: expected batch_size >= 1 and num_workers >= 0, got {batch_size}, "
                              f"{num_workers}")
        self.save_hyperparameters()
        common = dict(size=tuple(size), max_disparity_px=max_disparity_px, matcher=matcher, fill=fill,
                      photometric=photometric, cache_dir=cache_dir, rig=rig, rig_fraction=rig_fraction)
        # Built here, not in setup(), so a bad combination fails when the config is read.
        self.train_set = PairDataset(train_seed, train_pairs, **common)
        self.val_set = PairDataset(val_seed, val_pairs, **common)
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.cache_workers = cache_workers
        self.max_disparity_px = max_disparity_px

    def prepare_data(self) -> None:
        self.train_set.write_shards(self.cache_workers)
        self.val_set.write_shards(self.cache_workers)

    def _loader(self, dataset: PairDataset, shuffle: bool, batch_size: int) -> DataLoader:
        workers = self.num_workers
        return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=workers,
                          worker_init_fn=_quiet_worker if workers else None, persistent_workers=workers > 0)

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, True, self.batch_size)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, False, self.batch_size)


class RefineModule(pl.LightningModule):
    """Trains a :class:`RefineNet`: :func:`refine_loss` on its candidate (on its output when it blends)
    plus :func:`keep_loss` on its keep-or-replace choice.

    Args:
        net: the network (injected: ``class_path: mirrorstereo.refine.RefineNet`` in YAML).
        optimizer: builds the optimiser from the parameters (default AdamW, lr 1e-3).
        scheduler: builds a learning-rate scheduler from the optimiser, stepped every training step; None: none.
        hole_weight: loss weight of pixels the matcher left invalid (see :func:`refine_loss`).
        beta_px: the loss's error scale, px (see :func:`refine_loss`).
        loss: ``smooth_l1`` or ``log_l1`` (see :func:`refine_loss`).
        keep_weight: weight of the choice's loss (:func:`keep_loss` for keep-or-replace, :func:`choice_loss`
            for a ``candidates`` network) against the disparity loss of the regressed value.
        keep_tolerance_px: a value counts as right within this error, px.
    """

    def __init__(self, net: RefineNet, optimizer: OptimizerCallable = torch.optim.AdamW,
                 scheduler: LRSchedulerCallable | None = None, hole_weight: float = 2.0, beta_px: float = 1.0,
                 loss: Literal["smooth_l1", "log_l1"] = "smooth_l1", keep_weight: float = 1.0,
                 keep_tolerance_px: float = 1.0) -> None:
        super().__init__()
        self.save_hyperparameters(ignore=["net"])
        self.net = net
        self.optimizer = optimizer
        self.scheduler = scheduler
        self.hole_weight = hole_weight
        self.beta_px = beta_px
        self.loss_kind = loss
        self.keep_weight = keep_weight
        self.keep_tolerance_px = keep_tolerance_px

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """(B, 1, H, W) refined disparity px from the inputs ``net.input_names``; see :class:`RefineNet`."""
        return self.net(*inputs)

    def on_fit_start(self) -> None:
        data = getattr(self.trainer, "datamodule", None)
        data_range = getattr(data, "max_disparity_px", None)
        if data_range is not None and data_range > self.net.max_disparity_px:
            raise ConfigError(f"model.net.max_disparity_px ({self.net.max_disparity_px}) is below the data's "
                              f"max_disparity_px ({data_range})")

    def compute_loss(self, batch: RefineSample) -> tuple[torch.Tensor, torch.Tensor]:
        """(refined disparity, loss) of a batch."""
        if self.net.candidates:  # a choice among exact values: supervise the regressed one and the choice
            values, logits = self.net.choices(*batch.inputs(self.net.input_names))
            loss = refine_loss(values[:, -1:], batch.gt, batch.valid, hole_weight=self.hole_weight,
                               beta_px=self.beta_px, kind=self.loss_kind)
            if self.keep_weight > 0:
                loss = loss + self.keep_weight * choice_loss(logits, values, batch.gt,
                                                             tolerance_px=self.keep_tolerance_px,
                                                             allowed=logits > MASKED_LOGIT / 2)
            return values.gather(1, logits.argmax(dim=1, keepdim=True)), loss
        if not self.net.select:  # a soft blend: supervise the output itself
            prediction = self(*batch.inputs(self.net.input_names))
            return prediction, refine_loss(prediction, batch.gt, batch.valid, hole_weight=self.hole_weight,
                                           beta_px=self.beta_px, kind=self.loss_kind)
        # A hard choice has no gradient: supervise the candidate and the choice, each with its own loss.
        candidate, keep_logit = self.net.parts(*batch.inputs(self.net.input_names))
        loss = refine_loss(candidate, batch.gt, batch.valid, hole_weight=self.hole_weight, beta_px=self.beta_px,
                           kind=self.loss_kind)
        if self.keep_weight > 0:
            loss = loss + self.keep_weight * keep_loss(keep_logit, batch.disparity, batch.gt,
                                                       tolerance_px=self.keep_tolerance_px)
        return torch.where(keep_logit > 0, batch.disparity, candidate), loss

    def training_step(self, batch: RefineSample, batch_index: int) -> torch.Tensor:
        _, loss = self.compute_loss(batch)
        if not torch.isfinite(loss):
            # Stop before the optimiser step, so the weights and every checkpoint stay finite.
            raise ValueRangeError(f"train/loss: expected a finite number, got {float(loss)} at global step "
                                  f"{self.global_step} (epoch {self.current_epoch}, batch {batch_index}); training "
                                  f"stopped before the optimiser step, the last checkpoint holds the state before it")
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch.left))
        return loss

    def validation_step(self, batch: RefineSample, batch_index: int) -> None:
        prediction, loss = self.compute_loss(batch)
        size = len(batch.left)
        self.log("val/loss", loss, batch_size=size)
        rows = [per_pair_metrics(prediction[i, 0], batch, i) for i in range(size)]
        for name in rows[0]:
            values = [row[name] for row in rows if np.isfinite(row[name])]
            if values:  # a pair without occlusions has no occluded-only EPE
                self.log(f"val/{name}", float(np.mean(values)), batch_size=len(values), prog_bar=name == "epe")

    def configure_optimizers(self):
        optimizer = self.optimizer(self.parameters())
        if self.scheduler is None:
            return optimizer
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": self.scheduler(optimizer), "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        broken = [name for name, value in checkpoint["state_dict"].items()
                  if value.is_floating_point() and not bool(torch.isfinite(value).all())]
        if broken:  # raised before Lightning writes the file: a NaN state never reaches a checkpoint
            raise ValueRangeError(f"checkpoint at global step {self.global_step}: {len(broken)} weight tensors hold "
                                  f"NaN/inf (first: {broken[0]}); not written, training stopped")
        # Enough to rebuild the bare network without Lightning or the training config (export does).
        checkpoint["refine_net"] = {"class_path": f"{type(self.net).__module__}.{type(self.net).__name__}",
                                    "init_args": self.net.init_args}


def per_pair_metrics(prediction: torch.Tensor, batch: RefineSample, index: int) -> dict[str, float]:
    """Metrics of one pair of a batch: the refined map and the classical input, via eval.metrics.

    Args:
        prediction: (H, W) float px, the network output for pair ``index``.
        batch: the batch it came from.
        index: the pair's position in the batch.

    Returns:
        epe, bad2, density (percent) and epe_occluded of the output; input_epe, input_bad2 (holes count
        as errors), input_density of the matcher's measured pixels; init_epe, init_bad2 and
        init_epe_occluded of the filled input taken as dense.
    """
    gt = batch.gt[index, 0].numpy()
    measured = batch.valid[index, 0].numpy() > 0
    init = batch.disparity[index, 0].numpy()
    output = prediction.detach().float().cpu().numpy()
    occluded_gt = np.where(batch.occluded[index, 0].numpy(), gt, np.nan)
    return {
        "epe": epe(output, gt, None),
        "bad2": bad(output, gt, None, BAD_THRESHOLD_PX),
        "density": density(np.isfinite(output)),
        "epe_occluded": epe(output, occluded_gt, None),
        "input_epe": epe(init, gt, measured),
        "input_bad2": bad(init, gt, measured, BAD_THRESHOLD_PX),
        "input_density": density(measured),
        # The network's input as a dense map (a pixel left without any value counts with its 0).
        "init_epe": epe(init, gt, None),
        "init_bad2": bad(init, gt, None, BAD_THRESHOLD_PX),
        "init_epe_occluded": epe(init, occluded_gt, None),
    }


class _OneLineParser(LightningArgumentParser):
    """Reports a config error as one line on stderr and exit code 2 (jsonargparse prints the whole usage)."""

    def error(self, message: str, ex: Exception | None = None):
        if not self.exit_on_error:  # a subcommand's parser: the parent reports what it raises
            super().error(message, ex)
        print(f"error: {' '.join(str(message).split())}{_config_note(getattr(self, 'args', None))}", file=sys.stderr)
        raise SystemExit(2)


def _config_note(args: Sequence[str] | None) -> str:
    """`` (config: FILE)`` naming the ``--config`` files among ``args`` (default: the command line), or ''."""
    args = list(sys.argv[1:] if args is None else args)
    files = [value.split("=", 1)[1] for value in args if value.startswith("--config=")]
    files += [args[i + 1] for i, value in enumerate(args[:-1]) if value in ("--config", "-c")]
    return f" (config: {', '.join(files)})" if files else ""


class RefineCLI(LightningCLI):
    """LightningCLI for :class:`RefineModule` and :class:`RefineDataModule`; the resolved config is saved
    beside the logs of every run (Lightning's SaveConfigCallback)."""

    def init_parser(self, **kwargs) -> LightningArgumentParser:
        parser = super().init_parser(**kwargs)  # Lightning's parser with its --config option
        parser.__class__ = _OneLineParser  # the same parser, whose error() prints one line
        return parser

    def add_arguments_to_parser(self, parser) -> None:
        # One disparity range for the whole run: the network normalises by what the data produces.
        parser.link_arguments("data.max_disparity_px", "model.net.init_args.max_disparity_px")


def main(args: Sequence[str] | None = None, run: bool = True) -> RefineCLI:
    """Parse ``args`` (default: the command line) and run the LightningCLI subcommand.

    A project error (bad matcher settings, overlapping seeds) is printed as one line and exits with
    code 2, like the ``mirrorstereo`` command; jsonargparse reports config errors the same way.
    """
    try:
        return RefineCLI(RefineModule, RefineDataModule, args=None if args is None else list(args), run=run,
                         save_config_kwargs={"overwrite": True},
                         # the optimiser is injected into RefineModule, not configured by the CLI
                         auto_configure_optimizers=False)
    except MirrorStereoError as err:
        print(f"error: {err}{_config_note(args)}", file=sys.stderr)
        raise SystemExit(2) from err
