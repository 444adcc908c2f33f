"""Memory soak of the per-frame pipeline: many frames through :func:`mirrorstereo.recon.reconstruct_frame`,
resident memory sampled as it goes.

A long-running edge process must not grow: after a warm-up (allocator pools, OpenCV buffers, lazily built
caches), resident memory should stay flat. The streaming runtime calls the same :func:`soak_frames` with
its own per-frame step. Run it with::

    python -m mirrorstereo.eval.soak --frames 1000

(default: the shipped example frame and calibration under ``examples/default``, SGM, a little sensor noise
per frame so that no two frames are equal). Resident memory comes from ``/proc/self/statm`` (Linux).

Example:
    >>> import numpy as np
    >>> result = soak_frames(lambda frame: frame.sum(), np.zeros((8, 8, 3), np.uint8), frames=6, warmup=2,
    ...                      noise_sigma=0.0, log=None)
    >>> result.frames, len(result.rss_mib) >= 2
    (6, True)
"""

from __future__ import annotations

import argparse
import gc
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirrorstereo.check import InputError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "default"


def resident_mib() -> float:
    """Resident set size of this process, MiB (``/proc/self/statm``; Linux only)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except OSError as err:
        raise InputError(f"/proc/self/statm: resident memory is not available here ({err.__class__.__name__})") from None
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass(frozen=True)
class SoakResult:
    """What :func:`soak_frames` measured.

    Attributes:
        frames: frames processed after the warm-up.
        warmup: frames processed before the baseline sample.
        rss_mib: resident memory samples, MiB; the first is the baseline after the warm-up, the last after the
            final frame.
        growth_mib: last sample minus the baseline, MiB.
        max_growth_mib: largest sample minus the baseline, MiB.
        seconds_per_frame: median wall time per frame, s.
    """

    frames: int
    warmup: int
    rss_mib: tuple[float, ...]
    growth_mib: float
    max_growth_mib: float
    seconds_per_frame: float


def soak_frames(step: Callable[[np.ndarray], object], frame_bgr: np.ndarray, frames: int, warmup: int = 20,
                sample_every: int = 50, noise_sigma: float = 2.0, seed: int = 0,
                log: Callable[[str], None] | None = print) -> SoakResult:
    """Run ``step`` on ``warmup + frames`` noisy copies of ``frame_bgr`` and sample resident memory.

    Args:
        step: the per-frame work, called with an (H, W, 3) uint8 BGR frame; its result is dropped.
        frame_bgr: (H, W, 3) uint8 BGR base frame.
        frames: frames after the warm-up, >= 1.
        warmup: frames before the baseline sample.
        sample_every: frames between memory samples.
        noise_sigma: Gaussian noise added to each frame, grey levels (0: every frame is the base frame).
        seed: noise seed.
        log: where progress lines go (None: silent).
    """
    if frames < 1 or warmup < 0 or sample_every < 1:
        raise InputError(f"soak: expected frames >= 1, warmup >= 0, sample_every >= 1, got {frames}, {warmup}, "
                         f"{sample_every}")
    rng = np.random.default_rng(seed)
    base = frame_bgr.astype(np.float32)
    noisy = np.empty_like(base)  # reused: the soak must not measure its own allocations
    frame = np.empty_like(frame_bgr)

    def next_frame() -> np.ndarray:
        if noise_sigma <= 0:
            return frame_bgr
        rng.standard_normal(out=noisy, dtype=np.float32)
        np.multiply(noisy, noise_sigma, out=noisy)
        np.add(noisy, base, out=noisy)
        np.clip(noisy, 0, 255, out=noisy)
        np.rint(noisy, out=noisy)
        frame[...] = noisy
        return frame

    for _ in range(warmup):
        step(next_frame())
    gc.collect()
    samples = [resident_mib()]
    if log:
        log(f"soak: after {warmup} warm-up frames, resident {samples[0]:.1f} MiB")
    times = []
    for i in range(1, frames + 1):
        current = next_frame()
        t0 = time.perf_counter()
        step(current)
        times.append(time.perf_counter() - t0)
        if i % sample_every == 0 or i == frames:
            gc.collect()
            samples.append(resident_mib())
            if log:
                log(f"soak: frame {i:>5}/{frames}: resident {samples[-1]:.1f} MiB "
                    f"({samples[-1] - samples[0]:+.2f} MiB), {1e3 * float(np.median(times)):.0f} ms/frame")
    return SoakResult(frames, warmup, tuple(samples), samples[-1] - samples[0], max(samples) - samples[0],
                      float(np.median(times)))


def reconstruct_step(frame_path: str | os.PathLike, calib_path: str | os.PathLike, matcher: str = "sgm",
                     near_mm: float | None = None):
    """(step, base frame): :func:`~mirrorstereo.recon.reconstruct_frame` with a RemapRectifier built once
    from the calibration (the torch rectifier evaluates the maps, then only numpy and OpenCV run)."""
    import warnings

    from mirrorstereo.io import read_image
    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.recon import max_disparity_px, reconstruct_frame
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.rig.calibration import load_calibration
    from mirrorstereo.runtime.remap import RemapRectifier

    calib = load_calibration(calib_path)
    frame = read_image(frame_path)
    rectifier = RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size)
    config = MatcherConfig(name=matcher, max_disparity_px=max_disparity_px(calib, near_mm))

    def step(frame_bgr: np.ndarray):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a noisy frame may hold no object: not the point
            return reconstruct_frame(frame_bgr, calib, config, rectifier)

    return step, frame


def edge_step(frame_path: str | os.PathLike, bundle_dir: str | os.PathLike
              ) -> tuple[Callable[[np.ndarray], object], np.ndarray]:
    """(step, frame) for :func:`soak_frames` through the edge runtime: one
    :class:`~mirrorstereo.runtime.pipeline.EdgePipeline` call (remap, SGM, fill, refine.onnx, depth,
    cloud, segments, measurements) per frame, as ``mirrorstereo stream`` runs it."""
    from mirrorstereo.io import read_image
    from mirrorstereo.runtime.bundle import Bundle
    from mirrorstereo.runtime.pipeline import EdgePipeline

    pipeline = EdgePipeline(Bundle.load(bundle_dir))
    return pipeline, read_image(frame_path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mirrorstereo.eval.soak", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames after the warm-up (default 1000)")
    parser.add_argument("--warmup", type=int, default=20)
    parser.add_argument("--frame", default=str(EXAMPLE / "frame.png"))
    parser.add_argument("--calib", default=str(EXAMPLE / "rig-calib.yaml"))
    parser.add_argument("--matcher", choices=["sad", "ssd", "sgm", "graphcut"], default="sgm")
    parser.add_argument("--limit-mib", type=float, default=5.0, help="allowed growth after the warm-up (default 5)")
    parser.add_argument("--bundle", default=None,
                        help="run the streaming edge runtime (EdgePipeline with refine.onnx) of this bundle "
                             "instead (its own calibration; --calib and --matcher are ignored)")
    args = parser.parse_args(argv)
    if args.bundle is not None:
        step, frame = edge_step(args.frame, args.bundle)
    else:
        step, frame = reconstruct_step(args.frame, args.calib, args.matcher)
    result = soak_frames(step, frame, args.frames, args.warmup)
    verdict = "ok" if result.growth_mib < args.limit_mib else "FAIL"
    print(f"soak: {result.frames} frames after {result.warmup} warm-up: resident growth {result.growth_mib:+.2f} MiB "
          f"(max {result.max_growth_mib:+.2f}), limit {args.limit_mib} MiB: {verdict}; "
          f"{1e3 * result.seconds_per_frame:.0f} ms/frame")
    return 0 if verdict == "ok" else 1


if __name__ == "__main__":
    raise SystemExit(main())
