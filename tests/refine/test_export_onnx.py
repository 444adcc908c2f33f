"""ONNX export of RefineNet: checker, parity with torch at a size other than the traced one, INT8."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from mirrorstereo.check import InputError
from mirrorstereo.refine import RefineNet
from mirrorstereo.refine.export import (example_inputs, export_onnx, load_refinenet, parity, quantize_int8,
                                        run_onnx, session)
from mirrorstereo.refine.lightning import RefineModule

TRACED = (64, 48)  # (w, h)
# onnxruntime and torch sum the same float32 products in different orders; 1e-3 px is far above that
# (measured ~1e-5 px) and far below anything that matters for a disparity. (A keep-logit within ~1e-6 of
# 0 could pick the other branch in one runtime; with these seeded inputs none is that close.)
PARITY_PX = 1e-3


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    model = RefineNet(32.0, (8, 16, 16), (1, 2))
    for p in model.parameters():  # trained-looking weights: a zero last layer would hide errors
        p.data.normal_(0, 0.1)
    return model.eval()


@pytest.fixture(scope="module")
def files(net, tmp_path_factory):
    folder = tmp_path_factory.mktemp("onnx")
    return {"static": export_onnx(net, folder / "refine.onnx", TRACED, dynamic=False),
            "dynamic": export_onnx(net, folder / "refine_dynamic.onnx", TRACED, dynamic=True)}


def test_files_pass_the_checker_and_use_no_grid_sample(files):
    for path in files.values():
        model = onnx.load(str(path))
        onnx.checker.check_model(model, full_check=True)
        ops = {node.op_type for node in model.graph.node}
        assert "GridSample" not in ops and "Conv" in ops
        assert [i.name for i in model.graph.input] == ["left", "disparity", "valid"]


def test_static_parity_at_the_traced_size(files, net):
    assert parity(files["static"], net, TRACED) < PARITY_PX


@pytest.mark.parametrize("size, batch", [((75, 53), 1), ((33, 17), 2), ((128, 40), 1)])
def test_dynamic_parity_at_other_sizes(files, net, size, batch):
    assert parity(files["dynamic"], net, size, batch=batch) < PARITY_PX


def test_static_file_refuses_another_size(files):
    inputs = [t.numpy() for t in example_inputs((72, 48), 32.0)]
    with pytest.raises(Exception, match="(?i)dimension|shape"):
        run_onnx(session(files["static"]), *inputs)


@pytest.mark.parametrize("static", [False, True], ids=["dynamic", "static"])
def test_int8_quantisation_stays_close(files, net, tmp_path, static):
    calibration = None
    if static:
        calibration = [tuple(t.numpy() for t in example_inputs(TRACED, 32.0, seed=s)) for s in range(4)]
    path = quantize_int8(files["static"], tmp_path / "refine_int8.onnx", calibration)
    inputs = example_inputs(TRACED, 32.0, seed=3)
    with torch.no_grad():
        expected = net(*inputs).numpy()
    got = run_onnx(session(path), *(t.numpy() for t in inputs))
    assert got.shape == expected.shape
    # Random weights amplify quantisation error; a trained net stays within ~0.1 px (see the report).
    assert np.median(np.abs(got - expected)) < 0.05 * 32.0


def test_checkpoint_round_trip(net, tmp_path):
    module = RefineModule(net)
    checkpoint = {"state_dict": module.state_dict()}
    module.on_save_checkpoint(checkpoint)
    torch.save(checkpoint, tmp_path / "last.ckpt")
    loaded = load_refinenet(tmp_path / "last.ckpt")
    inputs = example_inputs((40, 24), 32.0)
    with torch.no_grad():
        assert torch.equal(loaded(*inputs), net(*inputs))
    checkpoint["hyper_parameters"] = {"optimizer": torch.optim.AdamW}  # what a Python-built module stores
    torch.save(checkpoint, tmp_path / "pickled.ckpt")
    with pytest.raises(InputError, match="trusted"):
        load_refinenet(tmp_path / "pickled.ckpt")
    assert torch.equal(load_refinenet(tmp_path / "pickled.ckpt", trusted=True)(*inputs), loaded(*inputs))
    torch.save({"state_dict": {}}, tmp_path / "other.ckpt")
    with pytest.raises(InputError, match="RefineModule"):
        load_refinenet(tmp_path / "other.ckpt")
    with pytest.raises(InputError, match="not found"):
        load_refinenet(tmp_path / "missing.ckpt")


def test_error_input_network_exports_with_four_named_inputs(tmp_path):
    torch.manual_seed(1)
    model = RefineNet(32.0, (8, 16, 16), (1,), error_input=True)
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    model.eval()
    path = export_onnx(model, tmp_path / "refine_dynamic.onnx", TRACED, dynamic=True)
    assert [i.name for i in onnx.load(str(path)).graph.input] == ["left", "disparity", "valid", "error"]
    assert parity(path, model, (75, 53)) < PARITY_PX
    # the error plane is really read: changing it changes the output
    inputs = example_inputs(TRACED, 32.0, seed=2, names=model.input_names)
    with torch.no_grad():
        base = model(*inputs)
        changed = model(*inputs[:3], inputs[3] + 0.5)
    assert float((base - changed).abs().max()) > 1e-3


def test_weights_file_round_trip_and_bad_file(tmp_path):
    from mirrorstereo.refine.export import load_weights, save_weights

    model = RefineNet(24.0, (4, 8, 8), (1,), error_input=True)
    path = save_weights(model, tmp_path / "refine.pt")
    # the same network, the same bytes (wherever it is written): a re-exported bundle does not churn
    assert save_weights(model, tmp_path / "again.pt").read_bytes() == path.read_bytes()
    loaded = load_weights(path)
    assert loaded.init_args == model.init_args
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), loaded.state_dict().values()))
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(InputError, match="junk.pt"):
        load_weights(tmp_path / "junk.pt")
    torch.save({"format": "something else"}, tmp_path / "other.pt")
    with pytest.raises(InputError, match="not a RefineNet weights file"):
        load_weights(tmp_path / "other.pt")


def test_candidates_network_exports_its_choice_exactly(tmp_path):
    torch.manual_seed(4)
    model = RefineNet(32.0, (8, 16, 16), (1,), error_input=True, candidates=True)
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    model.eval()
    path = export_onnx(model, tmp_path / "refine_dynamic.onnx", TRACED, dynamic=True)
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["left", "disparity", "valid", "error", "candidates"]
    ops = {node.op_type for node in graph.node}
    assert "GridSample" not in ops and "ArgMax" in ops
    # the output is one of the exact input values or the regressed one; the argmax is the same in both
    # runtimes unless two logits tie within float rounding, which seeded random weights do not produce
    assert parity(path, model, (75, 53)) < PARITY_PX
