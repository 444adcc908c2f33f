"""The bad-input corpus: malformed files made on the fly, and the CLI commands that take each kind.

``CASES`` lists every malformed input (what it is, how to make it, the problem its one error line must
name); ``COMMANDS`` lists, per kind of input, every command that takes one. ``test_corpus`` runs each case
through each command of its kind and expects exit code 2, one line on stderr naming the file and the
problem, no traceback and no file left behind. A new command joins by adding its rows to ``COMMANDS``
(a hook for ``ablate --rig`` is marked below).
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
        runner: ``mirrorstereo`` (``mirrorstereo.cli.main``), ``train`` (``python -m train``) or ``export``
            (``python -m export``).
        excludes: names of cases of its kind that it does not take (an input it reads another way).
    """

    name: str
    argv: Callable[[Path, Path], list[str]]
    runner: str = "mirrorstereo"
    excludes: tuple[str, ...] = ()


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


def _traced(**fields):
    """An edit that gives the calibration a rig fit (the shipped default rig, identity pose) with ``fields``
    replaced (a value None deletes the field)."""
    def edit(data):
        traced = {"rig": yaml.safe_load(RIG.read_text()), "R": np.eye(3).tolist(), "t": [0.0, 0.0, 0.0],
                  "rms_mrad": 0.2}
        for key, value in fields.items():
            if value is None:
                del traced[key]
            else:
                traced[key] = value
        data["traced"] = traced
    return edit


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
    BadInput("traced-nan-R", "calib", _calib("tracedR.yaml", _traced(R=[[math.nan] * 3] * 3)), "traced.R"),
    BadInput("traced-short-t", "calib", _calib("tracedt.yaml", _traced(t=[1.0])), "traced.t: expected 3"),
    BadInput("traced-no-rig", "calib", _calib("tracedrig.yaml", _traced(rig=None)), "traced.rig: missing"),
    BadInput("traced-bad-rig", "calib",
             _calib("tracedradius.yaml", _traced(rig={**yaml.safe_load(RIG.read_text()), "edge_distance_mm": -1})),
             "edge_distance_mm"),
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

# ------------------------------------------------------------------- bundles, checkpoints, ablation, stream

def _good_bundle() -> Path:
    from tests.runtime.bundle_fixture import built_bundle  # built once per session (a minute the first time)

    return built_bundle()[0]


def _weights() -> Path:
    return _good_bundle() / "refine.pt"


def _manifest_edit(root: Path, edit) -> None:
    import json

    path = root / "bundle.json"
    data = json.loads(path.read_text())
    path.write_text(json.dumps(edit(data) or data, indent=2))


def _rehash(root: Path, name: str) -> None:
    """Record ``name``'s new size and sha256 in bundle.json, so that the damage reaches the file's reader."""
    from mirrorstereo.runtime.bundle import file_record

    _manifest_edit(root, lambda data: data["files"].__setitem__(name, file_record(root / name)))


def _bundle(damage: Callable[[Path], None], rehash: str | None = None) -> Callable[[Path], Path]:
    """A copy of the session's good bundle, damaged by ``damage`` (and its file ``rehash`` re-recorded)."""
    def make(folder: Path) -> Path:
        import shutil

        root = folder / "bundle"
        shutil.copytree(_good_bundle(), root)
        damage(root)
        if rehash is not None:
            _rehash(root, rehash)
        return root
    return make


def _put(name: str, data: bytes | Callable[[Path], bytes]) -> Callable[[Path], None]:
    def damage(root: Path) -> None:
        (root / name).write_bytes(data(root) if callable(data) else data)
    return damage


def _onnx_model(left_channels: int, size: tuple[int, int] | None) -> bytes:
    """A refine-shaped ONNX graph (``refined = disparity``) with ``left`` of ``left_channels`` and fixed
    (w, h) ``size`` (None: symbolic)."""
    from onnx import TensorProto, helper

    h, w = ("height", "width") if size is None else (size[1], size[0])
    batch = "batch" if size is None else 1
    inputs = [helper.make_tensor_value_info(name, TensorProto.FLOAT, [batch, c, h, w])
              for name, c in (("left", left_channels), ("disparity", 1), ("valid", 1))]
    output = helper.make_tensor_value_info("refined", TensorProto.FLOAT, [batch, 1, h, w])
    graph = helper.make_graph([helper.make_node("Identity", ["disparity"], ["refined"])], "refine", inputs, [output])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    return model.SerializeToString()


def _frame_size_calib(root: Path) -> None:
    data = yaml.safe_load((root / "rig-calib.yaml").read_text())
    data["frame_size"] = [320, 240]
    (root / "rig-calib.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


def _flip_last_byte(root: Path) -> None:
    data = bytearray((root / "refine.onnx").read_bytes())
    data[-1] ^= 0xFF
    (root / "refine.onnx").write_bytes(bytes(data))


def _noise(count: int, seed: int = 1) -> Callable[[Path], bytes]:
    return lambda root: np.random.default_rng(seed).bytes(count)


def _half(name: str) -> Callable[[Path], bytes]:
    return lambda root: (root / name).read_bytes()[: (root / name).stat().st_size // 2]


BUNDLE_CASES = [
    BadInput("missing-folder", "bundle", _missing("bundle"), "bundle folder not found"),
    BadInput("a-file", "bundle", _file("bundle"), "bundle folder not found"),
    BadInput("no-bundle-json", "bundle", _bundle(lambda root: (root / "bundle.json").unlink()),
             "bundle.json: not found"),
    BadInput("malformed-json", "bundle", _bundle(_put("bundle.json", b'{"format": "mirrorstereo-bundle", ')),
             "bundle.json: not valid json"),
    BadInput("json-list", "bundle", _bundle(_put("bundle.json", b"[1, 2]")), "bundle.json: expected a json object"),
    BadInput("wrong-format", "bundle", _bundle(lambda root: _manifest_edit(root, _set("format", value="onnx-zoo"))),
             "bundle.json: format"),
    BadInput("wrong-format-version", "bundle",
             _bundle(lambda root: _manifest_edit(root, _set("format_version", value=2))),
             "bundle.json: format_version"),
    BadInput("missing-key", "bundle", _bundle(lambda root: _manifest_edit(root, _delete("matcher"))),
             "bundle.json: matcher: missing"),
    BadInput("unknown-input-name", "bundle",
             _bundle(lambda root: _manifest_edit(root, _set("inputs", value=["left", "disparty", "valid"]))),
             "bundle.json: inputs"),
    BadInput("bad-matcher", "bundle",
             _bundle(lambda root: _manifest_edit(root, _set("matcher", "name", value="sgn"))), "bundle.json: matcher"),
    BadInput("missing-file", "bundle", _bundle(lambda root: (root / "refine_dynamic.onnx").unlink()),
             "refine_dynamic.onnx: missing"),
    BadInput("zero-byte-onnx", "bundle", _bundle(_put("refine.onnx", b"")), "refine.onnx: 0 bytes"),
    BadInput("hash-mismatch", "bundle", _bundle(_flip_last_byte), "refine.onnx: sha256"),
    BadInput("zero-byte-onnx-rehashed", "bundle", _bundle(_put("refine.onnx", b""), "refine.onnx"),
             "refine.onnx: not a loadable onnx"),
    BadInput("truncated-onnx", "bundle", _bundle(_put("refine.onnx", _half("refine.onnx")), "refine.onnx"),
             "refine.onnx: not a loadable onnx"),
    BadInput("random-onnx", "bundle", _bundle(_put("refine.onnx", _noise(20000)), "refine.onnx"),
             "refine.onnx: not a loadable onnx"),
    BadInput("onnx-wrong-channels", "bundle",
             _bundle(_put("refine.onnx", lambda root: _onnx_model(1, (360, 528))), "refine.onnx"),
             "refine.onnx: input 'left': expected shape (b, 3, h, w)"),
    BadInput("static-onnx-wrong-size", "bundle",
             _bundle(_put("refine.onnx", lambda root: _onnx_model(3, (320, 240))), "refine.onnx"),
             "refine.onnx: input 'left': expected (1, 3, 528, 360)"),
    BadInput("dynamic-onnx-is-static", "bundle",
             _bundle(_put("refine_dynamic.onnx", lambda root: _onnx_model(3, (360, 528))), "refine_dynamic.onnx"),
             "refine_dynamic.onnx: input 'left': expected symbolic"),
    BadInput("calib-other-frame-size", "bundle", _bundle(_frame_size_calib, "rig-calib.yaml"),
             "rig-calib.yaml: frame_size (320, 240) differs"),
    BadInput("calib-malformed", "bundle", _bundle(_put("rig-calib.yaml", b"frame_size: [640, 480\n"), "rig-calib.yaml"),
             "rig-calib.yaml: malformed yaml"),
    BadInput("maps-random-bytes", "bundle", _bundle(_put("rectify_maps.npz", _noise(5000)), "rectify_maps.npz"),
             "rectify_maps.npz: not a readable .npz"),
    BadInput("maps-truncated", "bundle",
             _bundle(_put("rectify_maps.npz", _half("rectify_maps.npz")), "rectify_maps.npz"),
             "rectify_maps.npz: not a readable .npz"),
]


def _checkpoint_bytes() -> bytes:
    """A training-checkpoint-shaped torch file of the session bundle's network."""
    import io

    import torch

    from mirrorstereo.refine.export import load_weights

    net = load_weights(_weights())
    buffer = io.BytesIO()
    torch.save({"refine_net": {"init_args": dict(net.init_args)},
                "state_dict": {f"net.{k}": v for k, v in net.state_dict().items()}}, buffer)
    return buffer.getvalue()


def _torch_file(name: str, value: Callable[[], object]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        import torch

        torch.save(value(), folder / name)
        return folder / name
    return make


def _wrong_weights():
    import io

    import torch

    state = torch.load(io.BytesIO(_checkpoint_bytes()), weights_only=True)
    state["state_dict"] = {k: v[..., :1] for k, v in state["state_dict"].items()}  # every kernel cut to 1 wide
    return state


CHECKPOINT_CASES = [
    BadInput("zero-byte", "checkpoint", _bytes("zero.ckpt", b""), "not a readable torch file"),
    BadInput("truncated", "checkpoint", _bytes("truncated.ckpt", lambda: _checkpoint_bytes()[:3000]),
             "not a readable torch file"),
    BadInput("random-bytes", "checkpoint", _bytes("noise.ckpt", np.random.default_rng(2).bytes(4000)),
             "not a readable torch file"),
    BadInput("not-a-checkpoint", "checkpoint", _torch_file("tensors.ckpt", lambda: {"weights": [1.0, 2.0]}),
             "not a refinemodule checkpoint"),
    BadInput("wrong-shapes", "checkpoint", _torch_file("shapes.ckpt", _wrong_weights), "do not fit"),
    BadInput("unknown-init-arg", "checkpoint",
             _torch_file("args.ckpt", lambda: {"refine_net": {"init_args": {"chanels": [4]}}, "state_dict": {}}),
             "chanels"),
    BadInput("folder", "checkpoint", _folder("run.ckpt"), "checkpoint not found"),
    BadInput("missing", "checkpoint", _missing("missing.ckpt"), "checkpoint not found"),
]

QUICK_ABLATION = CONFIG_ROOT / "ablation" / "quick.yaml"


def _ablation(name: str, edit) -> Callable[[Path], Path]:
    return _yaml_edit(name, QUICK_ABLATION, edit)


ABLATION_CASES = [
    BadInput("zero-byte", "ablation_config", _bytes("zero.yaml", b""), "empty file"),
    BadInput("malformed-yaml", "ablation_config", _text("malformed.yaml", "post: [none, wls\n"), "malformed yaml"),
    BadInput("top-level-list", "ablation_config", _text("list.yaml", "- sgm\n"), "expected a mapping"),
    BadInput("unknown-key", "ablation_config", _ablation("typo.yaml", _rename("post", "posts")), "posts: unknown key"),
    BadInput("matcher-typo", "ablation_config", _ablation("matcher.yaml", _set("matchers", 0, "name", value="sda")),
             "sda"),
    BadInput("even-window", "ablation_config",
             _ablation("window.yaml", _set("matchers", 0, "window_size_px", value=4)), "window_size_px"),
    BadInput("count-wrong-type", "ablation_config",
             _ablation("count.yaml", _set("data", "pairs", "count", value="two")), "data.pairs.count"),
    BadInput("unknown-post", "ablation_config", _ablation("post.yaml", _set("post", 1, value="bilateral")), "post[1]"),
    BadInput("unknown-dataset", "ablation_config", _ablation("kitti.yaml", _set("datasets", 1, value="kitti")),
             "kitti"),
    BadInput("missing", "ablation_config", _missing("missing.yaml"), "file not found"),
]


def _frames(*makers: Callable[[Path], Path]) -> Callable[[Path], Path]:
    """A folder of frames, one per maker (each writes its file into the folder)."""
    def make(folder: Path) -> Path:
        frames = folder / "frames"
        frames.mkdir()
        for maker in makers:
            maker(frames)
        return frames
    return make


STREAM_CASES = [
    BadInput("missing", "stream_source", _missing("frames"), "no such folder or video file"),
    BadInput("empty-folder", "stream_source", _folder("frames"), "no frames"),
    BadInput("no-frame-files", "stream_source", _frames(_text("notes.txt", "no frames here\n")), "no frames"),
    BadInput("zero-byte-video", "stream_source", _bytes("clip.mp4", b""), "cannot open it as a video"),
    BadInput("random-bytes-video", "stream_source", _bytes("clip.avi", np.random.default_rng(3).bytes(20000)),
             "cannot open it as a video"),
    # a bad frame stops the stream (exit 2) after the good frames before it: see cmd_stream
    BadInput("wrong-size-frame", "stream_source",
             _frames(_bytes("frame_000.png", _png_bytes),
                     _image("frame_001.png", lambda: np.zeros((240, 320, 3), np.uint8))), "frame_001.png"),
    BadInput("unreadable-frame", "stream_source",
             _frames(_bytes("frame_000.png", lambda: _png_bytes()[:2000])), "frame_000.png: not a readable image"),
]

CASES = (IMAGE_CASES + CALIB_CASES + RIG_CASES + SCENE_CASES + OUT_DIR_CASES + OUT_FILE_CASES + TRAIN_CASES
         + BUNDLE_CASES + CHECKPOINT_CASES + ABLATION_CASES + STREAM_CASES)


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
        # the bad image alone in the work folder: the stream's first frame ("folder" and "missing" are not
        # frames of a folder: see STREAM_CASES)
        Command("stream", lambda bad, work: _s("stream", bad.parent, "--calib", CALIB, "--no-refine"),
                excludes=("folder", "missing")),
    ],
    "calib": [
        Command("rectify", lambda bad, work: _s("rectify", FRAME, "--calib", bad, "--out", work / "out")),
        Command("reconstruct", lambda bad, work: _s("reconstruct", FRAME, "--calib", bad, "--out", work / "out")),
        Command("stream", lambda bad, work: _s("stream", FRAME.parent, "--calib", bad, "--no-refine")),
        # a calibration of another frame size is a good one of another camera
        Command("export-bundle", lambda bad, work: _s("bundle", _weights(), "--calib", bad, "--out", work / "b"),
                runner="export", excludes=("other-frame-size",)),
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
        Command("objects-check", lambda bad, work: _s("objects-check", "--rig", bad, "--seeds", 0, "--no-progress")),
        Command("calibrate-fit-rig", lambda bad, work: _s("calibrate", FRAME, "--board", "9x6", "--square-mm", 16,
                                                          "--fit-rig", bad, "--out", work / "calib.yaml")),
        # hook: `mirrorstereo ablate --rig` once it exists
    ],
    "scene": [
        Command("render", lambda bad, work: _s("render", "--scene", bad, "--out", work / "out")),
        Command("demo", lambda bad, work: _s("demo", "--scene", bad, "--out", work / "out")),
        Command("objects-check", lambda bad, work: _s("objects-check", "--scene", bad, "--no-progress")),
    ],
    "out_dir": [
        Command("render", lambda bad, work: _s("render", "--out", bad)),
        Command("render-boards", lambda bad, work: _s("render-boards", "--count", 1, "--out", bad)),
        Command("rectify", lambda bad, work: _s("rectify", FRAME, "--calib", CALIB, "--out", bad)),
        Command("reconstruct", lambda bad, work: _s("reconstruct", FRAME, "--calib", CALIB, "--out", bad)),
        Command("demo", lambda bad, work: _s("demo", "--out", bad)),
        Command("ablate", lambda bad, work: _s("ablate", "--config", QUICK_ABLATION, "--out", bad, "--no-progress")),
        Command("stream", lambda bad, work: _s("stream", FRAME.parent, "--calib", CALIB, "--no-refine", "--out", bad)),
        Command("export-refine", lambda bad, work: _s("refine", _weights(), "--out", bad), runner="export"),
    ],
    "out_file": [
        Command("calibrate", lambda bad, work: _s("calibrate", FRAME, "--board", "9x6", "--square-mm", "16",
                                                  "--out", bad)),
        Command("disparity", lambda bad, work: _s("disparity", FRAME, FRAME, "--max-disparity", 16, "--out", bad)),
        Command("objects-check", lambda bad, work: _s("objects-check", "--seeds", 0, "--no-progress", "--json", bad)),
    ],
    "train_config": [
        Command("train-fit", lambda bad, work: _s("fit", "--config", bad, f"--trainer.default_root_dir={work / 'runs'}",
                                                  "--trainer.enable_progress_bar=false"), runner="train"),
    ],
    "bundle": [
        Command("reconstruct", lambda bad, work: _s("reconstruct", FRAME, "--bundle", bad, "--out", work / "out")),
        Command("disparity", lambda bad, work: _s("disparity", FRAME, FRAME, "--max-disparity", 16, "--bundle", bad,
                                                  "--out", work / "d.pfm")),
        Command("stream", lambda bad, work: _s("stream", FRAME.parent, "--bundle", bad)),
        Command("demo", lambda bad, work: _s("demo", "--bundle", bad, "--out", work / "out")),
        Command("bench-pipeline", lambda bad, work: _s("bench", "pipeline", "--bundle", bad, "--repeats", 1)),
    ],
    "checkpoint": [
        Command("export-bundle", lambda bad, work: _s("bundle", bad, "--calib", CALIB, "--out", work / "b"),
                runner="export"),
        Command("export-refine", lambda bad, work: _s("refine", bad, "--out", work / "out"), runner="export"),
    ],
    "ablation_config": [
        Command("ablate", lambda bad, work: _s("ablate", "--config", bad, "--out", work / "out", "--no-progress")),
    ],
    "stream_source": [
        Command("stream", lambda bad, work: _s("stream", bad, "--calib", CALIB, "--no-refine")),
    ],
}


def pairs() -> list[tuple[BadInput, Command]]:
    """Every (case, command) pair of the corpus."""
    return [(case, command) for case in CASES for command in COMMANDS[case.kind] if case.name not in command.excludes]
