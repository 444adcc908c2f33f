"""Write a :class:`~mirrorstereo.recon.pipeline.Reconstruction` to a folder, all or nothing.

Every file is first written into a hidden staging folder beside the outputs and moved into place only when
all of them are complete, so an interrupted or failed run leaves the folder as it was.

Outputs: ``cloud.ply`` (binary, coloured), ``object_<k>.ply`` per object, ``disparity.pfm`` (Middlebury
convention, inf where no value) and ``disparity.png`` (16-bit, x256, 0 = none) of the disparity the depth
came from (the refined one where ``report.json``'s ``refined`` is true, else the matcher's),
``disparity_preview.png``, ``depth_preview.png``, ``cloud_views.png`` (the cloud from three viewpoints)
and ``report.json`` (measurements, timings, settings).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from mirrorstereo.check import InputError
from mirrorstereo.io import write_image, write_pfm, write_ply, write_png16
from mirrorstereo.io.preview import cloud_three_views, colour_map
from mirrorstereo.recon.pipeline import Reconstruction


def report_dict(result: Reconstruction, extra: dict | None = None) -> dict:
    """The JSON-ready summary: per-object measurements (mm, mm^2, mm^3), timings (s), warnings."""
    objects = [{
        "label": int(o.label), "pixels": int(o.pixel_count), "points": int(o.point_count),
        "centroid_mm": [round(float(v), 3) for v in o.centroid_mm], "distance_mm": round(float(o.distance_mm), 3),
        "area_mm2": round(float(o.area_mm2), 2),
        "volume_mm3": None if not np.isfinite(o.volume_mm3) else round(float(o.volume_mm3), 1),
        "box_size_mm": [round(float(v), 3) for v in o.box_size_mm],
    } for o in result.objects]
    valid = result.disparity.valid
    return {
        "depth_model": result.depth_model,
        "volume_method": "closed against the fitted background surface behind each object",
        "rectified_size": [int(result.left_bgr.shape[1]), int(result.left_bgr.shape[0])],
        "refined": bool(result.refined),
        "disparity_density_pct": round(100.0 * float(valid.mean()), 2),
        "measured_density_pct": round(100.0 * float((result.measured or result.disparity).valid.mean()), 2),
        "points": len(result.cloud),
        "objects": objects,
        "timings_s": {k: round(float(v), 4) for k, v in result.timings_s.items()},
        "warnings": list(result.warnings),
        **(extra or {}),
    }


def write_reconstruction(result: Reconstruction, out_dir: str | os.PathLike, disparity_offset_px: float = 0.0,
                         extra: dict | None = None) -> list[Path]:
    """Write every output of one reconstruction into ``out_dir``; returns the written paths."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: cannot write the outputs there, it is a file")
    out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    try:
        d = result.disparity
        disparity = np.where(d.valid, d.disparity_px, np.inf).astype(np.float32)
        write_pfm(staging / "disparity.pfm", disparity)
        write_png16(staging / "disparity.png", np.where(d.valid, d.disparity_px, 0.0), d.valid)
        write_image(staging / "disparity_preview.png", colour_map(d.disparity_px, d.valid))
        depth_valid = np.isfinite(result.depth_mm)
        write_image(staging / "depth_preview.png", colour_map(result.depth_mm, depth_valid, invert=True))
        cloud = result.cloud
        write_ply(staging / "cloud.ply", cloud.points_mm, cloud.colors_bgr)
        for obj in result.objects:
            sel = cloud.label == obj.label if cloud.label is not None else np.zeros(len(cloud), bool)
            write_ply(staging / f"object_{obj.label}.ply", cloud.points_mm[sel], cloud.colors_bgr[sel])
        write_image(staging / "cloud_views.png", cloud_three_views(cloud.points_mm, cloud.colors_bgr))
        report = report_dict(result, {"disparity_offset_px": disparity_offset_px, **(extra or {})})
        (staging / "report.json").write_text(json.dumps(report, indent=2))
        written = []
        for path in sorted(staging.iterdir()):
            target = out / path.name
            os.replace(path, target)
            written.append(target)
        return written
    finally:
        shutil.rmtree(staging, ignore_errors=True)
