"""The introspection stage's jobs: collect the activation dataset, train the VAE, run experiment 1
(its t-SNE job in ``experiment1.py``).

Each writes one artifact atomically; the VAE job checkpoints every epoch and resumes.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm import tqdm

from introspect.behaviours.driver import HeadsDriver
from introspect.behaviours.io import load_behaviours
from introspect.behaviours.networks import FEATURE_ACTIVATION, FEATURE_LAYERS, FrozenPolicy, ReactiveNet
from introspect.env.expert import ExpertDriver
from introspect.env.runner import BEHAVIOURS, EpisodeRunner, make_env
from introspect.env.seeds import RECORDING_STREAM, EpisodeSeed
from introspect.errors import NumericalFault, UsageError
from introspect.fileio import (
    atomic_savez,
    atomic_torch_save,
    atomic_write_bytes,
    atomic_write_csv,
    atomic_write_json,
    atomic_write_text,
    claim_outputs,
    protect_inputs,
    torch_bytes,
)
from introspect.introspection.checkpoint import CKPT_KEYS, CheckpointError
from introspect.introspection.config import Point, RecordingConfig, TsneConfig, VAEConfig
from introspect.introspection.dataset import ActivationDataset, RecordingDriver, claim_dataset_output, load_dataset
from introspect.introspection.experiment1 import tsne_job
from introspect.introspection.health import reconstructs_worse_than_mean, vae_health
from introspect.introspection.io import (
    VaeOutputs,
    behaviours_sha256,
    vae_outputs,
)
from introspect.introspection.recorder import ActivationRecorder
from introspect.introspection.records import EpochLog, RecordingResult, VaeHealth, VaeInfo, VaeTrainingResult
from introspect.introspection.vae import load_vae
from introspect.introspection.vae_training import split_by_episode, train_vae
from introspect.loading import file_sha256, load_checkpoint
from introspect.locks import artifact_lock

__all__ = ["RecordingConfig", "TsneConfig", "VAEConfig", "collect_activations", "train_vae_job", "tsne_job"]

def collect_activations(behaviours: ReactiveNet | str | Path | None, out: str | Path,
                        config: RecordingConfig, progress: bool = False) -> RecordingResult:
    """Write ``out`` (.npz): activations float32 N×256 (fc1 ⊕ fc2), labels, episodes, steps.

    ``behaviours``: the network, or where to load it from (None: the shipped behaviours); ``out`` is
    claimed before it is loaded. ``config.driver``: ``"behaviours"`` (the reference: the learned
    heads in the fixed order, sampled) or ``"expert"`` (the paper's text: expert demonstrations).
    Hold steps are not kept: the driver is not asked for a command in hold.
    """

    config.validate()
    episodes, noise, seed, point, driver = config.episodes, config.noise, config.seed, config.point, config.driver
    # before loading or running anything: a dataset is never replaced, its folder is writable
    claim_dataset_output(out, None if isinstance(behaviours, ReactiveNet) else behaviours)
    net = behaviours if isinstance(behaviours, ReactiveNet) else load_behaviours(behaviours)
    torch.set_num_threads(1)
    env = net.env_options()  # the behaviours' own environment: the recording is of their activations there
    runner = EpisodeRunner(make_env(env), noise, float(net.approach_input_offset))
    inner = HeadsDriver(FrozenPolicy(net)) if driver == "behaviours" else ExpertDriver()
    rec_driver = RecordingDriver(inner, net)
    successes = 0
    with ActivationRecorder(net, list(FEATURE_LAYERS), point=cast(Point, point), activation=FEATURE_ACTIVATION,
                            accumulate=True) as rec:
        for i in tqdm(range(episodes), desc="activations", disable=not progress, dynamic_ncols=True):
            successes += runner.run(rec_driver, EpisodeSeed.derive(seed, i, RECORDING_STREAM)).success
        acts = rec.activations().numpy().astype(np.float32)
    labels = np.array(rec_driver.labels, dtype=np.int64)
    assert acts.shape[0] == labels.shape[0]
    meta = {"episodes": episodes, "noise": noise, "seed": seed, "point": point, "driver": driver,
            "success": successes / episodes, "goal": env.goal, "block_yaw": env.block_yaw,
            "behaviours_sha256": behaviours_sha256(net)}  # whose activations: every user of its VAE compares
    atomic_savez(
        out,
        exclusive=True,  # another process may have taken the name meanwhile: refuse, do not replace
        activations=acts,
        labels=labels,
        label_names=np.array(BEHAVIOURS),
        episodes=np.array(rec_driver.episode_ids, dtype=np.int64),
        steps=np.array(rec_driver.steps, dtype=np.int64),
        meta=np.array(json.dumps(meta)),
    )
    return RecordingResult(rows=int(acts.shape[0]), episodes=episodes, driver=driver, success=successes / episodes,
                           per_label={BEHAVIOURS[k]: int((labels == k).sum()) for k in range(len(BEHAVIOURS))},
                           out=str(out))


RECONSTRUCTS_WELL_R2 = 0.9  # few active units that still reconstruct this much of the data do carry it


def collapse_warning(health: VaeHealth, what: str) -> str | None:
    """One line saying a VAE's latent is (nearly) empty, read together with its reconstruction R² (few active
    units that reconstruct the data well still carry it), or that it reconstructs worse than the mean; None
    if neither."""
    r2 = health.recon_r2
    r2_text = f"reconstruction R² {r2:.3f}" if isinstance(r2, float) and math.isfinite(r2) else "no R² recorded"
    worse = (f"it reconstructs its data worse than predicting the mean ({r2_text})"
             if reconstructs_worse_than_mean(health) else "")
    if not health.collapsed:
        return f"warning: {what}: {worse}" if worse else None
    units = (f"{what} has {health.active_units} of {health.latent} active latent units "
             f"(Var E[z|x] > {health.threshold})")
    if isinstance(r2, float) and r2 >= RECONSTRUCTS_WELL_R2:
        return f"note: {units}, but they reconstruct the data ({r2_text}): a small latent, not an empty one"
    return (f"warning: {units}: its posterior has collapsed and the internal state carries (almost) no "
            f"information ({worse or r2_text})")


VAE_HEADER = ["epoch", "train_loss", "val_loss"]


def _vae_log_rows(history: list[EpochLog]) -> list[list[int | str]]:
    """The loss log's rows (:data:`VAE_HEADER`)."""
    return [[h.epoch, f"{h.train_loss:.6g}", f"{h.val_loss:.6g}"] for h in history]


def _check_resume(ckpt_path: Path, ck: dict[str, Any], config: VAEConfig, data_path: Path,
                  digest: str) -> dict[str, Any]:
    """The checkpoint (already checked for its keys), if it is this run's: same data file (sha256), same
    config (seed, split...: :meth:`VAEConfig.resume_mismatch`, so more epochs continue it). Its contents are
    ``train_vae``'s to check."""
    diff = config.resume_mismatch(ck["config"]) if isinstance(ck["config"], dict) else []
    if diff:
        raise UsageError(f"cannot resume {ckpt_path}: it was started with a different {', '.join(diff)}; "
                         "use the same arguments, or remove it (or choose another --out) to start over")
    if "data_sha256" in ck and ck["data_sha256"] != digest:
        raise UsageError(f"cannot resume {ckpt_path}: it was started on a different --data "
                         f"({ck.get('data', 'another file')}; {data_path} has another sha256); "
                         "use the same data, or remove it (or choose another --out) to start over")
    return ck


def train_vae_job(data_path: str | Path, out: str | Path, config: VAEConfig,
                  progress: bool = False) -> VaeTrainingResult:
    """Train the VAE on a dataset into ``out`` (a state dict), ``out``.csv (loss per epoch) and
    ``out``.json (what it was trained on: the data's sha256, the split seed, its health).

    Checkpoints after every epoch into ``out``.ckpt; a killed run resumes, only on the same data
    file and arguments (more ``--epochs`` continue it: :meth:`VAEConfig.resume_mismatch`). The names are
    claimed before any work; ``.out.lock`` keeps a second process off.
    """
    data_path, out = Path(data_path), Path(out)
    config.validate()
    outputs = vae_outputs(out)
    claim_outputs(outputs.by_role(), {"activation dataset": data_path})
    ckpt_path = outputs.checkpoint
    _check_fresh(outputs)  # before the lock creates anything
    data = load_dataset(data_path)
    with protect_inputs({"activation dataset": data_path}), artifact_lock(out):
        digest = file_sha256(data_path)
        _check_fresh(outputs)  # again, under the lock
        resume = None
        if ckpt_path.exists():
            checkpoint = load_checkpoint(ckpt_path, CKPT_KEYS, "VAE checkpoint")
            resume = _check_resume(ckpt_path, checkpoint, config, data_path, digest)
        return _train_vae_locked(data, data_path, digest, outputs, config, resume, progress)


def _check_fresh(outputs: VaeOutputs) -> None:
    """Without a checkpoint (no run in progress), none of the VAE's files may exist: they would belong
    to another artifact (or to a finished VAE)."""
    if outputs.checkpoint.exists():
        return
    if outputs.model.exists():
        raise UsageError(f"{outputs.model} exists; remove it or choose another --out")
    diverged = outputs.failure_note.exists()  # a run that went NaN left its loss log: a rerun replaces it
    for role, path in (("loss log", outputs.log), ("info file", outputs.info)):
        if path.exists() and not (diverged and path == outputs.log):
            raise UsageError(f"{path} exists and belongs to no VAE run in progress (the {role} of "
                             f"--out {outputs.model} would replace it); remove it or choose another --out")


def _train_vae_locked(data: ActivationDataset, data_path: Path, digest: str, outputs: VaeOutputs,
                      config: VAEConfig, resume: dict[str, Any] | None, progress: bool) -> VaeTrainingResult:
    out, log_path, ckpt_path = outputs.model, outputs.log, outputs.checkpoint
    torch.set_num_threads(1)

    def checkpoint(ck: dict[str, Any]) -> None:
        atomic_torch_save(ckpt_path, {**ck, "data_sha256": digest, "data": str(data_path)})
        atomic_write_csv(log_path, VAE_HEADER, _vae_log_rows([EpochLog.from_checkpoint(r) for r in ck["history"]]))

    try:
        best, history = train_vae(data.activations, data.episodes, config, progress=progress, resume=resume,
                                  checkpoint_fn=checkpoint)
    except CheckpointError as exc:  # checked before anything was loaded: the checkpoint is not this run's
        raise UsageError(f"cannot resume {ckpt_path}: {_line(exc)}; remove it to start over") from None
    except ValueError as exc:  # what train_vae refuses in the data
        raise UsageError(f"cannot train a VAE on {data_path}: {_line(exc)}") from None
    atomic_write_csv(log_path, VAE_HEADER, _vae_log_rows(history))
    bad = [h.epoch for h in history if not (np.isfinite(h.train_loss) and np.isfinite(h.val_loss))]
    if bad or not all(torch.isfinite(v).all() for v in best.values()):
        msg = f"non-finite VAE loss or weights (epochs {bad[:5]})"
        atomic_write_text(outputs.failure_note, msg + "\n")
        ckpt_path.unlink(missing_ok=True)  # its weights are NaN: a rerun (another seed, --max-grad-norm) starts over
        raise NumericalFault(f"{msg}; diagnostic in {outputs.failure_note}; the checkpoint is removed, so a "
                             "rerun starts over")
    # Is the latent informative? Measured on the validation split (rows the VAE never trained on).
    _, val = split_by_episode(data.episodes, config.val_fraction, config.seed)
    health = vae_health(load_vae(best), data.activations[val])
    model = torch_bytes(best)  # the VAE file's bytes: its info file records their sha256
    recorded = data.meta.get("behaviours_sha256")
    info = VaeInfo(point=data.point, data=str(data_path), data_sha256=digest,
                   vae_sha256=hashlib.sha256(model).hexdigest(),
                   behaviours_sha256=recorded if isinstance(recorded, str) else None, split_seed=config.seed,
                   val_fraction=config.val_fraction, recording=data.meta, config=asdict(config), health=health)
    # the info file first: a VAE file (a sweep's done marker) always has the record every user of it checks
    atomic_write_json(outputs.info, info.to_json(keep_nan=True))
    atomic_write_bytes(out, model)
    ckpt_path.unlink(missing_ok=True)
    outputs.failure_note.unlink(missing_ok=True)  # an earlier diverged run's note: this rerun went through
    warning = collapse_warning(health, f"VAE {out}")
    if warning:
        sys.stderr.write(warning + "\n")
    best_epoch = min(history, key=lambda h: h.val_loss)
    return VaeTrainingResult(out=str(out), epochs=len(history), best_epoch=best_epoch.epoch,
                             best_val_loss=best_epoch.val_loss, first_val_loss=history[0].val_loss,
                             config=asdict(config), active_units=health.active_units, recon_r2=health.recon_r2,
                             collapsed=health.collapsed, health=health)


def _line(exc: Exception) -> str:
    """An exception's message as one line of at most 200 characters."""
    msg = str(exc).strip()
    return msg.splitlines()[0][:200] if msg else type(exc).__name__
