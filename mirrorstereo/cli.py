"""The ``mirrorstereo`` command: parse, call the library, report.

Errors the project raises on purpose (:class:`~mirrorstereo.check.MirrorStereoError`) become one line on
stderr and exit code 2; an interrupt exits with 130. Every output goes through ``mirrorstereo.io``'s
atomic writers.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mirrorstereo import __version__
from mirrorstereo.check import InputError, MirrorStereoError
from mirrorstereo.io.atomic import check_writable

if TYPE_CHECKING:
    from mirrorstereo.rig.calibration import RigCalibration
    from mirrorstereo.rig.spec import RigSpec

EXIT_ERROR = 2


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLSxROWS inner corners such as 9x6, got {text!r}") from None
    return cols, rows


def _load_rig(name: str):
    from mirrorstereo.rig.spec import load_rig, rig_path

    return load_rig(rig_path(name))


def cmd_render(args: argparse.Namespace) -> None:
    from mirrorstereo.io import write_image, write_npz
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    from mirrorstereo.config import resolve_config

    check_writable(args.out, folder=True)
    rig = _load_rig(args.rig)
    scene = load_scene(resolve_config(args.scene, "scene"))
    frame = render(rig, scene, RenderOptions(supersample=args.supersample, noise_sigma=args.noise, seed=args.seed))
    out = Path(args.out)
    write_image(out / "frame.png", frame.image)
    write_npz(out / "truth.npz", {"points_mm": frame.points_mm.astype(np.float32), "object_id": frame.object_id,
                                  "mirror_id": frame.mirror_id}, compressed=True)
    print(f"wrote {out / 'frame.png'} and {out / 'truth.npz'}")


def cmd_render_boards(args: argparse.Namespace) -> None:
    from mirrorstereo.io import write_image
    from mirrorstereo.sim.board import BoardSpec, render_boards

    check_writable(args.out, folder=True)
    rig = _load_rig(args.rig)
    board = BoardSpec(corners=args.board, square_mm=args.square_mm)
    out = Path(args.out)
    for i, (frame, _) in enumerate(render_boards(rig, board, args.count, args.seed)):
        write_image(out / f"board_{i:03d}.png", frame.image)
    print(f"wrote {args.count} board frames of rig {rig.name!r} to {out}")


def cmd_calibrate(args: argparse.Namespace) -> None:
    from mirrorstereo.calib import CalibrationOptions, calibrate_frames
    from mirrorstereo.io import read_image
    from mirrorstereo.rig.calibration import save_calibration

    check_writable(args.out)
    if args.design_seed is not None and not args.fit_rig:
        raise InputError("--design-seed: give --fit-rig RIG too (the seed moves that rig's design)")
    design = _load_rig(args.fit_rig) if args.fit_rig else None  # a bad rig file fails before the frames are read
    if design is not None and args.design_seed is not None:
        from mirrorstereo.calib.simulated import as_designed

        design = as_designed(design, args.design_seed)
    paths = [Path(p) for p in args.images]
    frames = [read_image(p) for p in paths]
    options = CalibrationOptions(board_corners=args.board, square_mm=args.square_mm, model=args.model,
                                 split_px=args.split_px)
    t0 = time.perf_counter()
    calib, report = calibrate_frames(frames, options, names=[str(p) for p in paths], rig_name=args.rig_name,
                                     fit_rig=design)
    for index, reason in report.skipped:
        print(f"skipped {paths[index]}: {reason}")
    print(f"used {len(report.used)} of {len(frames)} frames ({time.perf_counter() - t0:.1f} s)")
    print(f"RMS reprojection error: mirror 0 {report.rms_px[0]:.3f} px, mirror 1 {report.rms_px[1]:.3f} px, "
          f"stereo {report.stereo_rms_px:.3f} px")
    print(f"stereo-left view: mirror {report.left_mirror}; baseline {report.baseline_mm:.2f} mm; "
          f"rectified size {calib.rectified_size[0]}x{calib.rectified_size[1]}")
    if design is not None:
        moved = "" if args.design_seed is None else f" (moved by the design tolerances, seed {args.design_seed})"
        print(f"rig fit from {design.name!r}{moved}: RMS ray angle {report.rig_fit_mrad:.3f} mrad "
              f"(depth model 'traced' available)")
    save_calibration(args.out, calib)
    print(f"wrote {args.out}")


def _calibrated_frame(frame_path: str, calib_path: str):
    """Load a calibration and a raw frame, and check that they fit each other."""
    from mirrorstereo.io import read_image
    from mirrorstereo.rig.calibration import load_calibration

    calib = load_calibration(calib_path)
    frame = read_image(frame_path)
    w, h = calib.frame_size
    if frame.shape[:2] != (h, w):
        raise InputError(f"{frame_path}: frame is {frame.shape[1]}x{frame.shape[0]} px but the calibration "
                         f"{calib_path} expects {w}x{h}")
    return calib, frame


def cmd_rectify(args: argparse.Namespace) -> None:
    from mirrorstereo.rectify import write_rectified

    check_writable(args.out, folder=True)
    calib, frame = _calibrated_frame(args.frame, args.calib)
    written = write_rectified(frame, calib, Path(args.out))
    print("wrote " + ", ".join(str(p) for p in written))


def print_objects(objects) -> None:
    """Summary table of per-object measurements."""
    print(f"{'object':>6} {'distance mm':>12} {'area mm2':>11} {'volume mm3':>12} {'points':>7}")
    for o in objects:
        print(f"{o.label:>6} {o.distance_mm:>12.1f} {o.area_mm2:>11.0f} {o.volume_mm3:>12.0f} {o.point_count:>7}")


def _matcher(name: str, max_disparity: int, bundle=None):
    """The settings of matcher ``name`` over 0..``max_disparity``: a refining ``bundle``'s own (the model's
    input must come from the matcher it was trained on) where it names the same matcher, else the defaults."""
    import dataclasses

    from mirrorstereo.match import MatcherConfig

    try:
        if bundle is not None and bundle.matcher.name == name:
            return dataclasses.replace(bundle.matcher, max_disparity_px=max_disparity)
        return MatcherConfig(name=name, max_disparity_px=max_disparity)
    except ValueError as err:
        raise InputError(f"matcher settings: {err}") from None


def _bundle_or_none(path: str | None, no_refine: bool = False, needed: bool = False):
    """The bundle at ``path`` (None: the shipped one), or None with a printed warning where the shipped
    bundle is missing (an explicit ``--bundle`` must exist)."""
    from mirrorstereo.runtime.bundle import DEFAULT_BUNDLE, Bundle

    if path is not None:
        return Bundle.load(path)
    if (DEFAULT_BUNDLE / "bundle.json").is_file():
        return Bundle.load(DEFAULT_BUNDLE)
    if needed:
        raise InputError(f"{DEFAULT_BUNDLE}: no shipped bundle; give --bundle DIR (or --calib)")
    if not no_refine:
        print(f"warning: no bundle at {DEFAULT_BUNDLE} (the shipped model is not written yet): classical result, "
              f"no refinement", flush=True)
    return None


def cmd_disparity(args: argparse.Namespace) -> None:
    from mirrorstereo.io import read_image, write_pfm
    from mirrorstereo.match import fill_holes, match

    check_writable(args.out)
    left, right = read_image(args.left), read_image(args.right)
    if left.shape != right.shape:
        raise InputError(f"{args.right}: {right.shape[1]}x{right.shape[0]} px does not match {args.left}'s "
                         f"{left.shape[1]}x{left.shape[0]}")
    bundle = None if args.no_refine else _bundle_or_none(args.bundle)
    config = _matcher(args.matcher, args.max_disparity, bundle)
    refiner = None if bundle is None else bundle.refiner("dynamic")
    t0 = time.perf_counter()
    result = match(left, right, config)
    seconds = time.perf_counter() - t0
    density = 100 * result.valid.mean()
    if refiner is not None:
        t1 = time.perf_counter()
        refined = refiner(left, right, result, fill_holes(result, left, bundle.fill))
        refine_s = time.perf_counter() - t1
        write_pfm(args.out, np.where(np.isfinite(refined), refined, np.inf).astype(np.float32))
        print(f"{args.matcher}: {density:.1f} % of pixels measured ({seconds:.2f} s); refined with {refiner.name} "
              f"({refine_s:.2f} s, dense); wrote {args.out}")
        return
    # Middlebury's convention: inf where there is no value
    write_pfm(args.out, np.where(result.valid, result.disparity_px, np.inf).astype(np.float32))
    reason = "--no-refine" if args.no_refine else "no bundle"
    print(f"{args.matcher}: {density:.1f} % of pixels have a disparity ({seconds:.2f} s); "
          f"wrote {args.out} (classical result, not refined: {reason})")


class _Setup:
    """What ``reconstruct`` and ``stream`` run with: calibration, rectifier, matcher, refiner, bundle."""

    def __init__(self, args: argparse.Namespace, needed: bool) -> None:
        from mirrorstereo.recon import max_disparity_px
        from mirrorstereo.rig.calibration import load_calibration
        from mirrorstereo.runtime.bundle import CALIBRATION_FILE, sha256_file

        bundle = _bundle_or_none(args.bundle, args.no_refine, needed=needed and args.calib is None)
        if bundle is None and args.calib is None:
            raise InputError("no calibration: give --calib FILE or --bundle DIR")
        self.bundle = bundle
        self.calib_path = args.calib or str(bundle.root / CALIBRATION_FILE)
        self.calib = load_calibration(self.calib_path)
        # the bundle's maps and matcher belong to its own calibration; another one is rectified by torch
        own = bundle is not None and (args.calib is None or sha256_file(args.calib) == sha256_file(
            bundle.root / CALIBRATION_FILE))
        self.rectifier = bundle.rectifier if own else None
        if own and args.matcher is None and args.max_disparity is None and args.near_mm is None:
            self.matcher = bundle.matcher
        else:  # an empty range (--max-disparity 0) is the matcher settings' own error, not the default
            max_d = max_disparity_px(self.calib, args.near_mm) if args.max_disparity is None else args.max_disparity
            self.matcher = _matcher(args.matcher or "sgm", max_d, None if args.no_refine else bundle)
        self.refiner = None
        if bundle is not None and not args.no_refine:
            self.refiner = bundle.refiner("auto", tuple(self.calib.rectified_size))
        self.fill = bundle.fill if bundle is not None else "scanline"
        if self.refiner is not None:
            self.refinement = f"applied ({self.refiner.name})"
        else:
            self.refinement = "not applied (" + ("--no-refine" if args.no_refine else "no bundle") + ")"

    def report(self) -> dict:
        return {"calibration": str(self.calib_path), "matcher": self.matcher.name,
                "max_disparity_px": self.matcher.max_disparity_px,
                "bundle": None if self.bundle is None else str(self.bundle.root),
                "refine_model": None if self.refiner is None else self.refiner.name}


def cmd_reconstruct(args: argparse.Namespace) -> None:
    from mirrorstereo.recon import reconstruct_frame
    from mirrorstereo.recon.report import write_reconstruction

    setup = _Setup(args, needed=False)
    calib, frame = _calibrated_frame(args.frame, setup.calib_path)
    out = Path(args.out)
    check_writable(out, folder=True)
    rig = _depth_model(args, calib)
    matcher = setup.matcher
    print(f"reconstruct: {args.frame} ({frame.shape[1]}x{frame.shape[0]}), matcher {matcher.name}, disparity "
          f"0..{matcher.max_disparity_px} px, depth model {args.depth_model}, refinement {setup.refinement}",
          flush=True)
    result = reconstruct_frame(frame, calib, matcher, setup.rectifier, rig=rig, depth_model=args.depth_model,
                               refine=setup.refiner, fill=setup.fill)
    for stage, seconds in result.timings_s.items():
        print(f"  {stage:<10} {1e3 * seconds:8.1f} ms")
    for message in result.warnings:
        print(f"warning: {message}")
    written = write_reconstruction(result, out, calib.disparity_offset_px, {"frame": str(args.frame), **setup.report()})
    print(f"{len(result.cloud)} points, {len(result.objects)} objects, refined: {'yes' if result.refined else 'no'}; "
          f"wrote {len(written)} files to {out}")
    print_objects(result.objects)


def _depth_model(args: argparse.Namespace, calib: RigCalibration) -> RigSpec | None:
    """Settle ``args.depth_model`` (None: ``traced`` where the calibration has a rig fit, else ``pinhole``) and
    return the rig spec the mirror formula needs (None for the other models)."""
    from mirrorstereo.recon import default_depth_model
    from mirrorstereo.recon.traced import check_fit

    if args.depth_model is None:
        args.depth_model = default_depth_model(calib)
    if args.depth_model == "traced":
        check_fit(calib)  # before any frame is read
    return _load_rig(args.rig) if args.depth_model == "mirror" else None


def cmd_stream(args: argparse.Namespace) -> None:
    from mirrorstereo.recon import reconstruct_frame
    from mirrorstereo.recon.report import report_dict, write_reconstruction
    from mirrorstereo.runtime.pipeline import read_frames

    setup = _Setup(args, needed=True)
    calib = setup.calib
    out = Path(args.out) if args.out else None
    if out is not None:
        check_writable(out, folder=True)
    rig = _depth_model(args, calib)
    print(f"stream: {args.source}, matcher {setup.matcher.name} 0..{setup.matcher.max_disparity_px} px, depth model "
          f"{args.depth_model}, refinement {setup.refinement}", flush=True)
    times, rows = [], []
    t_start = time.perf_counter()
    w, h = calib.frame_size
    for name, frame in read_frames(args.source, args.limit):
        if frame.shape[:2] != (h, w):
            raise InputError(f"{args.source}: {name}: frame is {frame.shape[1]}x{frame.shape[0]} px but the "
                             f"calibration {setup.calib_path} expects {w}x{h}")
        t0 = time.perf_counter()
        result = reconstruct_frame(frame, calib, setup.matcher, setup.rectifier, rig=rig, depth_model=args.depth_model,
                                   refine=setup.refiner, fill=setup.fill)
        times.append(time.perf_counter() - t0)
        rows.append({"frame": name, "seconds": round(times[-1], 4), **report_dict(result)})
        if out is not None:
            write_reconstruction(result, out / Path(name).stem, calib.disparity_offset_px,
                                 {"frame": name, **setup.report()})
        if len(times) % args.every == 0:
            recent = times[-args.every:]
            print(f"  {len(times):>6} frames: {len(recent) / sum(recent):6.1f} fps over the last {len(recent)}, "
                  f"{len(result.objects)} objects in {name}", flush=True)
    if not times:
        raise InputError(f"{args.source}: no frames")
    wall = time.perf_counter() - t_start
    median = float(np.median(times))
    print(f"{len(times)} frames: median {1e3 * median:.1f} ms per frame ({1 / median:.1f} fps), "
          f"{len(times) / wall:.1f} fps overall including reading{' and writing' if out else ''}; "
          f"refined: {'yes' if setup.refiner is not None else 'no'}")
    if out is not None:
        from mirrorstereo.io.atomic import atomic_write_text
        import json

        summary = {"source": str(args.source), **setup.report(), "depth_model": args.depth_model,
                   "refined": setup.refiner is not None,
                   "frames": len(times), "median_s": median, "overall_fps": len(times) / wall, "per_frame": rows}
        atomic_write_text(out / "stream.json", json.dumps(summary, indent=2))
        print(f"wrote {len(times)} reconstructions and stream.json to {out}")


def _check_depth_range(depth_range_mm: list[float] | None, flag: str) -> None:
    if depth_range_mm is not None and not 0 < depth_range_mm[0] < depth_range_mm[1]:
        raise InputError(f"{flag}: expected 0 < NEAR < FAR mm, got {depth_range_mm[0]:g} {depth_range_mm[1]:g}")


def cmd_calib_check(args: argparse.Namespace) -> None:
    from mirrorstereo.calib.accuracy import evaluate_rig

    _check_depth_range(args.held_out_depth, "--held-out-depth")

    print(f"{'rig':<8} {'model':<10} {'held-out RMS px':>16} {'rows px med/max':>16} {'B mm (paraxial)':>16} "
          f"{'depth err % centre/mid/edge':>28}")
    for rig_name in args.rig:
        for model in args.model:
            rig = _load_rig(rig_name)
            r = evaluate_rig(rig, model, train=args.train, held_out=args.held_out,
                             held_out_depth_mm=args.held_out_depth, fit_rig=args.fit_rig and rig.convex)
            rms = "/".join(f"{v:.3f}" for v in r["heldout_rms_px"])
            rows = f"{r['row_error_median_px']:.3f}/{r['row_error_max_px']:.2f}"
            base = f"{r['baseline_mm']:.2f} ({r['paraxial_baseline_mm']:.2f})"
            depth = "/".join(f"{v:.2f}" for v in r["depth_error_pct_centre_mid_periphery"])
            print(f"{rig_name:<8} {model:<10} {rms:>16} {rows:>16} {base:>16} {depth:>28}", flush=True)
            def bands(rows) -> str:
                return ", ".join(f"{near:.0f}-{far:.0f} mm {median:+.2f} % ({p10:+.2f}..{p90:+.2f})"
                                 for near, far, median, p10, p90 in rows)

            if args.held_out_depth or "rig_fit_mrad" in r:  # how the depth drifts beyond the boards' depths
                print(f"{'':<19} signed depth error (median, 10th..90th percentile) by depth: "
                      f"{bands(r['signed_depth_error_pct_by_distance'])}", flush=True)
            if "rig_fit_mrad" in r:
                print(f"{'':<19} traced (rig fit, {r['rig_fit_mrad']:.3f} mrad): "
                      f"{bands(r['traced_signed_depth_error_pct_by_distance'])}", flush=True)


def _seeds(text: str) -> list[int]:
    """``0-9``, ``3,5,8`` or a mix (``0-4,10``) -> a list of seeds."""
    seeds = []
    try:
        for part in text.split(","):
            first, _, last = part.partition("-")
            seeds += list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seeds such as 0-9 or 3,5,8, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError(f"no seeds in {text!r}")
    return seeds


def cmd_objects_check(args: argparse.Namespace) -> None:
    import json

    from tqdm import tqdm

    from mirrorstereo.calib.simulated import simulated_calibration
    from mirrorstereo.config import resolve_config
    from mirrorstereo.eval.objects import (band_what_if_table, budget_table, conditioning_table, model_table,
                                           objects_matcher, rows_to_json, scene_object_errors, slope_table)
    from mirrorstereo.io.atomic import atomic_write_text
    from mirrorstereo.match import SgmConfig
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.runtime.bundle import Bundle
    from mirrorstereo.runtime.remap import RemapRectifier
    from mirrorstereo.sim.random_scene import PlacementError
    from mirrorstereo.sim.scene import load_scene

    if args.json:
        check_writable(args.json)
    if args.pictures:
        check_writable(args.pictures, folder=True)
    if args.arrays:
        check_writable(args.arrays, folder=True)
    # a bad scene or range fails now, not after the calibration
    scenes = [load_scene(resolve_config(args.scene, "scene"))] if args.scene else args.seeds
    _check_depth_range(args.board_depth, "--board-depth")
    if args.bundle and args.half_pixel:
        raise InputError("--half-pixel: the bundle's matcher has its own settings; give one or the other")
    models = tuple(dict.fromkeys(args.depth_model))  # each once, in the order given
    bundle = Bundle.load(args.bundle) if args.bundle else None
    rig = _load_rig(args.rig)
    sim = simulated_calibration(rig, boards=args.boards, seed=args.board_seed, depth_range_mm=args.board_depth,
                                fit_rig="traced" in models)
    rectifier = RemapRectifier(*rectification_maps(sim.calib), frame_size=sim.calib.frame_size)
    if bundle is None:
        matcher = objects_matcher(sim.calib, args.matcher, SgmConfig(half_pixel_pass=args.half_pixel))
        name = args.matcher + (" (half-pixel pass)" if args.half_pixel else "")
    else:
        if tuple(bundle.calib.rectified_size) != tuple(sim.calib.rectified_size):
            raise InputError(f"{args.bundle}: its matcher is for rectified views of "
                             f"{'x'.join(map(str, bundle.calib.rectified_size))} px, this rig's calibration gives "
                             f"{'x'.join(map(str, sim.calib.rectified_size))} px")
        matcher, name = bundle.matcher, f"{bundle.matcher.name} of bundle {args.bundle}"
    rows, skipped = [], []
    for scene in tqdm(scenes, desc="scenes", unit="scene", disable=args.no_progress):
        try:
            rows += scene_object_errors(scene, rig, sim.calib, sim.pose, rectifier, matcher,
                                        depth_models=models, pictures=args.pictures, arrays=args.arrays,
                                        noise_sigma=args.noise)
        except PlacementError as err:  # a seed whose objects do not fit the views: the others still count
            tqdm.write(f"warning: {err}; seed skipped", file=sys.stderr)
            skipped.append(scene)
    if len(skipped) == len(scenes):
        raise InputError(f"--seeds: no scene could be made (seeds {', '.join(map(str, skipped))}: their objects do "
                         f"not fit the rig's views)")
    skip_note = f" ({len(skipped)} seeds skipped: {', '.join(map(str, skipped))})" if skipped else ""
    print(f"{len(rows)} objects in {len(scenes) - len(skipped)} scenes{skip_note}, "
          f"matcher {name} (0..{matcher.max_disparity_px} px), "
          f"depth model{'s' if len(models) > 1 else ''} {', '.join(models)}, sensor noise {args.noise:g} grey levels")
    if len(models) > 1:
        print("the depth models side by side, all objects: median |error|, objects within the bound, worst")
        print(model_table(rows))
    print(f"the error budget ({models[0]}): median |error|, objects within 5 %, worst")
    print(budget_table(rows))
    print("area with the true labels, by the true surface's slope under each 2x2 block (cut: the truth's depth "
          "jumps): mean share of the true area, and the error the estimate's blocks there add, median (mean abs)")
    print(slope_table(rows))
    print("objects whose area (true labels) would be within 5 % if the blocks of one band were exact, and if "
          "that band were the only one in error (the bands' errors add up, and cancel)")
    print(band_what_if_table(rows))
    print("objects whose area is within 5 %, by the largest jump of their true area itself when its depth-jump cut "
          "moves by a degree between 75 and 85 (a flat face near the 80 degree cut: the truth is ill-posed)")
    print(conditioning_table(rows))
    if rows:
        ious = [r.iou for r in rows]
        print(f"segmentation: mean IoU {np.mean(ious):.3f} against the true object ids (worst {min(ious):.3f})")
    if args.pictures:
        print(f"pictures of the objects more than 5 % off (green: label and truth, red: label only, blue: truth "
              f"only, yellow tint: matcher holes; the view; then each pixel block's area over its footprint, truth "
              f"and estimate, 0 to 4, red where a block counts none): {args.pictures}")
    if args.arrays:
        print(f"each scene's estimate and truth: {args.arrays}/seed<N>.npz (mirrorstereo.eval.objects.replay_areas "
              f"measures their areas again)")
    if args.json:
        atomic_write_text(args.json, json.dumps(rows_to_json(rows), indent=1))


def cmd_demo(args: argparse.Namespace) -> None:
    from mirrorstereo.config import resolve_config
    from mirrorstereo.eval.demo import run_demo

    from mirrorstereo.sim.scene import load_scene

    if args.out:
        check_writable(args.out, folder=True)
    rig = _load_rig(args.rig)
    load_scene(resolve_config(args.scene, "scene"))  # a bad scene fails now, not after the calibration
    bundle = None if args.no_refine else _bundle_or_none(args.bundle)
    run_demo(rig, resolve_config(args.scene, "scene"), Path(args.out) if args.out else None,
             matcher=args.matcher, depth_model=args.depth_model, bundle=bundle)


def cmd_ablate(args: argparse.Namespace) -> None:
    from mirrorstereo.eval.ablate import load_ablation_config, run_ablation

    check_writable(args.out, folder=True)
    result = run_ablation(load_ablation_config(args.config), Path(args.out), progress=not args.no_progress, log=print)
    print(f"{len(result.rows)} cells ({result.computed} computed, {result.reused} reused): "
          f"{Path(args.out) / 'results.md'}")


def cmd_bench(args: argparse.Namespace) -> None:
    from mirrorstereo.eval.bench import bench_sim

    if args.what == "sim":
        bench_sim(_load_rig(args.rig), repeats=args.repeats)
    elif args.what == "pipeline":
        from mirrorstereo.eval.bench import bench_pipeline

        bench_pipeline(args.bundle, size=args.size, repeats=args.repeats, threads=args.threads,
                       json_path=args.json, rig=_load_rig(args.rig))


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _int_from_to(low: int, high: int):
    """An argparse type: an integer in ``low``..``high``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer {low}..{high}, got {text!r}")
        return value
    return parse


def _finite_float(low: float, strict: bool):
    """An argparse type: a finite number above ``low`` (``strict``) or at least ``low``; NaN and inf are
    refused here, before any work (``float`` alone lets them through to the library, or past it)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (np.isfinite(value) and (value > low if strict else value >= low)):
            raise argparse.ArgumentTypeError(f"expected a finite number {'>' if strict else '>='} {low:g}, "
                                             f"got {text!r}")
        return value
    return parse


_positive_float, _non_negative_float = _finite_float(0.0, strict=True), _finite_float(0.0, strict=False)


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 320x240, got {text!r}") from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"expected a positive WxH, got {text!r}")
    return width, height


def _refine_arguments(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--bundle", default=None, help=f"{what}: a bundle folder (default: the shipped bundle, "
                                                  "mirrorstereo/models/default)")
    p.add_argument("--no-refine", action="store_true", help="the classical result, without the learned refinement")


def _calibration_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calib", default=None, help="calibration file from `mirrorstereo calibrate` (default: the "
                                                 "bundle's)")
    _refine_arguments(p, "rectification maps, matcher settings and refine model")
    p.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default=None,
                   help="default: the bundle's, else sgm")
    p.add_argument("--max-disparity", type=int, default=None,
                   help="disparity search range, px (default: the bundle's; given --near-mm or without a bundle, from "
                        "the nearest depth and the calibration)")
    p.add_argument("--near-mm", type=_positive_float, default=None,
                   help="nearest depth to search, mm (default: recon.NEAR_MM, 330)")


def _depth_model_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--depth-model", choices=["pinhole", "mirror", "traced"], default=None,
                   help="default: traced if the calibration has a rig fit (calibrate --fit-rig), else pinhole")
    p.add_argument("--rig", default="default", help="rig spec for --depth-model mirror (default: default)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mirrorstereo", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirrorstereo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="ray-trace a scene through a rig")
    p.add_argument("--rig", default="default", help="shipped rig name or rig file (default: default)")
    p.add_argument("--scene", default="default", help="shipped scene name or scene file (default: default)")
    p.add_argument("--supersample", type=_int_from_to(1, 8), default=2, help="s x s rays per pixel, 1..8 (default 2)")
    p.add_argument("--noise", type=_non_negative_float, default=1.0, help="sensor noise sigma, grey levels (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("render-boards", help="render checkerboard frames for calibration")
    p.add_argument("--rig", default="default")
    p.add_argument("--count", type=_positive_int, default=20)
    p.add_argument("--board", type=_board, default=(9, 6), help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square-mm", type=_positive_float, default=16.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_render_boards)

    p = sub.add_parser("calibrate", help="calibrate both mirror views from checkerboard frames")
    p.add_argument("images", nargs="+", help="raw frames showing the board in both views")
    p.add_argument("--board", type=_board, required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square-mm", type=_positive_float, required=True, help="square size, mm")
    p.add_argument("--model", choices=["standard", "radial", "rational", "thin_prism"], default="standard",
                   help="distortion model of each view (default standard: k1 k2 p1 p2 k3)")
    p.add_argument("--split-px", type=_non_negative_float, default=None, help="raw column where the mirrors meet")
    p.add_argument("--rig-name", default="", help="recorded in the calibration file")
    p.add_argument("--fit-rig", default=None, metavar="RIG",
                   help="also fit the physical rig, starting from this rig file's design (its camera block: the "
                        "camera's own calibration), for --depth-model traced")
    p.add_argument("--design-seed", type=int, default=None, metavar="N",
                   help="with --fit-rig, for boards rendered through that same rig file: start the fit from the "
                        "rig moved by the design tolerances (seeded), as the demo's calibration does, not from "
                        "the rendered rig itself")
    p.add_argument("--out", required=True, help="calibration file to write (YAML)")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("rectify", help="rectify a raw frame into left and right views")
    p.add_argument("frame")
    p.add_argument("--calib", required=True)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_rectify)

    p = sub.add_parser("disparity", help="disparity of an already rectified pair (left is the reference)")
    p.add_argument("left")
    p.add_argument("right")
    p.add_argument("--max-disparity", type=int, required=True, help="disparity search range, px")
    p.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default="sgm")
    p.add_argument("--out", required=True, help="PFM file to write")
    _refine_arguments(p, "refine with the bundle's dynamic model")
    p.set_defaults(func=cmd_disparity)

    p = sub.add_parser("reconstruct", help="one raw frame -> coloured point cloud and per-object measurements")
    p.add_argument("frame")
    _calibration_arguments(p)
    p.add_argument("--out", required=True, help="output folder")
    _depth_model_arguments(p)
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("stream", help="reconstruct every frame of a folder or video, printing frames per second")
    p.add_argument("source", help="a folder of raw frames (sorted by name) or a video file")
    _calibration_arguments(p)
    p.add_argument("--out", default=None, help="folder for one reconstruction per frame and stream.json")
    p.add_argument("--limit", type=_positive_int, default=None, help="stop after N frames")
    p.add_argument("--every", type=_positive_int, default=10, help="a progress line every N frames (default 10)")
    _depth_model_arguments(p)
    p.set_defaults(func=cmd_stream)

    p = sub.add_parser("demo", help="the whole job on the shipped rig and scene, against the simulator's truth")
    p.add_argument("--rig", default="default")
    p.add_argument("--scene", default="default")
    p.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default="sgm")
    p.add_argument("--depth-model", choices=["pinhole", "mirror", "traced"], default="traced",
                   help="default traced: the calibration also fits the physical rig (cached)")
    p.add_argument("--out", default=None, help="folder for the outputs (default: print only)")
    _refine_arguments(p, "refine with the bundle's model")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("objects-check", help="per-object distance, area and volume on rendered random scenes "
                                             "against the truth, with the error budget")
    p.add_argument("--rig", default="default")
    p.add_argument("--seeds", type=_seeds, default=list(range(100, 130)), help="scene seeds, e.g. 0-9 or 3,5 "
                                                                             "(default 100-129)")
    p.add_argument("--scene", default=None, help="one scene file instead of the seeded random scenes, e.g. "
                                                 "configs/scene/default.yaml (the demo's)")
    p.add_argument("--matcher", choices=["sgm", "sad", "ssd", "graphcut"], default="sgm")
    p.add_argument("--half-pixel", action="store_true", help="sgm: add the half-pixel pass")
    p.add_argument("--bundle", default=None,
                   help="measure with this bundle's matcher and range instead (the main job's: "
                        "mirrorstereo/models/default); a full-resolution bundle of the same rig")
    p.add_argument("--depth-model", choices=["pinhole", "traced", "mirror"], nargs="+", default=["pinhole"],
                   help="the depth model measured (traced: calibrate with a rig fit too; mirror: the paper's "
                        "formula); several: side by side, the error budget on the first")
    p.add_argument("--boards", type=_positive_int, default=20, help="calibration boards (default 20, as the demo)")
    p.add_argument("--board-seed", type=int, default=1, help="seed of the calibration boards' poses (default 1)")
    p.add_argument("--board-depth", type=float, nargs=2, metavar=("NEAR", "FAR"), default=None,
                   help="calibration boards' distances from the mirrors' edge, mm (default: the rig's working "
                        "range)")
    p.add_argument("--noise", type=_non_negative_float, default=1.0, metavar="SIGMA",
                   help="the rendered frames' sensor noise, grey levels (default 1)")
    p.add_argument("--json", default=None, help="also write every object's errors to this JSON file")
    p.add_argument("--pictures", default=None, metavar="DIR",
                   help="write a picture of each object whose area or volume is more than 5 %% off: its label "
                        "against the truth, and its pixel blocks' areas in the truth and the estimate "
                        "(seed<N>-<kind>.png)")
    p.add_argument("--arrays", default=None, metavar="DIR",
                   help="save each scene's estimate and truth as seed<N>.npz there, to measure the areas again on "
                        "other surfaces or other segmentations offline (mirrorstereo.eval.objects.replay_areas)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_objects_check)

    p = sub.add_parser("calib-check", help="calibrate rendered boards and measure on held-out boards")
    p.add_argument("--rig", nargs="+", default=["default", "planar", "wide"])
    p.add_argument("--model", nargs="+", default=["standard", "rational", "thin_prism"])
    p.add_argument("--train", type=_positive_int, default=20, help="training boards (default 20)")
    p.add_argument("--held-out", type=_positive_int, default=8, help="held-out boards (default 8)")
    p.add_argument("--held-out-depth", type=float, nargs=2, metavar=("NEAR", "FAR"), default=None,
                   help="held-out boards' distances from the mirrors' edge, mm (default: the rig's working range); "
                        "also prints the signed depth error by depth")
    p.add_argument("--fit-rig", action="store_true",
                   help="also fit the physical rig (convex rigs) and print the traced depth's signed error by depth")
    p.set_defaults(func=cmd_calib_check)

    p = sub.add_parser("bench", help="speed benchmarks (medians): the simulator, or the edge pipeline stage by stage")
    p.add_argument("what", choices=["sim", "pipeline"])
    p.add_argument("--rig", default="default")
    p.add_argument("--repeats", type=_positive_int, default=20)
    p.add_argument("--bundle", default=None, help="pipeline: bundle folder (default: the shipped one, else a "
                                                  "temporary bundle of an untrained RefineNet)")
    p.add_argument("--size", type=_size, default=(320, 240), help="pipeline: second size WxH for match and refine "
                                                                  "(default 320x240)")
    p.add_argument("--threads", type=_positive_int, default=2, help="pipeline: threads (default 2)")
    p.add_argument("--json", default=None, help="pipeline: also write the figures to this JSON file")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("ablate", help="matchers x post-processing x datasets: results.csv/.md, figure.png")
    p.add_argument("--config", required=True, help="ablation config, e.g. configs/ablation/default.yaml")
    p.add_argument("--out", required=True, help="output folder; a rerun into it reuses the finished cells")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_ablate)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except MirrorStereoError as err:
        print(f"mirrorstereo {args.command}: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"mirrorstereo {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (``| head``): stop quietly, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error when Python flushes
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
