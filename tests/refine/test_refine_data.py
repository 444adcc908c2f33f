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
    item = RefineItem(left, gt + 1, gt > 5, gt, gt > 20)
    sample = to_sample(item)
    assert sample.left.shape == (3, 4, 6) and sample.left.dtype == torch.float32
    assert sample.left[:, 0, 1].tolist() == [0.0, 0.0, 1.0]  # RGB in [0, 1]: blue is the last channel
    assert sample.disparity.shape == (1, 4, 6) and float(sample.disparity[0, 1, 2]) == 9.0  # (row, col)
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
