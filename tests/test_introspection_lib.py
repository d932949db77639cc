"""Introspection library: activation recorder, VAE, episode split, resume, separation, t-SNE."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from introspect.introspection import (
    N_PARAMETERS,
    VAE,
    ActivationRecorder,
    EpochLog,
    VAEConfig,
    latent_means,
    load_vae,
    plot_tsne,
    separation_scores,
    split_by_episode,
    train_vae,
    tsne_2d,
    vae_loss,
)
from introspect.introspection.checkpoint import HISTORY_KEYS


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    # Tiny models on a shared 2-core machine: intra-op threads only add contention (a 15-epoch
    # run takes ~0.5 s on one thread and can take 20 s on two when the other core is busy).
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _mlp() -> nn.Sequential:
    torch.manual_seed(0)
    return nn.Sequential(nn.Linear(4, 8), nn.ReLU(), nn.Linear(8, 6), nn.ELU())


class _Functional(nn.Module):
    """Like the feature net: activations applied with F.elu inside forward."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(1)
        self.fc1 = nn.Linear(5, 7)
        self.fc2 = nn.Linear(7, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.elu(self.fc2(F.elu(self.fc1(x))))


def _no_hooks(model: nn.Module) -> bool:
    return all(len(m._forward_hooks) == 0 for m in model.modules())


# -- recorder ------------------------------------------------------------------------------


def test_recorder_post_and_pre_on_sequential():
    net = _mlp()
    x = torch.randn(10, 4)
    h1 = net[0](x)
    h2 = net[2](torch.relu(h1))
    with ActivationRecorder(net, ["0", "2"]) as rec:  # post is the default
        net(x)
    assert torch.allclose(rec.get("0"), torch.relu(h1))
    assert torch.allclose(rec.get("2"), F.elu(h2))
    assert torch.allclose(rec.activations(), torch.cat([torch.relu(h1), F.elu(h2)], -1))
    assert rec.activations().shape == (10, 14)

    with ActivationRecorder(net, ["2", "0"], point="pre") as rec:
        net(x)
    assert torch.allclose(rec.activations(), torch.cat([h2, h1], -1))  # order of names
    assert _no_hooks(net)


def test_recorder_pre_survives_inplace_activation():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(3, 5), nn.ReLU(inplace=True))
    x = torch.randn(20, 3)
    expected = net[0](x)
    with ActivationRecorder(net, ["0"], point="pre") as rec:
        net(x)
    assert (rec.get("0") < 0).any()
    assert torch.allclose(rec.get("0"), expected)


def test_recorder_shared_activation_instance():
    torch.manual_seed(0)
    act = nn.Tanh()
    net = nn.Sequential(nn.Linear(3, 4), act, nn.Linear(4, 2), act)
    x = torch.randn(6, 3)
    with ActivationRecorder(net, ["0", "2"]) as rec:
        net(x)
    h1 = torch.tanh(net[0](x))
    assert torch.allclose(rec.get("0"), h1)
    assert torch.allclose(rec.get("2"), torch.tanh(net[2](h1)))


def test_recorder_functional_activation_and_errors():
    net = _Functional()
    x = torch.randn(4, 5)
    with pytest.raises(ValueError, match="no activation module"):
        ActivationRecorder(net, ["fc1", "fc2"])
    with pytest.raises(ValueError, match="unknown module"):
        ActivationRecorder(net, ["fc1", "fc3"])
    with ActivationRecorder(net, ["fc1", "fc2"], activation=F.elu) as rec:
        net(x)
    a1 = F.elu(net.fc1(x))
    assert torch.allclose(rec.get("fc1"), a1)
    assert torch.allclose(rec.get("fc2"), F.elu(net.fc2(a1)))
    assert _no_hooks(net)


def test_recorder_accumulate_and_latest_only():
    net = _mlp()
    xs = [torch.randn(3, 4), torch.randn(5, 4)]
    with ActivationRecorder(net, ["0"], accumulate=True) as rec:
        for x in xs:
            net(x)
    assert rec.activations().shape == (8, 8)
    assert len(rec.calls("0")) == 2
    with ActivationRecorder(net, ["0"]) as rec:
        for x in xs:
            net(x)
    assert rec.activations().shape == (5, 8)
    net(xs[0])  # outside the block: nothing recorded, no hooks
    assert rec.activations().shape == (5, 8)
    assert _no_hooks(net)


# -- VAE -----------------------------------------------------------------------------------


def _clusters(n_ep: int = 20, steps: int = 30, seed: int = 0):
    """600 rows: three behaviour clusters in 256-d, ``steps`` rows per episode."""
    rng = np.random.default_rng(seed)
    labels = np.tile(np.repeat([0, 1, 2], steps // 3), n_ep)
    episodes = np.repeat(np.arange(n_ep), steps)
    centres = rng.normal(size=(3, 256)).astype(np.float32)
    x = centres[labels] + 0.3 * rng.normal(size=(len(labels), 256)).astype(np.float32)
    return x.astype(np.float32), labels, episodes


def test_vae_architecture():
    vae = VAE()
    assert sum(p.numel() for p in vae.parameters()) == N_PARAMETERS == 327_812
    x = torch.randn(7, 256)
    mu, logvar = vae.encode(x)
    assert mu.shape == logvar.shape == (7, 50)
    recon, mu2, _ = vae(x)
    assert recon.shape == (7, 256) and torch.equal(mu, mu2)
    assert vae.decode(torch.zeros(2, 50)).shape == (2, 256)
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    assert torch.equal(vae.reparameterize(mu, logvar, g1), vae.reparameterize(mu, logvar, g2))
    loss = vae_loss(x, recon, mu, logvar)
    assert loss.ndim == 0 and torch.isfinite(loss)


def test_load_vae_checks_shapes():
    state = VAE().state_dict()
    assert isinstance(load_vae(state), VAE)
    bad = dict(state)
    bad["enc2.weight"] = torch.zeros(64, 400)
    with pytest.raises(ValueError, match=r"enc2\.weight.*\(64, 400\).*\(128, 400\)"):
        load_vae(bad)
    missing = dict(state)
    del missing["dec3.bias"]
    with pytest.raises(ValueError, match="dec3.bias"):
        load_vae(missing)


def test_split_by_episode():
    episodes = np.repeat(np.arange(37), 5)
    train, val = split_by_episode(episodes, 0.2, seed=4)
    assert not (train & val).any() and (train | val).all()
    assert not set(episodes[train]) & set(episodes[val])
    assert len(set(episodes[val])) == round(37 * 0.2)
    t2, v2 = split_by_episode(episodes, 0.2, seed=4)
    assert np.array_equal(val, v2)
    ids = episodes.astype(float)
    ids[3] = np.nan  # a missing id is refused as such (it read as "need at least 2 episodes")
    with pytest.raises(ValueError, match="episodes hold NaN"):
        split_by_episode(ids, 0.2, seed=4)


def test_train_vae_loss_decreases_and_is_deterministic():
    x, _, episodes = _clusters()
    cfg = VAEConfig(epochs=15, batch_size=64)
    best, history = train_vae(x, episodes, cfg)
    assert [h.epoch for h in history] == list(range(1, 16))
    assert history[-1].train_loss < 0.7 * history[0].train_loss
    assert history[-1].val_loss < history[0].val_loss
    vae = load_vae(best)
    assert latent_means(vae, x[:10]).shape == (10, 50)
    best2, history2 = train_vae(x, episodes, VAEConfig(epochs=2, batch_size=64))
    assert history2 == history[:2]


def test_vae_logvar_is_bounded_above_so_sampling_cannot_overflow():
    from introspect.introspection.vae import LOGVAR_MAX, VAE

    vae = VAE()
    with torch.no_grad():
        vae.logvar.bias.fill_(100.0)  # what an outlier row did to a diverging VAE, and beyond: exp(50) would be inf
        mu, logvar = vae.encode(torch.randn(8, 256))
        z = vae.reparameterize(mu, logvar, torch.Generator().manual_seed(0))
    assert float(logvar.max()) == LOGVAR_MAX and torch.isfinite(z).all()
    with torch.no_grad():
        vae.logvar.bias.fill_(-3.0)  # below the bound nothing changes
        assert float(vae.encode(torch.zeros(1, 256))[1].max()) < LOGVAR_MAX


def test_train_vae_clips_each_step_to_its_max_grad_norm(monkeypatch):
    """The clip is applied to every step with the config's value; a healthy step is far below the default,
    so the default changes nothing there; a tiny clip does change the run (Adam sees the clipped steps)."""
    x, _, episodes = _clusters()
    seen, norms = [], []
    clip = torch.nn.utils.clip_grad_norm_

    def spy(params, max_norm, *a, **k):
        seen.append(max_norm)
        norms.append(float(clip(params, max_norm, *a, **k)))
        return torch.tensor(norms[-1])

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    _, history = train_vae(x, episodes, VAEConfig(epochs=2, batch_size=64))
    assert seen and set(seen) == {VAEConfig().max_grad_norm} and max(norms) < VAEConfig().max_grad_norm
    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", clip)
    _, unclipped = train_vae(x, episodes, VAEConfig(epochs=2, batch_size=64, max_grad_norm=1e12))
    assert np.allclose([h.train_loss for h in unclipped], [h.train_loss for h in history], rtol=1e-6)
    _, tiny = train_vae(x, episodes, VAEConfig(epochs=2, batch_size=64, max_grad_norm=1e-6))
    assert not np.allclose([h.train_loss for h in tiny], [h.train_loss for h in history], rtol=1e-3)
    with pytest.raises(ValueError, match="max_grad_norm"):
        VAEConfig(max_grad_norm=0.0).validate()


def test_train_vae_resume_is_bit_identical():
    x, _, episodes = _clusters(n_ep=10)
    cfg = VAEConfig(epochs=4, batch_size=32, seed=3)
    ckpts: list[bytes] = []

    def save(ckpt: dict) -> None:
        buf = io.BytesIO()
        torch.save(ckpt, buf)
        ckpts.append(buf.getvalue())

    best_full, hist_full = train_vae(x, episodes, cfg, checkpoint_fn=save)
    assert len(ckpts) == 4
    ckpt = torch.load(io.BytesIO(ckpts[1]), weights_only=True)  # after epoch 2
    assert ckpt["epoch"] == 2
    assert ckpt["history"] == [h.to_checkpoint() for h in hist_full[:2]]  # plain dicts of numbers
    assert all(type(r) is dict and list(r) == list(HISTORY_KEYS) for r in ckpt["history"])
    assert [f.name for f in dataclasses.fields(EpochLog)] == list(HISTORY_KEYS)
    best_res, hist_res = train_vae(x, episodes, cfg, resume=ckpt)
    assert hist_res == hist_full
    assert best_res.keys() == best_full.keys()
    assert all(torch.equal(best_res[k], best_full[k]) for k in best_full)
    with pytest.raises(ValueError, match=r"differs from this run in --seed \(saved 3, now 4\)"):  # the flag
        train_vae(x, episodes, VAEConfig(epochs=4, batch_size=32, seed=4), resume=ckpt)


def test_more_epochs_continue_a_checkpoint_as_a_fresh_run_of_them():
    """The resume rule (``VAEConfig.resume_mismatch``): every field must agree but ``epochs``, since a
    checkpoint at epoch k continues to any --epochs >= k exactly as a fresh run of that many epochs goes."""
    from dataclasses import asdict

    from introspect.introspection.checkpoint import CheckpointError

    x, _, episodes = _clusters(n_ep=10)
    ckpts: list[bytes] = []

    def save(ckpt: dict) -> None:
        buf = io.BytesIO()
        torch.save(ckpt, buf)
        ckpts.append(buf.getvalue())

    train_vae(x, episodes, VAEConfig(epochs=2, batch_size=32, seed=3), checkpoint_fn=save)
    ckpt = torch.load(io.BytesIO(ckpts[-1]), weights_only=True)  # the last epoch of a 2-epoch run
    longer = VAEConfig(epochs=4, batch_size=32, seed=3)
    best_full, hist_full = train_vae(x, episodes, longer)
    best_res, hist_res = train_vae(x, episodes, longer, resume=ckpt)
    assert hist_res == hist_full and all(torch.equal(best_res[k], best_full[k]) for k in best_full)
    with pytest.raises(CheckpointError, match=r"at epoch 2, past --epochs 1"):  # a 1-epoch run ended before it
        train_vae(x, episodes, VAEConfig(epochs=1, batch_size=32, seed=3), resume=ckpt)
    assert VAEConfig(epochs=9, lr=0.01).resume_mismatch(asdict(VAEConfig())) == ["--lr (saved 0.001, now 0.01)"]
    assert VAEConfig(lr=0.01).resume_mismatch({"seed": 0}) == []  # a field the checkpoint predates is not compared


def _wrong_adam_state(ck: dict) -> dict:
    """The checkpoint's optimizer state with parameter 0's Adam moments in the wrong shape."""
    state = {0: {"step": torch.tensor(1.0), "exp_avg": torch.zeros(2), "exp_avg_sq": torch.zeros(2)}}
    return {**ck["optimizer"], "state": state}


@pytest.mark.parametrize("key,bad,named", [
    ("rng_state", lambda ck: torch.zeros(3, dtype=torch.uint8), "rng_state"),
    ("history", lambda ck: [], "history is not 2 rows"),
    ("epoch", lambda ck: "2", "epoch '2' is not a count"),
    ("best_val_loss", lambda ck: None, "best_val_loss"),
    ("model", lambda ck: {"enc1.weight": torch.zeros(1)}, "model"),
    ("best_state", lambda ck: None, "best_state"),
    ("config", lambda ck: [1], "config is a list"),
    ("optimizer", lambda ck: {"state": {}, "param_groups": []}, "optimizer state holds other parameters"),
    ("optimizer", _wrong_adam_state, "exp_avg of parameter 0 does not fit"),
])
def test_a_checkpoint_that_does_not_fit_is_refused_before_anything_loads(key, bad, named):
    """Every value train_vae reads from a checkpoint is checked first: one CheckpointError naming it, never a
    KeyError / TypeError / RuntimeError from deep inside torch."""
    from introspect.introspection.checkpoint import CheckpointError

    x, _, episodes = _clusters(n_ep=10)
    ckpts: list[dict] = []
    cfg = VAEConfig(epochs=3, batch_size=32, seed=3)
    with pytest.raises(KeyboardInterrupt):  # killed after its second epoch
        train_vae(x, episodes, cfg, checkpoint_fn=lambda ck: (ckpts.append(ck), ck["epoch"] < 2 or _stop()))
    good = ckpts[-1]
    with pytest.raises(CheckpointError, match=named):
        train_vae(x, episodes, cfg, resume={**good, key: bad(good)})
    with pytest.raises(CheckpointError, match="has no 'history'"):
        train_vae(x, episodes, cfg, resume={k: v for k, v in good.items() if k != "history"})
    train_vae(x, episodes, cfg, resume=good)  # the checkpoint as written resumes


def _stop():
    raise KeyboardInterrupt


# -- separation ----------------------------------------------------------------------------


def test_separation_scores_separated_beats_shuffled():
    rng = np.random.default_rng(0)
    labels = np.repeat([0, 1, 2], 100)
    feats = rng.normal(size=(300, 10)) + 4.0 * np.eye(3, 10)[labels]
    good = separation_scores(feats, labels, seed=0)
    bad = separation_scores(feats, rng.permutation(labels), seed=0)
    assert good.knn_accuracy > 0.9 > 0.6 > bad.knn_accuracy
    assert good.silhouette > 0.2 > bad.silhouette
    assert separation_scores(feats, labels, seed=0) == good


def test_tsne_png_written(tmp_path):
    rng = np.random.default_rng(1)
    labels = np.repeat([0, 1, 2], 150)
    feats = rng.normal(size=(450, 8)) + 3.0 * np.eye(3, 8)[labels]
    emb, index = tsne_2d(feats, seed=0, max_points=300)
    assert emb.shape == (300, 2) and index.shape == (300,)
    assert np.all(np.diff(index) > 0)
    out = tmp_path / "sub" / "tsne.png"
    plot_tsne(emb, labels[index], out, "latent means")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir()] == ["tsne.png"]  # no temp file left
    with pytest.raises(ValueError):
        plot_tsne(emb, np.full(300, 3), out, "bad labels")


def test_vae_standardises_with_training_split_statistics_and_stores_them():
    from introspect.introspection.vae import input_statistics
    from introspect.introspection.vae_training import split_by_episode

    rng = np.random.default_rng(0)
    x = (rng.normal(size=(400, 256)) * np.linspace(0.01, 0.1, 256) + 0.3).astype(np.float32)
    x[:, 7] = 0.5  # a dead unit: its std is floored, not zero
    episodes = np.repeat(np.arange(20), 20)
    state, _ = train_vae(x, episodes, VAEConfig(epochs=1, seed=3))
    train_mask, _ = split_by_episode(episodes, 0.2, 3)
    mean, std = input_statistics(x[train_mask], 0.1)
    np.testing.assert_allclose(state["input_mean"].numpy(), x[train_mask].mean(0), rtol=1e-5, atol=1e-6)
    assert std[7] == pytest.approx(0.1 * np.median(x[train_mask].std(0)), rel=1e-5)
    vae = load_vae(state)
    xt = torch.from_numpy(x[:5])
    mu_raw, _ = vae.encode(xt)
    mu_scaled, _ = vae.encode_scaled((xt - torch.from_numpy(mean)) / torch.from_numpy(std))
    torch.testing.assert_close(mu_raw, mu_scaled, rtol=1e-5, atol=1e-5)
    raw_state, _ = train_vae(x, episodes, VAEConfig(epochs=1, seed=3, standardize=False))
    assert (raw_state["input_std"] == 1).all() and (raw_state["input_mean"] == 0).all()


def test_vae_without_scaler_buffers_loads_as_unscaled():
    state = {k: v for k, v in VAE().state_dict().items() if k not in ("input_mean", "input_std")}
    vae = load_vae(state)
    assert (vae.input_std == 1).all() and (vae.input_mean == 0).all()


def test_vae_health_counts_active_units():
    from introspect.introspection.health import vae_health
    from introspect.introspection.records import VaeHealth

    torch.manual_seed(0)
    vae = VAE()
    x = np.random.default_rng(1).normal(size=(300, 256)).astype(np.float32)
    with torch.no_grad():  # an encoder whose mean ignores the input: nothing is active, KL ~ 0
        vae.mean.weight.zero_()
        vae.mean.bias.zero_()
        vae.logvar.weight.zero_()
        vae.logvar.bias.zero_()
    h = vae_health(vae, x)
    assert h.active_units == 0 and h.collapsed and h.kl_total == pytest.approx(0.0, abs=1e-6)
    with torch.no_grad():  # 3 mean dims read the input: exactly those are active
        vae.mean.weight[:3] = torch.randn(3, 128)
    h = vae_health(vae, x)
    assert h.active_units == 3 and h.collapsed and len(h.kl_per_dim) == 50
    assert h.kl_per_dim[0] > 0 and h.kl_per_dim[10] == pytest.approx(0.0, abs=1e-6)
    assert h.other == {} and VaeHealth.from_json(h.to_json()) == h  # every key it writes is a field
