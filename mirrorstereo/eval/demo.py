"""The demo job: render the shipped scene through the shipped rig, calibrate from rendered boards (cached
after the first run), rectify, match, and compare with the simulator's truth.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from mirrorstereo.calib.simulated import simulated_calibration
from mirrorstereo.rig.spec import RigSpec

def run_demo(rig: RigSpec, scene_path: Path, out: Path | None = None, matcher: str = "sgm",
             depth_model: str = "traced", log=print, bundle=None) -> dict:
    """Render the scene, calibrate (cached), reconstruct, and put the measurements beside the truth.

    ``depth_model`` ``traced`` (the default) also fits the physical rig to the calibration boards, from a
    design off the rendered rig by the tolerances (:func:`~mirrorstereo.calib.simulated.as_designed`).

    ``bundle`` (a :class:`~mirrorstereo.runtime.bundle.Bundle`) supplies the learned refinement and its hole
    filling; None gives the classical result. The figures say which (``refined``).
    """
    from mirrorstereo.eval.metrics import bad, density, epe
    from mirrorstereo.eval.truth import rectified_truth
    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    sim_calib = simulated_calibration(rig, log=log, fit_rig=depth_model == "traced")
    calib = sim_calib.calib
    scene = load_scene(scene_path)
    t0 = time.perf_counter()
    frame = render(rig, scene, RenderOptions(supersample=2, noise_sigma=1.0, seed=7))
    log(f"render: scene {scene.name!r} through rig {rig.name!r} ({time.perf_counter() - t0:.2f} s)")
    maps = rectification_maps(calib)
    rectifier = RemapRectifier(*maps, frame_size=calib.frame_size)
    config = MatcherConfig(name=matcher, max_disparity_px=max_disparity_px(calib))
    if bundle is not None and bundle.matcher.name == matcher:  # the input the model was trained on
        config = dataclasses.replace(bundle.matcher, max_disparity_px=config.max_disparity_px)
    refiner = None if bundle is None else bundle.refiner("auto", tuple(calib.rectified_size))
    log(f"refinement: {'applied (' + refiner.name + ')' if refiner is not None else 'not applied (classical result)'}")
    result = reconstruct_frame(frame.image, calib, config, rectifier, rig=rig, depth_model=depth_model,
                               refine=refiner, fill=bundle.fill if bundle is not None else "scanline")
    for stage, seconds in result.timings_s.items():
        log(f"{stage}: {1e3 * seconds:.1f} ms")
    truth = rectified_truth(frame.points_mm, frame.object_id, calib, maps[0], sim_calib.pose)
    d = result.disparity
    figures = {
        "refined": result.refined,
        "epe_px": epe(d.disparity_px, truth.disparity_px, d.valid),
        "bad2_valid_pct": bad(d.disparity_px, truth.disparity_px, d.valid, 2.0, holes="skip"),
        "density_pct": density(d.valid, np.isfinite(truth.disparity_px)),
    }
    log(f"disparity vs truth{' (refined)' if result.refined else ''}: EPE {figures['epe_px']:.2f} px, bad-2 "
        f"{figures['bad2_valid_pct']:.1f} % (valid pixels), density {figures['density_pct']:.1f} %")
    from mirrorstereo.eval.objects import true_objects as traced_objects

    # measured against the scene traced along the rig's ray of each rectified pixel (the objects' points lie on
    # their own rays, as the estimate's do; resampled truth moves a triangulated area by up to 14 %)
    *_, true_objects = traced_objects(rig, scene, calib, sim_calib.pose, result.labels >= 0, left_maps=maps[0])
    rows = []
    log(f"{'object':>6} {'distance mm':>26} {'area mm2':>28} {'volume mm3':>32}   (measured / truth, error)")
    for obj in result.objects:
        # the segment's label k is matched to the true object it overlaps most
        ids, counts = np.unique(truth.object_id[result.labels == obj.label], return_counts=True)
        keep = ids > 0
        true = true_objects.get(int(ids[keep][np.argmax(counts[keep])])) if keep.any() else None
        rows.append((obj, true))
        if true is None:
            log(f"{obj.label:>6} {f'{obj.distance_mm:.1f} / -':>26} {f'{obj.area_mm2:.0f} / -':>28} "
                f"{f'{obj.volume_mm3:.0f} / -':>32}")
            continue
        def cell(measured: float, truth: float, digits: int) -> str:
            return f"{measured:.{digits}f} / {truth:.{digits}f} ({100 * (measured / truth - 1):+.1f} %)"

        log(f"{obj.label:>6} {cell(obj.distance_mm, true.distance_mm, 1):>26} {cell(obj.area_mm2, true.area_mm2, 0):>28} "
            f"{cell(obj.volume_mm3, true.volume_mm3, 0):>32}")
    figures["objects"] = [{"label": o.label, "distance_mm": o.distance_mm, "area_mm2": o.area_mm2,
                           "volume_mm3": o.volume_mm3,
                           "true": None if t is None else {"distance_mm": t.distance_mm, "area_mm2": t.area_mm2,
                                                           "volume_mm3": t.volume_mm3}} for o, t in rows]
    if out is not None:
        from mirrorstereo.io import write_image
        from mirrorstereo.recon.report import write_reconstruction

        write_image(out / "frame.png", frame.image)
        written = write_reconstruction(result, out, calib.disparity_offset_px, {"truth": figures})
        log(f"wrote {len(written) + 1} files to {out}")
    return figures
