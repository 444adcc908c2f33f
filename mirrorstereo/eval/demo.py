"""The demo job: render the shipped scene through the shipped rig, calibrate from rendered boards (cached
after the first run), rectify, match, and compare with the simulator's truth.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirrorstereo import __version__
from mirrorstereo.config import to_mapping
from mirrorstereo.io import load_yaml, save_yaml
from mirrorstereo.rig.calibration import RigCalibration, load_calibration, save_calibration
from mirrorstereo.rig.spec import RigSpec

# The distortion model each shipped rig calibrates best with (see `mirrorstereo calib-check`).
CALIBRATION_MODEL = {"default": "standard", "planar": "standard", "wide": "thin_prism"}


def cache_dir() -> Path:
    """Where calibrations made from rendered boards are kept: $MIRRORSTEREO_CACHE or ~/.cache/mirrorstereo."""
    root = os.environ.get("MIRRORSTEREO_CACHE") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "mirrorstereo"
    return Path(root)


@dataclass(frozen=True, eq=False)
class SimulatedCalibration:
    """A calibration made by the calibrate stage from rendered boards, plus what only a simulation knows.

    Attributes:
        calib: the calibration (what a user of a real rig would have).
        pose: (R (3, 3), t (3,)) X_left = R X_world + t, mm, estimated from the boards' true corners; used
            only to carry the simulator's truth into the left camera frame for evaluation.
        path: the cached calibration file.
    """

    calib: RigCalibration
    pose: tuple[np.ndarray, np.ndarray]
    path: Path


def simulated_calibration(rig: RigSpec, model: str | None = None, boards: int = 20, seed: int = 1,
                          refresh: bool = False, log=print) -> SimulatedCalibration:
    """Calibrate ``rig`` from ``boards`` rendered boards, or load the cached result of the same inputs."""
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.calib.accuracy import left_camera_pose
    from mirrorstereo.sim.board import BoardSpec, render_boards

    model = model or CALIBRATION_MODEL.get(rig.name, "standard")
    board = BoardSpec()
    key = json.dumps({"rig": to_mapping(rig), "model": model, "boards": boards, "seed": seed,
                      "board": to_mapping(board), "version": __version__}, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    path = cache_dir() / f"{rig.name}-{model}-{digest}.yaml"
    pose_path = path.with_suffix(".pose.yaml")
    if path.exists() and pose_path.exists() and not refresh:
        pose = load_yaml(pose_path)
        log(f"calibration: cached {path}")
        return SimulatedCalibration(load_calibration(path), (np.asarray(pose["R"]), np.asarray(pose["t"])), path)
    t0 = time.perf_counter()
    log(f"calibration: rendering {boards} boards through rig {rig.name!r} (first run only)")
    frames = render_boards(rig, board, boards, seed=seed)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=model)
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=rig.name)
    pose = left_camera_pose(calib, [f.image for f, _ in frames], [c for _, c in frames], board.corners,
                            board.square_mm)
    save_yaml(pose_path, {"R": pose[0].tolist(), "t": pose[1].tolist()})
    save_calibration(path, calib)
    log(f"calibration: RMS {report.rms_px[0]:.3f}/{report.rms_px[1]:.3f} px, baseline {calib.baseline_mm:.2f} mm "
        f"({time.perf_counter() - t0:.0f} s) -> {path}")
    return SimulatedCalibration(calib, pose, path)


def run_demo(rig: RigSpec, scene_path: Path, out: Path | None = None, matcher: str = "sgm", log=print) -> dict:
    """Render the scene, calibrate (cached), rectify, match and compare with the truth; returns figures."""
    from mirrorstereo.eval.metrics import bad, density, epe
    from mirrorstereo.eval.truth import rectified_truth
    from mirrorstereo.match import MatcherConfig, match
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    sim_calib = simulated_calibration(rig, log=log)
    calib = sim_calib.calib
    scene = load_scene(scene_path)
    t0 = time.perf_counter()
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0, seed=7))
    log(f"render: scene {scene.name!r} through rig {rig.name!r} ({time.perf_counter() - t0:.2f} s)")
    maps = rectification_maps(calib)
    t0 = time.perf_counter()
    left, right = RemapRectifier(*maps, frame_size=calib.frame_size)(frame.image)
    log(f"rectify: {calib.rectified_size[0]}x{calib.rectified_size[1]} per view ({1e3 * (time.perf_counter() - t0):.1f} ms)")
    truth = rectified_truth(frame.points_mm, frame.object_id, calib, maps[0], sim_calib.pose)
    max_disparity = int(np.ceil(np.nanmax(truth.disparity_px) / 16.0 + 0.25) * 16)
    t0 = time.perf_counter()
    disparity = match(left, right, MatcherConfig(name=matcher, max_disparity_px=max_disparity))
    log(f"match: {matcher}, 0..{max_disparity} px ({1e3 * (time.perf_counter() - t0):.0f} ms)")
    has_truth = np.isfinite(truth.disparity_px)
    figures = {
        "epe_px": epe(disparity.disparity_px, truth.disparity_px, disparity.valid),
        "bad2_valid_pct": bad(disparity.disparity_px, truth.disparity_px, disparity.valid, 2.0, holes="skip"),
        "density_pct": density(disparity.valid, has_truth),
    }
    log(f"disparity vs truth: EPE {figures['epe_px']:.2f} px, bad-2 {figures['bad2_valid_pct']:.1f} % "
        f"(valid pixels), density {figures['density_pct']:.1f} %")
    if out is not None:
        from mirrorstereo.io import write_image, write_pfm

        write_image(out / "frame.png", frame.image)
        write_image(out / "rectified.png", np.hstack([left, right]))
        write_pfm(out / "disparity.pfm", np.where(disparity.valid, disparity.disparity_px, np.inf).astype(np.float32))
        log(f"wrote {out}")
    return figures
