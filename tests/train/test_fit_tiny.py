"""The training entry point with the real tiny config and cheap overrides (lightning-hydra-template style)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.refine.export import load_refinenet, parity
from mirrorstereo.refine.lightning import main

TINY = CONFIG_ROOT / "train" / "tiny.yaml"
DEFAULT = CONFIG_ROOT / "train" / "default.yaml"


@pytest.fixture(autouse=True)
def _no_pytest_argv(monkeypatch):
    # LightningCLI warns when it is given args while sys.argv holds pytest's own.
    monkeypatch.setattr("sys.argv", ["train"])


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    """One data cache for the module: every run below uses the same tiny data settings."""
    return tmp_path_factory.mktemp("cache")


def _args(tmp_path: Path, cache_dir: Path, *extra: str, config: Path = TINY) -> list[str]:
    return ["--config", str(config), f"--trainer.default_root_dir={tmp_path}",
            f"--trainer.logger.init_args.save_dir={tmp_path}", f"--data.cache_dir={cache_dir}",
            "--trainer.enable_progress_bar=false", "--data.cache_workers=1",
            # fewer pairs than the config's: the runs below need a few batches each
            "--data.train_pairs=32", "--data.val_pairs=8", *extra]


@pytest.mark.parametrize("config", [TINY, DEFAULT], ids=["tiny", "default"])
def test_print_config_shows_the_resolved_schema(config, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(config), "--print_config"])
    assert exit_info.value.code in (0, None)
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed["model"]["net"]["class_path"] == "mirrorstereo.refine.RefineNet"
    assert printed["data"]["matcher"]["name"] == "sgm"
    # defaults of the typed schema filled in (neither config sets SGBM's uniqueness ratio)
    assert printed["data"]["matcher"]["sgm"]["uniqueness_ratio"] == 10


@pytest.mark.parametrize("section, key", [("data", "bogus_key"), ("matcher", "window_px"), ("model", "hole_wieght")])
def test_unknown_key_fails_clearly(tmp_path, capsys, section, key):
    config = yaml.safe_load(TINY.read_text())
    target = config["data"]["matcher"] if section == "matcher" else config[section]
    target[key] = 3
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(config))
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--config", str(path)])
    assert exit_info.value.code == 2
    assert key in capsys.readouterr().err


def test_overlapping_seeds_fail_in_one_line(tmp_path, cache_dir, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", *_args(tmp_path, cache_dir, "--data.val_seed=10")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: data.val_seed") and "overlap" in err[-1]


def test_fast_dev_run_logs_the_validation_metrics(tmp_path, cache_dir):
    cli = main(["fit", *_args(tmp_path, cache_dir, "--trainer.fast_dev_run=true")])
    metrics = cli.trainer.callback_metrics
    for name in ("val/epe", "val/bad2", "val/density", "val/input_epe", "val/input_bad2", "val/input_density",
                 "val/init_epe", "train/loss"):
        assert name in metrics and torch.isfinite(metrics[name])
    assert float(metrics["val/density"]) == 100.0  # the refined map is dense


# the shipped model's architecture flags (configs/train/default.yaml) on the tiny network
CANDIDATES = ("--model.net.init_args.error_input=true", "--model.net.init_args.candidates=true")


@pytest.mark.parametrize("net", [(), CANDIDATES], ids=["keep-or-replace", "candidates"])
def test_overfit_one_batch(tmp_path, cache_dir, net):
    cli = main([*_args(tmp_path, cache_dir, "--trainer.overfit_batches=1", "--trainer.max_epochs=80",
                        "--trainer.limit_val_batches=0", "--trainer.enable_checkpointing=false",
                        "--trainer.logger=false", "--trainer.callbacks=[]", *net)], run=False)
    cli.datamodule.prepare_data()
    # the batch the trainer overfits: overfit_batches swaps in a sequential sampler, so it is the first one in
    # order (the shuffled loader's first batch is another one, and measured generalisation, not fitting)
    data = cli.datamodule
    batch = next(iter(data._loader(data.train_set, False, data.batch_size)))
    model = cli.model

    def loss() -> float:
        with torch.no_grad():
            return float(model.compute_loss(batch)[1])

    before = loss()
    cli.trainer.fit(model, cli.datamodule)
    after = loss()
    # 80 steps on the trained batch: measured 0.56x (keep-or-replace) and 0.58x (candidates); 0.8x fails if the
    # gradient does not reach the weights.
    assert after < 0.8 * before, (before, after)


def test_fit_checkpoint_validate_and_export(tmp_path, cache_dir):
    cli = main(["fit", *_args(tmp_path, cache_dir, "--trainer.max_epochs=2", "--trainer.limit_train_batches=3",
                              "--trainer.check_val_every_n_epoch=1",
                              "--trainer.limit_val_batches=1")])
    log_dir = Path(cli.trainer.log_dir)
    assert (log_dir / "config.yaml").is_file()  # the resolved config is saved with the run
    saved = yaml.safe_load((log_dir / "config.yaml").read_text())
    assert saved["data"]["cache_dir"] == str(cache_dir) and saved["trainer"]["max_epochs"] == 2
    checkpoints = log_dir / "checkpoints"
    assert (checkpoints / "last.ckpt").is_file() and list(checkpoints.glob("best-*.ckpt"))
    # last.ckpt is the end of training, not the best validation's step (Lightning 2.6 skipped it unless a
    # monitored callback saved: the first default run shipped nothing past step 500)
    assert torch.load(checkpoints / "last.ckpt", weights_only=False)["global_step"] == cli.trainer.global_step
    fitted = {k: float(v) for k, v in cli.trainer.callback_metrics.items() if k.startswith("val/")}

    # Validating the last checkpoint reproduces the metrics logged at the end of training.
    again = main(["validate", *_args(tmp_path, cache_dir, "--trainer.limit_val_batches=1",
                                     f"--ckpt_path={checkpoints / 'last.ckpt'}")])
    for name in ("val/epe", "val/bad2", "val/input_epe"):
        assert float(again.trainer.callback_metrics[name]) == pytest.approx(fitted[name], rel=1e-5)

    net = load_refinenet(checkpoints / "last.ckpt")
    assert net.max_disparity_px == 24.0  # linked from data.max_disparity_px
    from mirrorstereo.refine.export import export_onnx

    path = export_onnx(net, tmp_path / "refine.onnx", (64, 48), dynamic=True)
    assert parity(path, net, (71, 45)) < 1e-3
