"""Speed benchmarks: medians and spread over repeated runs, printed as a table and returned as a dict.

Speed targets are checked here, never in timed unit tests.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def time_call(fn: Callable[[], object], repeats: int, warmup: int = 1) -> dict[str, float]:
    """Median, 10th and 90th percentile wall time of ``fn()`` over ``repeats`` runs, seconds."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    t = np.asarray(times)
    return {"median_s": float(np.median(t)), "p10_s": float(np.percentile(t, 10)),
            "p90_s": float(np.percentile(t, 90)), "repeats": repeats}


def print_table(rows: list[tuple[str, dict[str, float]]]) -> None:
    """Print timing rows as an aligned table of milliseconds and frames per second."""
    print(f"{'stage':<34} {'median ms':>10} {'p10 ms':>8} {'p90 ms':>8} {'fps':>7}")
    for name, t in rows:
        print(f"{name:<34} {1e3 * t['median_s']:>10.1f} {1e3 * t['p10_s']:>8.1f} {1e3 * t['p90_s']:>8.1f} "
              f"{1.0 / t['median_s']:>7.1f}")


def bench_sim(rig, repeats: int = 20) -> dict[str, dict[str, float]]:
    """Time the ray tracer on the shipped default scene at the rig's resolution, no supersampling.

    Other processes share the cores, so the load average is printed with the table: compare runs made
    under similar load only.
    """
    import os

    from mirrorstereo.config import resolve_config
    from mirrorstereo.sim.raytrace import mirror_rays
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    scene = load_scene(resolve_config("default", "scene"))
    t0 = time.perf_counter()
    rays = mirror_rays(rig, 1)
    _ = rays.rows, rays.groups  # the other per-rig caches (ray rows, tile cones) belong to the setup too
    setup = time.perf_counter() - t0
    load_before = os.getloadavg()[0]
    results = {}
    for threads in (1, 2):
        options = RenderOptions(threads=threads)
        results[f"render {rig.camera.resolution[0]}x{rig.camera.resolution[1]}, {threads} thread(s)"] = \
            time_call(lambda: render(rig, scene, options), repeats)
    print(f"rig {rig.name!r}: mirror rays traced once in {1e3 * setup:.0f} ms (cached per rig)")
    print(f"1-min load average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after, on {os.cpu_count()} cores")
    print_table(list(results.items()))
    return results


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def bench_pipeline(bundle_dir=None, size: tuple[int, int] = (320, 240), repeats: int = 20, threads: int = 2,
                   json_path=None, rig=None, log=print) -> dict:
    """Time the edge pipeline stage by stage, and the alternatives of its two learned or torch stages.

    Rows (medians, p10, p90 over ``repeats`` runs after one warm-up):

    * ``edge frame -> refined disparity + cloud``: :class:`~mirrorstereo.runtime.pipeline.EdgePipeline` on a
      rendered raw frame without objects (remap, match, fill, refine.onnx, depth, cloud: issue 4's
      20 ms target), and each stage; then the whole pipeline with segmentation and measurements, with
      and without refinement, and each stage.
    * rectify: Kornia (torch grid_sample), ``cv2.remap`` maps, the rectifier as ONNX (onnxruntime).
    * at the rectified size and at ``size``: match, fill, refine in torch (refine.pt), ONNX (static at the
      rectified size, dynamic at ``size``), INT8 (if the bundle has it). The ONNX rows time the network on
      its own, in sessions whose pool threads spin (onnxruntime's default); the pipeline's sessions sleep
      between runs (:func:`~mirrorstereo.runtime.bundle.onnx_session`).

    The edge part runs first, without torch imported, so the first peak resident set is the edge runtime's.

    Args:
        bundle_dir: the bundle; None: the shipped one, or if missing a temporary bundle of an untrained
            default RefineNet and the demo's calibration (the speed does not depend on the weights).
        size: (w, h) of the second set of match/refine rows, px (issue 4's refine target is at 320x240).
        repeats: timed runs per row.
        threads: OpenCV, onnxruntime and torch threads.
        json_path: where to write the figures as JSON too.
        rig: the rig rendered for the raw frame (default: the shipped default rig).

    Returns:
        {"rows": {name: timing}, "peak_rss_mb": ..., ...} as also written to ``json_path``.
    """
    import json
    import os
    import platform
    import sys
    import tempfile
    from pathlib import Path

    import cv2

    from mirrorstereo.config import resolve_config
    from mirrorstereo.match import fill_holes, match
    from mirrorstereo.match.refine_input import OUTPUT_NAME, network_inputs
    from mirrorstereo.recon import default_depth_model
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle
    from mirrorstereo.runtime.pipeline import EdgePipeline

    cv2.setNumThreads(threads)
    temporary = None
    if bundle_dir is None and (DEFAULT_BUNDLE / "bundle.json").is_file():
        bundle_dir = DEFAULT_BUNDLE
    if bundle_dir is None:
        bundle_dir, temporary = _temporary_bundle(rig, log)
    bundle = Bundle.load(bundle_dir, threads=threads)
    depth_model = default_depth_model(bundle.calib)  # the one EdgePipeline takes below
    log(f"bundle {bundle.root}; {threads} thread(s); depth model {depth_model}; "
        f"1-min load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    frame = _rendered_frame(rig, resolve_config)
    rows: dict[str, dict[str, float]] = {}
    w, h = bundle.calib.rectified_size
    fw, fh = bundle.calib.frame_size

    # -- the edge pipeline, torch-free (torch is imported below, after the edge peak memory is read)
    # issue 4's target is the fast path: frame in memory -> dense refined disparity and point cloud
    fast_label = f"edge frame -> refined disparity + cloud {fw}x{fh}"
    variants = ((fast_label, True, False), (f"edge pipeline with objects {fw}x{fh}", True, True),
                (f"edge pipeline with objects, no refine {fw}x{fh}", False, True))
    for label, refine, objects in variants:
        pipeline = EdgePipeline(bundle, refine=refine)
        stages: dict[str, list[float]] = {}
        totals = []
        pipeline(frame, objects=objects)
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = pipeline(frame, objects=objects)
            totals.append(time.perf_counter() - t0)
            for stage, seconds in result.timings_s.items():
                stages.setdefault(stage, []).append(seconds)
        rows[label] = _stats(totals)
        if refine:  # the fast path's stages, then what objects add
            for stage, values in stages.items():
                if not objects or stage in ("flip", "check", "segment", "measure"):
                    rows[f"  {stage}"] = _stats(values)
    edge_rss = _peak_rss_mb()
    edge_torch_free = "torch" not in sys.modules

    left, right = bundle.rectifier(frame)
    measured = match(left, right, bundle.matcher)
    filled = fill_holes(measured, left, bundle.fill)
    rows[f"rectify cv2.remap {fw}x{fh}->{w}x{h}"] = time_call(lambda: bundle.rectifier(frame), repeats)
    pairs = {(w, h): (left, right, measured, filled)}
    if tuple(size) != (w, h):
        small_l, small_r = (cv2.resize(v, tuple(size), interpolation=cv2.INTER_AREA) for v in (left, right))
        scale = size[0] / w
        # the bundle's range scaled, as 16 k disparities 0..16 k - 1 (SGBM's multiple)
        sixteens = max(1, round((bundle.matcher.max_disparity_px + 1) * scale / 16))
        small_matcher = type(bundle.matcher)(**{**_fields(bundle.matcher), "max_disparity_px": 16 * sixteens - 1})
        small_measured = match(small_l, small_r, small_matcher)
        pairs[tuple(size)] = (small_l, small_r, small_measured, fill_holes(small_measured, small_l, bundle.fill))
        rows[f"match {bundle.matcher.name} {size[0]}x{size[1]} 0..{small_matcher.max_disparity_px}"] = \
            time_call(lambda: match(small_l, small_r, small_matcher), repeats)
    rows[f"match {bundle.matcher.name} {w}x{h} 0..{bundle.matcher.max_disparity_px}"] = \
        time_call(lambda: match(left, right, bundle.matcher), repeats)
    # the network timed on its own, with onnxruntime's default spinning thread pool (the pipeline's sessions
    # sleep between runs, which suits the OpenCV work around them but costs the network alone 0.6-2.5 ms)
    alone = Bundle.load(bundle_dir, threads=threads, spin=True)
    for (pw, ph), (pl, pr, pm, pf) in pairs.items():
        kinds = ["static" if (pw, ph) == (w, h) else "dynamic"] + (["int8"] if "int8" in alone.sessions else [])
        for kind in kinds:
            refiner = alone.refiner(kind)
            rows[f"refine onnx {kind} {pw}x{ph}"] = time_call(lambda: refiner(pl, pr, pm, pf), repeats)
            # the same split into its two parts: the numpy inputs, then the onnxruntime run alone
            feed = network_inputs(pl, pr, pf, pm.valid, names=refiner.input_names)
            if kind != "int8":
                rows[f"  inputs {pw}x{ph}"] = time_call(
                    lambda: network_inputs(pl, pr, pf, pm.valid, names=refiner.input_names), repeats)
            rows[f"  onnxruntime run {kind} {pw}x{ph}"] = time_call(
                lambda: refiner.session.run([OUTPUT_NAME], feed), repeats)

    # -- the torch side
    import torch

    from mirrorstereo.rectify import Rectifier
    from mirrorstereo.rectify.maps import export_onnx as export_rectifier_onnx
    from mirrorstereo.refine.export import load_weights
    from mirrorstereo.runtime.bundle import WEIGHTS_FILE, onnx_session

    torch.set_num_threads(threads)
    rectifier = Rectifier(bundle.calib).eval()
    frame_t = torch.from_numpy(frame[:, :, ::-1].copy()).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        rows[f"rectify kornia torch {fw}x{fh}->{w}x{h}"] = time_call(lambda: rectifier(frame_t), repeats)
    with tempfile.TemporaryDirectory() as tmp:
        path = export_rectifier_onnx(rectifier, Path(tmp) / "rectify.onnx", dynamic_batch=False)
        sess = onnx_session(path, threads, spin=True)  # timed alone, as the network rows
        name = sess.get_inputs()[0].name
        feed = {name: frame_t.numpy()}
        rows[f"rectify onnx {fw}x{fh}->{w}x{h}"] = time_call(lambda: sess.run(None, feed), repeats)
    weights = bundle.root / WEIGHTS_FILE
    if weights.is_file():
        net = load_weights(weights)
        names = tuple(net.input_names) if hasattr(net, "input_names") else ("left", "disparity", "valid")
        for (pw, ph), (pl, pr, pm, pf) in pairs.items():
            feed = network_inputs(pl, pr, pf, pm.valid, names=names)
            tensors = tuple(torch.from_numpy(feed[n]) for n in names)
            with torch.no_grad():
                rows[f"refine torch {pw}x{ph}"] = time_call(lambda: net(*tensors), repeats)

    # issue 4's two speed targets: the network in onnxruntime at 320 x 240 (2 threads), the fast edge path
    model_row = f"  onnxruntime run dynamic {size[0]}x{size[1]}"
    if model_row not in rows:  # the bundle's rectified size is the target's: its static model
        model_row = f"  onnxruntime run static {size[0]}x{size[1]}"
    targets = {model_row: 8.0, fast_label: 20.0}
    figures = {
        "bundle": str(bundle.root), "depth_model": depth_model, "threads": threads, "repeats": repeats,
        "frame_size": [fw, fh],
        "rectified_size": [w, h], "size": list(size), "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "load_average_1min": os.getloadavg()[0],
        "peak_rss_mb_edge": round(edge_rss, 1), "edge_torch_free": edge_torch_free,
        "peak_rss_mb_all": round(_peak_rss_mb(), 1),
        "targets_ms": targets,
        "rows": rows,
    }
    print_table(list(rows.items()))
    for label, limit in targets.items():
        median = 1e3 * rows[label]["median_s"]
        log(f"target {label}: median {median:.1f} ms, limit {limit:.0f} ms: {'met' if median <= limit else 'NOT met'}")
    log(f"peak resident set: {edge_rss:.0f} MB after the edge pipeline (torch imported: {not edge_torch_free}), "
        f"{figures['peak_rss_mb_all']:.0f} MB with torch; 1-min load average now {os.getloadavg()[0]:.2f}")
    if json_path is not None:
        from mirrorstereo.io.atomic import atomic_write_text

        atomic_write_text(json_path, json.dumps(figures, indent=2))
        log(f"wrote {json_path}")
    if temporary is not None:
        temporary.cleanup()
    return figures


def _stats(values: list[float]) -> dict[str, float]:
    t = np.asarray(values)
    return {"median_s": float(np.median(t)), "p10_s": float(np.percentile(t, 10)),
            "p90_s": float(np.percentile(t, 90)), "repeats": len(values)}


def _fields(config) -> dict:
    import dataclasses

    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.init}


def _rendered_frame(rig, resolve_config) -> np.ndarray:
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    if rig is None:
        from mirrorstereo.rig.spec import load_rig

        rig = load_rig(resolve_config("default", "rig"))
    return render(rig, load_scene(resolve_config("default", "scene")), RenderOptions(supersample=1, seed=7)).image


def _temporary_bundle(rig, log):
    import tempfile
    from pathlib import Path

    from mirrorstereo.calib.simulated import simulated_calibration
    from mirrorstereo.refine.export import export_bundle
    from mirrorstereo.refine.net import RefineNet

    if rig is None:
        from mirrorstereo.config import resolve_config
        from mirrorstereo.rig.spec import load_rig

        rig = load_rig(resolve_config("default", "rig"))
    log("no shipped bundle: timing a temporary one (untrained default RefineNet; speed does not depend on weights)")
    tmp = tempfile.TemporaryDirectory(prefix="mirrorstereo-bench-")
    calib = simulated_calibration(rig, log=log)
    export_bundle(RefineNet(), calib.path, Path(tmp.name) / "bundle", int8=True, log=log)
    return Path(tmp.name) / "bundle", tmp
