"""Training the VAE (protocol §6), top to bottom: split by episode, standardise, minibatch Adam, keep the best
validation epoch; a checkpoint each epoch resumes bit-identically."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from introspect.introspection.checkpoint import CheckpointError, checkpoint_problem
from introspect.introspection.config import VAEConfig
from introspect.introspection.records import EpochLog
from introspect.introspection.vae import INPUT_DIM, VAE, input_statistics, vae_loss


def split_by_episode(
    episodes: np.ndarray, val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean ``(train_mask, val_mask)`` rows; each episode's rows all go to one side.

    Steps within an episode are strongly correlated, so a row-level split would leak
    near-duplicates into validation and make its loss optimistic.
    """
    episodes = np.asarray(episodes)
    if episodes.ndim != 1:
        raise ValueError(f"episodes must be 1-D, got shape {episodes.shape}")
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    if episodes.dtype.kind == "f" and not np.isfinite(episodes).all():
        raise ValueError("episodes hold NaN or inf: each row needs the id of the episode it came from")
    unique = np.unique(episodes)  # sorted, so the split does not depend on row order
    if len(unique) < 2:
        raise ValueError(f"need at least 2 episodes to split, got {len(unique)}")
    n_val = min(max(1, round(len(unique) * val_fraction)), len(unique) - 1)
    perm = np.random.default_rng(seed).permutation(len(unique))
    val_eps = unique[perm[:n_val]]
    val_mask = np.isin(episodes, val_eps)
    return ~val_mask, val_mask


def _mean_loss(
    vae: VAE, x: torch.Tensor, batch_size: int, generator: torch.Generator, kl_reduction: str
) -> float:
    """Row-weighted mean loss over ``x`` without gradients."""
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(x), batch_size):
            xb = x[i : i + batch_size]
            recon, mu, logvar = vae(xb, generator)
            total += vae_loss(xb, recon, mu, logvar, kl_reduction).item() * len(xb)
    return total / len(x)


def _clone_state(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in state.items()}


def train_vae(
    activations: np.ndarray,
    episodes: np.ndarray,
    config: VAEConfig | None = None,
    progress: bool = False,
    on_epoch: Callable[[EpochLog], None] | None = None,
    resume: Mapping[str, Any] | None = None,
    checkpoint_fn: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[dict[str, torch.Tensor], list[EpochLog]]:
    """Train the VAE; return the best-validation-loss state dict and the per-epoch history.

    ``on_epoch(row)`` is called after every epoch; ``checkpoint_fn(ckpt)`` gets a dict of
    tensors and primitives only (``torch.load(weights_only=True)`` can read it back; its ``history``
    is :meth:`EpochLog.to_checkpoint`'s dicts) and
    ``train_vae(..., resume=ckpt)`` continues from it bit-identically to an uninterrupted run: of the
    checkpoint's config, or of more epochs (:data:`RESUMABLE_FIELDS`). A checkpoint that cannot resume
    this run (another config, past ``epochs``, contents that do not fit) is a :class:`CheckpointError`
    (a ValueError), raised before anything is loaded.
    """
    config = config or VAEConfig()
    config.validate()  # a ConfigError (a ValueError) naming the field out of its bounds
    x_all = np.asarray(activations, dtype=np.float32)
    if x_all.ndim != 2 or x_all.shape[1] < 1:
        raise ValueError(f"activations must be N x D (the FE's D = {INPUT_DIM}, any D for another network), "
                         f"got shape {x_all.shape}")
    if len(episodes) != len(x_all):
        raise ValueError(f"{len(episodes)} episode ids for {len(x_all)} activation rows")
    if not np.isfinite(x_all).all():
        raise ValueError("activations contain NaN or inf")
    train_mask, val_mask = split_by_episode(episodes, config.val_fraction, config.seed)
    torch.manual_seed(config.seed)  # parameter init
    vae = VAE(input_dim=x_all.shape[1], latent=config.latent)  # sized to the recorded layers
    if config.standardize:  # the training split's statistics only: validation stays unseen
        mean, std = input_statistics(x_all[train_mask], config.std_floor)
        vae.input_mean.copy_(torch.from_numpy(mean))
        vae.input_std.copy_(torch.from_numpy(std))
    with torch.no_grad():  # standardised once; the model trains on the scaled rows
        x_train = vae.scale(torch.from_numpy(x_all[train_mask]))
        x_val = vae.scale(torch.from_numpy(x_all[val_mask]))
    optimizer = torch.optim.Adam(vae.parameters(), lr=config.lr)
    # One generator drives shuffling and reparameterisation noise, so its state is the only
    # randomness a checkpoint has to carry.
    gen = torch.Generator().manual_seed(config.seed)
    start_epoch = 0
    best_val = math.inf
    best_state = _clone_state(vae.state_dict())
    history: list[EpochLog] = []

    if resume is not None:
        problem = checkpoint_problem(resume, config, vae, optimizer, gen)
        if problem is not None:
            raise CheckpointError(problem)
        vae.load_state_dict(resume["model"])
        optimizer.load_state_dict(resume["optimizer"])
        gen.set_state(resume["rng_state"])
        start_epoch = int(resume["epoch"])
        best_val = float(resume["best_val_loss"])
        best_state = _clone_state(resume["best_state"])
        history = [EpochLog.from_checkpoint(r) for r in resume["history"]]

    epochs = range(start_epoch, config.epochs)
    bar = None
    if progress:
        bar = tqdm(epochs, desc="vae", initial=start_epoch, total=config.epochs)
    n = len(x_train)
    for epoch in epochs if bar is None else bar:
        vae.train()
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for i in range(0, n, config.batch_size):
            xb = x_train[perm[i : i + config.batch_size]]
            recon, mu, logvar = vae(xb, gen)
            loss = vae_loss(xb, recon, mu, logvar, config.kl_reduction)
            optimizer.zero_grad()
            loss.backward()
            # A healthy step's gradient norm is ~50 here; without the clip, one step of ~9 000 sent the
            # noise-0.10 VAE of the paper preset to NaN by epoch 28. Below the clip, grads are scaled by 1.0.
            torch.nn.utils.clip_grad_norm_(vae.parameters(), config.max_grad_norm)
            optimizer.step()
            total += loss.item() * len(xb)
        vae.eval()
        # Validation noise is re-drawn from the same seed every epoch (common random
        # numbers): epochs are compared on the model, not on the luck of the sample, and it
        # needs no state in the checkpoint.
        val_gen = torch.Generator().manual_seed(config.seed + 1)
        val_loss = _mean_loss(vae, x_val, config.batch_size, val_gen, config.kl_reduction)
        row = EpochLog(epoch=epoch + 1, train_loss=total / n, val_loss=val_loss)
        history.append(row)
        if val_loss < best_val:
            best_val = val_loss
            best_state = _clone_state(vae.state_dict())
        if bar is not None:
            bar.set_postfix(train=f"{row.train_loss:.4f}", val=f"{val_loss:.4f}")
        if on_epoch is not None:
            on_epoch(row)
        if checkpoint_fn is not None:
            checkpoint_fn(
                {
                    "model": _clone_state(vae.state_dict()),
                    "optimizer": copy.deepcopy(optimizer.state_dict()),
                    "epoch": epoch + 1,
                    "best_state": _clone_state(best_state),
                    "best_val_loss": best_val,
                    "history": [r.to_checkpoint() for r in history],
                    "rng_state": gen.get_state(),
                    "config": asdict(config),
                }
            )
    return best_state, history
