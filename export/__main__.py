"""``python -m export refine CHECKPOINT --out DIR [--size 320x240] [--int8]``: RefineNet to ONNX;
``python -m export bundle CKPT --calib rig-calib.yaml --out DIR [--int8]``: a deployable bundle
(:func:`mirrorstereo.refine.export.export_bundle`).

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
    bundle = commands.add_parser("bundle", help="checkpoint or refine.pt + rig calibration -> deployable bundle")
    bundle.add_argument("checkpoint", help="a RefineModule checkpoint (.ckpt) or a refine.pt weights file")
    bundle.add_argument("--calib", required=True, help="rig calibration file (rig-calib.yaml)")
    bundle.add_argument("--out", required=True, help="bundle folder (replaced as a whole at the end)")
    bundle.add_argument("--int8", action="store_true", help="also write refine_int8.onnx (from the dynamic model)")
    bundle.add_argument("--fill", choices=["scanline", "wls", "none"], default="scanline",
                        help="hole filling before refinement, as in training (default scanline)")
    bundle.add_argument("--near-mm", type=float, default=None,
                        help="nearest depth of the rig's disparity range, mm (default: recon.NEAR_MM, 330)")
    bundle.add_argument("--scale", type=float, default=1.0,
                        help="rectified size against the calibration's, e.g. 0.5 for a half-resolution bundle")
    bundle.add_argument("--train-config", default=None,
                        help="the training config (configs/train/NAME.yaml): its data.matcher settings and fill are "
                             "used, with the disparity range of the rig")
    bundle.add_argument("--margin", default=None,
                        help="logit margin a measured pixel's regressed value needs over its own: a number, or "
                             "'auto' to choose it on the --train-config's validation pairs (default: the network's)")
    bundle.add_argument("--trusted", action="store_true",
                        help="allow pickled objects in the checkpoint (only for files you trust)")
    args = parser.parse_args(argv)
    if args.command == "bundle":
        return _bundle(args)
    from mirrorstereo.refine.export import export_refine, quantisation_pairs, quantize_int8

    try:
        result = export_refine(args.checkpoint, args.out, args.size, trusted=args.trusted)
        if args.int8:
            calibration = quantisation_pairs(args.size, result["max_disparity_px"], names=result["input_names"])
            result["int8"] = quantize_int8(result["static"], result["static"].with_name("refine_int8.onnx"),
                                           calibration)
    except MirrorStereoError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for key, value in result.items():
        print(f"{key}: {value:.2e}" if key in ("static_parity_px", "dynamic_parity_px") else f"{key}: {value}")
    return 0


def _training_matcher(args: argparse.Namespace):
    """The matcher and fill of a training config, over the bundle rig's disparity range."""
    import dataclasses

    from mirrorstereo.check import ConfigError
    from mirrorstereo.config import from_mapping
    from mirrorstereo.io.yamlio import load_yaml
    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.recon import max_disparity_px
    from mirrorstereo.rig.calibration import load_calibration

    data = load_yaml(args.train_config)
    settings = data.get("data", {}) if isinstance(data, dict) else {}
    if not isinstance(settings.get("matcher"), dict):
        raise ConfigError(f"{args.train_config}: data.matcher: expected the matcher settings the model was trained on")
    matcher = from_mapping(MatcherConfig, settings["matcher"], str(args.train_config), "data.matcher")
    calib = load_calibration(args.calib)
    if args.scale != 1.0:
        calib = calib.rescaled(args.scale)
    matcher = dataclasses.replace(matcher, max_disparity_px=max_disparity_px(calib, args.near_mm))
    return matcher, settings.get("fill", args.fill)


def _validation_batches(train_config: str):
    """The validation DataLoader of a training config (its cached pairs, generated if missing)."""
    from mirrorstereo.check import ConfigError
    from mirrorstereo.config import from_mapping
    from mirrorstereo.io.yamlio import load_yaml
    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.refine.lightning import RefineDataModule

    data = load_yaml(train_config)
    settings = dict(data.get("data", {})) if isinstance(data, dict) else {}
    if "matcher" in settings:
        settings["matcher"] = from_mapping(MatcherConfig, settings["matcher"], str(train_config), "data.matcher")
    try:
        module = RefineDataModule(**settings)
    except TypeError as err:
        raise ConfigError(f"{train_config}: data: {err}") from None
    module.prepare_data()
    return module.val_dataloader()


def _margin(args: argparse.Namespace, net) -> dict | None:
    """Apply --margin to ``net``; returns what to record in bundle.json (None: nothing was set)."""
    from mirrorstereo.check import ConfigError
    from mirrorstereo.refine.calibrate import choose_regressed_margin

    if args.margin is None:
        return None
    if args.margin == "auto":
        if not args.train_config:
            raise ConfigError("--margin auto: needs --train-config (its validation pairs choose the margin)")
        margin, table = choose_regressed_margin(net, _validation_batches(args.train_config))
        print("regressed margin on the validation pairs (pooled bad-2 %): "
              + ", ".join(f"{m:g}: {b:.2f}" for m, b in table.items()) + f" -> {margin:g}")
        net.set_regressed_margin(margin)
        return {"value": margin, "chosen_on": str(args.train_config), "val_bad2_pct": {str(m): round(b, 3)
                                                                                       for m, b in table.items()}}
    try:
        net.set_regressed_margin(float(args.margin))
    except (ValueError, MirrorStereoError):
        raise ConfigError(f"--margin: expected a finite number >= 0 or 'auto', got {args.margin!r}") from None
    return {"value": net.regressed_margin}


def _bundle(args: argparse.Namespace) -> int:
    from mirrorstereo.refine.export import export_bundle, load_network

    try:
        matcher, fill = _training_matcher(args) if args.train_config else (None, args.fill)
        net = load_network(args.checkpoint, args.trusted)
        margin = _margin(args, net)
        export_bundle(net, args.calib, args.out, int8=args.int8, matcher=matcher, fill=fill,
                      near_mm=args.near_mm, trusted=args.trusted, log=print, scale=args.scale,
                      extra=None if margin is None else {"regressed_margin": margin})
    except MirrorStereoError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
