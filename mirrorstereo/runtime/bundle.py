"""A deployable bundle: one folder with everything the edge pipeline needs, read without torch.

Layout (written by :func:`mirrorstereo.refine.export.export_bundle`):

* ``rig-calib.yaml``: the rig calibration.
* ``rectify_maps.npz``: ``cv2.remap`` maps of both views (:class:`~mirrorstereo.runtime.remap.RemapRectifier`).
* ``refine.onnx``: RefineNet, batch 1 at the calibration's rectified size.
* ``refine_dynamic.onnx``: the same network with symbolic batch, height and width (any pair size).
* ``refine_int8.onnx`` (optional): INT8 copy of the dynamic model.
* ``refine.pt`` (optional): the torch weights, for the torch side of benchmarks and ablations.
* ``bundle.json``: format version, library versions, frame and rectified size, disparity range, matcher
  settings, hole filling, the ONNX input names, each file's size and sha256, parity figures.

:meth:`Bundle.load` checks all of it before anything runs; every problem is one
:class:`~mirrorstereo.check.InputError` or :class:`~mirrorstereo.check.ConfigError` naming the file.

Example:
    >>> import tempfile, pathlib
    >>> Bundle.load(pathlib.Path(tempfile.mkdtemp()))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    mirrorstereo.check.InputError: .../bundle.json: not found (not a mirrorstereo bundle folder)
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from mirrorstereo.check import ConfigError, InputError
from mirrorstereo.match import Disparity, MatcherConfig
from mirrorstereo.match.fill import FILLS
from mirrorstereo.match.refine_input import FEATURE_CHANNELS, FEATURES, OUTPUT_NAME, network_inputs
from mirrorstereo.rig.calibration import RigCalibration, load_calibration
from mirrorstereo.runtime.remap import RemapRectifier

BUNDLE_FILE = "bundle.json"
FORMAT = "mirrorstereo-bundle"
FORMAT_VERSION = 1
CALIBRATION_FILE = "rig-calib.yaml"
MAPS_FILE = "rectify_maps.npz"
STATIC_FILE = "refine.onnx"
DYNAMIC_FILE = "refine_dynamic.onnx"
INT8_FILE = "refine_int8.onnx"
WEIGHTS_FILE = "refine.pt"
REQUIRED_FILES = (CALIBRATION_FILE, MAPS_FILE, STATIC_FILE, DYNAMIC_FILE)
OPTIONAL_FILES = (INT8_FILE, WEIGHTS_FILE)
REQUIRED_KEYS = ("format", "format_version", "versions", "frame_size", "rectified_size", "max_disparity_px",
                 "matcher", "fill", "inputs", "files", "parity")
# the shipped bundle: package data, written by the lead with export_bundle
DEFAULT_BUNDLE = Path(__file__).resolve().parents[1] / "models" / "default"

ModelKind = Literal["auto", "static", "dynamic", "int8"]


def sha256_file(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def file_record(path: str | os.PathLike) -> dict[str, object]:
    """The ``files`` entry of one bundle file: {"bytes": int, "sha256": hex str}."""
    return {"bytes": os.path.getsize(path), "sha256": sha256_file(path)}


def onnx_session(path: str | os.PathLike, threads: int = 2, spin: bool = False):
    """An onnxruntime CPU session with ``threads`` intra-op threads (one inter-op thread).

    ``spin``: the pool threads busy-wait between parallel operators and after a run (onnxruntime's own
    default; the network alone is fastest so). Off, they sleep: in the edge pipeline the work after a run
    is OpenCV's (SGBM, remap) on the same two cores, which a spinning thread slowed from 5 to 8 ms a frame
    (frame -> refined disparity 18-20 ms spinning, 17-17.5 ms sleeping; the network itself 0.6 ms slower
    at 180x264).

    Raises:
        InputError: naming the file, if onnxruntime cannot load it (damaged or not ONNX).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
    options.log_severity_level = 3  # errors only: a failed load is reported by the exception below
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as err:  # onnxruntime raises its own Fail / InvalidProtobuf / InvalidGraph types
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise InputError(f"{path}: not a loadable ONNX model ({first[:160]})") from None


class Refiner:
    """The learned refinement as a callable of the pipeline: (left, right, measured, filled) -> px.

    The feed is built from the session's own input names through
    :func:`~mirrorstereo.match.refine_input.network_inputs`, so a model trained on another feature set
    runs unchanged.

    Args:
        session: an onnxruntime session of a refine model (inputs named from ``FEATURES``, output
            ``refined``).
        name: the model file, for messages.
        size: (w, h) the model is fixed to, px, or None for a dynamic model.
    """

    def __init__(self, session, name: str, size: tuple[int, int] | None = None) -> None:
        self.session = session
        self.name = name
        self.size = size
        self.input_names = tuple(i.name for i in session.get_inputs())

    def __call__(self, left_bgr: np.ndarray, right_bgr: np.ndarray, measured: Disparity,
                 filled: Disparity) -> np.ndarray:
        """Refine one rectified pair's disparity.

        Args:
            left_bgr, right_bgr: (h, w, 3) uint8 BGR rectified views.
            measured: the matcher's disparity (its ``valid`` is the measured mask).
            filled: ``measured`` after hole filling.

        Returns:
            (h, w) float32 refined disparity, px, dense (matched convention, as the input).

        Raises:
            ShapeError: a static model and a pair of another size.
        """
        from mirrorstereo.check import ShapeError

        height, width = left_bgr.shape[:2]
        if self.size is not None and (width, height) != tuple(self.size):
            raise ShapeError(f"{self.name}: the static model takes {self.size[0]}x{self.size[1]} px pairs, got "
                             f"{width}x{height}; use the dynamic model")
        feed = network_inputs(left_bgr, right_bgr, filled, measured.valid, names=self.input_names)
        return self.session.run([OUTPUT_NAME], feed)[0][0, 0].astype(np.float32, copy=False)


@dataclass(frozen=True, eq=False)
class Bundle:
    """A loaded, checked bundle.

    Attributes:
        root: the bundle folder.
        manifest: the parsed ``bundle.json``.
        calib: the rig calibration.
        rectifier: the remap rectifier of ``calib`` (frame ``calib.frame_size`` -> ``calib.rectified_size``).
        matcher: the matcher settings the model was exported with.
        fill: hole filling before refinement (``scanline``, ``wls`` or ``none``).
        sessions: {"static", "dynamic"[, "int8"]}: onnxruntime sessions.
    """

    root: Path
    manifest: Mapping[str, object]
    calib: RigCalibration
    rectifier: RemapRectifier
    matcher: MatcherConfig
    fill: str
    sessions: Mapping[str, object]

    @classmethod
    def load(cls, root: str | os.PathLike, threads: int = 2, spin: bool = False) -> Bundle:
        """Read and check a bundle folder (see the module docstring).

        Args:
            root: the folder.
            threads: intra-op threads of each onnxruntime session.
            spin: whether the sessions' pool threads busy-wait (:func:`onnx_session`): off for a pipeline,
                on for the network timed alone.

        Raises:
            InputError: a missing, damaged or mismatching file (named in the message).
            ConfigError: ``bundle.json`` is malformed (a missing key, a wrong type or value).
        """
        from mirrorstereo.config import from_mapping

        root = Path(root)
        if not root.is_dir():
            raise InputError(f"{root}: bundle folder not found")
        manifest_path = root / BUNDLE_FILE
        if not manifest_path.is_file():
            raise InputError(f"{manifest_path}: not found (not a mirrorstereo bundle folder)")
        manifest = _read_manifest(manifest_path)
        files = manifest["files"]
        for name in REQUIRED_FILES:
            if name not in files:
                raise ConfigError(f"{manifest_path}: files: {name!r} missing")
        for name, record in files.items():
            _check_file(root, manifest_path, name, record)

        calib = load_calibration(root / CALIBRATION_FILE)
        frame_size = _size(manifest, "frame_size", manifest_path)
        rectified_size = _size(manifest, "rectified_size", manifest_path)
        for key, want, got in (("frame_size", frame_size, calib.frame_size),
                               ("rectified_size", rectified_size, calib.rectified_size)):
            if tuple(got) != want:
                raise InputError(f"{root / CALIBRATION_FILE}: {key} {tuple(got)} differs from {BUNDLE_FILE}'s {want}")
        rectifier = RemapRectifier.load(root / MAPS_FILE, frame_size, rectified_size)
        if not isinstance(manifest["matcher"], dict):
            raise ConfigError(f"{manifest_path}: matcher: expected a mapping, got {type(manifest['matcher']).__name__}")
        matcher = from_mapping(MatcherConfig, manifest["matcher"], str(manifest_path), "matcher")
        if manifest["fill"] not in FILLS:
            raise ConfigError(f"{manifest_path}: fill: expected one of {list(FILLS)}, got {manifest['fill']!r}")

        sessions = {"static": onnx_session(root / STATIC_FILE, threads, spin),
                    "dynamic": onnx_session(root / DYNAMIC_FILE, threads, spin)}
        if INT8_FILE in files:
            sessions["int8"] = onnx_session(root / INT8_FILE, threads, spin)
        for kind, session in sessions.items():
            _check_model(root / _MODEL_FILES[kind], session, None if kind != "static" else rectified_size)
        recorded = manifest["inputs"]
        got = [i.name for i in sessions["static"].get_inputs()]
        if list(recorded) != got:
            raise InputError(f"{root / STATIC_FILE}: inputs {got} differ from {BUNDLE_FILE}'s {list(recorded)}")
        return cls(root, manifest, calib, rectifier, matcher, str(manifest["fill"]), sessions)

    @property
    def max_disparity_px(self) -> int:
        """The rig's matched disparity range that the bundle was made for, px."""
        return int(self.manifest["max_disparity_px"])

    def refiner(self, kind: ModelKind = "auto", size: tuple[int, int] | None = None) -> Refiner:
        """The refinement callable of one of the bundle's models.

        Args:
            kind: ``static``, ``dynamic``, ``int8`` or ``auto``: the static model when ``size`` is the
                rectified size (or None), else the dynamic one.
            size: (w, h) of the pairs it will see, px (for ``auto``).

        Raises:
            InputError: ``int8`` and the bundle has no INT8 model.
        """
        rectified = tuple(self.calib.rectified_size)
        if kind == "auto":
            kind = "static" if size is None or tuple(size) == rectified else "dynamic"
        if kind not in self.sessions:
            raise InputError(f"{self.root}: the bundle has no {kind} model ({_MODEL_FILES.get(kind, kind)})")
        return Refiner(self.sessions[kind], str(self.root / _MODEL_FILES[kind]),
                       rectified if kind == "static" else None)


_MODEL_FILES = {"static": STATIC_FILE, "dynamic": DYNAMIC_FILE, "int8": INT8_FILE}


def _read_manifest(path: Path) -> dict:
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{path}: not valid JSON ({err.__class__.__name__}: {err})") from None
    if not isinstance(manifest, dict):
        raise ConfigError(f"{path}: expected a JSON object, got {type(manifest).__name__}")
    if manifest.get("format") != FORMAT:
        raise ConfigError(f"{path}: format: expected {FORMAT!r}, got {manifest.get('format')!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{path}: format_version: expected {FORMAT_VERSION} (this mirrorstereo reads only "
                          f"that), got {manifest.get('format_version')!r}")
    missing = [key for key in REQUIRED_KEYS if key not in manifest]
    if missing:
        raise ConfigError(f"{path}: {missing[0]}: missing")
    if not isinstance(manifest["files"], dict):
        raise ConfigError(f"{path}: files: expected a mapping of file name to size and sha256")
    if not isinstance(manifest["inputs"], list) or not all(isinstance(n, str) for n in manifest["inputs"]):
        raise ConfigError(f"{path}: inputs: expected a list of input names")
    unknown = sorted(set(manifest["inputs"]) - set(FEATURES))
    if unknown or not manifest["inputs"]:
        raise ConfigError(f"{path}: inputs: expected names from {list(FEATURES)}, got {manifest['inputs']}")
    if not isinstance(manifest["max_disparity_px"], int) or manifest["max_disparity_px"] < 1:
        raise ConfigError(f"{path}: max_disparity_px: expected a positive integer, got "
                          f"{manifest['max_disparity_px']!r}")
    return manifest


def _size(manifest: dict, key: str, path: Path) -> tuple[int, int]:
    value = manifest[key]
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)):
        raise ConfigError(f"{path}: {key}: expected [w, h] positive integers, got {value!r}")
    return int(value[0]), int(value[1])


def _check_file(root: Path, manifest_path: Path, name: object, record: object) -> None:
    if not isinstance(name, str) or name not in REQUIRED_FILES + OPTIONAL_FILES:
        raise ConfigError(f"{manifest_path}: files: unknown entry {name!r}")
    if not isinstance(record, dict) or not isinstance(record.get("sha256"), str) \
            or not isinstance(record.get("bytes"), int):
        raise ConfigError(f"{manifest_path}: files: {name}: expected {{bytes: int, sha256: str}}, got {record!r}")
    path = root / name
    if not path.is_file():
        raise InputError(f"{path}: missing (listed in {BUNDLE_FILE})")
    size = path.stat().st_size
    if size != record["bytes"]:
        raise InputError(f"{path}: {size} bytes, {BUNDLE_FILE} records {record['bytes']} (damaged or replaced)")
    digest = sha256_file(path)
    if digest != record["sha256"]:
        raise InputError(f"{path}: sha256 {digest[:12]}... differs from {BUNDLE_FILE}'s {record['sha256'][:12]}... "
                         f"(damaged or replaced)")


def _check_model(path: Path, session, size: tuple[int, int] | None) -> None:
    """Input names, channel counts and (static) sizes of a refine model against the feature set."""
    outputs = [o.name for o in session.get_outputs()]
    if OUTPUT_NAME not in outputs:
        raise InputError(f"{path}: expected an output {OUTPUT_NAME!r}, got {outputs}")
    for node in session.get_inputs():
        if node.name not in FEATURES:
            raise InputError(f"{path}: input {node.name!r} is not a known feature {list(FEATURES)}")
        shape = list(node.shape)
        channels = FEATURE_CHANNELS.get(node.name, 1)
        if len(shape) != 4 or shape[1] != channels:
            raise InputError(f"{path}: input {node.name!r}: expected shape (B, {channels}, H, W), got "
                             f"{tuple(shape)}")
        fixed = [isinstance(s, int) for s in shape[2:]]
        if size is None:
            if any(fixed):
                raise InputError(f"{path}: input {node.name!r}: expected symbolic height and width (a dynamic "
                                 f"model), got {tuple(shape)}")
        elif shape[0] != 1 or (shape[3], shape[2]) != tuple(size):
            raise InputError(f"{path}: input {node.name!r}: expected (1, {channels}, {size[1]}, {size[0]}) for the "
                             f"rectified size {size[0]}x{size[1]}, got {tuple(shape)}")
