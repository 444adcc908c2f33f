"""The mirrorstereo command end to end: outputs on success, one line and exit code 2 on bad input."""

import re
from pathlib import Path

import numpy as np
import pytest

from mirrorstereo.cli import main
from mirrorstereo.io import read_image, write_image
from mirrorstereo.rig.calibration import load_calibration, save_calibration
from tests.conftest import calibrated


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_render_writes_frame_and_truth(tmp_path, capsys):
    code, out, _ = run(capsys, "render", "--rig", "planar", "--supersample", "1", "--out", tmp_path)
    assert code == 0
    assert read_image(tmp_path / "frame.png").shape == (480, 640, 3)
    truth = np.load(tmp_path / "truth.npz")
    assert truth["points_mm"].shape == (480, 640, 3) and set(truth.files) == {"points_mm", "object_id", "mirror_id"}


def test_calibrate_then_rectify(tmp_path, capsys):
    _, _, _, train, held = calibrated("default")
    capsys.readouterr()  # drop the fixture's progress bars
    paths = []
    for i, (frame, _) in enumerate(train):
        paths.append(tmp_path / f"board_{i:02d}.png")
        write_image(paths[-1], frame.image)
    out_file = tmp_path / "calib" / "rig-calib.yaml"
    code, out, err = run(capsys, "calibrate", *paths, "--board", "9x6", "--square-mm", "16", "--out", out_file)
    assert code == 0, err
    assert "stereo-left view: mirror 1" in out
    calib = load_calibration(out_file)
    assert calib.left.mirror == 1 and 75 < calib.baseline_mm < 90

    write_image(tmp_path / "frame.png", held[0][0].image)
    code, out, err = run(capsys, "rectify", tmp_path / "frame.png", "--calib", out_file, "--out", tmp_path / "rect")
    assert code == 0, err
    left = read_image(tmp_path / "rect" / "left.png")
    w, h = calib.rectified_size
    assert left.shape == (h, w, 3)
    assert read_image(tmp_path / "rect" / "side_by_side.png").shape[1] >= 2 * w


def test_calibrate_with_a_rig_fit_then_reconstruct_traces(tmp_path, capsys):
    from mirrorstereo.calib.simulated import as_designed
    from mirrorstereo.config import resolve_config
    from mirrorstereo.rig.spec import save_rig
    from mirrorstereo.sim.render import render
    from mirrorstereo.sim.scene import load_scene

    rig, _, _, train, _ = calibrated("default")
    capsys.readouterr()
    paths = []
    for i, (frame, _) in enumerate(train):
        paths.append(tmp_path / f"board_{i:02d}.png")
        write_image(paths[-1], frame.image)
    save_rig(tmp_path / "design.yaml", as_designed(rig, seed=2))  # the rig file as designed, not as rendered
    out_file = tmp_path / "rig-calib.yaml"
    code, out, err = run(capsys, "calibrate", *paths, "--board", "9x6", "--square-mm", "16", "--fit-rig",
                         tmp_path / "design.yaml", "--out", out_file)
    assert code == 0, err
    assert "rig fit from 'default': RMS ray angle" in out
    calib = load_calibration(out_file)
    assert calib.traced is not None and calib.traced.rms_mrad < 0.3
    # reconstruct takes the traced model by default when the calibration has a rig fit
    write_image(tmp_path / "frame.png", render(rig, load_scene(resolve_config("default", "scene"))).image)
    code, out, err = run(capsys, "reconstruct", tmp_path / "frame.png", "--calib", out_file, "--out", tmp_path / "out")
    assert code == 0, err
    import json
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["depth_model"] == "traced" and len(report["objects"]) == 3


def test_traced_without_a_rig_fit_is_one_line(tmp_path, capsys):
    from mirrorstereo.config import resolve_config
    from mirrorstereo.sim.render import render
    from mirrorstereo.sim.scene import load_scene

    rig, calib, _, _, _ = calibrated("default")
    capsys.readouterr()
    save_calibration(tmp_path / "rig-calib.yaml", calib)
    write_image(tmp_path / "frame.png", render(rig, load_scene(resolve_config("default", "scene"))).image)
    code, _, err = run(capsys, "reconstruct", tmp_path / "frame.png", "--calib", tmp_path / "rig-calib.yaml",
                       "--depth-model", "traced", "--out", tmp_path / "out")
    assert code == 2 and "--fit-rig" in _one_error_line(err)
    assert not (tmp_path / "out").exists()
    # stream refuses it before reading a frame, with the same line
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "f0.png").write_bytes((tmp_path / "frame.png").read_bytes())
    code, out, err = run(capsys, "stream", tmp_path / "frames", "--calib", tmp_path / "rig-calib.yaml",
                         "--depth-model", "traced", "--out", tmp_path / "streamed")
    assert code == 2 and "--fit-rig" in _one_error_line(err) and "stream:" not in out
    assert not (tmp_path / "streamed").exists()


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


BAD_NUMBERS = [  # (argv before --out, the argument the one error line names)
    (("render", "--supersample", "0"), "--supersample"), (("render", "--supersample", "9"), "--supersample"),
    (("render", "--noise", "nan"), "--noise"), (("render", "--noise", "-1"), "--noise"),
    (("render-boards", "--count", "0"), "--count"), (("render-boards", "--square-mm", "inf"), "--square-mm"),
    (("calibrate", "frame.png", "--board", "9x6", "--square-mm", "nan"), "--square-mm"),
    (("calibrate", "frame.png", "--board", "9x6", "--square-mm", "16", "--split-px", "nan"), "--split-px"),
    (("reconstruct", "frame.png", "--near-mm", "-5"), "--near-mm"), (("reconstruct", "frame.png", "--near-mm", "nan"),
                                                                     "--near-mm"),
    (("stream", "frames", "--limit", "0"), "--limit"),
    (("calib-check", "--train", "0"), "--train"), (("calib-check", "--held-out", "-1"), "--held-out"),
    (("objects-check", "--noise", "nan"), "--noise"),
]


@pytest.mark.parametrize("argv, argument", BAD_NUMBERS, ids=[" ".join(a[-2:]) for a, _ in BAD_NUMBERS])
def test_bad_numbers_are_refused_before_any_work(tmp_path, capsys, argv, argument):
    # NaN, inf, zero counts and negative sizes: each once went through to a traceback from the library's own
    # check (render --noise -1, --supersample 0, --square-mm nan), to a frame of NaN noise written with exit
    # code 0 (render --noise nan), or to a misleading error after minutes of rendering (calib-check
    # --held-out 0: "found only 0 of 0 board poses")
    out_argv = () if argv[0] in ("calib-check", "objects-check") else ("--out", tmp_path / "out")
    with pytest.raises(SystemExit) as exit_info:
        run(capsys, *argv, *out_argv)
    out, err = capsys.readouterr()
    assert exit_info.value.code == 2 and not out and "Traceback" not in err
    assert f"argument {argument}: expected " in err.strip().splitlines()[-1]
    assert not (tmp_path / "out").exists()


def test_a_closed_stdout_stops_quietly(tmp_path):
    import subprocess
    import sys

    # a command whose reader goes away (``mirrorstereo ... | head -1``): exit 1, no traceback
    script = ("import sys, mirrorstereo.cli as cli\n"
              "cli.cmd_render = lambda args: [print('line', i, flush=True) for i in range(10 ** 6)]\n"
              f"sys.exit(cli.main(['render', '--out', {str(tmp_path / 'out')!r}]))\n")
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert child.stdout.readline() == b"line 0\n"
    child.stdout.close()
    err = child.stderr.read().decode()
    assert child.wait(timeout=60) == 1 and "Traceback" not in err and "Broken pipe" not in err, err


def test_render_options_refuse_nan():
    from mirrorstereo.sim.render import RenderOptions

    for field in ("noise_sigma", "blur_sigma_px", "vignetting", "gain"):
        with pytest.raises(ValueError, match=f"^{field}: expected"):
            RenderOptions(**{field: float("nan")})
    assert RenderOptions(noise_sigma=0.0, gain=2.0).gain == 2.0


def test_calibrate_errors(tmp_path, capsys):
    capsys.readouterr()
    blank = tmp_path / "blank.png"
    write_image(blank, np.zeros((480, 640, 3), np.uint8))
    truncated = tmp_path / "truncated.png"
    truncated.write_bytes(blank.read_bytes()[:40])
    out_file = tmp_path / "rig-calib.yaml"
    code, _, err = run(capsys, "calibrate", blank, blank, blank, "--board", "9x6", "--square-mm", "16",
                       "--out", out_file)
    line = _one_error_line(err)
    assert code == 2 and "only 0 of 3 frames" in line and str(blank) in line and not out_file.exists()
    code, _, err = run(capsys, "calibrate", truncated, "--board", "9x6", "--square-mm", "16", "--out", out_file)
    assert code == 2 and str(truncated) in _one_error_line(err) and not out_file.exists()
    code, _, err = run(capsys, "calibrate", tmp_path / "missing.png", "--board", "9x6", "--square-mm", "16",
                       "--out", out_file)
    assert code == 2 and "file not found" in _one_error_line(err)
    code, _, err = run(capsys, "calibrate", blank, "--board", "9x6", "--square-mm", "16", "--design-seed", "1",
                       "--out", out_file)
    assert code == 2 and "give --fit-rig RIG too" in _one_error_line(err) and not out_file.exists()


def test_rectify_errors(tmp_path, capsys):
    _, calib, _, _, _ = calibrated("planar")
    capsys.readouterr()  # drop the fixture's progress bars
    good = tmp_path / "rig-calib.yaml"
    save_calibration(good, calib)
    small = tmp_path / "small.png"
    write_image(small, np.zeros((240, 320, 3), np.uint8))
    code, _, err = run(capsys, "rectify", small, "--calib", good, "--out", tmp_path / "out")
    assert code == 2 and "320x240 px but the calibration" in _one_error_line(err)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())

    broken = tmp_path / "broken.yaml"
    broken.write_text(good.read_text().replace("rectified_size:", "rectified_sise:"))
    code, _, err = run(capsys, "rectify", small, "--calib", broken, "--out", tmp_path / "out")
    assert code == 2 and "rectified_sise: unknown key" in _one_error_line(err)

    nan = tmp_path / "nan.yaml"
    text = good.read_text()
    nan.write_text(re.sub(r"dist: \[[-+0-9.e]+", "dist: [.nan", text, count=1))
    code, _, err = run(capsys, "rectify", small, "--calib", nan, "--out", tmp_path / "out")
    assert code == 2 and str(nan) in _one_error_line(err)

    file_as_dir = tmp_path / "afile"
    file_as_dir.write_text("x")
    write_image(tmp_path / "frame.png", np.zeros((480, 640, 3), np.uint8))
    code, _, err = run(capsys, "rectify", tmp_path / "frame.png", "--calib", good, "--out", file_as_dir)
    assert code == 2 and "afile" in _one_error_line(err)


def test_bad_rig_file_is_one_line(tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    rig.write_text((Path(__file__).parents[1] / "configs" / "rig" / "default.yaml").read_text()
                   .replace("radius_mm: 1000.0", "radius_mm: -1.0", 1))
    code, _, err = run(capsys, "render", "--rig", rig, "--out", tmp_path / "out")
    line = _one_error_line(err)
    assert code == 2 and str(rig) in line and "radius_mm" in line and not (tmp_path / "out").exists()


def test_reconstruct_writes_every_output(tmp_path, capsys):
    from mirrorstereo.config import resolve_config
    from mirrorstereo.io.formats import read_pfm, read_ply
    from mirrorstereo.sim.render import render
    from mirrorstereo.sim.scene import load_scene

    rig, calib, _, _, _ = calibrated("default")
    capsys.readouterr()
    save_calibration(tmp_path / "rig-calib.yaml", calib)
    write_image(tmp_path / "frame.png", render(rig, load_scene(resolve_config("default", "scene"))).image)
    out = tmp_path / "out"
    code, stdout, err = run(capsys, "reconstruct", tmp_path / "frame.png", "--calib", tmp_path / "rig-calib.yaml",
                            "--out", out)
    assert code == 0, err
    import json
    report = json.loads((out / "report.json").read_text())
    assert len(report["objects"]) == 3  # the default scene's sphere, box and cylinder
    assert {"match", "rectify"} <= set(report["timings_s"])
    points, colours = read_ply(out / "cloud.ply")
    assert len(points) == report["points"] > 1000 and colours.dtype == np.uint8
    w, h = calib.rectified_size
    assert read_pfm(out / "disparity.pfm").shape == (h, w)
    for name in ("disparity.png", "disparity_preview.png", "depth_preview.png", "cloud_views.png", "object_1.ply"):
        assert (out / name).is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no staging left behind


def test_reconstruct_bad_input(tmp_path, capsys):
    _, calib, _, _, _ = calibrated("planar")
    capsys.readouterr()
    save_calibration(tmp_path / "rig-calib.yaml", calib)
    write_image(tmp_path / "small.png", np.zeros((100, 120, 3), np.uint8))
    code, _, err = run(capsys, "reconstruct", tmp_path / "small.png", "--calib", tmp_path / "rig-calib.yaml",
                       "--out", tmp_path / "out")
    assert code == 2 and "120x100 px but the calibration" in _one_error_line(err)
    assert not (tmp_path / "out").exists()
    write_image(tmp_path / "black.png", np.zeros((480, 640, 3), np.uint8))
    code, stdout, err = run(capsys, "reconstruct", tmp_path / "black.png", "--calib", tmp_path / "rig-calib.yaml",
                            "--out", tmp_path / "out")
    assert code == 0 and "warning:" in stdout  # an all-black frame: an empty cloud and a warning, no crash


def test_reconstruct_search_range_follows_near_mm_and_refuses_an_empty_one(tmp_path, capsys):
    import json

    from mirrorstereo.recon import max_disparity_px
    from mirrorstereo.rig.calibration import load_calibration
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE

    frame = DEFAULT_BUNDLE.parents[2] / "examples" / "default" / "frame.png"
    calib = load_calibration(DEFAULT_BUNDLE / "rig-calib.yaml")
    # with the shipped bundle, --near-mm was once dropped without a word (the bundle's 0..111 px searched)
    code, _, err = run(capsys, "reconstruct", frame, "--near-mm", 500, "--out", tmp_path / "near")
    assert code == 0, err
    searched = json.loads((tmp_path / "near" / "report.json").read_text())["max_disparity_px"]
    assert searched == max_disparity_px(calib, 500.0) < max_disparity_px(calib)
    # and --max-disparity 0 for the bundle's default range
    code, _, err = run(capsys, "reconstruct", frame, "--max-disparity", 0, "--out", tmp_path / "empty")
    assert code == 2 and "disparity range is empty" in _one_error_line(err) and not (tmp_path / "empty").exists()


def test_disparity_command_on_a_generated_pair(tmp_path, capsys):
    from mirrorstereo.eval.metrics import bad
    from mirrorstereo.io.formats import read_pfm
    from tests.match.layered_scene import make_layered_scene

    scene = make_layered_scene(height=64, width=128)
    write_image(tmp_path / "left.png", scene.left_bgr)
    write_image(tmp_path / "right.png", scene.right_bgr)
    code, out, err = run(capsys, "disparity", tmp_path / "left.png", tmp_path / "right.png", "--max-disparity",
                         32, "--out", tmp_path / "d.pfm")
    assert code == 0, err
    d = read_pfm(tmp_path / "d.pfm")
    valid = np.isfinite(d)
    assert bad(np.where(valid, d, 0), scene.gt_px, valid & ~scene.occluded, 2.0, holes="skip") < 5.0
    code, _, err = run(capsys, "disparity", tmp_path / "left.png", tmp_path / "right.png", "--max-disparity",
                       0, "--out", tmp_path / "e.pfm")
    assert code == 2 and "max_disparity" in _one_error_line(err) and not (tmp_path / "e.pfm").exists()
    write_image(tmp_path / "small.png", scene.right_bgr[:-4])
    code, _, err = run(capsys, "disparity", tmp_path / "left.png", tmp_path / "small.png", "--max-disparity",
                       32, "--out", tmp_path / "e.pfm")
    assert code == 2 and "does not match" in _one_error_line(err)


def _replayed_areas_are_the_checks(folder, rows):
    """The saved arrays give the check's own areas again offline, and another surface's."""
    import functools

    from mirrorstereo.check import InputError
    from mirrorstereo.eval.objects import replay_areas
    from mirrorstereo.recon import MeasureConfig, SurfaceConfig, object_surface
    from mirrorstereo.segment import WatershedConfig

    assert [p.name for p in folder.iterdir()] == ["seed2.npz"]
    replayed = replay_areas(folder)
    assert [(r.seed, r.kind) for r in replayed] == [(2, row["kind"]) for row in rows]
    assert [r.error for r in replayed] == pytest.approx([row["budget"]["measured"]["area"] for row in rows], abs=1e-9)
    # another surface (no flat-faced objects taken on their planes, no cylinders fitted): the secant off changes
    # every area; the measured points themselves, as with no surface
    quadric = MeasureConfig(faces=None, cylinders=None)
    flat = replay_areas(folder, functools.partial(object_surface, config=SurfaceConfig(secant_px=0)), quadric)
    assert all(abs(a.error - b.error) > 1e-4 for a, b in zip(flat, replay_areas(folder, measure=quadric)))
    raw = replay_areas(folder, lambda depth, labels, focal: depth, quadric)
    assert [r.error for r in raw] == [r.error for r in replay_areas(folder, measure=MeasureConfig(surface=None))]
    # segmented again with the check's own settings (its matcher's: the defaults), the same labels and areas;
    # without GrabCut, other labels
    assert [r.error for r in replay_areas(folder, segmentation=WatershedConfig())] == [r.error for r in replayed]
    flooded = replay_areas(folder, segmentation=WatershedConfig(grabcut_iterations=0))
    assert any(abs(a.error - b.error) > 1e-4 for a, b in zip(flooded, replayed))
    with pytest.raises(InputError, match="cut at 80 degrees, not 70"):
        replay_areas(folder, measure=MeasureConfig(max_slope_deg=70.0))
    with pytest.raises(InputError, match="no seed<N>.npz arrays"):
        replay_areas(folder / "none")
    saved = dict(np.load(folder / "seed2.npz"))
    np.savez(folder / "seed3.npz", **{k: v for k, v in saved.items() if not k.startswith("segmented_")})
    assert len(replay_areas(folder)) == 2 * len(replayed)  # arrays saved before the segmented disparity
    with pytest.raises(InputError, match=r"seed3.npz: not saved by objects-check --arrays \(no segmented_dis"):
        replay_areas(folder, segmentation=WatershedConfig())
    np.savez(folder / "seed3.npz", labels=np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"seed3.npz: not saved by objects-check --arrays \(no object_depth_mm,"):
        replay_areas(folder)
    (folder / "seed3.npz").write_bytes(b"not an archive")
    with pytest.raises(InputError, match="seed3.npz: not a readable .npz file"):
        replay_areas(folder)
    (folder / "seed3.npz").write_bytes((folder / "seed2.npz").read_bytes()[:5000])  # cut short
    with pytest.raises(InputError, match="seed3.npz: not a readable .npz file"):
        replay_areas(folder)


def test_objects_check_prints_the_budget_and_writes_every_object(tmp_path, capsys, monkeypatch):
    import json

    from mirrorstereo.calib.simulated import SimulatedCalibration
    from tests.conftest import calibrated_chain

    _, calib, pose, _, _ = calibrated_chain("default")  # the session's calibration, not a second one
    monkeypatch.setattr("mirrorstereo.calib.simulated.simulated_calibration",
                        lambda rig, **_: SimulatedCalibration(calib, pose, tmp_path / "unused.yaml"))
    code, out, err = run(capsys, "objects-check", "--seeds", "2,1165", "--no-progress", "--json", tmp_path / "o.json",
                         "--pictures", tmp_path / "pictures", "--arrays", tmp_path / "arrays")
    assert code == 0, err
    # seed 1165's objects do not fit the views: a warning, and the other seed still measured
    assert "seed 1165: placed only 2 of 3 objects" in err and "seed skipped" in err and "Traceback" not in err
    assert "3 objects in 1 scenes (1 seeds skipped: 1165)" in out and out.count("| all_true |") == 3
    assert "by the true surface's slope" in out and all(f"| {band} |" in out for band in ("0-40", "70-90", "cut"))
    assert "if the blocks of one band were exact" in out  # and its table: one row per band, 3 objects each
    assert all(out.count(f"| {band} | exact ") == 1 for band in ("0-40", "70-90", "cut")) and "/3, alone " in out
    rows = json.loads((tmp_path / "o.json").read_text())
    assert sorted(r["kind"] for r in rows) == ["box", "cylinder", "sphere"]
    # the hits by how ill-posed each true area is: every object in one band, its jump in the JSON
    table = out.split("| true area's largest jump per degree of its cut |")[1].split("segmentation:")[0]
    counts = [row.split("|")[2].strip() for row in table.strip().splitlines()[2:]]
    assert sum(int(c.split("/")[1]) for c in counts) == 3, table
    assert all(0 <= r["area_truth_jump"] < 10 for r in rows)
    mean_iou = float(out.split("segmentation: mean IoU ")[1].split()[0])
    assert mean_iou == pytest.approx(np.mean([r["iou"] for r in rows]), abs=5e-4) and mean_iou > 0.85
    for r in rows:  # the truth on the rig's rays, the true depth on the pinhole's (see tests/recon/test_measure.py)
        assert abs(r["budget"]["all_true"]["volume"]) < 1e-4 and abs(r["budget"]["all_true"]["distance"]) < 1e-3
        assert abs(r["budget"]["all_true"]["area"]) < 0.02
        assert abs(r["budget"]["measured"]["distance"]) < 0.05
    # a picture for exactly the objects whose area or volume is more than 5 % off
    off = {f"seed2-{r['kind']}.png" for r in rows
           if max(abs(r["budget"]["measured"][q]) for q in ("area", "volume")) > 0.05}
    assert off and {p.name for p in (tmp_path / "pictures").iterdir()} == off
    picture = read_image(tmp_path / "pictures" / sorted(off)[0])
    assert picture.ndim == 3 and picture.shape[1] > picture.shape[0] / 2
    _replayed_areas_are_the_checks(tmp_path / "arrays", rows)
    # the main job's matcher: the shipped bundle's settings and range; a half-resolution bundle is refused
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    code, out, err = run(capsys, "objects-check", "--seeds", "1", "--no-progress", "--bundle", DEFAULT_BUNDLE)
    assert code == 0, err
    assert f"matcher sgm of bundle {DEFAULT_BUNDLE} (0..{Bundle.load(DEFAULT_BUNDLE).max_disparity_px} px)" in out
    assert "3 objects in 1 scenes" in out
    code, out, err = run(capsys, "objects-check", "--seeds", "1", "--no-progress", "--bundle",
                         DEFAULT_BUNDLE.parent / "fast")
    assert code == 2 and "180x264 px, this rig's calibration gives 360x528 px" in _one_error_line(err)
    code, out, err = run(capsys, "objects-check", "--seeds", "1165", "--no-progress")
    assert code == 2 and "no scene could be made (seeds 1165" in _one_error_line(err.split("seed skipped")[-1])
    with pytest.raises(SystemExit) as exit_info:  # argparse's own usage error
        run(capsys, "objects-check", "--seeds", "3-1")
    assert exit_info.value.code == 2 and "no seeds in '3-1'" in capsys.readouterr().err


def test_objects_check_puts_the_depth_models_side_by_side(tmp_path, capsys, monkeypatch):
    import json

    from mirrorstereo.calib.simulated import SimulatedCalibration
    from tests.conftest import calibrated_chain

    _, calib, pose, _, _ = calibrated_chain("default")
    asked = []

    def calibration(rig, **kwargs):
        asked.append(kwargs["fit_rig"])
        return SimulatedCalibration(calib, pose, tmp_path / "unused.yaml")

    monkeypatch.setattr("mirrorstereo.calib.simulated.simulated_calibration", calibration)
    code, out, err = run(capsys, "objects-check", "--seeds", "1", "--no-progress", "--depth-model", "pinhole",
                         "mirror", "pinhole", "--json", tmp_path / "o.json")
    assert code == 0, err
    assert asked == [False]  # no rig fit without the traced model
    assert "depth models pinhole, mirror," in out and "the error budget (pinhole)" in out
    table = out.split("the depth models side by side")[1].split("the error budget")[0]
    cells = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
             for line in table.splitlines() if line.startswith("| ") and "---" not in line}
    assert set(cells) == {"depth model", "pinhole", "mirror"}, table
    # the paper's formula puts every object far too near (tests/recon/test_measure.py), the pinhole model not
    rows = json.loads((tmp_path / "o.json").read_text())
    assert all(r["errors"]["mirror"]["distance"] < -0.25 and abs(r["errors"]["pinhole"]["distance"]) < 0.05
               for r in rows)
    assert cells["pinhole"][1].split(", ")[1] == "3/3" and cells["mirror"][1].split(", ")[1] == "0/3", table
    assert cells["mirror"][0].endswith(" 0/3"), table  # object depth within 1 %
    # the budget is the first model's: its measured row is that model's error
    assert all(r["budget"]["measured"] == r["errors"]["pinhole"] for r in rows)


def test_objects_check_renders_with_the_noise_asked_for(tmp_path, capsys, monkeypatch):
    from mirrorstereo.calib.simulated import SimulatedCalibration
    from mirrorstereo.eval import objects
    from tests.conftest import calibrated_chain

    _, calib, pose, _, _ = calibrated_chain("default")
    monkeypatch.setattr("mirrorstereo.calib.simulated.simulated_calibration",
                        lambda rig, **_: SimulatedCalibration(calib, pose, tmp_path / "unused.yaml"))
    seen = []

    class Stop(Exception):
        pass

    def spy_render(rig, scene, options):
        seen.append(options.noise_sigma)
        raise Stop

    monkeypatch.setattr(objects, "render", spy_render)
    for argv, noise in (((), 1.0), (("--noise", "0"), 0.0), (("--noise", "2.5"), 2.5)):
        with pytest.raises(Stop):
            run(capsys, "objects-check", "--seeds", "1", "--no-progress", *argv)
        assert seen[-1] == noise


def test_board_depth_ranges_are_checked_before_any_rendering(capsys):
    for argv in (("objects-check", "--seeds", "0", "--board-depth", "900", "300"),
                 ("calib-check", "--rig", "default", "--model", "standard", "--held-out-depth", "0", "800")):
        code, out, err = run(capsys, *argv)
        assert code == 2 and "expected 0 < NEAR < FAR mm" in _one_error_line(err) and not out


def test_calib_check_with_a_rig_fit_prints_both_depth_models(capsys):
    code, out, err = run(capsys, "calib-check", "--rig", "default", "planar", "--model", "standard", "--train", 8,
                         "--held-out", 3, "--fit-rig")
    assert code == 0, err
    rows = [line for line in out.splitlines() if "by depth:" in line or "traced (rig fit" in line]
    # the convex rig gets both models' lines; the planar one (a central view: nothing to fit) its figures only
    assert len(rows) == 2 and "traced (rig fit" in rows[1] and out.splitlines()[-1].startswith("planar"), out
    bands = re.findall(r"([+-]\d+\.\d+) % \(", rows[1])
    assert len(bands) == 3 and all(abs(float(b)) < 1.0 for b in bands), rows[1]
