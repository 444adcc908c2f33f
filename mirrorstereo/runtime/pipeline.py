"""The edge pipeline over a bundle: raw frame -> remap rectify -> match -> fill -> refine.onnx -> depth ->
point cloud -> segments and measurements. numpy, OpenCV and onnxruntime only (no torch).

It is :func:`~mirrorstereo.recon.pipeline.reconstruct_frame` with the bundle's rectifier, matcher settings,
hole filling and refine model injected, so the edge and the library compute the same thing.

Example:
    >>> import numpy as np
    >>> pipeline = EdgePipeline(bundle)  # doctest: +SKIP
    >>> result = pipeline(frame_bgr)  # doctest: +SKIP
    >>> result.refined, sorted(result.timings_s)  # doctest: +SKIP
    (True, ['depth', 'fill', 'match', 'measure', 'rectify', 'refine', 'segment'])
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from mirrorstereo.check import InputError
from mirrorstereo.recon.cloud import DepthModel, default_depth_model
from mirrorstereo.recon.pipeline import Reconstruction, reconstruct_frame
from mirrorstereo.runtime.bundle import Bundle, ModelKind

FRAME_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class EdgePipeline:
    """Reconstruct raw frames with a loaded :class:`~mirrorstereo.runtime.bundle.Bundle`.

    Args:
        bundle: the loaded bundle.
        refine: False: the classical result (no refine model runs).
        model: which refine model (``auto``: the static one at the rectified size).
        depth_model: None: ``traced`` where the bundle's calibration has a rig fit, else ``pinhole``, as
            ``mirrorstereo reconstruct`` and ``stream`` take it (the traced depth costs about 16 ms a frame more
            than the pinhole's at the default bundle's 360x528 on 2 cores, 3 ms at the fast bundle's 180x264).
    """

    def __init__(self, bundle: Bundle, refine: bool = True, model: ModelKind = "auto",
                 depth_model: DepthModel | None = None) -> None:
        self.bundle = bundle
        self.refiner = bundle.refiner(model) if refine else None
        self.depth_model = depth_model or default_depth_model(bundle.calib)

    @property
    def refine(self) -> bool:
        """Whether the learned refinement runs."""
        return self.refiner is not None

    def __call__(self, frame_bgr: np.ndarray, **options) -> Reconstruction:
        """One raw frame, (H, W, 3) uint8 BGR at the bundle's frame size -> :class:`Reconstruction`.

        ``options`` go to :func:`reconstruct_frame` (``segmentation``, ``measure``, ``objects``, ...;
        ``depth_model`` overrides the pipeline's).
        """
        bundle = self.bundle
        options.setdefault("depth_model", self.depth_model)
        return reconstruct_frame(frame_bgr, bundle.calib, bundle.matcher, bundle.rectifier, refine=self.refiner,
                                 fill=bundle.fill, **options)


def read_frames(source: str | os.PathLike, limit: int | None = None) -> Iterator[tuple[str, np.ndarray]]:
    """(name, (H, W, 3) uint8 BGR frame) from a folder of images (sorted by name) or a video file.

    Raises:
        InputError: the source is missing, an empty folder, an unreadable image or a video OpenCV cannot open.
    """
    from mirrorstereo.io import read_image

    source = Path(source)
    count = 0
    if source.is_dir():
        paths = sorted(p for p in source.iterdir() if p.suffix.lower() in FRAME_SUFFIXES and p.is_file())
        if not paths:
            raise InputError(f"{source}: no frames ({', '.join(FRAME_SUFFIXES)}) in the folder")
        for path in paths:
            if limit is not None and count >= limit:
                return
            yield path.name, read_image(path)
            count += 1
        return
    if not source.is_file():
        raise InputError(f"{source}: no such folder or video file")
    capture = cv2.VideoCapture(str(source))
    try:
        if not capture.isOpened():
            raise InputError(f"{source}: OpenCV cannot open it as a video")
        while limit is None or count < limit:
            ok, frame = capture.read()
            if not ok:
                break
            yield f"frame_{count:06d}", frame
            count += 1
        if count == 0:
            raise InputError(f"{source}: the video holds no readable frame")
    finally:
        capture.release()
