"""How many runs have learned by episode x (the authors' way of reading BBRL), on synthetic runs."""

import numpy as np
import pytest

from introspect.experiments.analysis.aggregate import time_to_learn
from introspect.experiments.analysis.stats import block_means, episodes_to_reach


def test_a_runs_first_evaluation_at_the_threshold_or_never():
    episodes = np.array([100, 200, 300, 400])
    assert episodes_to_reach(episodes, [0.1, 0.85, 0.7, 0.9], 0.8) == 200
    assert episodes_to_reach(episodes, [0.1, 0.79, 0.7, 0.75], 0.8) is None
    assert episodes_to_reach(episodes, [0.1, 0.2, 0.8, 0.7], 0.8) == 300  # exactly at it counts
    assert episodes_to_reach(episodes, [0.1, 0.2, 0.8 * 0.85, 0.7], 0.8 * 0.85) == 300  # a relative threshold


def test_with_one_training_length_the_fraction_learned_is_the_plain_fraction():
    """No run is censored before the end, so Kaplan-Meier steps by 1/n at each run's first episode."""
    first = [300, 100, None, 300, None]
    t = time_to_learn(first, [2000] * 5)
    np.testing.assert_allclose(t.x, [0, 100, 300, 2000])  # the censored runs' end is a step of zero height
    np.testing.assert_allclose(t.fraction, [0.0, 0.2, 0.6, 0.6])
    assert (t.low <= t.fraction + 1e-12).all() and (t.fraction <= t.high + 1e-12).all()
    # a plain proportion, so its exact Clopper-Pearson band: 1 of 5, then 3 of 5
    assert t.low[1] == pytest.approx(0.00505, abs=1e-4) and t.high[1] == pytest.approx(0.7164, abs=1e-3)
    assert t.high[-1] == pytest.approx(0.9473, abs=1e-3)
    assert t.learned == 3 and t.median == 300
    everyone = time_to_learn([100] * 10, [2000] * 10)
    assert everyone.fraction[-1] == 1.0 and everyone.median == 100
    assert everyone.high[-1] == 1.0 and everyone.low[-1] == pytest.approx(0.6915, abs=1e-3)  # 10 of 10


def test_block_means_are_the_authors_100_episode_blocks():
    success = np.r_[np.zeros(100), np.ones(100), np.ones(50)]
    np.testing.assert_array_equal(block_means(success), [0.0, 1.0])
    assert block_means(np.ones(99)).size == 0
    with pytest.raises(ValueError):
        time_to_learn([], [])
