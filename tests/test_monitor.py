"""Experiment 4, the monitor: monitored episodes (``introspect monitor``), the VAE's reading of activations,
and the grouped cross-validation behind ``introspect predict-state``."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
from scipy import stats

from introspect import cli
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import ACTIVATION_DIM
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.records import Provenance
from introspect.choreographer.train import train_choreographer
from introspect.env.fetch_rot import NET_INPUT_DIM
from introspect.introspection.config import VAEConfig
from introspect.introspection.io import behaviours_used, load_vae_file
from introspect.introspection.jobs import RecordingConfig, collect_activations, train_vae_job
from introspect.monitor.jobs import RECORD_FILE, PredictConfig, predict_state, read_monitor_output
from introspect.monitor.predict import (
    AUROC,
    BALANCED_ACCURACY,
    INTERVAL,
    T_INTERVAL,
    Score,
    cross_validated,
    detector,
    grouped_folds,
    permuted_labels,
)
from introspect.monitor.records import (
    DECISIONS,
    NOT_REACHED,
    InternalStateTrace,
    MonitorProvenance,
    MonitorRecord,
    save_record,
)
from introspect.monitor.trace import internal_state_trace


@pytest.fixture(scope="module")
def vae_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("vae")
    collect_activations(None, d / "acts.npz", RecordingConfig(episodes=6, seed=0))
    train_vae_job(d / "acts.npz", d / "vae.pt", VAEConfig(epochs=2, seed=0))
    return d / "vae.pt"


def _monitor(vae_file, out, *extra):
    return cli.main(["monitor", "--vae", str(vae_file), "--episodes", "3", "--noise", "0.1", "--out", str(out),
                     "--json", *extra])


# ----------------------------------------------------------------------------- introspect monitor
def test_monitor_writes_the_record_the_figure_and_its_summary(vae_file, tmp_path, capsys):
    assert _monitor(vae_file, tmp_path / "a") == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for name in ("monitor.npz", "monitor.png", "monitor.json"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    assert (tmp_path / "a" / "monitor.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = read_monitor_output(tmp_path / "a")
    n = len(r.phase)
    assert r.episodes == 3 and summary["rows"] == n and 3 <= n <= 150  # driven steps only, at most 50 each
    assert r.net_input.shape == (n, NET_INPUT_DIM) and r.activations.shape == (n, ACTIVATION_DIM)
    assert r.state.latent_mean.shape == r.state.latent_logvar.shape == (n, 50)
    assert r.state.recon_error.shape == r.state.kl.shape == (n,) and (r.state.kl >= 0).all()
    assert r.decision_steps.shape == (3, DECISIONS) and (r.decision_steps[:, 0] == 0).all()
    assert set(np.unique(r.phase)) <= {0, 1, 2} and (r.behaviour == r.phase).all()  # the fixed order
    for e in range(3):
        steps = r.step[r.episode == e]
        assert (steps == np.arange(len(steps))).all()  # every driven step, in order
    for k in range(DECISIONS):
        rows = r.decision_rows(k)
        assert all(r.phase[row] >= k for row in rows if row >= 0)  # the phase's first input (or a later one's)
    # the stored activations are the FE's on the stored input, and the trace is the VAE's reading of them
    net = load_behaviours(None)
    with torch.no_grad():
        h1 = torch.nn.functional.elu(net.fc1(torch.from_numpy(r.net_input)))
        h2 = torch.nn.functional.elu(net.fc2(h1))
    np.testing.assert_allclose(r.activations, torch.cat([h1, h2], 1).numpy(), atol=1e-5)
    again = internal_state_trace(load_vae_file(vae_file, behaviours_used(net)), r.activations)
    np.testing.assert_allclose(again.recon_error, r.state.recon_error, rtol=1e-5)
    assert r.provenance.noise == 0.1 and r.provenance.controller == "fixed order"


def test_monitor_is_deterministic(vae_file, tmp_path):
    assert _monitor(vae_file, tmp_path / "a") == 0
    assert _monitor(vae_file, tmp_path / "b") == 0
    assert _monitor(vae_file, tmp_path / "c", "--seed", "1") == 0
    a, b, c = (read_monitor_output(tmp_path / x) for x in "abc")
    for key in ("success", "decision_steps", "timeout_phase", "phase", "step", "episode"):
        assert np.array_equal(getattr(a, key), getattr(b, key)), key
    np.testing.assert_array_equal(a.net_input, b.net_input)
    np.testing.assert_array_equal(a.state.latent_mean, b.state.latent_mean)
    assert not np.array_equal(a.net_input[:3], c.net_input[:3])  # another seed: other episodes


def test_monitor_plays_a_choreographer_run(vae_file, tmp_path):
    config = ChoreographerConfig(variant="means", episodes=2, eval_every=2, eval_episodes=1)
    net = load_behaviours(None)
    train_choreographer(config, tmp_path / "run", net, load_vae_file(vae_file, behaviours_used(net)), progress=False,
                        provenance=Provenance(vae=str(vae_file)), tensorboard=False)
    assert _monitor(vae_file, tmp_path / "m", "--run", str(tmp_path / "run")) == 0
    r = read_monitor_output(tmp_path / "m")
    assert r.provenance.variant == "means" and r.provenance.controller == str(tmp_path / "run")
    assert set(np.unique(r.behaviour)) <= {0, 1, 2}
    reached = r.decision_steps != NOT_REACHED
    assert (reached[:, 0]).all() and (reached[:, 1:] <= reached[:, :-1]).all()  # a later one only after each


def test_monitor_refuses_bad_input_with_one_line(vae_file, tmp_path, capsys):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("mine")
    alone = tmp_path / "alone.pt"
    shutil.copy(vae_file, alone)  # no .json beside it: nothing says whose activations it read
    (tmp_path / "notarun").mkdir()
    cases = [
        (["--out", str(tmp_path / "full")], "not empty"),
        (["--out", str(tmp_path / "full" / "x")], "not a folder"),
        (["--out", str(tmp_path / "o1"), "--episodes", "0"], "--episodes must be positive"),
        (["--out", str(tmp_path / "o2"), "--noise", "2"], "--noise"),
        (["--out", str(tmp_path / "o3"), "--vae", str(alone)], "info file"),
        (["--out", str(tmp_path / "o4"), "--run", str(tmp_path / "notarun")], "notarun"),
    ]
    for args, words in cases:
        argv = ["monitor", "--vae", str(vae_file), "--episodes", "2"]
        assert cli.main([*argv, *args]) == 2, args
        err = capsys.readouterr().err.strip()
        assert err.splitlines() == [err] and words in err, (args, err)
    assert (tmp_path / "full" / "x").read_text() == "mine"
    assert not any((tmp_path / f"o{i}").exists() for i in range(1, 5))


# ----------------------------------------------------------------------------- the cross-validation
def episodes_of(n_episodes: int, rows: int) -> np.ndarray:
    return np.repeat(np.arange(n_episodes), rows)


def test_the_folds_are_grouped_by_episode():
    rng = np.random.default_rng(0)
    groups = episodes_of(40, 7)
    outcome = rng.integers(0, 2, 40)[groups]  # constant within an episode
    phase = np.tile(np.array([0, 0, 1, 1, 2, 2, 2]), 40)  # varies within an episode
    for labels in (outcome, phase):
        folds = grouped_folds(labels, groups, 5, seed=0)
        assert len(folds) == 5
        tested = np.concatenate([test for _, test in folds])
        assert np.array_equal(np.sort(tested), np.arange(len(groups)))  # each row tested exactly once
        for train, test in folds:
            assert not set(groups[train]) & set(groups[test])  # no episode on both sides
            assert len(np.intersect1d(train, test)) == 0
    with pytest.raises(ValueError, match="fewer than the 5 folds"):
        grouped_folds(np.r_[np.ones(7), np.zeros(7 * 39)].astype(int), groups, 5, seed=0)


def test_a_label_independent_of_the_inputs_scores_chance():
    rng = np.random.default_rng(1)
    n = 2000  # episodes: with few, cross-validation under the null scores below chance (the held-out folds'
    # class means sit opposite the training folds'), by about 0.07 AUROC at 300 episodes here
    groups = episodes_of(n, 5)
    # rows of an episode share a fingerprint: a split that let an episode into train and test could learn it
    x = rng.normal(size=(n, 8))[groups] + 0.1 * rng.normal(size=(5 * n, 8))
    y = rng.integers(0, 2, n)[groups]
    score = cross_validated(x, y, groups, AUROC, 5, seed=0, permuted=True)
    assert abs(score.mean - 0.5) < 0.04 and score.chance == 0.5
    assert score.permuted is not None and abs(score.permuted - 0.5) < 0.04
    k3 = rng.integers(0, 3, n)[groups]
    acc = cross_validated(x, k3, groups, BALANCED_ACCURACY, 5, seed=0, permuted=False)
    assert abs(acc.mean - 1 / 3) < 0.04 and acc.chance == pytest.approx(1 / 3, abs=1e-4)
    assert abs(detector(rng.normal(size=5 * n), y, groups, 5, seed=0).mean - 0.5) < 0.04


def test_a_separable_label_scores_near_one():
    rng = np.random.default_rng(2)
    groups = episodes_of(60, 10)
    y = rng.integers(0, 2, 60)[groups]
    x = np.c_[y + 0.1 * rng.normal(size=600), rng.normal(size=(600, 5))]
    score = cross_validated(x, y, groups, AUROC, 5, seed=0, permuted=True)
    assert score.mean > 0.99 and abs(score.permuted - 0.5) < 0.2
    k3 = np.tile(np.array([0, 0, 1, 1, 1, 2, 2, 2, 2, 2]), 60)
    x3 = np.eye(3)[k3] + 0.1 * rng.normal(size=(600, 3))
    assert cross_validated(x3, k3, groups, BALANCED_ACCURACY, 5, seed=0, permuted=False).mean > 0.97
    assert detector(x[:, 0], y, groups, 5, seed=0).mean > 0.99
    assert detector(-x[:, 0], y, groups, 5, seed=0).mean < 0.01  # read as it is: higher means class 1


def _t_interval(folds: list[float]) -> tuple[float, float]:
    """The 95 % t-interval over the folds, as the scores made before the bootstrap held."""
    v = np.asarray(folds)
    half = stats.t.ppf(0.975, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return v.mean() - half, v.mean() + half


def test_an_interval_from_few_episodes_stays_within_the_metrics_bounds():
    """10 episodes of each class, 2 rows each, in 5 folds: a t-interval over the 5 folds leaves [0, 1] (as a
    balanced accuracy of 0.10 [-0.04, 0.24] did); the bootstrap over the test episodes cannot."""
    outside = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        groups = episodes_of(20, 2)
        y = np.r_[np.zeros(10), np.ones(10)].astype(int)[groups]
        x = rng.normal(size=(20, 3))[groups] + (0.6 * y)[:, None]
        for score in (cross_validated(x, y, groups, AUROC, 5, seed=seed, permuted=False),
                      cross_validated(x, y, groups, BALANCED_ACCURACY, 5, seed=seed, permuted=False),
                      detector(-x[:, 0], y, groups, 5, seed=seed)):
            assert 0.0 <= score.ci_low <= score.ci_high <= 1.0, score
            assert score.interval == INTERVAL
            lo, hi = _t_interval(score.folds)
            outside += lo < 0 or hi > 1
    assert outside > 0  # the case the bootstrap is there for did occur
    rng = np.random.default_rng(0)
    groups = episodes_of(30, 4)
    y = rng.integers(0, 2, 30)[groups]
    perfect = detector(y + 0.1 * rng.random(len(y)), y, groups, 5, seed=0)
    assert (perfect.mean, perfect.ci_low, perfect.ci_high) == (1.0, 1.0, 1.0)


def test_a_score_made_before_the_bootstrap_says_it_holds_a_t_interval():
    old = {"metric": AUROC, "mean": 0.6, "ci_low": 0.5, "ci_high": 0.7, "folds": [0.6] * 5, "chance": 0.5,
           "permuted": None, "rows": 100, "episodes": 20}
    assert Score.from_json(old).interval_text == T_INTERVAL
    assert "interval" not in Score.from_json(old).to_json()  # it reads back and writes as it was


def test_permuted_labels_keep_an_episode_label_per_episode():
    groups = episodes_of(20, 4)
    y = np.arange(20)[groups] % 2
    p = permuted_labels(y, groups, seed=0)
    assert all(len(np.unique(p[groups == g])) == 1 for g in range(20))
    assert sorted(p[::4]) == sorted(y[::4]) and not np.array_equal(p, y)


# ----------------------------------------------------------------------------- predict-state
def synthetic_record(noise: float, seed: int, vae_sha: str = "v") -> MonitorRecord:
    """A record whose first activation column says the outcome and whose KL says the noise level."""
    rng = np.random.default_rng(seed)
    episodes, rows = 30, 6
    success = rng.integers(0, 2, episodes).astype(bool)
    episode = episodes_of(episodes, rows)
    acts = rng.normal(size=(episodes * rows, ACTIVATION_DIM)).astype(np.float32)
    acts[:, 0] = (~success[episode]) * 3.0
    state = InternalStateTrace(latent_mean=acts[:, :50], latent_logvar=acts[:, 50:100],
                               recon_error=rng.normal(size=len(episode)).astype(np.float32),
                               kl=(noise * 100 + rng.normal(size=len(episode))).astype(np.float32))
    return MonitorRecord(
        net_input=rng.normal(size=(len(episode), NET_INPUT_DIM)).astype(np.float32), activations=acts, state=state,
        phase=np.tile([0, 0, 1, 1, 2, 2], episodes), step=np.tile(np.arange(rows), episodes), episode=episode,
        behaviour=np.tile([0, 0, 1, 1, 2, 2], episodes), success=success,
        decision_steps=np.tile([0, 2, 4], (episodes, 1)), timeout_phase=np.full(episodes, NOT_REACHED),
        provenance=MonitorProvenance("fixed order", "", "shipped", "vae.pt", vae_sha, noise, seed, episodes, 13))


def test_predict_state_writes_the_tables(tmp_path):
    for i, noise in enumerate((0.0, 0.1)):
        (tmp_path / f"m{i}").mkdir()
        save_record(tmp_path / f"m{i}" / RECORD_FILE, synthetic_record(noise, i))
    result = predict_state([tmp_path / "m0", tmp_path / "m1"], tmp_path / "t", PredictConfig(folds=3,
                                                                                            permuted=False))
    kinds = [(t.task, t.noise) for t in result.tables]
    assert kinds == [("failure", 0.0), ("phase", 0.0), ("failure", 0.1), ("phase", 0.1), ("noise", None)]
    failure = result.tables[0]
    cells = {(c.row, c.column): c.score for c in failure.cells}
    assert cells[("activations (256)", "every step")].mean > 0.95  # column 0 says the outcome
    assert cells[("activations (256)", "after grasp")].episodes == 30  # one row per episode
    noise = result.tables[-1]
    kl = {(c.row, c.column): c.score for c in noise.cells}[("KL, as a score", "0.10 vs 0.00 (AUROC)")]
    assert kl.mean > 0.99
    assert json.loads((tmp_path / "t" / "tables.json").read_text())["folds"] == 3
    markdown = (tmp_path / "t" / "tables.md").read_text()
    assert "| latent means (50) |" in markdown
    assert "interval: 95% bootstrap interval over the test episodes." in markdown and "t-interval" not in markdown


def test_predict_state_compares_noise_levels_only_under_one_vae(tmp_path, capsys):
    for i, (noise, sha) in enumerate(((0.0, "a"), (0.1, "b"))):
        (tmp_path / f"m{i}").mkdir()
        save_record(tmp_path / f"m{i}" / RECORD_FILE, synthetic_record(noise, i, sha))
    result = predict_state([tmp_path / "m0", tmp_path / "m1"], tmp_path / "t", PredictConfig(folds=3,
                                                                                            task="noise"))
    assert len(result.tables) == 1 and not result.tables[0].cells and "--vae" in result.tables[0].note
    (tmp_path / "t2").mkdir()
    (tmp_path / "t2" / "x").write_text("")
    assert cli.main(["predict-state", str(tmp_path / "m0"), "--out", str(tmp_path / "t2")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert cli.main(["predict-state", str(tmp_path), "--out", str(tmp_path / "t3")]) == 2  # no monitor.npz
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and "monitor record" in err
    assert cli.main(["predict-state", str(tmp_path / "m0"), "--out", str(tmp_path / "t4"), "--folds", "1"]) == 2
    assert "--folds must be at least 2" in capsys.readouterr().err


def test_predict_state_refuses_a_record_given_twice(tmp_path, capsys):
    """The same record twice, a copy of it, or its episodes under another provenance: one episode would sit
    on both sides of a fold (the failure AUROC of pooled copies read 0.98)."""
    record = synthetic_record(0.0, 0)
    for name, r in (("m", record), ("copy", record),
                    ("relabelled", dataclasses.replace(record, provenance=dataclasses.replace(record.provenance,
                                                                                              seed=7)))):
        (tmp_path / name).mkdir()
        save_record(tmp_path / name / RECORD_FILE, r)
    for second, what in (("m", "provenance"), ("copy", "provenance"), ("relabelled", "episodes")):
        out = tmp_path / f"t_{second}"
        assert cli.main(["predict-state", str(tmp_path / "m"), str(tmp_path / second), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.splitlines() == [err] and f"hold the same {what}" in err and second in err
        assert not out.exists()
    # another controller that chose the same behaviours played the same episodes: never pooled with these
    (tmp_path / "brief").mkdir()
    save_record(tmp_path / "brief" / RECORD_FILE, dataclasses.replace(
        record, provenance=dataclasses.replace(record.provenance, controller="runs/brief")))
    (tmp_path / "other").mkdir()
    save_record(tmp_path / "other" / RECORD_FILE, synthetic_record(0.0, 1))
    predict_state([tmp_path / "m", tmp_path / "brief", tmp_path / "other"], tmp_path / "ok",
                  PredictConfig(folds=3, permuted=False, task="failure"))


def test_predict_state_marks_a_task_it_cannot_fold_and_writes_the_rest(tmp_path):
    """Failures in 3 episodes cannot fill 5 folds: the failure table says "not scored", the phase table is
    scored, and both are written."""
    record = synthetic_record(0.0, 0)
    success = np.ones(record.episodes, bool)
    success[[1, 7, 20]] = False
    (tmp_path / "m").mkdir()
    save_record(tmp_path / "m" / RECORD_FILE, dataclasses.replace(record, success=success))
    result = predict_state([tmp_path / "m"], tmp_path / "t", PredictConfig(folds=5, permuted=False))
    failure, phase = result.tables
    assert all(c.score is None for c in failure.cells) and "not scored" in failure.note
    assert phase.cells and all(c.score is not None for c in phase.cells)
    assert "not scored" in (tmp_path / "t" / "tables.md").read_text().lower()


def test_a_record_holding_nan_is_refused_naming_the_array_and_the_cell(tmp_path, capsys):
    record = synthetic_record(0.0, 0)
    acts = record.activations.copy()
    acts[5, 3] = np.nan
    (tmp_path / "m").mkdir()
    save_record(tmp_path / "m" / RECORD_FILE, dataclasses.replace(record, activations=acts))
    assert cli.main(["predict-state", str(tmp_path / "m"), "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [err] and "activations row 5, column 3" in err and "monitor.npz" in err
