"""Accuracy and CPU timings of the rectification paths at 640 x 480 (not a test: no timed assertions).

Run from the repository root:  python tests/rectify/bench_edge_paths.py [--threads 2] [--repeats 50]
"""

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import torch
from tests.rectify.example_rig import make_calibration, smooth_frame

from mirrorstereo.rectify import Rectifier, export_onnx, rectification_grid, rectification_maps, \
    rectification_valid
from mirrorstereo.runtime.remap import RemapRectifier


def median_ms(candidates, repeats):
    """Median wall time of each candidate, ms; interleaved, so that a busy machine slows all alike."""
    times = {name: [] for name in candidates}
    for name, fn in candidates.items():
        fn()  # warm-up: first-call allocations and thread-pool start
    for _ in range(repeats):
        for name, fn in candidates.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * statistics.median(t) for name, t in times.items()}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    cv2.setNumThreads(args.threads)
    torch.set_num_threads(args.threads)
    calib = make_calibration(frame_size=(640, 480), rectified_size=(640, 480))
    w, h = calib.frame_size

    for side in ("left", "right"):
        view = getattr(calib, side)
        grid = rectification_grid(view, calib.frame_size, calib.rectified_size)[0].numpy()
        valid = rectification_valid(view, calib.frame_size, calib.rectified_size)[0, 0].numpy()
        map_x, map_y = cv2.initUndistortRectifyMap(view.K, view.dist, view.R_rect, view.P_rect[:, :3],
                                                   calib.rectified_size, cv2.CV_32FC1)
        error = np.hypot(grid[..., 0] - (w - 1 - map_x), grid[..., 1] - map_y)[valid]
        print(f"grid vs cv2.initUndistortRectifyMap, {side}: max {error.max():.2e} px, "
              f"median {np.median(error):.2e} px over {valid.sum()} valid px ({valid.mean():.0%})")

    rectifier = Rectifier(calib)
    remap = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    frame_f32 = smooth_frame(calib.frame_size)
    frame_u8 = np.round(frame_f32 * 255).astype(np.uint8)
    frame_t = torch.from_numpy(frame_f32).permute(2, 0, 1)[None].contiguous()
    with torch.no_grad():
        reference = [v[0].permute(1, 2, 0).numpy() for v in rectifier(frame_t)]
    for side, ref, got, valid in zip(("left", "right"), reference, remap(frame_f32), remap.valid_masks()):
        print(f"cv2.remap (float32) vs torch Rectifier, {side}: max {np.abs(got - ref)[valid].max():.2e} "
              f"on valid px, {np.abs(got - ref).max():.2e} on all px")

    with tempfile.TemporaryDirectory() as folder:
        path = export_onnx(rectifier, Path(folder) / "rectify.onnx")
        options = ort.SessionOptions()
        options.intra_op_num_threads = args.threads
        options.inter_op_num_threads = 1
        session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    frame_nchw = frame_t.numpy()
    onnx_left = session.run(["left"], {"frame": frame_nchw})[0][0].transpose(1, 2, 0)
    print(f"onnxruntime vs torch Rectifier, left: max {np.abs(onnx_left - reference[0]).max():.2e}")

    map_fixed = [cv2.convertMaps(mx, my, cv2.CV_16SC2) for mx, my in (remap.left, remap.right)]

    def onnx_from_u8():
        nchw = (frame_u8.transpose(2, 0, 1)[None].astype(np.float32)) / 255.0
        return session.run(None, {"frame": nchw})

    def torch_sampling_only(grids=rectifier.grids()):
        from mirrorstereo.rectify import sample_view
        with torch.no_grad():
            return [sample_view(frame_t, g.float()) for g in grids]

    def torch_forward():
        with torch.no_grad():
            return rectifier(frame_t)

    def torch_forward_autograd():
        return rectifier(frame_t)

    timings = {
        "cv2.remap float32 maps, uint8 frame (RemapRectifier)": lambda: remap(frame_u8),
        "cv2.remap float32 maps, float32 frame": lambda: remap(frame_f32),
        "cv2.remap CV_16SC2 fixed-point maps, uint8 (1/32 px)": lambda: [
            cv2.remap(frame_u8, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT) for m1, m2 in map_fixed],
        "onnxruntime, float32 NCHW frame": lambda: session.run(None, {"frame": frame_nchw}),
        "onnxruntime incl. uint8 HWC -> float32 NCHW": onnx_from_u8,
        "torch grid_sample, precomputed grids": torch_sampling_only,
        "torch Rectifier.forward, no_grad (cached grid)": torch_forward,
        "torch Rectifier.forward, autograd on (grid rebuilt in float64)": torch_forward_autograd,
    }
    print(f"median ms per frame (both views), {w}x{h}, {args.threads} threads, {args.repeats} runs:")
    for name, ms in median_ms(timings, args.repeats).items():
        print(f"  {ms:8.2f}  {name}")


if __name__ == "__main__":
    main()
