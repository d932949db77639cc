"""Introspection jobs end to end (protocol §6): dataset, VAE, t-SNE, and the fine-tuned encoder."""

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from introspect import cli
from introspect.behaviours.io import load_behaviours
from introspect.choreographer.config import ChoreographerConfig
from introspect.choreographer.train import train_choreographer
from introspect.env import BEHAVIOURS
from introspect.errors import UsageError
from introspect.fileio import atomic_write_json
from introspect.introspection.config import ENCODER_POINT, VAEConfig
from introspect.introspection.dataset import ActivationDataset, load_dataset
from introspect.introspection.experiment1 import TsneConfig, TsneOutputs, tsne_job, tsne_outputs
from introspect.introspection.io import VaeOutputs, vae_info, vae_outputs
from introspect.introspection.jobs import RecordingConfig, collapse_warning, collect_activations, train_vae_job
from introspect.introspection.records import TsneResult, VaeHealth, VaeInfo
from introspect.introspection.vae import N_PARAMETERS, load_vae
from introspect.loading import safe_np_load, safe_torch_load


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    d = tmp_path_factory.mktemp("intro")
    net = load_behaviours()
    info = collect_activations(net, d / "acts.npz", RecordingConfig(episodes=30, seed=0))
    vae_info = train_vae_job(d / "acts.npz", d / "vae.pt", VAEConfig(epochs=8, seed=0))
    return d, info, vae_info


def test_dataset_rows_and_labels(artifacts):
    d, info, _ = artifacts
    data = safe_np_load(d / "acts.npz")
    assert info.rows > 300 and sum(info.per_label.values()) == info.rows
    assert data["activations"].dtype == np.float32 and data["activations"].shape == (info.rows, 256)
    assert set(np.unique(data["labels"])) == {0, 1, 2}
    assert len(np.unique(data["episodes"])) == 30
    assert (data["activations"][:, :128] >= -1).all()  # post-ELU
    dataset = load_dataset(d / "acts.npz")  # the same arrays, by name
    assert isinstance(dataset, ActivationDataset) and dataset.other == {}
    for key in ("activations", "labels", "episodes", "steps"):
        np.testing.assert_array_equal(getattr(dataset, key), data[key])
    assert dataset.label_names == tuple(BEHAVIOURS) and dataset.meta == json.loads(str(data["meta"]))
    assert dataset.meta["episodes"] == 30 and dataset.point == "post"


def test_vae_checkpoint_shapes_and_falling_loss(artifacts):
    d, _, vae_info = artifacts
    state = safe_torch_load(d / "vae.pt")
    vae = load_vae(state)
    assert sum(p.numel() for p in vae.parameters()) == N_PARAMETERS == 327812
    lines = (d / "vae.csv").read_text().splitlines()
    assert lines[0] == "epoch,train_loss,val_loss" and len(lines) == 9
    val = [float(x.split(",")[2]) for x in lines[1:]]
    assert val[-1] < val[0]


def test_vae_is_informative_and_says_so(artifacts):
    """Standardised inputs (the default): the latent is used; health is in the result and the sidecar."""
    d, _, vae_info = artifacts
    side = json.loads((d / "vae.json").read_text())
    assert side["health"]["active_units"] == vae_info.active_units >= 10
    assert not vae_info.collapsed and vae_info.recon_r2 > 0.3
    assert len(side["health"]["kl_per_dim"]) == 50 and side["recording"]["driver"] == "behaviours"
    vae = load_vae(safe_torch_load(d / "vae.pt"))
    assert (vae.input_std != 1).all()  # the statistics travel inside the VAE file


TRAIN_VAE_KEYS = {"out", "epochs", "best_epoch", "best_val_loss", "first_val_loss", "config", "active_units",
                  "recon_r2", "collapsed", "health"}  # train-vae --json


def test_the_vae_info_file_reads_into_its_record_and_writes_back_identical(artifacts, tmp_path):
    """vae.json is VaeInfo's JSON: every key typed (nothing left over), and written back byte for byte."""
    d, _, result = artifacts
    text = (d / "vae.json").read_text()
    info = vae_info(d / "vae.pt")
    assert isinstance(info, VaeInfo) and isinstance(info.health, VaeHealth)
    assert info.other == {} and info.health.other == {}
    assert info.recorded_point() == "post" and info.recorded_split() == (0, VAEConfig().val_fraction)
    atomic_write_json(tmp_path / "again.json", info.to_json(keep_nan=True))
    assert (tmp_path / "again.json").read_text() == text
    printed = result.to_json(keep_nan=True)
    assert set(printed) == TRAIN_VAE_KEYS and printed["health"] == info.health.to_json(keep_nan=True)
    # an older info file: no point and no split of its own (its config's), a key this code does not know
    old = {k: v for k, v in json.loads(text).items() if k not in ("point", "split_seed", "val_fraction")}
    older = VaeInfo.from_json({**old, "surprise": [1]})
    assert older.recorded_point() == "post" and older.recorded_split() == (0, 0.2)
    assert older.to_json() == {**old, "surprise": [1]}
    # NaN (a constant validation split's R²) stays NaN in the files, as the dicts wrote it; null in a summary
    assert json.dumps(VaeHealth(recon_r2=float("nan")).to_json(keep_nan=True)) == '{"recon_r2": NaN}'
    assert VaeHealth(recon_r2=float("nan")).to_json() == {"recon_r2": None}


def test_unscaled_vae_collapses_and_warns(artifacts, tmp_path, capsys):
    d, _, _ = artifacts
    info = train_vae_job(d / "acts.npz", tmp_path / "raw.pt", VAEConfig(epochs=8, seed=0, standardize=False))
    assert info.active_units < 5 and info.collapsed
    assert "posterior has collapsed" in capsys.readouterr().err


def test_a_vae_that_goes_nan_fails_and_its_rerun_starts_over(artifacts, tmp_path, monkeypatch):
    """A diverged VAE is refused (no vae.pt, a FAILED note) and leaves no NaN checkpoint to resume from."""
    import introspect.introspection.vae_training as vae_module  # where train_vae looks vae_loss up
    from introspect.errors import NumericalFault

    d, _, _ = artifacts
    out = tmp_path / "v.pt"
    honest = vae_module.vae_loss
    calls = [0]

    def diverging(*a, **k):  # NaN from the second epoch's batches on
        calls[0] += 1
        loss = honest(*a, **k)
        return loss * float("nan") if calls[0] > 12 else loss

    monkeypatch.setattr(vae_module, "vae_loss", diverging)
    with pytest.raises(NumericalFault, match="non-finite VAE loss"):
        train_vae_job(d / "acts.npz", out, VAEConfig(epochs=3, seed=0))
    assert not out.exists() and not out.with_suffix(".ckpt").exists() and out.with_suffix(".FAILED").exists()
    monkeypatch.setattr(vae_module, "vae_loss", honest)
    info = train_vae_job(d / "acts.npz", out, VAEConfig(epochs=3, seed=0))
    assert out.exists() and info.epochs == 3  # all three epochs run again, from the first
    assert not out.with_suffix(".FAILED").exists()


def test_expert_or_behaviours_drive_the_recording(tmp_path):
    net = load_behaviours()
    a = collect_activations(net, tmp_path / "e.npz", RecordingConfig(episodes=3, seed=0, driver="expert"))
    b = collect_activations(net, tmp_path / "b.npz", RecordingConfig(episodes=3, seed=0, driver="behaviours"))
    assert a.driver == "expert" and b.driver == "behaviours" and a.success == 1.0
    ea, eb = safe_np_load(tmp_path / "e.npz"), safe_np_load(tmp_path / "b.npz")
    assert not np.array_equal(ea["activations"][5:40], eb["activations"][5:40])  # different trajectories
    assert json.loads(str(eb["meta"]))["driver"] == "behaviours"
    with pytest.raises(UsageError, match="unknown recording driver"):
        collect_activations(net, tmp_path / "x.npz", RecordingConfig(episodes=1, driver="nobody"))
    assert not (tmp_path / "x.npz").exists()


def test_tsne_png_and_scores(artifacts, tmp_path):
    d, _, _ = artifacts
    r = tsne_job(d / "acts.npz", d / "vae.pt", tmp_path / "t.png", TsneConfig(max_points=200))
    assert (tmp_path / "t.png").stat().st_size > 1000
    assert 0 <= r.latent.knn_accuracy <= 1 and 0 <= r.raw_activations.knn_accuracy <= 1
    assert r.health.rows == r.rows and r.health.active_units >= 10
    record = json.loads((tmp_path / "t.json").read_text())
    assert record["rows"] == r.rows and r.png == str(tmp_path / "t.png")
    assert record["png"] == "t.png"  # beside the record, whatever --out's folder was
    typed = TsneResult.from_json(record)  # the record is TsneResult's JSON, every key typed
    assert typed.to_json(keep_nan=True) == record and typed.other == {} and typed.latent.other == {}
    assert set(r.to_json()) == {"png", "rows", "split_seed", "latent", "raw_activations", "health"}  # tsne --json
    assert {**record, "png": r.png} == r.to_json(keep_nan=True)  # the record, with the figure's path


def test_encoder_is_fine_tuned_and_feature_net_is_not(artifacts, tmp_path):
    d, _, _ = artifacts
    net = load_behaviours()
    encoder = load_vae(safe_torch_load(d / "vae.pt"))
    enc_before = {k: v.clone() for k, v in encoder.state_dict().items() if k.startswith(("enc", "mean", "logvar"))}
    fe_before = {k: v.clone() for k, v in net.state_dict().items()}
    cfg = ChoreographerConfig(variant="means_logvar", episodes=4, eval_every=4, eval_episodes=1)
    train_choreographer(cfg, tmp_path / "run", net, encoder, progress=False)
    assert any(not torch.equal(v, encoder.state_dict()[k]) for k, v in enc_before.items())
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in fe_before.items())


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, (f"touch {_Evil.target}",))


def test_crafted_pickle_runs_no_code(tmp_path):
    _Evil.target = tmp_path / "pwned"
    bad = tmp_path / "vae.pt"
    bad.write_bytes(pickle.dumps({"x": _Evil()}))
    with pytest.raises(UsageError):
        safe_torch_load(bad)
    torch.save({"x": _Evil()}, tmp_path / "vae2.pt")
    with pytest.raises(UsageError):
        safe_torch_load(tmp_path / "vae2.pt")
    assert not _Evil.target.exists()


def test_bad_dataset_is_a_usage_error(tmp_path):
    np.savez(tmp_path / "bad.npz", activations=np.zeros(5, dtype=np.float32), labels=np.zeros(5, dtype=int),
             episodes=np.arange(5))
    with pytest.raises(UsageError, match="N×D"):
        train_vae_job(tmp_path / "bad.npz", tmp_path / "v.pt", VAEConfig(epochs=1))
    np.savez(tmp_path / "bad.npz", activations=np.zeros((5, 10), dtype=np.float32), labels=np.full(5, 2),
             episodes=np.arange(5), label_names=np.array(["left", "right"]))
    with pytest.raises(UsageError, match="from 0 to 1 \\(left, right\\)"):
        train_vae_job(tmp_path / "bad.npz", tmp_path / "v.pt", VAEConfig(epochs=1))
    assert not (tmp_path / "v.pt").exists()


def test_a_dataset_that_states_only_its_rows_loads_with_the_defaults(tmp_path):
    """An .npz of the three arrays every dataset has: the behaviours name its labels, its recording is
    unknown (at the encoder's point), no steps; an array the dataset does not name is kept as it is."""
    np.savez(tmp_path / "old.npz", activations=np.ones((4, 3), dtype=np.float32), labels=np.array([0, 1, 2, 0]),
             episodes=np.array([0, 0, 1, 1]), returns=np.array([1.5, 2.5]))
    dataset = load_dataset(tmp_path / "old.npz")
    assert dataset.label_names == tuple(BEHAVIOURS) and dataset.meta == {} and dataset.point == ENCODER_POINT
    assert dataset.steps is None and list(dataset.other) == ["returns"]
    np.testing.assert_array_equal(dataset.other["returns"], [1.5, 2.5])
    np.savez(tmp_path / "bad_meta.npz", activations=np.ones((4, 3)), labels=np.zeros(4, dtype=int),
             episodes=np.array([0, 0, 1, 1]), meta=np.array("[1, 2]"), label_names=np.array(["only"]))
    dataset = load_dataset(tmp_path / "bad_meta.npz")
    assert dataset.meta == {} and dataset.label_names == ("only",)


def test_the_output_files_keep_their_names():
    assert vae_outputs("runs/v.pt") == VaeOutputs(model=Path("runs/v.pt"), log=Path("runs/v.csv"),
                                                  info=Path("runs/v.json"), checkpoint=Path("runs/v.ckpt"),
                                                  failure_note=Path("runs/v.FAILED"))
    assert list(vae_outputs("v.pt").by_role()) == ["VAE", "loss log", "info file", "checkpoint", "failure note"]
    assert tsne_outputs("t.png") == TsneOutputs(figure=Path("t.png"), scores=Path("t.json"))
    assert tsne_outputs("t.png").by_role() == {"figure": Path("t.png"), "scores file": Path("t.json")}
    with pytest.raises(UsageError, match="names no file"):
        vae_outputs("..")


def test_train_vae_and_tsne_take_any_recorded_width(tmp_path, capsys):
    """A 64-wide recording of another network with its own label names: the VAE's width comes from the
    file, t-SNE colours its labels by their names, and a VAE of another width is refused."""
    rng = np.random.default_rng(0)
    episodes = np.repeat(np.arange(40), 10)
    labels = (np.arange(400) % 10 >= 5).astype(np.int64)  # two labels within every episode
    acts = (rng.normal(size=(400, 64)) + 3.0 * labels[:, None]).astype(np.float32)
    data = tmp_path / "other.npz"
    np.savez(data, activations=acts, labels=labels, episodes=episodes, label_names=np.array(["left", "right"]))
    assert cli.main(["train-vae", "--data", str(data), "--out", str(tmp_path / "v.pt"), "--epochs", "2",
                     "--json"]) == 0
    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])  # train-vae --json
    assert set(printed) == TRAIN_VAE_KEYS and printed["epochs"] == 2 and printed["out"] == str(tmp_path / "v.pt")
    assert printed["health"] == json.loads((tmp_path / "v.json").read_text())["health"]
    vae = load_vae(torch.load(tmp_path / "v.pt", weights_only=True))
    assert vae.input_dim == 64
    png = tmp_path / "t.png"
    assert cli.main(["tsne", "--data", str(data), "--vae", str(tmp_path / "v.pt"), "--out", str(png)]) == 0
    scores = json.loads((tmp_path / "t.json").read_text())
    assert f"png: {png}" in capsys.readouterr().out.splitlines()  # tsne's text: one line a key
    assert (tmp_path / "t.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and scores["rows"] > 0
    assert scores["raw_activations"]["knn_accuracy"] > 0.9  # the labels are 3 std apart in every dimension
    wide = tmp_path / "wide.npz"
    np.savez(wide, activations=np.concatenate([acts, acts], axis=1), labels=labels, episodes=episodes)
    with pytest.raises(UsageError, match="reads 64 activations"):
        tsne_job(wide, tmp_path / "v.pt", tmp_path / "t2.png", TsneConfig())


def test_an_unlabelled_recording_trains_a_vae_and_only_tsne_asks_for_labels(tmp_path, capsys):
    """save_activations takes a dataset without labels; train-vae trains on it (a VAE needs none), and tsne,
    which colours by the labels, refuses it in one line."""
    from introspect.introspection.sb3.recording import save_activations

    rng = np.random.default_rng(1)
    data = tmp_path / "unlabelled.npz"
    save_activations(data, {"activations": rng.normal(size=(200, 16)).astype(np.float32),
                            "episodes": np.repeat(np.arange(20), 10)})
    assert load_dataset(data).labels is None
    assert cli.main(["train-vae", "--data", str(data), "--out", str(tmp_path / "v.pt"), "--epochs", "1"]) == 0
    png = tmp_path / "t.png"
    assert cli.main(["tsne", "--data", str(data), "--vae", str(tmp_path / "v.pt"), "--out", str(png)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "has no 'labels' array: t-SNE colours" in err[-1] and not png.exists()


def test_the_collapse_warning_reads_the_reconstruction_too():
    """Few active units that reconstruct the data well are a small latent, not an empty one; a VAE worse than
    the mean is said to be, collapsed or not."""
    few = dict(latent=50, active_units=4, threshold=0.01, collapsed=True)
    good = collapse_warning(VaeHealth(**few, recon_r2=0.994), "VAE v.pt")
    assert good.startswith("note:") and "R² 0.994" in good and "no information" not in good
    empty = collapse_warning(VaeHealth(**few, recon_r2=0.2), "VAE v.pt")
    assert empty.startswith("warning:") and "posterior has collapsed" in empty and "R² 0.200" in empty
    worse = collapse_warning(VaeHealth(latent=50, active_units=30, threshold=0.01, collapsed=False,
                                       recon_r2=-1.8), "VAE v.pt")
    assert worse.startswith("warning:") and "worse than predicting the mean" in worse
    assert collapse_warning(VaeHealth(latent=50, active_units=30, threshold=0.01, collapsed=False,
                                      recon_r2=0.5), "VAE v.pt") is None
