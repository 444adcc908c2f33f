"""The ``mirrorstereo`` command: parse, call the library, report.

Errors the project raises on purpose (:class:`~mirrorstereo.check.MirrorStereoError`) become one line on
stderr and exit code 2; an interrupt exits with 130. Every output goes through ``mirrorstereo.io``'s
atomic writers.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from mirrorstereo import __version__
from mirrorstereo.check import InputError, MirrorStereoError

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
    from mirrorstereo.io import atomic_path, write_image
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene

    from mirrorstereo.config import resolve_config

    rig = _load_rig(args.rig)
    scene = load_scene(resolve_config(args.scene, "scene"))
    frame = render(rig, scene, RenderOptions(supersample=args.supersample, noise_sigma=args.noise, seed=args.seed))
    out = Path(args.out)
    write_image(out / "frame.png", frame.image)
    with atomic_path(out / "truth.npz") as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, points_mm=frame.points_mm.astype(np.float32), object_id=frame.object_id,
                                mirror_id=frame.mirror_id)
    print(f"wrote {out / 'frame.png'} and {out / 'truth.npz'}")


def cmd_render_boards(args: argparse.Namespace) -> None:
    from mirrorstereo.io import write_image
    from mirrorstereo.sim.board import BoardSpec, render_boards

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

    paths = [Path(p) for p in args.images]
    frames = [read_image(p) for p in paths]
    options = CalibrationOptions(board_corners=args.board, square_mm=args.square_mm, model=args.model,
                                 split_px=args.split_px)
    t0 = time.perf_counter()
    calib, report = calibrate_frames(frames, options, names=[str(p) for p in paths], rig_name=args.rig_name)
    for index, reason in report.skipped:
        print(f"skipped {paths[index]}: {reason}")
    print(f"used {len(report.used)} of {len(frames)} frames ({time.perf_counter() - t0:.1f} s)")
    print(f"RMS reprojection error: mirror 0 {report.rms_px[0]:.3f} px, mirror 1 {report.rms_px[1]:.3f} px, "
          f"stereo {report.stereo_rms_px:.3f} px")
    print(f"stereo-left view: mirror {report.left_mirror}; baseline {report.baseline_mm:.2f} mm; "
          f"rectified size {calib.rectified_size[0]}x{calib.rectified_size[1]}")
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

    calib, frame = _calibrated_frame(args.frame, args.calib)
    written = write_rectified(frame, calib, Path(args.out))
    print("wrote " + ", ".join(str(p) for p in written))


def print_objects(objects) -> None:
    """Summary table of per-object measurements."""
    print(f"{'object':>6} {'distance mm':>12} {'area mm2':>11} {'volume mm3':>12} {'points':>7}")
    for o in objects:
        print(f"{o.label:>6} {o.distance_mm:>12.1f} {o.area_mm2:>11.0f} {o.volume_mm3:>12.0f} {o.point_count:>7}")


def _matcher(name: str, max_disparity: int):
    from mirrorstereo.match import MatcherConfig

    try:
        return MatcherConfig(name=name, max_disparity_px=max_disparity)
    except ValueError as err:
        raise InputError(f"matcher settings: {err}") from None


def cmd_disparity(args: argparse.Namespace) -> None:
    from mirrorstereo.io import read_image, write_pfm
    from mirrorstereo.match import match

    left, right = read_image(args.left), read_image(args.right)
    if left.shape != right.shape:
        raise InputError(f"{args.right}: {right.shape[1]}x{right.shape[0]} px does not match {args.left}'s "
                         f"{left.shape[1]}x{left.shape[0]}")
    config = _matcher(args.matcher, args.max_disparity)
    t0 = time.perf_counter()
    result = match(left, right, config)
    seconds = time.perf_counter() - t0
    # Middlebury's convention: inf where there is no value
    write_pfm(args.out, np.where(result.valid, result.disparity_px, np.inf).astype(np.float32))
    print(f"{args.matcher}: {100 * result.valid.mean():.1f} % of pixels have a disparity ({seconds:.2f} s); "
          f"wrote {args.out} (classical result: the learned refinement is not built yet)")


def cmd_reconstruct(args: argparse.Namespace) -> None:
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.recon.report import write_reconstruction

    calib, frame = _calibrated_frame(args.frame, args.calib)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: cannot write the outputs there, it is a file")
    rig = _load_rig(args.rig) if args.depth_model == "mirror" else None
    max_d = args.max_disparity or max_disparity_px(calib, args.near_mm)
    matcher = _matcher(args.matcher, max_d)
    print(f"reconstruct: {args.frame} ({frame.shape[1]}x{frame.shape[0]}), matcher {args.matcher}, disparity 0..{max_d} px, "
          f"depth model {args.depth_model}", flush=True)
    result = reconstruct_frame(frame, calib, matcher, rig=rig, depth_model=args.depth_model)
    for stage, seconds in result.timings_s.items():
        print(f"  {stage:<10} {1e3 * seconds:8.1f} ms")
    for message in result.warnings:
        print(f"warning: {message}")
    written = write_reconstruction(result, out, calib.disparity_offset_px,
                                   {"frame": str(args.frame), "calibration": str(args.calib),
                                    "matcher": args.matcher, "max_disparity_px": max_d})
    print(f"{len(result.cloud)} points, {len(result.objects)} objects; wrote {len(written)} files to {out}")
    print_objects(result.objects)


def cmd_calib_check(args: argparse.Namespace) -> None:
    from mirrorstereo.calib.accuracy import evaluate_rig

    print(f"{'rig':<8} {'model':<10} {'held-out RMS px':>16} {'rows px med/max':>16} {'B mm (paraxial)':>16} "
          f"{'depth err % centre/mid/edge':>28}")
    for rig_name in args.rig:
        for model in args.model:
            r = evaluate_rig(_load_rig(rig_name), model, train=args.train, held_out=args.held_out)
            rms = "/".join(f"{v:.3f}" for v in r["heldout_rms_px"])
            rows = f"{r['row_error_median_px']:.3f}/{r['row_error_max_px']:.2f}"
            base = f"{r['baseline_mm']:.2f} ({r['paraxial_baseline_mm']:.2f})"
            depth = "/".join(f"{v:.2f}" for v in r["depth_error_pct_centre_mid_periphery"])
            print(f"{rig_name:<8} {model:<10} {rms:>16} {rows:>16} {base:>16} {depth:>28}", flush=True)


def cmd_demo(args: argparse.Namespace) -> None:
    from mirrorstereo.config import resolve_config
    from mirrorstereo.eval.demo import run_demo

    run_demo(_load_rig(args.rig), resolve_config(args.scene, "scene"), Path(args.out) if args.out else None,
             matcher=args.matcher, depth_model=args.depth_model)


def cmd_bench(args: argparse.Namespace) -> None:
    from mirrorstereo.eval.bench import bench_sim

    if args.what == "sim":
        bench_sim(_load_rig(args.rig), repeats=args.repeats)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mirrorstereo", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mirrorstereo {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="ray-trace a scene through a rig")
    p.add_argument("--rig", default="default", help="shipped rig name or rig file (default: default)")
    p.add_argument("--scene", default="default", help="shipped scene name or scene file (default: default)")
    p.add_argument("--supersample", type=int, default=2, help="s x s rays per pixel (default 2)")
    p.add_argument("--noise", type=float, default=1.0, help="sensor noise sigma, grey levels (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("render-boards", help="render checkerboard frames for calibration")
    p.add_argument("--rig", default="default")
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--board", type=_board, default=(9, 6), help="inner corners COLSxROWS (default 9x6)")
    p.add_argument("--square-mm", type=float, default=16.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_render_boards)

    p = sub.add_parser("calibrate", help="calibrate both mirror views from checkerboard frames")
    p.add_argument("images", nargs="+", help="raw frames showing the board in both views")
    p.add_argument("--board", type=_board, required=True, help="inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--square-mm", type=float, required=True, help="square size, mm")
    p.add_argument("--model", choices=["standard", "radial", "rational", "thin_prism"], default="standard",
                   help="distortion model of each view (default standard: k1 k2 p1 p2 k3)")
    p.add_argument("--split-px", type=float, default=None, help="raw column where the mirrors meet")
    p.add_argument("--rig-name", default="", help="recorded in the calibration file")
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
    p.set_defaults(func=cmd_disparity)

    p = sub.add_parser("reconstruct", help="one raw frame -> coloured point cloud and per-object measurements")
    p.add_argument("frame")
    p.add_argument("--calib", required=True, help="calibration file from `mirrorstereo calibrate`")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default="sgm")
    p.add_argument("--max-disparity", type=int, default=None,
                   help="disparity search range, px (default: from --near-mm and the calibration)")
    p.add_argument("--near-mm", type=float, default=400.0, help="nearest depth to search, mm (default 400)")
    p.add_argument("--depth-model", choices=["pinhole", "mirror"], default="pinhole")
    p.add_argument("--rig", default="default", help="rig spec for --depth-model mirror (default: default)")
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("demo", help="the whole job on the shipped rig and scene, against the simulator's truth")
    p.add_argument("--rig", default="default")
    p.add_argument("--scene", default="default")
    p.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default="sgm")
    p.add_argument("--depth-model", choices=["pinhole", "mirror"], default="pinhole")
    p.add_argument("--out", default=None, help="folder for the outputs (default: print only)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("calib-check", help="calibrate rendered boards and measure on held-out boards")
    p.add_argument("--rig", nargs="+", default=["default", "planar", "wide"])
    p.add_argument("--model", nargs="+", default=["standard", "rational", "thin_prism"])
    p.add_argument("--train", type=int, default=20, help="training boards (default 20)")
    p.add_argument("--held-out", type=int, default=8, help="held-out boards (default 8)")
    p.set_defaults(func=cmd_calib_check)

    p = sub.add_parser("bench", help="speed benchmarks (medians)")
    p.add_argument("what", choices=["sim"])
    p.add_argument("--rig", default="default")
    p.add_argument("--repeats", type=int, default=20)
    p.set_defaults(func=cmd_bench)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
