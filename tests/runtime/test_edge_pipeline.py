"""The edge pipeline over a bundle: torch-free, dense refined disparity, flags reported, streaming."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from mirrorstereo.cli import main
from tests.runtime.bundle_fixture import built_bundle, rendered_frame


@pytest.fixture(scope="module")
def bundle_dir():
    return built_bundle()[0]


@pytest.fixture(scope="module")
def frame_path(tmp_path_factory):
    from mirrorstereo.io import write_image

    path = tmp_path_factory.mktemp("frame") / "frame.png"
    write_image(path, rendered_frame())
    return path


def test_edge_pipeline_runs_with_torch_blocked(bundle_dir, frame_path):
    code = textwrap.dedent(f"""
        import sys
        sys.modules["torch"] = None  # any 'import torch' now raises ImportError
        import numpy as np
        from mirrorstereo.io import read_image
        from mirrorstereo.runtime.bundle import Bundle
        from mirrorstereo.runtime.pipeline import EdgePipeline
        bundle = Bundle.load({str(bundle_dir)!r})
        frame = read_image({str(frame_path)!r})
        refined = EdgePipeline(bundle)(frame)
        classical = EdgePipeline(bundle, refine=False)(frame)
        assert refined.refined and not classical.refined
        assert {{"fill", "refine"}} <= set(refined.timings_s) and "refine" not in classical.timings_s
        measured = refined.measured.valid.mean()
        # dense: the refined map covers the view's data, far more than the matcher measured
        assert refined.disparity.valid.mean() > measured + 0.1, (refined.disparity.valid.mean(), measured)
        assert len(refined.cloud) > len(classical.cloud) > 1000
        assert "torch" not in [m for m in sys.modules if sys.modules[m] is not None]
        print("ok")
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr


def test_reconstruct_reports_whether_it_refined(bundle_dir, frame_path, tmp_path, capsys):
    for flags, refined in (([], True), (["--no-refine"], False)):
        out = tmp_path / ("refined" if refined else "classical")
        assert main(["reconstruct", str(frame_path), "--bundle", str(bundle_dir), "--out", str(out)] + flags) == 0
        printed = capsys.readouterr().out
        assert f"refined: {'yes' if refined else 'no'}" in printed
        report = json.loads((out / "report.json").read_text())
        assert report["refined"] is refined and report["bundle"] == str(bundle_dir)
        assert (report["refine_model"] is not None) is refined


def test_missing_default_bundle_falls_back_with_a_warning(frame_path, tmp_path, capsys, monkeypatch):
    import mirrorstereo.runtime.bundle as layout

    monkeypatch.setattr(layout, "DEFAULT_BUNDLE", tmp_path / "no-such-bundle")
    calib = built_bundle()[0] / "rig-calib.yaml"
    assert main(["reconstruct", str(frame_path), "--calib", str(calib), "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr().out
    assert f"warning: no bundle at {tmp_path / 'no-such-bundle'}" in printed and "refined: no" in printed
    assert json.loads((tmp_path / "o" / "report.json").read_text())["refined"] is False


def test_stream_over_a_folder_of_three_frames(bundle_dir, tmp_path, capsys):
    from mirrorstereo.io import write_image

    frames = tmp_path / "frames"
    rng = np.random.default_rng(0)
    base = rendered_frame().astype(np.int16)
    for i in range(3):  # three frames of the one rendering, each with its own sensor noise
        write_image(frames / f"f{i}.png", np.clip(base + rng.integers(-2, 3, base.shape), 0, 255).astype(np.uint8))
    out = tmp_path / "out"
    assert main(["stream", str(frames), "--bundle", str(bundle_dir), "--every", "2", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "2 frames:" in printed and "3 frames: median" in printed and "refined: yes" in printed
    summary = json.loads((out / "stream.json").read_text())
    assert summary["frames"] == 3 and summary["refined"] is True
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["f0", "f1", "f2"]
    assert main(["stream", str(frames), "--bundle", str(bundle_dir), "--no-refine", "--limit", "1"]) == 0
    assert "1 frames: median" in capsys.readouterr().out


def test_stream_measures_with_the_depth_model_reconstruct_does(frame_path, tmp_path, capsys):
    """With a rig-fit calibration both commands take the traced depth by default, so one frame's objects come
    out the same from either; --depth-model pinhole still gives the pinhole's."""
    from mirrorstereo.rig.calibration import save_calibration
    from tests.conftest import calibrated

    calib_path = tmp_path / "rig-calib.yaml"
    save_calibration(calib_path, calibrated("default", fit_rig=True)[1])
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "frame.png").write_bytes(frame_path.read_bytes())
    common = ["--calib", str(calib_path), "--no-refine"]
    assert main(["reconstruct", str(frame_path), *common, "--out", str(tmp_path / "one")]) == 0
    assert "depth model traced" in capsys.readouterr().out
    for model, out in ((None, "stream"), ("pinhole", "pinhole")):
        flags = [] if model is None else ["--depth-model", model]
        assert main(["stream", str(frames), *common, *flags, "--out", str(tmp_path / out)]) == 0
        assert f"depth model {model or 'traced'}" in capsys.readouterr().out
        assert json.loads((tmp_path / out / "stream.json").read_text())["depth_model"] == (model or "traced")

    def distances(folder):
        report = json.loads((folder / "report.json").read_text())
        return [o["distance_mm"] for o in report["objects"]]

    one = distances(tmp_path / "one")
    assert len(one) == 3
    assert distances(tmp_path / "stream" / "frame") == pytest.approx(one, rel=1e-6)
    pinhole = distances(tmp_path / "pinhole" / "frame")
    assert len(pinhole) == 3 and max(abs(p / t - 1) for p, t in zip(pinhole, one)) > 1e-3
