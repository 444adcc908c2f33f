import math

import pytest

from mirrorstereo.check import ConfigError
from mirrorstereo.config import CONFIG_ROOT
from mirrorstereo.io import load_yaml, save_yaml
from mirrorstereo.rig.spec import load_rig, save_rig
RIGS = ("default", "planar", "wide")


@pytest.mark.parametrize("name", RIGS)
def test_shipped_rigs_load_and_round_trip(name, tmp_path):
    rig = load_rig(CONFIG_ROOT / "rig" / f"{name}.yaml")
    assert rig.camera.resolution == (640, 480)
    save_rig(tmp_path / "rig.yaml", rig)
    assert load_rig(tmp_path / "rig.yaml") == rig


def test_planar_rig_has_infinite_radius():
    rig = load_rig(CONFIG_ROOT / "rig" / "planar.yaml")
    assert all(m.planar and math.isinf(m.focal_mm) for m in rig.mirrors)
    assert not rig.convex


def _broken(tmp_path, edit):
    data = load_yaml(CONFIG_ROOT / "rig" / "default.yaml")
    edit(data)
    path = tmp_path / "broken.yaml"
    save_yaml(path, data)
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["mirrors"][1].pop("radius_mm"), "mirrors[1].radius_mm: missing required field"),
    (lambda d: d["mirrors"][0].update(radius_mm=-5.0), "radius_mm: expected a positive"),
    (lambda d: d["mirrors"][0].update(radius_mm=float("nan")), "expected a number, got NaN"),
    (lambda d: d["camera"].update(focal_mm="long"), "camera.focal_mm: expected a number"),
    (lambda d: d["camera"].update(focl_mm=4.0), "camera.focl_mm: unknown key"),
    (lambda d: d["camera"].update(resolution=[640]), "camera.resolution: expected 2 items"),
    (lambda d: d["camera"].update(principal_point_px=[900.0, 10.0]), "principal_point_px"),
    (lambda d: d["mirrors"][0].update(vertex_mm=[36.0, 0.0, 140.0]), "must lie on the -x side"),
    (lambda d: d.update(edge_distance_mm=0), "edge_distance_mm: expected a positive"),
])
def test_bad_rig_files_name_file_and_field(tmp_path, edit, message):
    path = _broken(tmp_path, edit)
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_rig(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera: [1, 2\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_rig(bad)
