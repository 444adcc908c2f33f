"""The graph cut's integer smoothness table must stay a metric (alpha-expansion needs it)."""

import itertools

import numpy as np
import pytest

from mirrorstereo.match import GraphCutConfig
from mirrorstereo.match.graph_cut import ENERGY_SCALE, smoothness_table


@pytest.mark.parametrize("smoothness", ["potts", "truncated_linear"])
@pytest.mark.parametrize("weight", [0.1, 0.37, 1.0, 10.0])
@pytest.mark.parametrize("truncation", [0.5, 2.5, 4.0])
def test_smoothness_table_is_a_metric(smoothness, weight, truncation):
    params = GraphCutConfig(smoothness=smoothness, smoothness_weight=weight, truncation_px=truncation)
    table = smoothness_table(7, 1, params).astype(np.int64)
    assert table.dtype == np.int64 and np.array_equal(table, table.T) and np.all(np.diag(table) == 0)
    for a, b, c in itertools.product(range(7), repeat=3):
        assert table[a, c] <= table[a, b] + table[b, c]


def test_smoothness_table_values():
    params = GraphCutConfig(smoothness_weight=2.0, truncation_px=3.0)
    np.testing.assert_array_equal(smoothness_table(5, 2, params)[0],  # label step 2 px
                                  ENERGY_SCALE * 2.0 * np.array([0, 2, 3, 3, 3]))
