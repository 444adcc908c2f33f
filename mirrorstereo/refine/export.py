"""RefineNet checkpoint -> ONNX: a static-size and a dynamic-size ``refine.onnx``, optional INT8.

The graph's format is :class:`~mirrorstereo.refine.net.RefineNet`'s: inputs named by ``net.input_names``
(``left`` (B, 3, H, W) float32 RGB in [0, 1], ``disparity`` (B, 1, H, W) float32 px, ``valid`` (B, 1, H, W)
float32 in {0, 1}, and ``error`` (B, 1, H, W) in [0, 1] for a network with ``error_input``; the features of
:mod:`mirrorstereo.match.refine_input`); output ``refined`` (B, 1, H, W) float32 px. The static file fixes B = 1 and the traced (H, W); the dynamic one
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
from mirrorstereo.io.atomic import atomic_path, check_writable
from mirrorstereo.refine.net import RefineNet

from mirrorstereo.match.refine_input import OUTPUT_NAME

INPUT_NAMES = ("left", "disparity", "valid")  # the inputs every RefineNet takes; see RefineNet.input_names
WEIGHTS_FORMAT = "mirrorstereo-refinenet"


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
        import zipfile

        if not zipfile.is_zipfile(path):  # torch >= 1.6 writes a zip: this is a damaged or foreign file
            raise InputError(f"{path}: not a readable torch file ({_first_line(err)})") from None
        raise InputError(f"{path}: checkpoint holds pickled objects; load it with trusted=True only if you trust "
                         f"the file ({_first_line(err)})") from err
    except Exception as err:  # torch raises zip, EOF and runtime errors for an empty, cut or foreign file
        raise InputError(f"{path}: not a readable torch file ({_first_line(err)})") from None
    spec = state.get("refine_net") if isinstance(state, dict) else None
    if not isinstance(spec, dict) or not isinstance(spec.get("init_args"), dict) \
            or not isinstance(state.get("state_dict"), dict):
        raise InputError(f"{path}: not a RefineModule checkpoint (no 'refine_net' entry)")
    try:
        net = RefineNet(**spec["init_args"])
    except (TypeError, ValueError) as err:
        raise InputError(f"{path}: refine_net.init_args: {_first_line(err)}") from None
    weights = {k[len("net."):]: v for k, v in state["state_dict"].items() if k.startswith("net.")}
    try:
        net.load_state_dict(weights)
    except RuntimeError as err:
        raise InputError(f"{path}: weights do not fit RefineNet({spec['init_args']}): {_first_line(err)}") from None
    return net.eval()


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0][:200] if text else type(err).__name__


def save_weights(net: RefineNet, path: str | os.PathLike) -> Path:
    """Write the bare network (``init_args`` and ``state_dict``, no optimiser or trainer state) to a small
    ``refine.pt`` that :func:`load_weights` reads back; atomic.

    The same network gives the same bytes: saved to a file, torch names the archive's folder after the
    file, and the atomic write's temporary name is random; through a buffer the name is fixed.
    """
    import io

    path = Path(path)
    state = {"format": WEIGHTS_FORMAT, "init_args": dict(net.init_args),
             "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}}
    buffer = io.BytesIO()
    torch.save(state, buffer)
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(buffer.getvalue())
    return path


def load_weights(path: str | os.PathLike) -> RefineNet:
    """The :class:`RefineNet` of a :func:`save_weights` file, in eval mode (loaded with ``weights_only``).

    Raises:
        InputError: the file is missing, unreadable, or not a RefineNet weights file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: weights file not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises pickle, zip and runtime errors for a damaged file
        raise InputError(f"{path}: not a readable torch file ({str(err).splitlines()[0] if str(err) else type(err).__name__})"
                         ) from err
    if not isinstance(state, dict) or state.get("format") != WEIGHTS_FORMAT:
        raise InputError(f"{path}: not a RefineNet weights file (no format {WEIGHTS_FORMAT!r})")
    net = RefineNet(**state["init_args"])
    try:
        net.load_state_dict(state["state_dict"])
    except RuntimeError as err:
        raise InputError(f"{path}: weights do not fit RefineNet{tuple(state['init_args'].values())}: "
                         f"{str(err).splitlines()[0]}") from err
    return net.eval()


def example_inputs(size: tuple[int, int], max_disparity_px: float, seed: int = 0, batch: int = 1,
                   names: tuple[str, ...] = INPUT_NAMES) -> tuple[torch.Tensor, ...]:
    """Random inputs ``names`` (default: left, disparity, valid) of (w, h) ``size`` in the network's input
    format, for tracing and parity checks (about a third of the pixels invalid, as after a left-right check)."""
    width, height = size
    generator = torch.Generator().manual_seed(seed)
    left = torch.rand(batch, 3, height, width, generator=generator)
    disparity = torch.rand(batch, 1, height, width, generator=generator) * max_disparity_px
    valid = (torch.rand(batch, 1, height, width, generator=generator) > 0.3).float()
    error = torch.rand(batch, 1, height, width, generator=generator) * 0.2
    candidates = torch.rand(batch, 2, height, width, generator=generator) * max_disparity_px
    planes = {"left": left, "disparity": disparity, "valid": valid, "error": error, "candidates": candidates}
    return tuple(planes[name] for name in names)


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
    names = tuple(net.input_names)
    example = example_inputs(size, net.max_disparity_px, names=names)
    axes = None
    if dynamic:
        axes = {name: {0: "batch", 2: "height", 3: "width"} for name in names + (OUTPUT_NAME,)}
    was_training = net.training
    net.eval()
    try:
        with atomic_path(path) as tmp, warnings.catch_warnings(), torch.no_grad():
            # The TorchScript exporter is deprecated in torch 2.13 but needs no onnxscript (see module doc).
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            warnings.filterwarnings("ignore", category=UserWarning, module=r"torch\.onnx.*")
            torch.onnx.export(net, example, str(tmp), dynamo=False, input_names=list(names),
                              output_names=[OUTPUT_NAME], dynamic_axes=axes, opset_version=opset,
                              do_constant_folding=True)
            onnx.checker.check_model(str(tmp), full_check=True)
    finally:
        net.train(was_training)
    return path


def session(path: str | os.PathLike, threads: int = 2):
    """An onnxruntime CPU session for a model run on its own: :func:`~mirrorstereo.runtime.bundle.onnx_session`
    with onnxruntime's default spinning thread pool."""
    from mirrorstereo.runtime.bundle import onnx_session

    return onnx_session(path, threads, spin=True)


def run_onnx(sess, *arrays: np.ndarray) -> np.ndarray:
    """Run a refine session on its inputs in the session's order (left (B, 3, H, W), disparity, valid
    (, error) (B, 1, H, W) float32); returns (B, 1, H, W) px."""
    names = [i.name for i in sess.get_inputs()]
    if len(arrays) != len(names):
        raise InputError(f"refine model takes {len(names)} inputs {names}, got {len(arrays)} arrays")
    feed = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in zip(names, arrays)}
    return sess.run([OUTPUT_NAME], feed)[0]


def parity(path: str | os.PathLike, net: RefineNet, size: tuple[int, int], seed: int = 1, batch: int = 1) -> float:
    """Largest |onnxruntime - torch| disparity, px, on random inputs of (w, h) ``size``."""
    inputs = example_inputs(size, net.max_disparity_px, seed, batch, names=tuple(net.input_names))
    was_training = net.training
    net.eval()
    with torch.no_grad():
        expected = net(*inputs).numpy()
    net.train(was_training)
    got = run_onnx(session(path), *(t.numpy() for t in inputs))
    return float(np.max(np.abs(got - expected)))


def quantize_int8(source: str | os.PathLike, target: str | os.PathLike,
                  calibration: Iterable[tuple[np.ndarray, ...]] | None = None) -> Path:
    """INT8 copy of a refine ONNX file.

    Args:
        source: float32 ONNX file.
        target: where the INT8 file goes.
        calibration: None: dynamic quantisation (int8 weights, activations quantised at run time);
            else tuples of float32 input arrays in the model's input order, for static QDQ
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
                import onnx

                names = [i.name for i in onnx.load(str(source)).graph.input]
                feeds = [dict(zip(names, (np.asarray(a, np.float32) for a in item))) for item in calibration]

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
        "max_disparity_px": float, "input_names": tuple of str}.
    """
    check_writable(out_dir, folder=True)
    net = load_refinenet(checkpoint, trusted)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    static = export_onnx(net, out_dir / "refine.onnx", size, dynamic=False)
    dynamic = export_onnx(net, out_dir / "refine_dynamic.onnx", size, dynamic=True)
    return {"static": static, "dynamic": dynamic, "static_parity_px": parity(static, net, size),
            "dynamic_parity_px": parity(dynamic, net, parity_size, batch=2),
            "max_disparity_px": net.max_disparity_px, "input_names": tuple(net.input_names)}


def quantisation_pairs(size: tuple[int, int], max_disparity_px: float, pairs: int = 16, base_seed: int = 5_000_000,
                       names: tuple[str, ...] = INPUT_NAMES) -> list[tuple[np.ndarray, ...]]:
    """Network inputs ``names`` of ``pairs`` simulated pairs (SGM, scanline fill), batch 1 each, for
    :func:`quantize_int8`.

    The seeds start far from the training and validation defaults (0 and 1 000 000).
    """
    import math

    from mirrorstereo.match import MatcherConfig
    from mirrorstereo.refine.data import PairDataset

    matcher = MatcherConfig(name="sgm", max_disparity_px=int(math.ceil(max_disparity_px)))
    data = PairDataset(base_seed, pairs, size, int(max_disparity_px), matcher)
    return [tuple(t[None].numpy() for t in data[i].inputs(names)) for i in range(pairs)]


def load_network(source: RefineNet | str | os.PathLike, trusted: bool = False) -> RefineNet:
    """A RefineNet from a network, a :func:`save_weights` file (``refine.pt``) or a training checkpoint.

    Raises:
        InputError: the file is missing or neither kind of file.
    """
    if isinstance(source, RefineNet):
        return source.eval()
    path = Path(source)
    if path.suffix == ".ckpt":
        return load_refinenet(path, trusted)
    try:
        return load_weights(path)
    except InputError as err:
        if "not a RefineNet weights file" not in str(err):
            raise
    return load_refinenet(path, trusted)


def onnx_input_names(path: str | os.PathLike) -> list[str]:
    """The graph input names of an ONNX file, in order."""
    import onnx

    return [node.name for node in onnx.load(str(path), load_external_data=False).graph.input]


def export_bundle(source: RefineNet | str | os.PathLike, calib_path: str | os.PathLike, out_dir: str | os.PathLike,
                  int8: bool = False, matcher=None, fill: str = "scanline", near_mm: float | None = None,
                  parity_size: tuple[int, int] = (257, 181), trusted: bool = False, log=None,
                  scale: float = 1.0, extra: dict | None = None) -> dict:
    """Write a deployable bundle (see :mod:`mirrorstereo.runtime.bundle` for the layout), all or nothing.

    Everything is staged in a hidden folder beside ``out_dir`` and renamed into place at the end; an
    existing ``out_dir`` is replaced only then.

    Args:
        source: a RefineNet, a ``refine.pt`` (:func:`save_weights`) or a training checkpoint (``.ckpt``).
        calib_path: the rig calibration file (copied into the bundle).
        out_dir: the bundle folder.
        int8: also write ``refine_int8.onnx``, static QDQ INT8 quantised from the dynamic model
            (calibrated on 16 simulated pairs), so that it runs at any size.
        matcher: the matcher settings (a :class:`~mirrorstereo.match.MatcherConfig`); None: ``sgm`` with
            its defaults over the rig's range for ``near_mm``.
        fill: hole filling before refinement (``scanline``, ``wls``, ``none``): the one the model was
            trained with.
        near_mm: nearest depth the rig's disparity range covers, mm (when ``matcher`` is None, and for the
            recorded ``max_disparity_px``); None: :data:`~mirrorstereo.recon.NEAR_MM`.
        parity_size: (w, h) at which the dynamic and INT8 models are checked against torch, px: not the
            traced size.
        trusted: see :func:`load_refinenet`.
        log: optional callable taking progress lines.
        scale: size of the bundle's rectified views against the calibration's
            (:meth:`~mirrorstereo.rig.calibration.RigCalibration.rescaled`; e.g. 0.5 matches and refines at
            half resolution, about 4x less work); the bundle's ``rig-calib.yaml`` is the rescaled one.
        extra: more JSON-able entries for ``bundle.json`` (e.g. how the network was calibrated).

    Returns:
        the manifest written to ``bundle.json``.

    Raises:
        InputError, ConfigError: an unreadable network or calibration, or a bad setting.
    """
    import hashlib
    import json
    import shutil
    import tempfile

    import cv2
    import onnx
    import onnxruntime

    from mirrorstereo import __version__
    from mirrorstereo.config import to_mapping
    from mirrorstereo.match import FILLS, MatcherConfig
    from mirrorstereo.recon import NEAR_MM, max_disparity_px
    from mirrorstereo.rectify import rectification_maps
    from mirrorstereo.rig.calibration import load_calibration, save_calibration
    from mirrorstereo.runtime import bundle as layout
    from mirrorstereo.runtime.remap import RemapRectifier

    log = log or (lambda line: None)
    if fill not in FILLS:
        raise InputError(f"fill: expected one of {list(FILLS)}, got {fill!r}")
    net = load_network(source, trusted)
    calib_path = Path(calib_path)
    calib = load_calibration(calib_path)
    if scale != 1.0:
        try:
            calib = calib.rescaled(scale)
        except ValueError as err:
            raise InputError(f"scale: {err}") from None
    near_mm = NEAR_MM if near_mm is None else near_mm
    max_d = max_disparity_px(calib, near_mm)
    if matcher is None:
        matcher = MatcherConfig(name="sgm", max_disparity_px=max_d)
    size = tuple(int(s) for s in calib.rectified_size)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: cannot write the bundle there, it is a file")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    try:
        if scale == 1.0:
            shutil.copyfile(calib_path, staging / layout.CALIBRATION_FILE)
        else:
            save_calibration(staging / layout.CALIBRATION_FILE, calib)
        RemapRectifier(*rectification_maps(calib), frame_size=calib.frame_size).save(staging / layout.MAPS_FILE)
        static = export_onnx(net, staging / layout.STATIC_FILE, size, dynamic=False)
        dynamic = export_onnx(net, staging / layout.DYNAMIC_FILE, size, dynamic=True)
        save_weights(net, staging / layout.WEIGHTS_FILE)
        figures = {"static_max_abs_px": parity(static, net, size),
                   "dynamic_max_abs_px": parity(dynamic, net, parity_size, batch=2),
                   "size": list(size), "dynamic_size": list(parity_size)}
        log(f"parity vs torch: static {figures['static_max_abs_px']:.2e} px at {size[0]}x{size[1]}, dynamic "
            f"{figures['dynamic_max_abs_px']:.2e} px at {parity_size[0]}x{parity_size[1]}")
        if int8:
            calibration = quantisation_pairs(parity_size, net.max_disparity_px, names=tuple(net.input_names))
            quantised = quantize_int8(dynamic, staging / layout.INT8_FILE, calibration)
            figures.update(int8_difference(quantised, net, parity_size))
            log(f"int8 vs torch at {parity_size[0]}x{parity_size[1]}: max {figures['int8_max_abs_px']:.3f} px, "
                f"mean {figures['int8_mean_abs_px']:.4f} px")
        names = onnx_input_names(static)
        files = {p.name: layout.file_record(p) for p in sorted(staging.iterdir())}
        manifest = {
            "format": layout.FORMAT, "format_version": layout.FORMAT_VERSION,
            "versions": {"mirrorstereo": __version__, "torch": torch.__version__, "onnx": onnx.__version__,
                         "onnxruntime": onnxruntime.__version__, "opencv": cv2.__version__},
            "frame_size": [int(s) for s in calib.frame_size], "rectified_size": list(size),
            "max_disparity_px": int(max_d), "near_mm": float(near_mm), "scale": float(scale),
            "network_max_disparity_px": float(net.max_disparity_px), "network": to_mapping(net.init_args),
            "matcher": to_mapping(matcher), "fill": fill, "inputs": names, "output": OUTPUT_NAME,
            "calibration_sha256": hashlib.sha256(calib_path.read_bytes()).hexdigest(),
            "files": files, "parity": figures, **(extra or {}),
        }
        (staging / layout.BUNDLE_FILE).write_text(json.dumps(manifest, indent=2) + "\n")
        os.chmod(staging, 0o777 & ~_umask())
        previous = None
        if out.exists():
            previous = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, previous)
        os.replace(staging, out)
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)
        log(f"wrote bundle {out} ({len(files) + 1} files)")
        return manifest
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def int8_difference(path: str | os.PathLike, net: RefineNet, size: tuple[int, int], seed: int = 2) -> dict:
    """|INT8 onnxruntime - torch float32| on one simulated pair of (w, h) ``size``: max and mean, px."""
    sample = quantisation_pairs(size, net.max_disparity_px, pairs=1, base_seed=6_000_000 + seed,
                                   names=tuple(net.input_names))[0]
    with torch.no_grad():
        expected = net(*(torch.from_numpy(a) for a in sample)).numpy()
    got = run_onnx(session(path), *sample)
    diff = np.abs(got - expected)
    return {"int8_max_abs_px": float(diff.max()), "int8_mean_abs_px": float(diff.mean()),
            "int8_size": list(size)}
