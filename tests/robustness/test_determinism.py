"""Determinism: the same settings and seeds give byte-identical synthetic shards (the tiny config's identical
CPU loss curve is checked in test_training_faults)."""

from __future__ import annotations

import hashlib

from mirrorstereo.match import MatcherConfig
from mirrorstereo.refine.data import PairDataset


def _shards(root, **kwargs) -> dict[str, str]:
    data = PairDataset(base_seed=7, length=5, size=(64, 48), max_disparity_px=16,
                       matcher=MatcherConfig(name="sgm", max_disparity_px=16), cache_dir=root, shard_size=2, **kwargs)
    data.write_shards(workers=1, progress=False)
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(data.cache_dir.glob("*.npz"))}


def test_same_seed_same_shard_hashes(tmp_path):
    first = _shards(tmp_path / "a")
    assert len(first) == 3 and first == _shards(tmp_path / "b")
    assert _shards(tmp_path / "c", photometric=False) != first  # the hash does see the content
