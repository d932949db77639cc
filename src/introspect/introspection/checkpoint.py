"""The VAE trainer's checkpoint (``train_vae``'s ``checkpoint_fn`` / ``resume``): its keys, and what keeps
one from resuming a run, checked before anything is loaded, so a resume that cannot go on is one
:class:`CheckpointError` naming why (the job's "cannot resume" line) and nothing else is caught."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import torch

from introspect.introspection.records import EpochLog
from introspect.loading import state_dict_problem
from introspect.options import flag_of

if TYPE_CHECKING:
    from introspect.introspection.config import VAEConfig
    from introspect.introspection.vae import VAE

CKPT_KEYS = ("model", "optimizer", "epoch", "best_state", "best_val_loss", "history", "rng_state", "config")
HISTORY_KEYS = tuple(f.name for f in fields(EpochLog))  # a history row's keys: the record's fields


class CheckpointError(ValueError):
    """A checkpoint that cannot resume this run: started with another config, or contents that do not fit
    the VAE and optimizer it would load into (:func:`checkpoint_problem`)."""


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _optimizer_problem(saved: Any, optimizer: torch.optim.Optimizer) -> str | None:
    """What keeps ``saved`` from being ``optimizer``'s (Adam's) state dict, or None."""
    groups = saved.get("param_groups") if isinstance(saved, Mapping) else None
    if not (isinstance(groups, list) and isinstance(saved.get("state"), Mapping)):
        return "optimizer state is not an optimizer's state dict"
    if len(groups) != len(optimizer.param_groups) or any(
            not isinstance(g, Mapping) or not isinstance(g.get("params"), list) or len(g["params"]) != len(o["params"])
            for g, o in zip(groups, optimizer.param_groups)):
        return "optimizer state holds other parameters than this VAE's"
    shapes = {i: p.shape for g, o in zip(groups, optimizer.param_groups) for i, p in zip(g["params"], o["params"])
              if _is_count(i)}
    for i, st in saved["state"].items():
        if not (_is_count(i) and i in shapes and isinstance(st, Mapping)):
            return f"optimizer state names a parameter {i!r} this VAE does not have"
        step = st.get("step")
        if not (_is_number(step) or isinstance(step, torch.Tensor) and step.numel() == 1):
            return f"optimizer step of parameter {i} is a {type(step).__name__}, not a count"
        for name in ("exp_avg", "exp_avg_sq"):
            t = st.get(name)
            if not (isinstance(t, torch.Tensor) and t.shape == shapes[i]):
                return f"optimizer {name} of parameter {i} does not fit the parameter's shape"
    return None


def checkpoint_problem(ck: Mapping[str, Any], config: VAEConfig, vae: VAE, optimizer: torch.optim.Optimizer,
                       generator: torch.Generator) -> str | None:
    """What keeps checkpoint ``ck`` from resuming ``config``'s run into ``vae``, ``optimizer`` and
    ``generator``, in one line, or None: every value :func:`train_vae` reads from it, checked before it is
    loaded."""
    if not isinstance(ck, Mapping):
        return f"checkpoint is a {type(ck).__name__}, not a checkpoint dict"
    missing = [k for k in CKPT_KEYS if k not in ck]
    if missing:
        return f"checkpoint has no {', '.join(repr(k) for k in missing)}"
    if not isinstance(ck["config"], Mapping):
        return f"checkpoint config is a {type(ck['config']).__name__}, not a config"
    mismatch = config.resume_mismatch(ck["config"])
    if mismatch:
        return f"checkpoint config differs from this run in {', '.join(mismatch)}"
    epoch, history = ck["epoch"], ck["history"]
    if not _is_count(epoch):
        return f"checkpoint epoch {epoch!r} is not a count of epochs"
    if epoch > config.epochs:
        return (f"checkpoint is at epoch {epoch}, past {flag_of(type(config), 'epochs')} {config.epochs} (a run of "
                f"{epoch} epochs or more continues it)")
    if not (isinstance(history, list) and len(history) == epoch and all(
            isinstance(r, Mapping) and all(_is_number(r.get(k)) for k in HISTORY_KEYS) for r in history)):
        return f"checkpoint history is not {epoch} rows of {', '.join(HISTORY_KEYS)}"
    if not _is_number(ck["best_val_loss"]):
        return f"checkpoint best_val_loss is a {type(ck['best_val_loss']).__name__}, not a number"
    for key in ("model", "best_state"):
        problem = state_dict_problem(vae, ck[key], finite=False)
        if problem is not None:
            return f"checkpoint's {key}: {problem}"
    rng, want = ck["rng_state"], generator.get_state()
    if not (isinstance(rng, torch.Tensor) and rng.dtype == want.dtype and rng.shape == want.shape):
        return "checkpoint rng_state is not a CPU generator's state"
    problem = _optimizer_problem(ck["optimizer"], optimizer)
    return None if problem is None else f"checkpoint's {problem}"
