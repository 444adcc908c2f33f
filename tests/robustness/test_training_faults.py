"""Training faults: a run killed mid-epoch resumes from last.ckpt at the same step and ends where an
uninterrupted run ends; a NaN loss stops training with one clear line and no broken checkpoint; the tiny
config's loss curve is the same on every CPU run."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from mirrorstereo.check import ValueRangeError
from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.refine.lightning import RefineModule, main
from mirrorstereo.refine.net import RefineNet

ROOT = Path(__file__).resolve().parents[2]
TINY = CONFIG_ROOT / "train" / "tiny.yaml"
STEPS_PER_EPOCH = 4  # 16 pairs, batches of 4
EPOCHS = 3


@pytest.fixture(autouse=True)
def _no_pytest_argv(monkeypatch):
    monkeypatch.setattr("sys.argv", ["train"])


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


def _args(root: Path, cache: Path, *extra: str) -> list[str]:
    return ["fit", "--config", str(TINY), f"--trainer.default_root_dir={root}",
            f"--trainer.logger.init_args.save_dir={root}", f"--data.cache_dir={cache}", "--data.cache_workers=1",
            "--trainer.enable_progress_bar=false", "--data.train_pairs=16", "--data.val_pairs=4",
            "--data.batch_size=4", f"--trainer.max_epochs={EPOCHS}", "--trainer.check_val_every_n_epoch=1",
            "--trainer.log_every_n_steps=1", *extra]


def _losses(log_dir: Path) -> list[tuple[int, float]]:
    with open(log_dir / "metrics.csv") as handle:
        return [(int(row["step"]), float(row["train/loss"])) for row in csv.DictReader(handle) if row.get("train/loss")]


def test_kill_mid_epoch_then_resume_matches_an_uninterrupted_run(tmp_path, cache_dir):
    # the uninterrupted run, twice: on CPU the same config and seed give the same loss curve
    first = main(_args(tmp_path / "a", cache_dir))
    again = main(_args(tmp_path / "b", cache_dir))
    curve = _losses(Path(first.trainer.log_dir))
    assert len(curve) == STEPS_PER_EPOCH * EPOCHS and curve == _losses(Path(again.trainer.log_dir))
    assert first.trainer.global_step == STEPS_PER_EPOCH * EPOCHS

    # the same run in a subprocess, killed (SIGKILL: no chance to clean up) in the middle of epoch 1
    marker = tmp_path / "paused"
    pause = ('{"class_path": "tests.robustness.faults.PauseAt", "init_args": {"step": %d, "marker": "%s"}}'
             % (STEPS_PER_EPOCH + 2, marker))
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    process = subprocess.Popen([sys.executable, "-m", "train", *_args(tmp_path / "killed", cache_dir),
                                f"--trainer.callbacks+={pause}"], cwd=ROOT, env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 240
        while not marker.exists():
            assert process.poll() is None, process.stderr.read().decode()[-3000:]
            assert time.monotonic() < deadline, "the run never reached the pause"
            time.sleep(0.2)
        assert marker.read_text().split() == ["1", "2"]  # epoch 1, its third batch: mid-epoch
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait()
        process.stderr.close()
    last = next((tmp_path / "killed").rglob("last.ckpt"))
    state = torch.load(last, map_location="cpu", weights_only=False)
    assert state["global_step"] == STEPS_PER_EPOCH and state["epoch"] == 0  # the end of epoch 0
    assert not [p for p in last.parent.iterdir() if p.name.startswith(".")]  # no temporary file left

    resumed = main(_args(tmp_path / "resumed", cache_dir, f"--ckpt_path={last}"))
    assert resumed.trainer.global_step == first.trainer.global_step
    steps = [step for step, _ in _losses(Path(resumed.trainer.log_dir))]
    assert steps[0] == STEPS_PER_EPOCH  # it continued from the checkpoint's step, not from 0
    # The shuffle order of the resumed epochs comes from a reseeded generator, so the weights differ a
    # little: within 10 % of the uninterrupted run's validation EPE (measured: 1-3 %).
    for name in ("val/epe", "val/bad2"):
        a = float(first.trainer.callback_metrics[name])
        b = float(resumed.trainer.callback_metrics[name])
        assert b == pytest.approx(a, rel=0.10), (name, a, b)


def test_nan_loss_stops_training_in_one_line(tmp_path, cache_dir, capsys):
    # lr = 1e30: the first step throws every weight to +-1e30, so the second step's loss is inf or NaN
    with pytest.raises(SystemExit) as exit_info:
        main(_args(tmp_path, cache_dir, "--model.optimizer.init_args.lr=1e30", "--trainer.max_epochs=1"))
    assert exit_info.value.code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(lines) == 1 and "train/loss" in lines[0] and "global step 1" in lines[0], lines
    assert str(TINY) in lines[0]  # names the config
    assert not list(tmp_path.rglob("*.ckpt"))  # the epoch never ended: no checkpoint at all


def test_a_checkpoint_of_nan_weights_is_refused():
    module = RefineModule(RefineNet(max_disparity_px=16.0, channels=(4, 8, 8), context_dilations=(1,)))
    state = module.state_dict()
    first = next(name for name, value in state.items() if value.is_floating_point())
    state[first] = torch.full_like(state[first], float("nan"))
    with pytest.raises(ValueRangeError, match="NaN/inf"):
        module.on_save_checkpoint({"state_dict": state})
    module.on_save_checkpoint({"state_dict": module.state_dict()})  # finite weights pass
