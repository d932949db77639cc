"""examples/sb3_monitor.py end to end at tiny budgets: experiment 4's table on a Stable-Baselines3 policy."""

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from introspect.monitor.predict import AUROC, BALANCED_ACCURACY, cross_validated, grouped_folds

ROOT = Path(__file__).resolve().parents[1]
FOLDS = 2


def _example(name: str):
    """An example script as a module (registered, so that its dataclasses resolve their module)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}", ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


monitor = _example("sb3_monitor")

# a few thousand teacher steps learn enough that, with a 120-step limit, some episodes of each level fail
# and some do not
TINY = dict(teacher_steps=1024, n_steps=256, record_episodes=4, vae_epochs=2, vae_batch_size=64, episodes=10,
            max_episode_steps=120, folds=FOLDS)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("sb3-monitor")
    return monitor.main(monitor.Args(out=str(out), **TINY))


def _scores(run):
    return [c.score for c in run["cells"] if c.score is not None]


def test_the_teacher_is_sb3_internal_states_teacher():
    """The same defaults and the same seeds as examples/sb3_internal_states.py give the same teacher."""
    other = _example("sb3_internal_states")
    mine, theirs = monitor.Args(), other.Args()
    for name in ("seed", "env_id", "threads", "teacher_steps", "n_steps", "batch_size", "n_epochs", "learning_rate",
                 "eval_episodes", "record_episodes", "layers", "vae_epochs", "vae_batch_size"):
        assert getattr(mine, name) == getattr(theirs, name), name
    # its seeds are the first four of the example's (teacher, recording, VAE, evaluation)
    assert monitor.derived_seeds(0, 10)[:4] == other.derived_seeds(0, 4 + theirs.learner_seeds)[:4]


def test_every_field_is_a_flag():
    args = monitor.parse_args(["--episodes", "7", "--noise-levels", "0,0.2", "--no-permuted",
                               "--learning-rate", "1e-3"])
    assert (args.episodes, args.noise_levels, args.permuted, args.learning_rate) == (7, "0,0.2", False, 1e-3)
    assert dataclasses.asdict(monitor.parse_args([])) == dataclasses.asdict(monitor.Args())
    assert all(f.metadata.get("help") for f in dataclasses.fields(monitor.Args))  # --help describes each


def test_the_noise_is_added_to_what_the_policy_sees():
    std = np.array([0.5, 0.0, 0.02, 0.1])
    noisy = monitor.GaussianObservationNoise(gym.make("CartPole-v1"), std, seed=3)
    clean = gym.make("CartPole-v1")
    a, b = noisy.reset(seed=1)[0], clean.reset(seed=1)[0]  # the same state, seen through the noise
    assert a.dtype == b.dtype and a[1] == b[1] and (a[[0, 2, 3]] != b[[0, 2, 3]]).all()
    a, b = noisy.step(1)[0], clean.step(1)[0]
    assert a[1] == b[1] and (a[[0, 2, 3]] != b[[0, 2, 3]]).all()
    z = np.array([noisy.observation(np.zeros(4, dtype=np.float32)) for _ in range(2000)])
    np.testing.assert_allclose(z.std(axis=0), std, rtol=0.1)
    np.testing.assert_allclose(z.mean(axis=0), 0, atol=0.05)
    same = monitor.GaussianObservationNoise(gym.make("CartPole-v1"), std, seed=3)
    np.testing.assert_array_equal(same.reset(seed=1)[0], monitor.GaussianObservationNoise(
        gym.make("CartPole-v1"), std, seed=3).reset(seed=1)[0])  # seeded: the same noise
    with pytest.raises(ValueError, match="non-negative"):
        monitor.GaussianObservationNoise(gym.make("CartPole-v1"), -std, seed=0)


def test_outputs_exist_and_the_counts_add_up(run):
    out, m, args = run["out"], run["monitored"], monitor.Args(**TINY)
    results = json.loads((out / "results.json").read_text())
    table = (out / "table.md").read_text()
    assert results["counts"] == run["counts"]
    assert sum(c["episodes"] for c in run["counts"]) == len(run["levels"]) * args.episodes == len(m["lengths"])
    assert sum(c["rows"] for c in run["counts"]) == len(m["episode"]) == len(m["activations"])
    assert sum(c["failed"] for c in run["counts"]) == int(m["failed"].sum())
    # a row per step of each episode; failed: it ended before the step limit
    np.testing.assert_array_equal(np.bincount(m["episode"]), m["lengths"])
    np.testing.assert_array_equal(m["failed"], m["lengths"] < args.max_episode_steps)
    assert m["lengths"].max() <= args.max_episode_steps
    assert [len(v) for v in results["lengths"].values()] == [args.episodes] * len(run["levels"])
    for c in run["counts"]:
        assert 0 <= c["failed"] <= c["episodes"]
        assert f"noise {c['noise']:.2f}, {c['episodes']} episodes, {c['failed']} failed" in table
    assert results["vae_health"]["latent"] == 50 and len(results["table"]["cells"]) == len(run["cells"])
    # every input and detector has its row; the failure column pooled over levels is scored
    for row in run["rows"]:
        assert f"| {row} |" in table
    pooled = [c.score for c in run["cells"] if c.column == "failure, levels pooled"]
    assert len(pooled) == 7 and all(s is not None for s in pooled)


def test_the_recorded_row_is_the_policys_forward_on_the_noisy_observation(run):
    m, teacher = run["monitored"], run["teacher"]
    net = teacher.policy.mlp_extractor.policy_net
    rows = np.flatnonzero(m["level"] == len(run["levels"]) - 1)[:50]  # the noisiest level
    with torch.no_grad():
        h1 = net[1](net[0](torch.as_tensor(m["observations"][rows])))
        h2 = net[3](net[2](h1))
    np.testing.assert_allclose(m["activations"][rows], torch.cat([h1, h2], -1).numpy(), rtol=1e-5, atol=1e-6)
    assert m["observations"].shape[1] == 4 and m["activations"].shape[1] == 128
    assert m["state"].latent_mean.shape == (len(m["episode"]), 50)


def test_each_score_has_its_mean_inside_its_interval_and_the_right_chance(run):
    scores = _scores(run)
    assert scores
    for s in scores:
        assert s.ci_low <= s.mean <= s.ci_high, s
        assert len(s.folds) == FOLDS
        if s.metric == AUROC:
            assert s.chance == 0.5
        else:
            assert s.metric == BALANCED_ACCURACY and s.chance == pytest.approx(1 / len(run["levels"]), abs=1e-4)
    noise = [c.score for c in run["cells"] if c.column.startswith("noise level")]
    assert len(noise) == 5 and all(s.metric == BALANCED_ACCURACY for s in noise)


def test_no_episode_is_in_a_folds_train_and_test_rows(run):
    m = run["monitored"]
    groups = m["episode"]
    for labels in (m["failed"][groups], m["level"]):
        folds = grouped_folds(labels, groups, FOLDS, seed=0)
        assert len(folds) == FOLDS
        for train, test in folds:
            assert not set(groups[train]) & set(groups[test])
        assert sorted(np.concatenate([test for _, test in folds]).tolist()) == list(range(len(groups)))


def test_a_label_independent_of_the_inputs_scores_near_chance(run):
    """An outcome drawn at random per episode, read from the means + log-variances (100 inputs): the mean AUROC
    over 20 draws stays near 0.5 on folds grouped by episode. On folds that split episodes (a row on each side)
    the same labels are learned from the episodes' own rows, and the mean is well above: what the grouping
    prevents."""
    m = run["monitored"]
    inputs, _ = monitor.table_inputs(m)
    x, groups = inputs["means + log-variances (100)"], m["episode"]

    def mean_auroc(folds_by: np.ndarray) -> float:
        rng = np.random.default_rng(0)
        labels = [rng.permutation(np.arange(len(m["lengths"])) % 2)[groups] for _ in range(20)]  # half "fail"
        return float(np.mean([cross_validated(x, y, folds_by, AUROC, FOLDS, seed=0, permuted=False).mean
                              for y in labels]))

    grouped = mean_auroc(groups)
    assert abs(grouped - 0.5) < 0.08, grouped
    assert mean_auroc(np.arange(len(groups))) > grouped + 0.08  # rows as groups: episodes leak
