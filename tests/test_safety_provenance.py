"""A checkpoint is resumed only by the run that made it, and only if its contents fit; tsne reads only the data
its VAE was trained on, with the VAE's split. Otherwise: exit 2, one line naming what differs, nothing touched."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict

import pytest
from conftest import main, refused, snapshot


# ----------------------------------------------------------------------------- train-vae resumes only its own run
@pytest.fixture()
def vae_ckpt(art, scratch, monkeypatch):
    """A VAE run killed after its first epoch: out.ckpt and out.csv, no model."""
    from introspect.introspection import jobs
    from introspect.introspection.config import VAEConfig

    real = jobs.train_vae

    def killed(*a, checkpoint_fn, **k):
        def after_first(ck):
            checkpoint_fn(ck)
            raise KeyboardInterrupt

        return real(*a, checkpoint_fn=after_first, **k)

    monkeypatch.setattr(jobs, "train_vae", killed)
    with pytest.raises(KeyboardInterrupt):
        jobs.train_vae_job(art / "data.npz", scratch / "v.pt", VAEConfig(epochs=3, seed=0))
    monkeypatch.setattr(jobs, "train_vae", real)
    assert (scratch / "v.ckpt").exists() and not (scratch / "v.pt").exists()
    return scratch / "v.pt"


@pytest.mark.parametrize("change,field", [(["--data", "twin.npz"], "--data"), (["--lr", "0.002"], "--lr"),
                                          (["--seed", "1"], "--seed"), (["--no-standardize"], "--no-standardize")])
def test_train_vae_resume_refuses_another_identity(art, vae_ckpt, change, field):
    args = {"--data": str(art / "data.npz"), "--epochs": "3", "--seed": "0"}
    flags = []
    if change[0] == "--no-standardize":
        flags = ["--no-standardize"]
    else:
        args[change[0]] = str(art / change[1]) if change[0] == "--data" else change[1]
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--out", vae_ckpt, *[x for kv in args.items() for x in kv], *flags), 2,
                   "cannot resume")
    assert field in line
    assert snapshot(vae_ckpt.parent) == before
    code, err = main("train-vae", "--data", art / "data.npz", "--out", vae_ckpt, "--epochs", "3", "--json")
    assert code == 0, err
    info = json.loads(vae_ckpt.with_suffix(".json").read_text())
    assert info["data_sha256"] == hashlib.sha256((art / "data.npz").read_bytes()).hexdigest()
    assert info["split_seed"] == 0 and len(vae_ckpt.with_suffix(".csv").read_text().splitlines()) == 4


def test_train_vae_resume_continues_to_more_epochs_and_refuses_another_lr(art, vae_ckpt):
    """The command line resumes by the library's rule (one copy of it): more --epochs continue the run, as a
    fresh run of that many epochs goes; another --lr is refused, exit 2, one line, nothing touched."""
    from introspect.loading import safe_torch_load

    data = art / "data.npz"
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--data", data, "--out", vae_ckpt, "--epochs", "5", "--lr", "0.002"), 2,
                   "cannot resume")
    assert "--lr (saved 0.001, now 0.002)" in line and snapshot(vae_ckpt.parent) == before
    code, err = main("train-vae", "--data", data, "--out", vae_ckpt, "--epochs", "5")  # 3 when it was killed
    assert code == 0, err
    assert not vae_ckpt.with_suffix(".ckpt").exists()
    fresh = vae_ckpt.parent / "fresh.pt"
    code, err = main("train-vae", "--data", data, "--out", fresh, "--epochs", "5")
    assert code == 0, err
    assert fresh.with_suffix(".csv").read_text() == vae_ckpt.with_suffix(".csv").read_text()  # 5 epochs, the same
    a, b = safe_torch_load(fresh), safe_torch_load(vae_ckpt)
    assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)


def test_train_vae_resume_refuses_a_checkpoint_whose_contents_do_not_fit(vae_ckpt, art):
    """A checkpoint of this run whose contents do not load: exit 2 and one line naming what, nothing touched
    (what the validation finds, not whatever torch raises)."""
    import torch

    ckpt = vae_ckpt.with_suffix(".ckpt")
    ck = torch.load(ckpt, weights_only=True)
    torch.save({**ck, "rng_state": torch.zeros(3, dtype=torch.uint8)}, ckpt)
    before = snapshot(vae_ckpt.parent)
    line = refused(main("train-vae", "--data", art / "data.npz", "--out", vae_ckpt, "--epochs", "3"), 2,
                   "cannot resume")
    assert "rng_state" in line and "remove it to start over" in line
    assert snapshot(vae_ckpt.parent) == before


# ----------------------------------------------------------------------------- train-choreographer's checkpoint
def test_checkpoint_missing_a_key(scratch):
    import torch

    from introspect.choreographer.config import ChoreographerConfig

    out = scratch / "run"
    cmd = ["train-choreographer", "--out", out, "--variant", "bbrl", "--episodes", "4", "--eval-every", "2",
           "--eval-episodes", "1"]

    # the config.json of exactly this command, then a checkpoint without its optimizer
    cfg = ChoreographerConfig(variant="bbrl", episodes=4, eval_every=2, eval_episodes=1)
    out.mkdir()
    (out / "config.json").write_text(json.dumps({**asdict(cfg), "behaviours": "shipped", "vae": None}))
    torch.save({"model": {}, "readout": {}, "torch_rng": torch.get_rng_state(), "episode": 0, "train": [],
                "eval": []}, out / "checkpoint.pt")
    before = snapshot(out)
    refused(main(*cmd), 2, "'optimizer'")
    assert snapshot(out, ignore=(".lock",)) == before


# ----------------------------------------------------------------------------- tsne: the data and the VAE together
def test_tsne_refuses_data_the_vae_was_not_trained_on(art, scratch):
    vae = art / "vae.pt"
    refused(main("tsne", "--data", art / "noisy.npz", "--vae", vae, "--out", scratch / "t.png"), 2, "noise")
    refused(main("tsne", "--data", art / "twin.npz", "--vae", vae, "--out", scratch / "t.png"), 2, "sha256")
    refused(main("tsne", "--data", art / "data.npz", "--vae", vae, "--out", scratch / "t.png", "--seed", "1"), 2,
            "validation split")
    assert list(scratch.iterdir()) == []


def test_tsne_uses_the_vaes_split_seed(art, scratch):
    from introspect.introspection.config import VAEConfig
    from introspect.introspection.experiment1 import TsneConfig, tsne_job
    from introspect.introspection.jobs import train_vae_job

    train_vae_job(art / "data.npz", scratch / "v3.pt", VAEConfig(epochs=1, seed=3))
    r = tsne_job(art / "data.npz", scratch / "v3.pt", scratch / "t.png", TsneConfig(max_points=100))
    assert r.split_seed == 3
    assert json.loads((scratch / "v3.json").read_text())["split_seed"] == 3
