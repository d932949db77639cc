"""The introspection stage's jobs: collect the activation dataset, train the VAE, run experiment 1.

Each writes one artifact atomically; the VAE job checkpoints every epoch and resumes.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from introspect.behaviours.networks import ReactiveNet
from introspect.env.expert import ExpertDriver
from introspect.env.runner import BEHAVIOURS, EpisodeRunner, EpisodeSeed, make_env
from introspect.errors import NumericalFault, UsageError
from introspect.fileio import (
    atomic_savez,
    atomic_torch_save,
    atomic_write_csv,
    atomic_write_json,
    atomic_write_text,
    safe_np_load,
    safe_torch_load,
)
from introspect.introspection.recorder import ActivationRecorder
from introspect.introspection.vae import VAEConfig, load_vae, split_by_episode, train_vae, vae_health

DATA_STREAM = 3
ACTIVATION_LAYERS = ("fc1", "fc2")


RECORDING_DRIVERS = ("behaviours", "expert")  # who drives the recorded episodes


class RecordingDriver:
    """Wraps the driver of the recorded episodes; runs the feature network on each step's (noisy)
    network input, so the recorder's hooks see every driven step."""

    def __init__(self, inner, net: ReactiveNet):
        self.inner, self.net = inner, net
        self.labels: list[int] = []
        self.episode_ids: list[int] = []
        self.steps: list[int] = []
        self.episode = -1

    def start_episode(self, seed):
        self.episode += 1
        self.step = 0
        self.inner.start_episode(seed)

    def start_phase(self, phase, net_input):
        self.inner.start_phase(phase, net_input)

    def command(self, phase, net_input, obs, goal):
        with torch.no_grad():
            self.net.features(torch.from_numpy(net_input).unsqueeze(0))  # the recorder keeps fc1, fc2 (1 row)
        self.labels.append(phase)
        self.episode_ids.append(self.episode)
        self.steps.append(self.step)
        self.step += 1
        return self.inner.command(phase, net_input, obs, goal)

    def end_phase(self, phase, completed):
        self.inner.end_phase(phase, completed)

    def end_episode(self, result):
        self.inner.end_episode(result)


def collect_activations(
    net: ReactiveNet, out: str | Path, episodes: int, noise: float = 0.0, seed: int = 0, point: str = "post",
    driver: str = "behaviours", progress: bool = False,
) -> dict:
    """Write ``out`` (.npz): activations float32 N×256 (fc1 ⊕ fc2), labels, episodes, steps.

    ``driver``: ``"behaviours"`` (the reference: the learned heads in the fixed order, sampled) or
    ``"expert"`` (the paper's text: expert demonstrations). Hold steps are not kept: the driver is
    not asked for a command in hold.
    """
    from tqdm import tqdm

    from introspect.behaviours.driver import HeadsDriver
    from introspect.behaviours.networks import FrozenPolicy

    if driver not in RECORDING_DRIVERS:
        raise UsageError(f"unknown recording driver {driver!r}; choose from {', '.join(RECORDING_DRIVERS)}")
    torch.set_num_threads(1)
    runner = EpisodeRunner(make_env(), noise)
    inner = HeadsDriver(FrozenPolicy(net)) if driver == "behaviours" else ExpertDriver()
    rec_driver = RecordingDriver(inner, net)
    successes = 0
    with ActivationRecorder(net, list(ACTIVATION_LAYERS), point=point, activation=F.elu, accumulate=True) as rec:
        for i in tqdm(range(episodes), desc="activations", disable=not progress, dynamic_ncols=True):
            successes += runner.run(rec_driver, EpisodeSeed.derive(seed, i, DATA_STREAM)).success
        acts = rec.activations().numpy().astype(np.float32)
    labels = np.array(rec_driver.labels, dtype=np.int64)
    assert acts.shape[0] == labels.shape[0]
    meta = {"episodes": episodes, "noise": noise, "seed": seed, "point": point, "driver": driver,
            "success": successes / episodes}
    atomic_savez(
        out,
        activations=acts,
        labels=labels,
        label_names=np.array(BEHAVIOURS),
        episodes=np.array(rec_driver.episode_ids, dtype=np.int64),
        steps=np.array(rec_driver.steps, dtype=np.int64),
        meta=np.array(json.dumps(meta)),
    )
    return {"rows": int(acts.shape[0]), "episodes": episodes, "driver": driver, "success": successes / episodes,
            "per_label": {BEHAVIOURS[k]: int((labels == k).sum()) for k in range(3)}, "out": str(out)}


def load_dataset(path: str | Path) -> dict[str, np.ndarray]:
    data = safe_np_load(path, "activation dataset")
    for key in ("activations", "labels", "episodes"):
        if key not in data:
            raise UsageError(f"activation dataset {path} has no '{key}' array")
    acts = data["activations"]
    if acts.ndim != 2 or acts.shape[1] != 256 or len(acts) != len(data["labels"]) or len(acts) != len(data["episodes"]):
        raise UsageError(f"activation dataset {path}: expected activations N×256 with N labels and episodes, "
                         f"got {acts.shape}")
    if len(np.unique(data["episodes"])) < 2:
        raise UsageError(f"activation dataset {path} holds fewer than 2 episodes: cannot split by episode")
    if not np.isfinite(acts).all():
        raise UsageError(f"activation dataset {path} holds NaN or inf")
    labels = data["labels"]
    if labels.dtype.kind not in "iu" or labels.min() < 0 or labels.max() > 2:
        raise UsageError(f"activation dataset {path}: labels must be integers 0 (approach), 1 (grasp), 2 (retract)")
    return data


def dataset_meta(data: dict[str, np.ndarray]) -> dict:
    """How the dataset was recorded (episodes, noise, seed, point, driver), ``{}`` if unknown."""
    try:
        meta = json.loads(str(data["meta"]))
    except (KeyError, ValueError, AttributeError):
        return {}
    return meta if isinstance(meta, dict) else {}


def dataset_point(data: dict[str, np.ndarray]) -> str:
    """Where the dataset's activations were recorded ("post" or "pre" the ELU)."""
    return dataset_meta(data).get("point", "post")


def collapse_warning(health: dict, what: str) -> str | None:
    """One line saying a VAE's latent is (nearly) empty, or None."""
    if not health.get("collapsed"):
        return None
    return (f"warning: {what} has {health['active_units']} of {health['latent']} active latent units "
            f"(Var E[z|x] > {health['threshold']}): its posterior has collapsed and the internal state "
            "carries (almost) no information")


VAE_HEADER = ["epoch", "train_loss", "val_loss"]


def train_vae_job(data_path: str | Path, out: str | Path, config: VAEConfig, progress: bool = False) -> dict:
    """Train the VAE on a dataset into ``out`` (a state dict), ``out``.csv (loss per epoch).

    Checkpoints after every epoch into ``out``.ckpt; a killed run resumes.
    """
    data = load_dataset(data_path)
    out = Path(out)
    log_path, ckpt_path = out.with_suffix(".csv"), out.with_suffix(".ckpt")
    if out.exists() and not ckpt_path.exists():
        raise UsageError(f"{out} exists; remove it or choose another --out")
    torch.set_num_threads(1)
    resume = safe_torch_load(ckpt_path, "VAE checkpoint") if ckpt_path.exists() else None

    def checkpoint(ck: dict) -> None:
        atomic_torch_save(ckpt_path, ck)
        atomic_write_csv(log_path, VAE_HEADER, [[h["epoch"], f"{h['train_loss']:.6g}", f"{h['val_loss']:.6g}"]
                                                for h in ck["history"]])

    try:
        best, history = train_vae(data["activations"], data["episodes"], config, progress=progress, resume=resume,
                                  checkpoint_fn=checkpoint)
    except ValueError as exc:
        raise UsageError(f"cannot resume {ckpt_path}: {exc}") from None
    atomic_write_csv(log_path, VAE_HEADER, [[h["epoch"], f"{h['train_loss']:.6g}", f"{h['val_loss']:.6g}"]
                                            for h in history])
    bad = [h["epoch"] for h in history if not (np.isfinite(h["train_loss"]) and np.isfinite(h["val_loss"]))]
    if bad or not all(torch.isfinite(v).all() for v in best.values()):
        msg = f"non-finite VAE loss or weights (epochs {bad[:5]})"
        atomic_write_text(out.with_suffix(".FAILED"), msg + "\n")
        raise NumericalFault(f"{msg}; diagnostic in {out.with_suffix('.FAILED')}")
    # Is the latent informative? Measured on the validation split (rows the VAE never trained on).
    _, val = split_by_episode(data["episodes"], config.val_fraction, config.seed)
    health = vae_health(load_vae(best), data["activations"][val])
    atomic_torch_save(out, best)
    # what the readouts need to know about this VAE: where its inputs were recorded, and its health
    atomic_write_json(out.with_suffix(".json"), {"point": dataset_point(data), "data": str(data_path),
                                                 "recording": dataset_meta(data), "config": asdict(config),
                                                 "health": health})
    ckpt_path.unlink(missing_ok=True)
    warning = collapse_warning(health, f"VAE {out}")
    if warning:
        sys.stderr.write(warning + "\n")
    best_epoch = min(history, key=lambda h: h["val_loss"])
    return {"out": str(out), "epochs": len(history), "best_epoch": best_epoch["epoch"],
            "best_val_loss": best_epoch["val_loss"], "first_val_loss": history[0]["val_loss"],
            "config": asdict(config), "active_units": health["active_units"], "recon_r2": health["recon_r2"],
            "collapsed": health["collapsed"], "health": health}


def tsne_job(data_path: str | Path, vae_path: str | Path, out_png: str | Path, seed: int = 0,
             max_points: int = 3000, val_fraction: float = 0.2) -> dict:
    """Experiment 1: t-SNE of the validation latent means, and separation scores (latent vs raw)."""
    from introspect.introspection.separation import latent_means, plot_tsne, separation_scores, tsne_2d

    from introspect.pipeline_api import load_encoder

    data = load_dataset(data_path)
    vae = load_encoder(vae_path)
    _, val = split_by_episode(data["episodes"], val_fraction, seed)
    acts, labels = data["activations"][val], data["labels"][val]
    if len(acts) < 10 or len(np.unique(labels)) < 2:
        raise UsageError(f"activation dataset {data_path}: its validation split has {len(acts)} rows and "
                         f"{len(np.unique(labels))} behaviour(s); t-SNE and separation need more")
    mu = latent_means(vae, acts)
    result = {  # scores first: nothing is written if they fail
        "png": str(out_png),
        "rows": int(len(acts)),
        "latent": separation_scores(mu, labels, seed=seed),
        "raw_activations": separation_scores(acts, labels, seed=seed),
        "health": vae_health(vae, acts),
    }
    emb, idx = tsne_2d(mu, seed=seed, max_points=max_points)
    plot_tsne(emb, labels[idx], out_png, title="VAE latent means (validation set), t-SNE")
    atomic_write_json(Path(out_png).with_suffix(".json"), result)
    return result
