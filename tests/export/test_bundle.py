"""The bundle writer and reader: layout, hashes, parity at a second size, and bad bundles through the CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from mirrorstereo.check import InputError
from mirrorstereo.cli import main
from mirrorstereo.runtime.bundle import (BUNDLE_FILE, DYNAMIC_FILE, REQUIRED_FILES, STATIC_FILE, WEIGHTS_FILE, Bundle,
                                         file_record)
from tests.runtime.bundle_fixture import PARITY_SIZE, built_bundle

# onnxruntime and torch sum the same float32 convolutions in other orders: ~1e-5 px here; 1e-3 px is the
# export's contract (a wrong graph is off by whole pixels)
PARITY_PX = 1e-3


@pytest.fixture(scope="module")
def bundle_dir():
    return built_bundle()[0]


def test_bundle_round_trip_records_every_file_with_its_hash(bundle_dir):
    manifest = json.loads((bundle_dir / BUNDLE_FILE).read_text())
    assert set(REQUIRED_FILES) | {WEIGHTS_FILE} <= set(manifest["files"])
    for name, record in manifest["files"].items():
        assert record == file_record(bundle_dir / name), name
    bundle = Bundle.load(bundle_dir)
    assert bundle.manifest["inputs"] == ["left", "disparity", "valid"]
    assert tuple(bundle.calib.rectified_size) == tuple(manifest["rectified_size"]) == (360, 528)
    assert bundle.matcher.max_disparity_px == manifest["max_disparity_px"] == bundle.max_disparity_px
    assert set(manifest["versions"]) == {"mirrorstereo", "torch", "onnx", "onnxruntime", "opencv"}
    assert manifest["parity"]["dynamic_max_abs_px"] < PARITY_PX
    assert not list(bundle_dir.parent.glob(".bundle.staging-*"))  # the staging folder is gone


def test_dynamic_model_matches_torch_at_another_size(bundle_dir):
    import torch

    from mirrorstereo.match import Disparity
    from mirrorstereo.match.refine_input import network_inputs
    from mirrorstereo.refine.export import load_weights

    bundle = Bundle.load(bundle_dir)
    net = load_weights(bundle_dir / WEIGHTS_FILE)
    w, h = PARITY_SIZE  # neither the traced size nor a multiple of the network's stride
    rng = np.random.default_rng(4)
    right = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    left = np.roll(right, 7, axis=1)
    measured = Disparity(np.full((h, w), 7.0, np.float32), rng.random((h, w)) > 0.3)
    filled = Disparity(np.where(measured.valid, 7.0, 3.0).astype(np.float32), np.ones((h, w), bool))
    got = bundle.refiner("dynamic")(left, right, measured, filled)
    feed = network_inputs(left, right, filled, measured.valid, names=net.input_names)
    with torch.no_grad():
        expected = net(*(torch.from_numpy(feed[n]) for n in net.input_names))[0, 0].numpy()
    assert got.shape == (h, w)
    assert np.abs(got - expected).max() < PARITY_PX
    assert np.abs(got - filled.disparity_px).max() > 0.01  # the random head really changes the disparity
    with pytest.raises(InputError, match="static model takes 360x528"):
        bundle.refiner("static")(left, right, measured, filled)


def _rehash(root, name):
    manifest = json.loads((root / BUNDLE_FILE).read_text())
    manifest["files"][name] = file_record(root / name)
    (root / BUNDLE_FILE).write_text(json.dumps(manifest))


def _one_channel_left(path, size):
    import onnx
    from onnx import TensorProto, helper

    w, h = size
    inputs = [helper.make_tensor_value_info(n, TensorProto.FLOAT, [1, 1, h, w]) for n in ("left", "disparity", "valid")]
    output = helper.make_tensor_value_info("refined", TensorProto.FLOAT, [1, 1, h, w])
    graph = helper.make_graph([helper.make_node("Identity", ["disparity"], ["refined"])], "g", inputs, [output])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))


def _break(root, how):
    """Damage a copied bundle; returns the file the error must name."""
    if how == "missing file":
        (root / DYNAMIC_FILE).unlink()
        return DYNAMIC_FILE
    if how == "hash mismatch":
        data = bytearray((root / STATIC_FILE).read_bytes())
        data[len(data) // 2] ^= 0xFF
        (root / STATIC_FILE).write_bytes(bytes(data))
        return STATIC_FILE
    if how == "corrupt onnx":
        (root / DYNAMIC_FILE).write_bytes(b"not an onnx model at all")
        _rehash(root, DYNAMIC_FILE)
        return DYNAMIC_FILE
    if how == "wrong channels":
        _one_channel_left(root / STATIC_FILE, (360, 528))
        _rehash(root, STATIC_FILE)
        return STATIC_FILE
    if how == "static wrong size":
        from mirrorstereo.refine.export import export_onnx

        export_onnx(built_bundle()[1], root / STATIC_FILE, (200, 120), dynamic=False)
        _rehash(root, STATIC_FILE)
        return STATIC_FILE
    if how == "malformed json":
        (root / BUNDLE_FILE).write_text('{"format": "mirrorstereo-bundle", ')
        return BUNDLE_FILE
    if how == "missing key":
        manifest = json.loads((root / BUNDLE_FILE).read_text())
        del manifest["matcher"]
        (root / BUNDLE_FILE).write_text(json.dumps(manifest))
        return BUNDLE_FILE
    raise ValueError(how)


@pytest.mark.parametrize("how", ["missing file", "hash mismatch", "corrupt onnx", "wrong channels",
                                 "static wrong size", "malformed json", "missing key"])
def test_bad_bundle_is_one_line_naming_the_file(bundle_dir, tmp_path, capsys, how):
    broken = tmp_path / "bundle"
    shutil.copytree(bundle_dir, broken)
    name = _break(broken, how)
    rng = np.random.default_rng(0)
    from mirrorstereo.io import write_image

    right = rng.integers(0, 256, (40, 64, 3), dtype=np.uint8)
    write_image(tmp_path / "l.png", np.roll(right, 3, axis=1))
    write_image(tmp_path / "r.png", right)
    capsys.readouterr()
    out = tmp_path / "d.pfm"
    code = main(["disparity", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--max-disparity", "16",
                 "--bundle", str(broken), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert str(broken / name) in err, err
    assert not out.exists()  # no partial output


def test_disparity_refines_by_default_and_not_with_no_refine(bundle_dir, tmp_path, capsys):
    from mirrorstereo.io import read_pfm, write_image

    rng = np.random.default_rng(1)
    right = rng.integers(0, 256, (48, 80, 3), dtype=np.uint8)
    write_image(tmp_path / "l.png", np.roll(right, 5, axis=1))
    write_image(tmp_path / "r.png", right)
    args = ["disparity", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--max-disparity", "16"]
    assert main(args + ["--bundle", str(bundle_dir), "--out", str(tmp_path / "a.pfm")]) == 0
    assert f"refined with {bundle_dir / DYNAMIC_FILE}" in capsys.readouterr().out
    assert np.isfinite(read_pfm(tmp_path / "a.pfm")).all()  # dense
    assert main(args + ["--bundle", str(bundle_dir), "--no-refine", "--out", str(tmp_path / "b.pfm")]) == 0
    assert "not refined: --no-refine" in capsys.readouterr().out


@pytest.mark.parametrize("margin, needs", [("-1", "--margin"), ("lots", "--margin"), ("auto", "--train-config")])
def test_bad_margin_is_one_line(bundle_dir, tmp_path, capsys, margin, needs):
    from export.__main__ import main as export_main

    code = export_main(["bundle", str(bundle_dir / WEIGHTS_FILE), "--calib", str(bundle_dir / "rig-calib.yaml"),
                        "--margin", margin, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needs in err, err
    assert not (tmp_path / "out").exists()


def test_margin_is_recorded_in_the_bundle(bundle_dir, tmp_path):
    from export.__main__ import main as export_main

    out = tmp_path / "out"
    assert export_main(["bundle", str(bundle_dir / WEIGHTS_FILE), "--calib", str(bundle_dir / "rig-calib.yaml"),
                        "--margin", "0.75", "--out", str(out)]) == 0
    manifest = json.loads((out / BUNDLE_FILE).read_text())
    assert manifest["regressed_margin"] == {"value": 0.75} and manifest["network"]["regressed_margin"] == 0.75
    assert Bundle.load(out).manifest["network"]["regressed_margin"] == 0.75
