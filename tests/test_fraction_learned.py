"""How many runs have learned by episode x (the authors' way of reading BBRL), on synthetic runs."""

import numpy as np
import pytest

from introspect.experiments.analysis.stats import block_means, first_at_or_above, fraction_learned


def test_first_evaluation_at_the_threshold_or_never():
    episodes = np.array([100, 200, 300, 400])
    assert first_at_or_above(episodes, [0.1, 0.85, 0.7, 0.9], 0.8) == 200
    assert first_at_or_above(episodes, [0.1, 0.79, 0.7, 0.75], 0.8) is None
    assert first_at_or_above(episodes, [0.1, 0.2, 0.8, 0.7], 0.8) == 300  # exactly at it counts


def test_fraction_learned_steps_up_at_each_runs_first_episode_with_exact_bounds():
    first = [300, 100, None, 300, None]
    frac, low, high = fraction_learned(first, [100, 200, 300, 400])
    np.testing.assert_allclose(frac, [0.2, 0.2, 0.6, 0.6])
    assert (low <= frac).all() and (frac <= high).all()
    assert low[0] == pytest.approx(0.00505, abs=1e-4) and high[-1] == pytest.approx(0.9473, abs=1e-3)  # 1/5, 3/5
    all_learned, lo, hi = fraction_learned([100] * 10, [100])
    assert all_learned[0] == 1.0 and hi[0] == 1.0 and lo[0] == pytest.approx(0.6915, abs=1e-3)
    with pytest.raises(ValueError):
        fraction_learned([], [100])


def test_block_means_are_the_authors_100_episode_blocks():
    success = np.r_[np.zeros(100), np.ones(100), np.ones(50)]
    np.testing.assert_array_equal(block_means(success), [0.0, 1.0])
    assert block_means(np.ones(99)).size == 0
