"""RefineNet checkpoint -> ONNX: a static-size and a dynamic-size ``refine.onnx``, optional INT8.

The graph's format is :class:`~mirrorstereo.refine.net.RefineNet`'s: inputs ``left`` (B, 3, H, W) float32
RGB in [0, 1], ``disparity`` (B, 1, H, W) float32 px, ``valid`` (B, 1, H, W) float32 in {0, 1}; output
``refined`` (B, 1, H, W) float32 px. The static file fixes B = 1 and the traced (H, W); the dynamic one
leaves B, H and W symbolic (the padding to a multiple of 8 is part of the graph).

Torch 2.13's default exporter (torch.export) needs onnxscript, which the project does not depend on;
the TorchScript exporter (``dynamo=False``) exports this graph (convolutions, Pad, Resize, DepthToSpace,
Where) exactly.

Example:
    >>> import tempfile, pathlib
    >>> net = RefineNet(max_disparity_px=16.0, channels=(4, 8, 8), context_dilations=(1,))
    >>> path = export_onnx(net, pathlib.Path(tempfile.mkdtemp()) / "refine.onnx", size=(40, 24), dynamic=True)
    >>> parity(path, net, size=(37, 21)) < 1e-3  # max |onnxruntime - torch| px at another size
    True
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from mirrorstereo.check import InputError
from mirrorstereo.io.atomic import atomic_path
from mirrorstereo.refine.net import RefineNet

INPUT_NAMES = ("left", "disparity", "valid")
OUTPUT_NAME = "refined"


def load_refinenet(checkpoint: str | os.PathLike, trusted: bool = False) -> RefineNet:
    """The bare :class:`RefineNet` of a training checkpoint (``last.ckpt`` / ``best-*.ckpt``), in eval mode.

    Args:
        checkpoint: a RefineModule checkpoint.
        trusted: False: load with ``torch.load(weights_only=True)``, which refuses arbitrary pickled
            objects (LightningCLI runs store plain values and load this way); True: allow them (a module
            built in Python pickles e.g. its optimiser class), only for files you trust.

    Raises:
        InputError: the file is missing, holds objects that need ``trusted``, or is not a RefineModule
            checkpoint.
    """
    import pickle

    path = Path(checkpoint)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=not trusted)
    except pickle.UnpicklingError as err:
        raise InputError(f"{path}: checkpoint holds pickled objects; load it with trusted=True only if you trust "
                         f"the file ({str(err).splitlines()[0]})") from err
    spec = state.get("refine_net") if isinstance(state, dict) else None
    if not spec or "init_args" not in spec:
        raise InputError(f"{path}: not a RefineModule checkpoint (no 'refine_net' entry)")
    net = RefineNet(**spec["init_args"])
    weights = {k[len("net."):]: v for k, v in state["state_dict"].items() if k.startswith("net.")}
    net.load_state_dict(weights)
    return net.eval()


def example_inputs(size: tuple[int, int], max_disparity_px: float, seed: int = 0, batch: int = 1
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random (left, disparity, valid) of (w, h) ``size`` in the network's input format, for tracing and
    parity checks (about a third of the pixels invalid, as after a left-right check)."""
    width, height = size
    generator = torch.Generator().manual_seed(seed)
    left = torch.rand(batch, 3, height, width, generator=generator)
    disparity = torch.rand(batch, 1, height, width, generator=generator) * max_disparity_px
    valid = (torch.rand(batch, 1, height, width, generator=generator) > 0.3).float()
    return left, disparity, valid


def export_onnx(net: RefineNet, path: str | os.PathLike, size: tuple[int, int] = (320, 240), dynamic: bool = False,
                opset: int = 17) -> Path:
    """Write ``net`` as ONNX and check the file with ``onnx.checker``.

    Args:
        net: the network (exported in eval mode; its training flag is restored afterwards).
        path: target ``.onnx`` file, written atomically.
        size: (w, h) traced, px; the static file accepts only this size and batch 1.
        dynamic: True: batch, height and width are symbolic (``batch``, ``height``, ``width``).
        opset: ONNX opset version.

    Returns:
        the path written.
    """
    import onnx

    path = Path(path)
    example = example_inputs(size, net.max_disparity_px)
    axes = None
    if dynamic:
        axes = {name: {0: "batch", 2: "height", 3: "width"} for name in INPUT_NAMES + (OUTPUT_NAME,)}
    was_training = net.training
    net.eval()
    try:
        with atomic_path(path) as tmp, warnings.catch_warnings(), torch.no_grad():
            # The TorchScript exporter is deprecated in torch 2.13 but needs no onnxscript (see module doc).
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            warnings.filterwarnings("ignore", category=UserWarning, module=r"torch\.onnx.*")
            torch.onnx.export(net, example, str(tmp), dynamo=False, input_names=list(INPUT_NAMES),
                              output_names=[OUTPUT_NAME], dynamic_axes=axes, opset_version=opset,
                              do_constant_folding=True)
            onnx.checker.check_model(str(tmp), full_check=True)
    finally:
        net.train(was_training)
    return path


def session(path: str | os.PathLike, threads: int = 2):
    """An onnxruntime CPU session with ``threads`` intra-op threads (one inter-op thread)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def run_onnx(sess, left: np.ndarray, disparity: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Run a refine session on (B, 3, H, W), (B, 1, H, W), (B, 1, H, W) float32 arrays; (B, 1, H, W) px."""
    arrays = (left, disparity, valid)
    feed = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in zip(INPUT_NAMES, arrays)}
    return sess.run([OUTPUT_NAME], feed)[0]


def parity(path: str | os.PathLike, net: RefineNet, size: tuple[int, int], seed: int = 1, batch: int = 1) -> float:
    """Largest |onnxruntime - torch| disparity, px, on random inputs of (w, h) ``size``."""
    inputs = example_inputs(size, net.max_disparity_px, seed, batch)
    was_training = net.training
    net.eval()
    with torch.no_grad():
        expected = net(*inputs).numpy()
    net.train(was_training)
    got = run_onnx(session(path), *(t.numpy() for t in inputs))
    return float(np.max(np.abs(got - expected)))


def quantize_int8(source: str | os.PathLike, target: str | os.PathLike,
                  calibration: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None) -> Path:
    """INT8 copy of a refine ONNX file.

    Args:
        source: float32 ONNX file.
        target: where the INT8 file goes.
        calibration: None: dynamic quantisation (int8 weights, activations quantised at run time);
            else (left, disparity, valid) float32 arrays in the network's format, for static QDQ
            quantisation with per-channel weights.

    Returns:
        the path written.
    """
    from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType, quantize_dynamic,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    target = Path(target)
    with atomic_path(target) as tmp:
        prepared = tmp.with_name(tmp.stem + "-prep.onnx")
        quant_pre_process(str(source), str(prepared), skip_symbolic_shape=True)
        try:
            if calibration is None:
                quantize_dynamic(str(prepared), str(tmp), weight_type=QuantType.QInt8)
            else:
                feeds = [dict(zip(INPUT_NAMES, (np.asarray(a, np.float32) for a in item))) for item in calibration]

                class _Reader(CalibrationDataReader):
                    def __init__(self) -> None:
                        self._items = iter(feeds)

                    def get_next(self):
                        return next(self._items, None)

                quantize_static(str(prepared), str(tmp), _Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                                activation_type=QuantType.QInt8, weight_type=QuantType.QInt8)
        finally:
            prepared.unlink(missing_ok=True)
    return target


def export_refine(checkpoint: str | os.PathLike, out_dir: str | os.PathLike, size: tuple[int, int] = (320, 240),
                  parity_size: tuple[int, int] = (257, 181), trusted: bool = False) -> dict[str, object]:
    """Export a training checkpoint: ``refine.onnx`` (static, batch 1 at ``size``) and
    ``refine_dynamic.onnx`` (any batch and size), each checked against torch.

    Args:
        checkpoint: a RefineModule checkpoint.
        out_dir: folder for the files (created).
        size: (w, h) of the static file, px (the rectified view size of the target rig).
        parity_size: (w, h) at which the dynamic file is checked, px: deliberately not the traced size.
        trusted: see :func:`load_refinenet`.

    Returns:
        {"static": path, "dynamic": path, "static_parity_px": float, "dynamic_parity_px": float,
        "max_disparity_px": float}.
    """
    net = load_refinenet(checkpoint, trusted)
    out_dir = Path(out_dir)
    static = export_onnx(net, out_dir / "refine.onnx", size, dynamic=False)
    dynamic = export_onnx(net, out_dir / "refine_dynamic.onnx", size, dynamic=True)
    return {"static": static, "dynamic": dynamic, "static_parity_px": parity(static, net, size),
            "dynamic_parity_px": parity(dynamic, net, parity_size, batch=2),
            "max_disparity_px": net.max_disparity_px}


def simulated_calibration(size: tuple[int, int], max_disparity_px: float, pairs: int = 16, base_seed: int = 5_000_000
                          ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Network inputs of ``pairs`` simulated pairs (SGM, scanline fill), batch 1 each, for :func:`quantize_int8`.

    The seeds start far from the training and validation defaults (0 and 1 000 000).
    """
    import math

    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.refine.data import PairDataset

    matcher = MatcherConfig(name="sgm", max_disparity_px=int(math.ceil(max_disparity_px)))
    data = PairDataset(base_seed, pairs, size, int(max_disparity_px), matcher)
    return [tuple(t[None].numpy() for t in data[i][:3]) for i in range(pairs)]
