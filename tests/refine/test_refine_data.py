"""mirrorstereo.refine.data: seeded items, the numpy -> torch converter, the npz cache."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mirrorstereo.check import ConfigError, InputError
from mirrorstereo.match import MatcherConfig
from mirrorstereo.refine.data import PairDataset, RefineItem, initialise, to_sample
from mirrorstereo.sim.pairs import make_pair

SIZE = (96, 64)  # (w, h)
MATCHER = MatcherConfig(name="sgm", max_disparity_px=16)


def _dataset(**kwargs) -> PairDataset:
    args = dict(base_seed=100, length=5, size=SIZE, max_disparity_px=16, matcher=MATCHER)
    args.update(kwargs)
    return PairDataset(**args)


def test_item_is_the_pair_of_its_seed_with_the_matcher_output():
    data = _dataset()
    item = data.item(3)
    pair = make_pair(103, SIZE, 16)
    assert np.array_equal(item.left_bgr, pair.left_bgr) and np.array_equal(item.gt_px, pair.disparity_px)
    measured, filled = initialise(pair.left_bgr, pair.right_bgr, MATCHER)
    assert np.array_equal(item.measured, measured.valid) and np.array_equal(item.init_px, filled.disparity_px)
    # Measured pixels keep the matcher's value; the filling only touches the holes.
    assert np.array_equal(item.init_px[measured.valid], measured.disparity_px[measured.valid])
    assert 0.2 < measured.valid.mean() < 1.0


def test_same_index_same_tensors():
    a, b = _dataset()[2], _dataset()[2]
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not torch.equal(_dataset()[1].left, a.left)


def test_converter_conventions():
    left = np.zeros((4, 6, 3), np.uint8)
    left[0, 1] = (255, 0, 0)  # pure blue in BGR
    gt = np.arange(24, dtype=np.float32).reshape(4, 6)
    right = np.roll(left, -1, axis=1)  # left x matches right x - 1
    item = RefineItem(left, right, np.ones_like(gt), gt > 5, gt, gt > 20)
    sample = to_sample(item)
    # d = 1 px is exact except where x - 1 leaves the view (column 0, spread 2 px by the 5 x 5 box)
    assert sample.error.shape == (1, 4, 6) and float(sample.error[0, :, 3:].max()) == 0.0
    assert sample.left.shape == (3, 4, 6) and sample.left.dtype == torch.float32
    assert sample.left[:, 0, 1].tolist() == [0.0, 0.0, 1.0]  # RGB in [0, 1]: blue is the last channel
    assert sample.disparity.shape == (1, 4, 6) and float(sample.disparity[0, 1, 2]) == 1.0
    assert sample.valid.dtype == torch.float32 and set(sample.valid.unique().tolist()) == {0.0, 1.0}
    assert sample.occluded.dtype == torch.bool


def test_cache_round_trip(tmp_path):
    cached = _dataset(cache_dir=tmp_path, shard_size=2)
    with pytest.raises(InputError, match="shard"):
        cached.item(0)  # nothing written yet: a clear error, not silent generation
    cached.write_shards(workers=1, progress=False)
    assert len(list(cached.cache_dir.glob("shard*.npz"))) == 3
    fresh = _dataset()
    for index in (0, 3, 4):
        assert all(torch.equal(x, y) for x, y in zip(cached[index], fresh[index]))
    # Other settings, other folder: a cache never serves items of another configuration.
    assert _dataset(cache_dir=tmp_path, base_seed=200).cache_dir != cached.cache_dir


def test_bad_settings_raise_config_errors():
    with pytest.raises(ConfigError, match="matcher.max_disparity_px"):
        _dataset(max_disparity_px=32)
    with pytest.raises(ConfigError, match="fill"):
        _dataset(fill="bilateral")
    with pytest.raises(ConfigError):
        _dataset(length=0)


@pytest.fixture
def default_rig_chain(monkeypatch):
    """Rig pairs through the session's calibrated default rig (the data module's own chain calibrates
    from other boards, ~30 s more: the pairs' logic is the same)."""
    from mirrorstereo.refine import data
    from tests.conftest import calibrated_chain

    rig, calib, pose, _, rectifier = calibrated_chain("default")
    monkeypatch.setattr(data, "_rig_chain", lambda name: (rig, calib, rectifier, pose))
    return calib


def test_rig_pairs_mix_in_by_fraction_and_are_cropped_with_trusted_truth(default_rig_chain):
    from mirrorstereo.refine.data import rig_item

    size = (128, 96)
    matcher = MatcherConfig(name="sgm", max_disparity_px=64)
    mixed = PairDataset(0, 6, size, 64, matcher, rig="default", rig_fraction=0.5)
    fast = PairDataset(0, 6, size, 64, matcher)
    same = [np.array_equal(mixed.item(i).left_bgr, fast.item(i).left_bgr) for i in range(6)]
    assert 0 < sum(same) < 6  # some items are rig pairs, the others the very fast pairs of their seed
    rig_index = same.index(False)
    a, b = rig_item(rig_index, "default", size), rig_item(rig_index, "default", size)
    assert np.array_equal(a.left_bgr, b.left_bgr) and np.array_equal(a.disparity_px, b.disparity_px, equal_nan=True)
    assert a.disparity_px.shape == size[::-1] and a.left_bgr.shape == size[::-1] + (3,)
    # the chosen window is mostly trusted truth; untrusted truth and nothing-there are NaN, never 0
    assert np.isfinite(a.disparity_px).mean() > 0.5
    assert np.all(a.disparity_px[np.isfinite(a.disparity_px)] > 0)
    # the cache key separates mixed data from fast-only data
    assert mixed.cache_key() != fast.cache_key()
    with pytest.raises(ConfigError, match="rig_fraction"):
        PairDataset(0, 6, size, 64, matcher, rig=None, rig_fraction=0.5)
