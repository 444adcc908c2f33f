"""``python -m export refine CHECKPOINT --out DIR [--size 320x240] [--int8]``: RefineNet to ONNX.

Writes ``refine.onnx`` (static, batch 1 at --size) and ``refine_dynamic.onnx`` (any batch and size),
prints the torch/onnxruntime parity of each; --int8 adds ``refine_int8.onnx`` (static QDQ quantisation
calibrated on 16 simulated pairs; on the project's CPU it was no faster than float32, see the report).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from mirrorstereo.check import MirrorStereoError


def _size(text: str) -> tuple[int, int]:
    width, _, height = text.lower().partition("x")
    return int(width), int(height)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m export", description="Export trained models.")
    commands = parser.add_subparsers(dest="command", required=True)
    refine = commands.add_parser("refine", help="RefineNet checkpoint -> refine.onnx (static and dynamic)")
    refine.add_argument("checkpoint", help="a RefineModule checkpoint (runs/.../checkpoints/*.ckpt)")
    refine.add_argument("--out", required=True, help="output folder")
    refine.add_argument("--size", type=_size, default=(320, 240), help="static input size WxH (default 320x240)")
    refine.add_argument("--int8", action="store_true", help="also write refine_int8.onnx (static INT8)")
    refine.add_argument("--trusted", action="store_true",
                        help="allow pickled objects in the checkpoint (only for files you trust)")
    args = parser.parse_args(argv)
    from mirrorstereo.refine.export import export_refine, quantize_int8, simulated_calibration

    try:
        result = export_refine(args.checkpoint, args.out, args.size, trusted=args.trusted)
        if args.int8:
            calibration = simulated_calibration(args.size, result["max_disparity_px"])
            result["int8"] = quantize_int8(result["static"], result["static"].with_name("refine_int8.onnx"),
                                           calibration)
    except MirrorStereoError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for key, value in result.items():
        print(f"{key}: {value:.2e}" if key in ("static_parity_px", "dynamic_parity_px") else f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
