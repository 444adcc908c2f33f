"""Atomic outputs: an interrupted run leaves the old complete files or none, never a partial or temporary one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from mirrorstereo.io import atomic_write_text, read_ply
from tests.robustness.corpus import CALIB, FRAME, ROOT


def _hidden(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.startswith(".")]


def _old_outputs(out: Path) -> dict[str, bytes]:
    out.mkdir(parents=True)
    old = {"report.json": b'{"old": true}', "cloud.ply": b"old cloud", "disparity.pfm": b"old pfm"}
    for name, data in old.items():
        (out / name).write_bytes(data)
    return old


def test_interrupted_write_keeps_the_old_files(tmp_path, monkeypatch):
    """KeyboardInterrupt while the outputs are being written: no new file appears, the old ones stay."""
    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.recon import reconstruct_frame
    from mirrorstereo.recon import report
    from tests.rectify.example_rig import make_calibration

    calib = make_calibration((80, 60), (80, 60))
    frame = (np.random.default_rng(0).random((60, 80, 3)) * 255).astype(np.uint8)
    result = reconstruct_frame(frame, calib, MatcherConfig("sgm", 16), lambda f: (f, np.roll(f, -3, axis=1)))
    out = tmp_path / "out"
    old = _old_outputs(out)
    calls = []

    def write_ply_then_interrupt(*args, **kwargs):
        calls.append(args[0])
        raise KeyboardInterrupt  # as if Ctrl-C arrived while the cloud was being written

    monkeypatch.setattr(report, "write_ply", write_ply_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        report.write_reconstruction(result, out)
    assert calls  # it did get as far as writing
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old and not _hidden(out)


def test_atomic_write_interrupted_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "note.txt"
    target.write_text("old")

    def interrupted(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(target, "new")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["note.txt"]


def _wait_for(process: subprocess.Popen, text: str, timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    for line in process.stdout:
        if text in line:
            return
        assert time.monotonic() < deadline, f"no {text!r} before the deadline"
    raise AssertionError(f"process ended before printing {text!r}: {process.stderr.read()[-2000:]}")


def _interrupt_once_written(process: subprocess.Popen, folder: Path, pattern: str, count: int,
                            timeout_s: float = 120.0) -> tuple[str, str]:
    """SIGINT ``process`` as soon as ``folder`` holds ``count`` files matching ``pattern``; (stdout, stderr)."""
    try:
        deadline = time.monotonic() + timeout_s
        while len(list(folder.glob(pattern))) < count:
            assert process.poll() is None and time.monotonic() < deadline, process.stderr.read()[-2000:]
            time.sleep(0.02)
        process.send_signal(signal.SIGINT)
        return process.communicate(timeout=60)
    finally:
        process.kill()


def test_sigint_in_the_middle_of_reconstruct(tmp_path):
    out = tmp_path / "out"
    old = _old_outputs(out)
    process = subprocess.Popen([sys.executable, "-m", "mirrorstereo.cli", "reconstruct", str(FRAME), "--calib",
                                str(CALIB), "--out", str(out), "--matcher", "graphcut"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(process, "reconstruct:")  # printed just before the pipeline starts; graph cut takes seconds
        time.sleep(0.3)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=120)
    finally:
        process.kill()
    if process.returncode == 0:
        pytest.skip("the run finished before the interrupt arrived")
    assert process.returncode == 130 and err.strip().splitlines()[-1].endswith("interrupted"), err
    assert "Traceback" not in err
    files = {p.name: p.read_bytes() for p in out.iterdir()}
    assert not _hidden(out)
    for name, data in files.items():  # each file is the old one or a complete new one
        if name in old and data == old[name]:
            continue
        if name == "report.json":
            json.loads(data)
        elif name.endswith(".ply"):
            read_ply(out / name)


def test_sigint_while_caching_pairs(tmp_path):
    """Ctrl-C while PairDataset writes its shards: the shards on disk are complete, none is temporary, and
    a second run completes the cache without touching them."""
    code = textwrap.dedent(f"""
        import sys
        from mirrorstereo.match import MatcherConfig
        from mirrorstereo.refine.data import PairDataset
        data = PairDataset(base_seed=3, length=40, size=(64, 48), max_disparity_px=16,
                           matcher=MatcherConfig(name="sgm", max_disparity_px=16), cache_dir={str(tmp_path)!r},
                           shard_size=1)
        print(data.cache_dir, flush=True)
        data.write_shards(workers=1, progress=False)
        print("finished", flush=True)
    """)
    process = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    cache = Path(process.stdout.readline().strip())
    out, err = _interrupt_once_written(process, cache, "shard*.npz", 3)
    if "finished" in out:
        pytest.skip("caching finished before the interrupt arrived")
    assert "KeyboardInterrupt" in err and not _hidden(cache)
    written = {p: p.stat().st_mtime_ns for p in cache.glob("shard*.npz")}
    assert 3 <= len(written) < 40
    for path in written:
        with np.load(path) as shard:
            assert shard["left_bgr"].shape == (1, 48, 64, 3)  # complete and readable

    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.refine.data import PairDataset

    data = PairDataset(base_seed=3, length=40, size=(64, 48), max_disparity_px=16,
                       matcher=MatcherConfig(name="sgm", max_disparity_px=16), cache_dir=tmp_path, shard_size=1)
    data.write_shards(workers=1, progress=False)
    assert len(list(cache.glob("shard*.npz"))) == 40
    assert all(path.stat().st_mtime_ns == mtime for path, mtime in written.items())  # kept, not rewritten


def test_sigint_in_the_middle_of_an_ablation(tmp_path):
    """Ctrl-C mid-grid: every stored cell is complete, nothing temporary is left, and a rerun recomputes only
    the unfinished cells (quick.yaml on its fast pairs, with a stand-in model folder)."""
    import yaml

    from mirrorstereo.config import CONFIG_ROOT
    from mirrorstereo.eval.ablate import load_ablation_config, run_ablation
    from mirrorstereo.refine import RefineNet
    from mirrorstereo.refine.export import export_onnx, quantize_int8, save_weights

    model = tmp_path / "model"
    model.mkdir()
    net = RefineNet(max_disparity_px=24.0, channels=(4, 8, 8), context_dilations=(1,)).eval()
    save_weights(net, model / "refine.pt")
    export_onnx(net, model / "refine_dynamic.onnx", size=(64, 48), dynamic=True)
    quantize_int8(model / "refine_dynamic.onnx", model / "refine_int8.onnx")
    config = yaml.safe_load((CONFIG_ROOT / "ablation" / "quick.yaml").read_text())
    config["refine"]["model_dir"] = str(model)
    config["datasets"] = ["pairs"]  # 24 cells; Motorcycle adds load time, not another way to fail
    config["figure_dataset"] = "pairs"
    config_path = tmp_path / "quick.yaml"
    config_path.write_text(yaml.safe_dump(config))
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "mirrorstereo.cli", "ablate", "--config", str(config_path),
                                "--out", str(out), "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    _, err = _interrupt_once_written(process, out / "cells", "*.json", 3)
    if process.returncode == 0:
        pytest.skip("the ablation finished before the interrupt arrived")
    assert process.returncode == 130 and err.strip().splitlines()[-1].endswith("interrupted"), err
    assert "Traceback" not in err and not _hidden(out) and not (out / "results.csv").exists()
    done = {p: p.stat().st_mtime_ns for p in (out / "cells").glob("*.json")}
    assert 3 <= len(done) < 24
    for record in done:
        json.loads(record.read_text())
        with np.load(record.with_suffix(".npz")) as preview:  # written before its record
            assert preview["disparity_px"].ndim == 2

    result = run_ablation(load_ablation_config(config_path), out, progress=False)
    assert (result.computed, result.reused) == (24 - len(done), len(done)) and len(result.rows) == 24
    assert all(p.stat().st_mtime_ns == mtime for p, mtime in done.items())  # kept, not recomputed
    assert (out / "results.csv").is_file() and not _hidden(out)
