"""A bundle made once per test session from a small random RefineNet and the cached default calibration,
plus a rendered raw frame of the default rig (no training: the mechanics do not depend on the weights)."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

import numpy as np

# the traced (static) size is the rectified one; parity is checked at this other size
PARITY_SIZE = (203, 147)


def random_net(seed: int = 0, **overrides):
    """A small RefineNet whose output differs from its input (the untrained head is the identity).

    ``select=False`` (a soft blend): with the hard choice a pixel whose keep-logit is within float rounding of
    0 may pick the other branch in onnxruntime than in torch, a difference of a whole residual that says
    nothing about the export.
    """
    import torch

    from mirrorstereo.refine.net import RefineNet

    torch.manual_seed(seed)
    net = RefineNet(**{"max_disparity_px": 96.0, "channels": (4, 8, 8), "context_dilations": (1,),
                       "select": False, **overrides})
    torch.nn.init.normal_(net.head.weight, std=0.05)
    return net.eval()


@functools.lru_cache(maxsize=None)
def built_bundle() -> tuple[Path, object]:
    """(bundle folder, the RefineNet in it), once per session."""
    from mirrorstereo.refine.export import export_bundle
    from mirrorstereo.rig.calibration import save_calibration
    from tests.conftest import calibrated_chain

    _, calib, _, _, _ = calibrated_chain("default")
    root = Path(tempfile.mkdtemp(prefix="mirrorstereo-test-bundle-"))
    atexit.register(shutil.rmtree, root, True)
    save_calibration(root / "rig-calib.yaml", calib)
    net = random_net()
    export_bundle(net, root / "rig-calib.yaml", root / "bundle", parity_size=PARITY_SIZE)
    return root / "bundle", net


@functools.lru_cache(maxsize=None)
def rendered_frame() -> np.ndarray:
    """(480, 640, 3) uint8 BGR raw frame of the default scene through the default rig."""
    from mirrorstereo.sim.render import RenderOptions, render
    from mirrorstereo.sim.scene import load_scene
    from mirrorstereo.config import resolve_config
    from tests.conftest import shipped_rig

    scene = load_scene(resolve_config("default", "scene"))
    return render(shipped_rig("default"), scene, RenderOptions(supersample=1, noise_sigma=1.0, seed=7)).image
