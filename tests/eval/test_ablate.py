"""The ablation runner: configs/ablation/quick.yaml end to end with a stand-in model, its figures against
a direct computation with eval.metrics, resume, Middlebury-layout folders, rig scenes and bad configs."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from mirrorstereo.config import CONFIG_ROOT, to_mapping
from mirrorstereo.eval.ablate import (COLUMNS, AblationConfig, MatcherEntry, RigData,
                                      load_ablation_config, occlusion_from_disparity, read_middlebury_pair,
                                      read_results_csv, refine_variants, run_ablation)
from mirrorstereo.eval.metrics import bad, density, epe
from mirrorstereo.match import fill_scanline_background, match
from mirrorstereo.sim.pairs import make_pair

QUICK = CONFIG_ROOT / "ablation" / "quick.yaml"


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory) -> Path:
    """A stand-in for the shipped model folder: a tiny RefineNet whose head is random (an untrained one
    returns its input unchanged, which would hide a wrong feature or a swapped output)."""
    import torch

    from mirrorstereo.refine import RefineNet
    from mirrorstereo.refine.export import export_onnx, quantize_int8, save_weights

    folder = tmp_path_factory.mktemp("model")
    torch.manual_seed(0)
    net = RefineNet(max_disparity_px=24.0, channels=(4, 8, 8), context_dilations=(1,)).eval()
    with torch.no_grad():
        torch.nn.init.normal_(net.head.weight, std=0.05)
    save_weights(net, folder / "refine.pt")
    export_onnx(net, folder / "refine_dynamic.onnx", size=(64, 48), dynamic=True)
    quantize_int8(folder / "refine_dynamic.onnx", folder / "refine_int8.onnx")
    return folder


def _with_model(config: AblationConfig, model_dir: Path) -> AblationConfig:
    return dataclasses.replace(config, refine=dataclasses.replace(config.refine, model_dir=model_dir))


@pytest.fixture(scope="module")
def quick(tmp_path_factory, model_dir):
    config = _with_model(load_ablation_config(QUICK), model_dir)
    out = tmp_path_factory.mktemp("quick")
    return config, out, run_ablation(config, out, progress=False)


def _row(result, dataset, matcher, post):
    (row,) = [r for r in result.rows if (r["dataset"], r["matcher"], r["post"]) == (dataset, matcher, post)]
    return row


def test_quick_table_has_one_row_per_cell_and_every_output(quick):
    config, out, result = quick
    rows = read_results_csv(out / "results.csv")
    assert tuple(rows[0]) == COLUMNS
    grid = {(d, m.name, p) for d in config.datasets for m in config.matchers for p in config.post}
    assert len(rows) == len(grid) == 48 and {(r["dataset"], r["matcher"], r["post"]) for r in rows} == grid
    assert result.computed == 48 and result.reused == 0
    for r in rows:
        # graph cut is limited to one frame per dataset (max_frames); the others see them all
        expected = 1 if r["matcher"] == "graphcut" or r["dataset"] == "motorcycle" else config.data.pairs.count
        assert r["frames"] == expected
        assert 0 <= r["bad2_pct"] <= 100 and r["epe_px"] >= 0 and r["ms_per_frame"] > 0
        # every filling is dense; no post-processing keeps the matcher's holes (a sparse result)
        assert (r["density_pct"] == 100.0) == (r["post"] != "none")
        assert math.isnan(r["depth_absrel_pct"])  # no rig scene in quick.yaml
    for name in ("results.md", "figure.png", "config.yaml", "versions.json"):
        assert (out / name).stat().st_size > 0
    # the config as run loads back as the same config
    assert load_ablation_config(out / "config.yaml") == config
    assert "| sgm | refine_onnx |" in (out / "results.md").read_text()
    assert set(json.loads((out / "versions.json").read_text())["models"]) == {"refine_torch", "refine_onnx",
                                                                               "refine_int8"}


def test_a_cell_equals_the_metrics_computed_directly(quick, model_dir):
    config, out, result = quick
    pairs = config.data.pairs
    entry = next(m for m in config.matchers if m.name == "sgm")
    onnx = refine_variants(model_dir, ["refine_onnx"])["refine_onnx"]
    direct = {"scanline": [], "refine_onnx": []}
    for i in range(pairs.count):
        pair = make_pair(pairs.first_seed + i, tuple(pairs.size), pairs.max_disparity_px)
        measured = match(pair.left_bgr, pair.right_bgr, entry.config(pairs.max_disparity_px))
        filled = fill_scanline_background(measured)
        refined = onnx(pair.left_bgr, pair.right_bgr, filled, measured.valid)
        noc = np.where(pair.occluded, np.nan, pair.disparity_px)
        for post, d in (("scanline", filled), ("refine_onnx", refined)):
            direct[post].append({
                "bad2_pct": bad(d.disparity_px, pair.disparity_px, d.valid, 2.0),
                "epe_px": epe(d.disparity_px, pair.disparity_px, d.valid),
                "bad2_valid_pct": bad(d.disparity_px, pair.disparity_px, measured.valid, 2.0, holes="skip"),
                "bad2_noc_pct": bad(d.disparity_px, noc, d.valid, 2.0),
                "density_pct": density(d.valid, np.isfinite(pair.disparity_px))})
    csv_rows = read_results_csv(out / "results.csv")
    for post, frames in direct.items():
        row = _row(result, "pairs", "sgm", post)
        (csv_row,) = [r for r in csv_rows if (r["dataset"], r["matcher"], r["post"]) == ("pairs", "sgm", post)]
        for column in frames[0]:
            expected = np.mean([f[column] for f in frames])  # a cell is the mean over its frames
            assert row[column] == pytest.approx(expected, rel=1e-9), (post, column)
            assert csv_row[column] == pytest.approx(expected, rel=1e-5), (post, column)  # 6 digits in the CSV
    # the refinement really ran (the stand-in is not the identity) and torch agrees with onnxruntime
    assert _row(result, "pairs", "sgm", "refine_onnx")["epe_px"] != _row(result, "pairs", "sgm", "scanline")["epe_px"]
    for column in ("epe_px", "bad2_pct"):
        assert _row(result, "pairs", "sgm", "refine_torch")[column] == pytest.approx(
            _row(result, "pairs", "sgm", "refine_onnx")[column], abs=0.05)
    # Motorcycle: one frame, no holes filled, holes counted as errors in bad-x
    from mirrorstereo.eval.middlebury import load_motorcycle

    moto = load_motorcycle(config.data.motorcycle.factor)
    sad = next(m for m in config.matchers if m.name == "sad")
    top = int(math.ceil(np.max(moto.gt_disparity_px[np.isfinite(moto.gt_disparity_px)]))) + 1
    d = match(moto.left_bgr, moto.right_bgr, sad.config(top))
    row = _row(result, "motorcycle", "sad", "none")
    assert row["bad2_pct"] == pytest.approx(bad(d.disparity_px, moto.gt_disparity_px, d.valid, 2.0), rel=1e-9)
    assert row["bad1_valid_pct"] == pytest.approx(
        bad(d.disparity_px, moto.gt_disparity_px, d.valid, 1.0, holes="skip"), rel=1e-9)


def test_resume_recomputes_nothing_then_only_what_is_missing(quick):
    config, out, _ = quick
    cells = sorted((out / "cells").glob("*.json"))
    stamps = {p: p.stat().st_mtime_ns for p in cells}
    again = run_ablation(config, out, progress=False)
    assert (again.computed, again.reused) == (0, 48)
    assert {p: p.stat().st_mtime_ns for p in cells} == stamps
    first = again.rows
    victim = cells[0]
    victim.unlink()
    third = run_ablation(config, out, progress=False)
    assert (third.computed, third.reused) == (1, 47) and victim.is_file()
    # the recomputed cell gives the same figures (timing aside)
    for a, b in zip(first, third.rows):
        assert {k: v for k, v in a.items() if k != "ms_per_frame"} == pytest.approx(
            {k: v for k, v in b.items() if k != "ms_per_frame"}, nan_ok=True)


def test_occlusion_from_disparity_agrees_with_the_simulator():
    # measured on seeds 9 000 000-9 000 005 at 128 x 96: agreement >= 0.975, recall >= 0.88, precision >= 0.92
    for seed in range(9_000_000, 9_000_004):
        pair = make_pair(seed, (128, 96), 24)
        estimate = occlusion_from_disparity(pair.disparity_px)
        hit = np.count_nonzero(estimate & pair.occluded)
        assert np.mean(estimate == pair.occluded) >= 0.95
        assert hit / np.count_nonzero(pair.occluded) >= 0.85 and hit / np.count_nonzero(estimate) >= 0.9


def _write_middlebury(folder: Path, pair, png: bool = False) -> None:
    import cv2

    from mirrorstereo.io import write_pfm, write_png16

    folder.mkdir(parents=True)
    cv2.imwrite(str(folder / "im0.png"), pair.left_bgr)
    cv2.imwrite(str(folder / "im1.png"), pair.right_bgr)
    gt = pair.disparity_px.copy()
    gt[:3] = np.inf  # a band without ground truth
    if png:
        write_png16(folder / "disp0GT.png", np.where(np.isfinite(gt), gt, 0), np.isfinite(gt))
    else:
        write_pfm(folder / "disp0GT.pfm", gt)


def test_a_middlebury_folder_runs_from_the_command_line(tmp_path, capsys):
    from mirrorstereo.cli import main

    pairs = [make_pair(9_500_000 + i, (96, 64), 16) for i in range(2)]
    _write_middlebury(tmp_path / "data" / "a", pairs[0])
    _write_middlebury(tmp_path / "data" / "b", pairs[1], png=True)
    b = read_middlebury_pair(tmp_path / "data" / "b")
    np.testing.assert_allclose(b.gt_disparity_px[3:], pairs[1].disparity_px[3:], atol=1 / 512)  # PNG16: 1/256 px
    assert np.isinf(b.gt_disparity_px[:3]).all() and b.occluded.shape == (64, 96)
    config = {"matchers": [{"name": "sgm", "window_size_px": 3}], "post": ["none", "wls"], "datasets": ["mine"],
              "data": {"folders": [{"name": "mine", "path": str(tmp_path / "data"), "max_disparity_px": 16}]}}
    path = tmp_path / "folder.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["ablate", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 0
    assert "2 cells (2 computed, 0 reused)" in capsys.readouterr().out
    rows = read_results_csv(tmp_path / "out" / "results.csv")
    assert [(r["dataset"], r["post"], r["frames"]) for r in rows] == [("mine", "none", 2), ("mine", "wls", 2)]


@pytest.mark.parametrize("change, message", [
    (lambda c: c.update(matcher=[]), "matcher: unknown key"),
    (lambda c: c["data"]["pairs"].update(count="two"), "data.pairs.count: expected an integer"),
    (lambda c: c.update(post=["none", "bilateral"]), "post[1]: expected one of"),
    (lambda c: c.update(datasets=["pairs", "kitti"]), "unknown dataset 'kitti'"),
    (lambda c: c["refine"].update(model_dir="no/such/model"), "model folder not found"),
])
def test_bad_configs_fail_in_one_line_with_exit_2(tmp_path, capsys, change, message):
    from mirrorstereo.cli import main

    config = yaml.safe_load(QUICK.read_text())
    change(config)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(config))
    assert main(["ablate", "--config", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mirrorstereo ablate: error: ") and message in err, err
    assert not (tmp_path / "out" / "results.csv").exists()


def test_rig_scenes_give_depth_and_object_figures(tmp_path):
    # one rig pair through the default rig (make_rig_pair; calibration from rendered boards, cached on disk)
    from mirrorstereo.recon import max_disparity_px
    from mirrorstereo.refine.data import _rig_chain
    from mirrorstereo.segment import view_data_mask
    from mirrorstereo.sim.rig_pairs import make_rig_pair

    config = AblationConfig(matchers=(MatcherEntry("sgm", window_size_px=3),), post=("none", "scanline"),
                            datasets=("rig",))
    config = dataclasses.replace(config, data=dataclasses.replace(config.data, rig=RigData(count=1)))
    result = run_ablation(config, tmp_path, progress=False)
    none, filled = (_row(result, "rig", "sgm", p) for p in ("none", "scanline"))
    assert none["objects_true"] >= 1 and none["objects_found"] >= 1
    # depth over every pixel with a value and a true depth (wall, rims, mismatches and the untrusted
    # periphery too): measured 2.2 % on seed 9 100 000; the centroid distance within 5 % as in
    # tests/recon/test_measure.py
    assert none["depth_absrel_pct"] < 5 and none["distance_err_pct"] < 5
    # the disparity figures are the trusted truth's: the training chain's pair of the same seed, scored directly
    rig, calib, rectifier, pose = _rig_chain("default")
    pair = make_rig_pair(config.data.rig.first_seed, rig, calib, rectifier, pose)
    measured = match(pair.left_bgr, pair.right_bgr, config.matchers[0].config(max_disparity_px(calib, 400.0)))
    data = view_data_mask(pair.left_bgr) & rectifier.valid_masks()[0]
    trusted = np.where(pair.trusted & data, pair.disparity_px, np.nan)
    assert none["bad2_pct"] == pytest.approx(bad(measured.disparity_px, trusted, measured.valid, 2.0), rel=1e-9)
    assert none["density_pct"] == pytest.approx(density(measured.valid, np.isfinite(trusted)), rel=1e-9)
    # ... which leaves out pixels that the full truth has and no matcher finds
    full = np.where(data, pair.disparity_px, np.nan)
    assert bad(measured.disparity_px, full, measured.valid, 2.0) > none["bad2_pct"]
    assert 0 < none["density_pct"] < filled["density_pct"]
    assert none["bad2_occ_pct"] > none["bad2_noc_pct"]
    ideal = {r["model"]: r for r in result.depth_rows if r["disparity"] == "ideal"}
    bins = [k for k in ideal["pinhole"] if k.endswith(" mm") and math.isfinite(ideal["pinhole"][k])]
    assert bins and all(ideal["pinhole"][b] < 1e-3 for b in bins)  # exact by construction
    # the paper's formula is tens of percent off on this rig (README: 37-60 % too near)
    assert all(ideal["mirror"][b] > 10 for b in bins)
    assert (tmp_path / "depth_models.csv").is_file() and "Depth model" in (tmp_path / "results.md").read_text()
    assert to_mapping(load_ablation_config(tmp_path / "config.yaml")) == to_mapping(config)


def test_refine_variants_feed_every_input_the_model_names(tmp_path):
    # a stand-in with five inputs (error and candidates besides left, disparity, valid): torch and onnxruntime
    # feed what the model names, agree, and torch runs on the configured threads (as onnxruntime does)
    import torch

    from mirrorstereo.refine import RefineNet
    from mirrorstereo.refine.export import export_onnx, save_weights

    torch.manual_seed(0)
    net = RefineNet(max_disparity_px=16.0, channels=(4, 8, 8), context_dilations=(1,), error_input=True,
                    candidates=True).eval()
    with torch.no_grad():
        torch.nn.init.normal_(net.head.weight, std=0.05)
    save_weights(net, tmp_path / "refine.pt")
    export_onnx(net, tmp_path / "refine_dynamic.onnx", size=(64, 48), dynamic=True)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(3)
        variants = refine_variants(tmp_path, ["refine_torch", "refine_onnx"], threads=1)
        assert {n: v.input_names for n, v in variants.items()} == {n: net.input_names for n in variants}
        assert len(net.input_names) == 5
        pair = make_pair(9_000_001, (96, 64), 16)
        measured = match(pair.left_bgr, pair.right_bgr, MatcherEntry("sgm", window_size_px=3).config(16))
        filled = fill_scanline_background(measured)
        torch.set_num_threads(3)  # something else changed torch's pool: the next call sets it back
        out = {n: v(pair.left_bgr, pair.right_bgr, filled, measured.valid).disparity_px for n, v in variants.items()}
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    np.testing.assert_allclose(out["refine_torch"], out["refine_onnx"], atol=1e-4)
    assert np.abs(out["refine_onnx"] - filled.disparity_px).max() > 0.1  # the stand-in is not the identity


def test_default_config_is_the_full_grid():
    config = load_ablation_config(CONFIG_ROOT / "ablation" / "default.yaml")
    assert [m.name for m in config.matchers] == ["sad", "ssd", "sgm", "graphcut"]
    assert config.post == ("none", "scanline", "wls", "refine_torch", "refine_onnx", "refine_int8")
    assert config.datasets == ("pairs", "rig", "motorcycle")
    # held-out seeds: far from training (0...) and validation (1 000 000...)
    assert config.data.pairs.first_seed >= 9_000_000 and config.data.rig.first_seed >= 9_000_000
    with pytest.raises(ValueError, match="rig.first_seed"):  # rig pairs in training share those seeds
        RigData(first_seed=1_000_005)
