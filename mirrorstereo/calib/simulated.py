"""Calibrations made by the calibrate stage from boards rendered through a simulated rig, cached on disk.

What the demo, the rig training pairs, the ablation and the benchmarks calibrate with: the same inputs give
the same cached file (``$MIRRORSTEREO_CACHE`` or ``~/.cache/mirrorstereo``), made once in about a minute.
"""

from __future__ import annotations

import dataclasses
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


# How far :func:`as_designed` puts a rig file from the rig itself: the camera as its own calibration (without
# the mirrors) knows it, focal length (fraction) and principal point (px); each mirror as mounted, its centre
# of curvature (mm, per axis) and radius (fraction).
DESIGN_TOLERANCE = {"focal": 0.001, "principal_px": 0.3, "centre_mm": 2.0, "radius": 0.02}


def as_designed(rig: RigSpec, seed: int = 0, scale: float = 1.0) -> RigSpec:
    """The design a built ``rig`` came from: the rig moved by up to ``scale`` times :data:`DESIGN_TOLERANCE`
    (seeded, uniform). A simulated rig fit starts from this, as a real one starts from the rig file, never
    from the rendered rig itself."""
    rng = np.random.default_rng(seed)
    tol = {k: v * scale for k, v in DESIGN_TOLERANCE.items()}
    camera = rig.camera
    focal = 1.0 + rng.uniform(-tol["focal"], tol["focal"], 2)
    pp = np.asarray(camera.principal_point_px) + rng.uniform(-tol["principal_px"], tol["principal_px"], 2)
    pixel_size = np.asarray(camera.pixel_size_mm) / focal
    camera = dataclasses.replace(camera, pixel_size_mm=tuple(float(s) for s in pixel_size),
                                 principal_point_px=tuple(float(c) for c in pp))
    mirrors = []
    for mirror in rig.mirrors:
        radius = mirror.radius_mm * (1.0 + rng.uniform(-tol["radius"], tol["radius"]))
        centre = mirror.centre_mm + rng.uniform(-tol["centre_mm"], tol["centre_mm"], 3)
        vertex = centre + radius * np.asarray(mirror.normal)
        mirrors.append(dataclasses.replace(mirror, vertex_mm=tuple(float(v) for v in vertex), radius_mm=float(radius)))
    return dataclasses.replace(rig, camera=camera, mirrors=tuple(mirrors))


def simulated_calibration(rig: RigSpec, model: str | None = None, boards: int = 20, seed: int = 1,
                          refresh: bool = False, log=print,
                          depth_range_mm: tuple[float, float] | None = None,
                          fit_rig: bool = False) -> SimulatedCalibration:
    """Calibrate ``rig`` from ``boards`` rendered boards, or load the cached result of the same inputs.

    ``depth_range_mm``: (near, far) board distances from the mirrors' edge, mm; None: the rig's working
    range. Which boards calibrate (their count, seed and depths) moves the per-object figures more than
    most measurement changes do: ``mirrorstereo objects-check --boards N --board-depth NEAR FAR`` measures it.
    ``fit_rig``: also fit the physical rig (the ``traced`` depth model), starting from :func:`as_designed`.
    """
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.calib.accuracy import left_camera_pose
    from mirrorstereo.calib.rig_fit import RigFitOptions
    from mirrorstereo.sim.board import BoardSpec, render_boards

    model = model or CALIBRATION_MODEL.get(rig.name, "standard")
    board = BoardSpec()
    inputs = {"rig": to_mapping(rig), "model": model, "boards": boards, "seed": seed, "board": to_mapping(board),
              "version": __version__}
    if depth_range_mm is not None:  # absent from the key by default: earlier caches stay valid
        inputs["depth_range_mm"] = [float(v) for v in depth_range_mm]
    if fit_rig:
        inputs["fit_rig"] = {"design_seed": seed, "tolerance": DESIGN_TOLERANCE, "options": to_mapping(RigFitOptions())}
    key = json.dumps(inputs, sort_keys=True)
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    path = cache_dir() / f"{rig.name}-{model}-{digest}.yaml"
    pose_path = path.with_suffix(".pose.yaml")
    if path.exists() and pose_path.exists() and not refresh:
        pose = load_yaml(pose_path)
        log(f"calibration: cached {path}")
        return SimulatedCalibration(load_calibration(path), (np.asarray(pose["R"]), np.asarray(pose["t"])), path)
    t0 = time.perf_counter()
    log(f"calibration: rendering {boards} boards through rig {rig.name!r} (first run only)")
    frames = render_boards(rig, board, boards, seed=seed, depth_range_mm=depth_range_mm)
    options = CalibrationOptions(board_corners=board.corners, square_mm=board.square_mm, model=model)
    calib, report = calibrate_frames([f.image for f, _ in frames], options, rig_name=rig.name,
                                     fit_rig=as_designed(rig, seed) if fit_rig else None)
    pose = left_camera_pose(calib, [f.image for f, _ in frames], [c for _, c in frames], board.corners,
                            board.square_mm)
    save_yaml(pose_path, {"R": pose[0].tolist(), "t": pose[1].tolist()})
    save_calibration(path, calib)
    fitted = f", rig fit {report.rig_fit_mrad:.3f} mrad" if fit_rig else ""
    log(f"calibration: RMS {report.rms_px[0]:.3f}/{report.rms_px[1]:.3f} px{fitted}, baseline {calib.baseline_mm:.2f} mm "
        f"({time.perf_counter() - t0:.0f} s) -> {path}")
    return SimulatedCalibration(calib, pose, path)
