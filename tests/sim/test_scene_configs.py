"""Every shipped config loads; scene files fail with the file and field named."""

from pathlib import Path

import pytest

from mirrorstereo.check import ConfigError
from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.io import save_yaml
from mirrorstereo.rig.spec import load_rig
from mirrorstereo.sim.scene import load_scene

LOADERS = {"rig": load_rig, "scene": load_scene}


@pytest.mark.parametrize("path", sorted(p for p in CONFIG_ROOT.glob("*/*.yaml") if p.parent.name in LOADERS),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_config_loads(path: Path):
    LOADERS[path.parent.name](path)


@pytest.mark.parametrize("objects, message", [
    ([{"kind": "sphere", "centre_mm": [0, 0, 500]}], "radius_mm must be positive"),
    ([{"kind": "cone", "centre_mm": [0, 0, 500]}], "objects[0].kind: expected one of"),
    ([{"kind": "sphere", "centre_mm": [0, 0, 500], "radius_mm": 5, "colour": [1, 0, 0]}],
     "objects[0].colour: unknown key"),
    ([{"kind": "box", "centre_mm": [0, 0], "size_mm": [1, 1, 1]}], "objects[0].centre_mm: expected 3 items"),
])
def test_bad_scene_files(tmp_path, objects, message):
    path = tmp_path / "scene.yaml"
    save_yaml(path, {"name": "bad", "objects": objects})
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    assert str(path) in str(info.value) and message in str(info.value)
