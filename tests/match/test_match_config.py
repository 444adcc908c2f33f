"""MatcherConfig and its nested SGM / graph-cut settings: defaults, YAML round trip, clear errors."""

import math

import pytest

from mirrorstereo.check import ConfigError
from mirrorstereo.config import from_mapping, to_mapping
from mirrorstereo.match import GraphCutConfig, MatcherConfig, SgmConfig


def test_defaults_are_valid_and_round_trip_through_a_mapping():
    config = MatcherConfig("graphcut", max_disparity_px=64)
    assert config.num_disparities == 65
    assert from_mapping(MatcherConfig, to_mapping(config), "x.yaml") == config


def test_nested_settings_from_a_mapping():
    config = from_mapping(MatcherConfig, {"name": "sgm", "max_disparity_px": 40, "lr_tolerance_px": "inf",
                                          "sgm": {"mode": "sgbm_3way", "p1": 100, "p2": 400}}, "m.yaml")
    assert config.sgm == SgmConfig(mode="sgbm_3way", p1=100, p2=400)
    assert math.isinf(config.lr_tolerance_px) and config.one_pass
    assert not MatcherConfig("sgm", 40).one_pass  # the default checks both ways


@pytest.mark.parametrize("kwargs, message", [
    (dict(max_disparity_px=10, min_disparity_px=10), "disparity range is empty"),
    (dict(max_disparity_px=5, min_disparity_px=10), "disparity range is empty"),
    (dict(max_disparity_px=10, min_disparity_px=-2), "min_disparity_px"),
    (dict(max_disparity_px=10, window_size_px=4), "odd"),
    (dict(max_disparity_px=10, window_size_px=0), "window_size_px"),
    (dict(max_disparity_px=10, lr_tolerance_px=-1.0), "lr_tolerance_px"),
    (dict(max_disparity_px=10.5), "max_disparity_px"),
    (dict(max_disparity_px=10, sgm=SgmConfig()), None),
    (dict(max_disparity_px=10, sgm=SgmConfig(p1=5000)), "p2"),  # above the default P2 = 32 * 3 * 5^2
])
def test_matcher_config_validation(kwargs, message):
    if message is None:
        MatcherConfig("sgm", **kwargs)
        return
    with pytest.raises(ValueError, match=message):
        MatcherConfig("sad", **kwargs)


def test_unknown_matcher_name():
    with pytest.raises(ValueError, match="name"):
        MatcherConfig("census", 10)


@pytest.mark.parametrize("kwargs, message", [
    (dict(p1=100, p2=100), "p2"),
    (dict(pre_filter_cap=64), "pre_filter_cap"),
    (dict(uniqueness_ratio=-1), "uniqueness_ratio"),
    (dict(mode="fast"), "mode"),
    (dict(half_pixel_pass=1), "half_pixel_pass"),
])
def test_sgm_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SgmConfig(**kwargs)


@pytest.mark.parametrize("kwargs, message", [
    (dict(smoothness="quadratic"), "smoothness"),
    (dict(smoothness_weight=-1.0), "smoothness_weight"),
    (dict(truncation_px=0.0), "truncation_px"),
    (dict(data_truncation=float("nan")), "data_truncation"),
    (dict(iterations=0), "iterations"),
    (dict(label_step_px=0), "label_step_px"),
])
def test_graphcut_config_validation(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GraphCutConfig(**kwargs)


def test_yaml_errors_name_the_file_and_field():
    with pytest.raises(ConfigError, match=r"m\.yaml: .*disparity range is empty"):
        from_mapping(MatcherConfig, {"name": "sad", "max_disparity_px": 0}, "m.yaml")
    with pytest.raises(ConfigError, match=r"m\.yaml: graphcut\.lamda: unknown key"):
        from_mapping(MatcherConfig, {"name": "graphcut", "max_disparity_px": 9, "graphcut": {"lamda": 3}},
                     "m.yaml")
    with pytest.raises(ConfigError, match=r"m\.yaml: name: expected one of"):
        from_mapping(MatcherConfig, {"name": "bm", "max_disparity_px": 9}, "m.yaml")
