"""The bad-input corpus: malformed files made on the fly, and the CLI commands that take each kind.

``CASES`` lists every malformed input (what it is, how to make it, the problem its one error line must
name); ``COMMANDS`` lists, per kind of input, every command that takes one. ``test_corpus`` runs each case
through each command of its kind and expects exit code 2, one line on stderr naming the file and the
problem, no traceback and no file left behind. A new command joins by adding its rows to ``COMMANDS``
(hooks for ``stream``, ``ablate`` and the bundle/ONNX inputs are marked below).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from mirrorstereo.config import CONFIG_ROOT

ROOT = Path(__file__).resolve().parents[2]
FRAME = ROOT / "examples" / "default" / "frame.png"  # a good 640 x 480 raw frame
CALIB = ROOT / "examples" / "default" / "rig-calib.yaml"  # its calibration
RIG = CONFIG_ROOT / "rig" / "default.yaml"
SCENE = CONFIG_ROOT / "scene" / "default.yaml"
TRAIN = CONFIG_ROOT / "train" / "tiny.yaml"


@dataclass(frozen=True)
class BadInput:
    """One malformed input.

    Attributes:
        name: test id.
        kind: which argument it fills (a key of ``COMMANDS``).
        make: writes the input under the given folder and returns its path.
        problem: text the error line must contain (case-insensitive), besides the file's path.
    """

    name: str
    kind: str
    make: Callable[[Path], Path]
    problem: str


@dataclass(frozen=True)
class Command:
    """A command that takes an input of some kind.

    Attributes:
        name: test id.
        argv: (bad input, work folder) -> the command's arguments.
        runner: ``mirrorstereo`` (``mirrorstereo.cli.main``) or ``train`` (``python -m train``).
    """

    name: str
    argv: Callable[[Path, Path], list[str]]
    runner: str = "mirrorstereo"


# ----------------------------------------------------------------------------------------------- makers

def _bytes(name: str, data: bytes | Callable[[], bytes]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        path = folder / name
        path.write_bytes(data() if callable(data) else data)
        return path
    return make


def _image(name: str, array: Callable[[], np.ndarray]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        path = folder / name
        ok, encoded = cv2.imencode(path.suffix, array())
        assert ok  # test set-up, not input validation
        path.write_bytes(encoded.tobytes())
        return path
    return make


def _png_bytes() -> bytes:
    return FRAME.read_bytes()


def _folder(name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / name).mkdir()
        return folder / name
    return make


def _missing(name: str) -> Callable[[Path], Path]:
    return lambda folder: folder / name


def _yaml_edit(name: str, source: Path, edit: Callable[[dict], object]) -> Callable[[Path], Path]:
    """A copy of the YAML file ``source`` changed by ``edit`` (which edits in place or returns a new value)."""
    def make(folder: Path) -> Path:
        data = copy.deepcopy(yaml.safe_load(source.read_text()))
        result = edit(data)
        path = folder / name
        path.write_text(yaml.safe_dump(data if result is None else result, sort_keys=False))
        return path
    return make


def _text(name: str, text: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / name).write_text(text)
        return folder / name
    return make


def _set(*keys, value):
    """An edit that sets data[k0][k1]... = value (ints index lists)."""
    def edit(data):
        target = data
        for key in keys[:-1]:
            target = target[key]
        target[keys[-1]] = value
    return edit


def _delete(*keys):
    def edit(data):
        target = data
        for key in keys[:-1]:
            target = target[key]
        del target[keys[-1]]
    return edit


def _rename(old: str, new: str):
    def edit(data):
        return {new if k == old else k: v for k, v in data.items()}
    return edit


def _file(name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / name).write_text("an existing file\n")
        return folder / name
    return make


def _under_file(name: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / "plain-file").write_text("an existing file\n")
        return folder / "plain-file" / name
    return make


def _long_name(name: str) -> Callable[[Path], Path]:
    return lambda folder: folder / ("x" * 300 + name)


def _unwritable(name: str) -> Callable[[Path], Path]:
    # /sys refuses new files even to root (a read-only folder would not stop root)
    return lambda folder: Path("/sys") / "mirrorstereo-robustness" / name


# ------------------------------------------------------------------------------------------------- cases

_GOOD_SIZE = (480, 640)


def _float_image(value: float) -> Callable[[], np.ndarray]:
    return lambda: np.full((*_GOOD_SIZE, 3), value, np.float32)


IMAGE_CASES = [
    BadInput("zero-byte", "image", _bytes("zero.png", b""), "empty file"),
    BadInput("truncated-png", "image", _bytes("truncated.png", lambda: _png_bytes()[:2000]), "not a readable image"),
    BadInput("header-only-png", "image", _bytes("header.png", lambda: _png_bytes()[:40]), "not a readable image"),
    BadInput("text-as-png", "image", _bytes("text.png", b"this is not an image\n"), "not a readable image"),
    BadInput("random-bytes", "image", _bytes("noise.png", np.random.default_rng(0).bytes(5000)),
             "not a readable image"),
    BadInput("wrong-size", "image", _image("small.png", lambda: np.zeros((240, 320, 3), np.uint8)), "320x240"),
    BadInput("transposed", "image", _image("portrait.png", lambda: np.zeros((640, 480, 3), np.uint8)), "480x640"),
    BadInput("one-pixel", "image", _image("pixel.png", lambda: np.zeros((1, 1, 3), np.uint8)), "1x1"),
    BadInput("int32-depth", "image", _image("deep.tiff", lambda: np.zeros(_GOOD_SIZE, np.int32)), "int32"),
    BadInput("float-nan", "image", _image("nan.tiff", _float_image(math.nan)), "nan"),
    BadInput("float-out-of-range", "image", _image("hdr.tiff", _float_image(200.0)), "[0, 1]"),
    BadInput("folder", "image", _folder("frames.png"), "folder"),
    BadInput("missing", "image", _missing("missing.png"), "file not found"),
]


def _calib(name: str, edit) -> Callable[[Path], Path]:
    return _yaml_edit(name, CALIB, edit)


CALIB_CASES = [
    BadInput("zero-byte", "calib", _bytes("zero.yaml", b""), "empty file"),
    BadInput("malformed-yaml", "calib", _text("malformed.yaml", "frame_size: [640, 480\nleft: {"), "malformed yaml"),
    BadInput("not-utf8", "calib", _bytes("latin1.yaml", b"rig: caf\xe9\xff\n"), "cannot read"),
    BadInput("top-level-list", "calib", _text("list.yaml", "- 1\n- 2\n"), "not a mirrorstereo calibration"),
    BadInput("no-marker", "calib", _calib("nomarker.yaml", _delete("mirrorstereo_calibration")),
             "not a mirrorstereo calibration"),
    BadInput("missing-field", "calib", _calib("noQ.yaml", _delete("Q")), "Q: missing required field"),
    BadInput("missing-view-field", "calib", _calib("noK.yaml", _delete("left", "K")), "left.K: missing"),
    BadInput("unknown-key", "calib", _calib("typo.yaml", _rename("rectified_size", "rectified_sise")),
             "rectified_sise: unknown key"),
    BadInput("nan-dist", "calib", _calib("nan.yaml", _set("left", "dist", 0, value=math.nan)), "finite"),
    BadInput("inf-K", "calib", _calib("inf.yaml", _set("right", "K", 0, 0, value=math.inf)), "finite"),
    BadInput("nan-Q", "calib", _calib("nanq.yaml", _set("Q", 3, 2, value=math.nan)), "finite"),
    BadInput("K-wrong-type", "calib", _calib("ktype.yaml", _set("left", "K", value="identity")), "malformed value"),
    BadInput("P-wrong-shape", "calib", _calib("pshape.yaml", _set("left", "P_rect", value=[[1, 0, 0]] * 3)),
             "P_rect: expected shape"),
    BadInput("negative-focal", "calib", _calib("negf.yaml", _set("left", "K", 0, 0, value=-540.0)),
             "positive focal"),
    BadInput("mirror-out-of-range", "calib", _calib("mirror2.yaml", _set("left", "mirror", value=2)),
             "expected 0 or 1"),
    BadInput("mirror-wrong-type", "calib", _calib("mirrorstr.yaml", _set("left", "mirror", value="one")),
             "malformed value"),
    BadInput("zero-rectified-size", "calib", _calib("rect0.yaml", _set("rectified_size", value=[0, 528])),
             "rectified_size"),
    BadInput("huge-rectified-size", "calib", _calib("rectbig.yaml", _set("rectified_size", value=[200000, 200000])),
             "rectified_size"),
    BadInput("short-T", "calib", _calib("shortT.yaml", _set("T", value=[1.0, 2.0])), "T: expected 3"),
    BadInput("three-dist", "calib", _calib("dist3.yaml", _set("right", "dist", value=[0.1, 0.0, 0.0])),
             "coefficients"),
    BadInput("rms-wrong-type", "calib", _calib("rms.yaml", _set("left", "rms_px", value="low")), "malformed value"),
    BadInput("other-frame-size", "calib", _calib("size.yaml", _set("frame_size", value=[320, 240])),
             "expects 320x240"),
    BadInput("folder", "calib", _folder("calib.yaml"), "cannot read"),
    BadInput("missing", "calib", _missing("missing.yaml"), "file not found"),
]


def _rig(name: str, edit) -> Callable[[Path], Path]:
    return _yaml_edit(name, RIG, edit)


def _wrong_side(data):
    data["mirrors"][0]["vertex_mm"][0] = 36.0


RIG_CASES = [
    BadInput("zero-byte", "rig", _bytes("zero.yaml", b""), "empty file"),
    BadInput("malformed-yaml", "rig", _text("malformed.yaml", "camera: {resolution: [640, 480]\n"), "malformed yaml"),
    BadInput("missing-field", "rig", _rig("nofocal.yaml", _delete("camera", "focal_mm")),
             "camera.focal_mm: missing required field"),
    BadInput("unknown-key", "rig", _rig("typo.yaml", _rename("edge_distance_mm", "edge_distanse_mm")),
             "unknown key"),
    BadInput("nan-radius", "rig", _rig("nan.yaml", _set("mirrors", 0, "radius_mm", value=math.nan)), "nan"),
    BadInput("inf-edge", "rig", _rig("inf.yaml", _set("edge_distance_mm", value=math.inf)), "edge_distance_mm"),
    BadInput("focal-wrong-type", "rig", _rig("focal.yaml", _set("camera", "focal_mm", value="four")),
             "expected a number"),
    BadInput("resolution-wrong-type", "rig", _rig("res.yaml", _set("camera", "resolution", value="640x480")),
             "expected a list"),
    BadInput("principal-point-outside", "rig",
             _rig("pp.yaml", _set("camera", "principal_point_px", value=[900.0, 241.0])), "principal_point_px"),
    BadInput("odd-width", "rig", _rig("odd.yaml", _set("camera", "resolution", value=[641, 480])), "even"),
    BadInput("zero-normal", "rig", _rig("normal.yaml", _set("mirrors", 1, "normal", value=[0.0, 0.0, 0.0])),
             "non-zero"),
    BadInput("range-reversed", "rig", _rig("range.yaml", _set("working_range_mm", value=[800.0, 300.0])),
             "working_range_mm"),
    BadInput("mirror-wrong-side", "rig", _rig("side.yaml", _wrong_side), "must lie on the"),
    BadInput("one-mirror", "rig", _rig("onemirror.yaml", _delete("mirrors", 1)), "expected 2 items"),
    BadInput("negative-radius", "rig", _rig("negr.yaml", _set("mirrors", 0, "radius_mm", value=-1.0)), "radius_mm"),
    BadInput("aperture-too-wide", "rig", _rig("aperture.yaml", _set("mirrors", 1, "aperture_mm", value=2500.0)),
             "exceeds"),
    BadInput("huge-distortion", "rig", _rig("dist.yaml", _set("camera", "distortion", value=[50.0, 0.0, 0.0])),
             "distortion"),
    BadInput("unknown-rig-name", "rig", lambda folder: Path("defualt"), "file not found"),
]


def _scene(name: str, edit) -> Callable[[Path], Path]:
    return _yaml_edit(name, SCENE, edit)


SCENE_CASES = [
    BadInput("zero-byte", "scene", _bytes("zero.yaml", b""), "empty file"),
    BadInput("missing-field", "scene", _scene("noobjects.yaml", _delete("objects")), "objects: missing"),
    BadInput("unknown-key", "scene", _scene("typo.yaml", _set("objects", 1, "radius", value=55.0)), "unknown key"),
    BadInput("unknown-kind", "scene", _scene("kind.yaml", _set("objects", 1, "kind", value="torus")), "torus"),
    BadInput("nan-centre", "scene", _scene("nan.yaml", _set("objects", 1, "centre_mm", 0, value=math.nan)), "nan"),
    BadInput("ambient-out-of-range", "scene", _scene("ambient.yaml", _set("ambient", value=3.0)), "ambient"),
    BadInput("radius-wrong-type", "scene", _scene("radius.yaml", _set("objects", 1, "radius_mm", value="big")),
             "expected a number"),
]


OUT_DIR_CASES = [
    BadInput("out-is-a-file", "out_dir", _file("out"), "is a file"),
    BadInput("out-under-a-file", "out_dir", _under_file("out"), "is a file"),
    BadInput("out-name-too-long", "out_dir", _long_name("out"), "cannot write"),
    BadInput("out-unwritable", "out_dir", _unwritable("out"), "cannot write"),
]

OUT_FILE_CASES = [
    BadInput("out-is-a-folder", "out_file", _folder("out.yaml"), "is a folder"),
    BadInput("out-under-a-file", "out_file", _under_file("out.yaml"), "is a file"),
    BadInput("out-name-too-long", "out_file", _long_name("out.yaml"), "cannot write"),
    BadInput("out-unwritable", "out_file", _unwritable("out.yaml"), "cannot write"),
]


def _train(name: str, edit) -> Callable[[Path], Path]:
    return _yaml_edit(name, TRAIN, edit)


TRAIN_CASES = [
    BadInput("zero-byte", "train_config", _bytes("zero.yaml", b""), "zero.yaml"),
    BadInput("malformed-yaml", "train_config", _text("malformed.yaml", "data: [1, 2\n"), "malformed.yaml"),
    BadInput("unknown-key", "train_config", _train("typo.yaml", _set("data", "batch_sise", value=8)), "batch_sise"),
    BadInput("wrong-type", "train_config", _train("type.yaml", _set("data", "batch_size", value="eight")), "eight"),
    BadInput("matcher-typo", "train_config", _train("matcher.yaml", _set("data", "matcher", "name", value="sgn")),
             "sgn"),
    BadInput("out-of-range", "train_config", _train("batch.yaml", _set("data", "batch_size", value=0)), "batch_size"),
    BadInput("missing", "train_config", _missing("missing.yaml"), "does not exist"),
]

CASES = IMAGE_CASES + CALIB_CASES + RIG_CASES + SCENE_CASES + OUT_DIR_CASES + OUT_FILE_CASES + TRAIN_CASES


# ---------------------------------------------------------------------------------------------- commands

def _s(*parts) -> list[str]:
    return [str(p) for p in parts]


COMMANDS: dict[str, list[Command]] = {
    "image": [
        Command("rectify", lambda bad, work: _s("rectify", bad, "--calib", CALIB, "--out", work / "out")),
        Command("reconstruct", lambda bad, work: _s("reconstruct", bad, "--calib", CALIB, "--out", work / "out")),
        Command("calibrate", lambda bad, work: _s("calibrate", FRAME, bad, "--board", "9x6", "--square-mm", "16",
                                                  "--out", work / "calib.yaml")),
        Command("disparity-left", lambda bad, work: _s("disparity", bad, FRAME, "--max-disparity", 16,
                                                       "--out", work / "d.pfm")),
        Command("disparity-right", lambda bad, work: _s("disparity", FRAME, bad, "--max-disparity", 16,
                                                        "--out", work / "d.pfm")),
        # hook: ("stream", a folder or video of such frames) once `mirrorstereo stream` exists
    ],
    "calib": [
        Command("rectify", lambda bad, work: _s("rectify", FRAME, "--calib", bad, "--out", work / "out")),
        Command("reconstruct", lambda bad, work: _s("reconstruct", FRAME, "--calib", bad, "--out", work / "out")),
        # hook: bundle export / `mirrorstereo stream --calib` / the runtime's bundle loader
    ],
    "rig": [
        Command("render", lambda bad, work: _s("render", "--rig", bad, "--out", work / "out")),
        Command("render-boards", lambda bad, work: _s("render-boards", "--rig", bad, "--count", 1,
                                                      "--out", work / "out")),
        Command("reconstruct-mirror", lambda bad, work: _s("reconstruct", FRAME, "--calib", CALIB, "--depth-model",
                                                           "mirror", "--rig", bad, "--out", work / "out")),
        Command("demo", lambda bad, work: _s("demo", "--rig", bad, "--out", work / "out")),
        Command("calib-check", lambda bad, work: _s("calib-check", "--rig", bad, "--model", "standard")),
        Command("bench", lambda bad, work: _s("bench", "sim", "--rig", bad, "--repeats", 1)),
        # hook: `mirrorstereo ablate --rig` once it exists
    ],
    "scene": [
        Command("render", lambda bad, work: _s("render", "--scene", bad, "--out", work / "out")),
        Command("demo", lambda bad, work: _s("demo", "--scene", bad, "--out", work / "out")),
    ],
    "out_dir": [
        Command("render", lambda bad, work: _s("render", "--out", bad)),
        Command("render-boards", lambda bad, work: _s("render-boards", "--count", 1, "--out", bad)),
        Command("rectify", lambda bad, work: _s("rectify", FRAME, "--calib", CALIB, "--out", bad)),
        Command("reconstruct", lambda bad, work: _s("reconstruct", FRAME, "--calib", CALIB, "--out", bad)),
        Command("demo", lambda bad, work: _s("demo", "--out", bad)),
        # hook: `mirrorstereo ablate --out`, `mirrorstereo stream --out`, `python -m export refine --out`
    ],
    "out_file": [
        Command("calibrate", lambda bad, work: _s("calibrate", FRAME, "--board", "9x6", "--square-mm", "16",
                                                  "--out", bad)),
        Command("disparity", lambda bad, work: _s("disparity", FRAME, FRAME, "--max-disparity", 16, "--out", bad)),
    ],
    "train_config": [
        Command("train-fit", lambda bad, work: _s("fit", "--config", bad, f"--trainer.default_root_dir={work / 'runs'}",
                                                  "--trainer.enable_progress_bar=false"), runner="train"),
    ],
    # hook: "onnx" (corrupt, truncated, wrong-input-name, wrong-size refine.onnx / rectify.onnx) and "bundle"
    # (missing bundle.json, hash mismatch, version mismatch) for the runtime's bundle loader and `stream`
}


def pairs() -> list[tuple[BadInput, Command]]:
    """Every (case, command) pair of the corpus."""
    return [(case, command) for case in CASES for command in COMMANDS[case.kind]]
