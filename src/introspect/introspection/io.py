"""The VAE file and the files beside it: one place for their names and for loading a VAE safely."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from introspect.behaviours.io import behaviours_file
from introspect.behaviours.networks import ReactiveNet
from introspect.errors import UsageError
from introspect.introspection.config import ENCODER_POINT
from introspect.introspection.records import VaeInfo
from introspect.introspection.vae import INPUT_DIM, SCALER_KEYS, VAE, load_vae
from introspect.loading import check_state_dict, file_sha256, module_sha256, read_json_dict, safe_torch_load
from introspect.rundir import FAILED_FILE


@dataclass(frozen=True)
class VaeOutputs:
    """The fixed set of files ``train-vae --out OUT`` writes: the VAE itself (``OUT``), its loss log
    (``.csv``), its info file (``.json``), the checkpoint of a run in progress (``.ckpt``) and the note of
    a run that diverged (``.FAILED``)."""

    model: Path
    log: Path
    info: Path
    checkpoint: Path
    failure_note: Path

    def by_role(self) -> dict[str, Path]:
        """The files by the role a message names them by (``claim_outputs``'s ``{role: path}``)."""
        return {"VAE": self.model, "loss log": self.log, "info file": self.info, "checkpoint": self.checkpoint,
                "failure note": self.failure_note}


def vae_outputs(out: str | Path) -> VaeOutputs:
    """The files ``train-vae --out OUT`` writes."""
    out = Path(out)
    if out.name in ("", ".", ".."):
        raise UsageError(f"--out {out} names no file")
    return VaeOutputs(model=out, log=out.with_suffix(".csv"), info=vae_info_path(out),
                      checkpoint=out.with_suffix(".ckpt"), failure_note=out.with_suffix("." + FAILED_FILE))


def vae_info_path(vae_path: str | Path) -> Path:
    """The VAE's info file (written by train-vae): what it was trained on, its split, its health."""
    return Path(vae_path).with_suffix(".json")


def vae_info(vae_path: str | Path) -> VaeInfo | None:
    """The VAE's info file, or None if it has none (UsageError if it is not the record train-vae writes)."""
    side = vae_info_path(vae_path)
    if not side.exists():
        return None
    try:
        return VaeInfo.from_json(read_json_dict(side, "VAE info"))
    except ValueError as exc:  # a value of the wrong kind: its health not an object...
        raise UsageError(f"VAE info {side} is not the record train-vae writes ({exc})") from None


# The keys of a recording's settings that say whose activations it holds: another network's recording
# (record_sb3_activations') states them, collect-activations' (the feature network's) states none of them.
NETWORK_KEYS = ("source", "policy", "layers")
# keys compared only when the VAE's recording states them (a recording made before they were written)
IF_RECORDED = ("policy_sha256",)
FE_RECORDING: dict[str, Any] = {**dict.fromkeys(NETWORK_KEYS), "point": ENCODER_POINT}
FE_NETWORK = "the behaviours' feature network"


def recording_differences(recorded: Mapping[str, Any], other: Mapping[str, Any],
                          keys: Iterable[str] | None = None) -> list[str]:
    """The keys (every key of either, sorted, or ``keys`` in their order) whose values differ between the
    settings of two recordings: the VAE's (its info file's ``recording``) and another's."""
    keys = sorted(set(recorded) | set(other)) if keys is None else list(keys)
    return [k for k in keys if recorded.get(k) != other.get(k)]


def recording_problem(recorded: Mapping[str, Any] | None, expected: Mapping[str, Any], network: str) -> str | None:
    """Does a VAE belong to ``network``? The one check of every user of a trained VAE, in one line or None.

    ``recorded``: the settings of the recording the VAE was trained on (its info file's ``recording``, with
    its ``point``; None for an info file that predates them, which is a feature-network recording);
    ``expected``: those of a recording of ``network`` (:data:`FE_RECORDING` for the feature network). Every
    key of ``expected`` must be equal, those of :data:`IF_RECORDED` only where the VAE's recording states
    them."""
    recorded = dict(recorded or {})
    recorded.setdefault("point", ENCODER_POINT)  # a recording that does not say predates the choice
    keys = [k for k in expected if k not in IF_RECORDED or k in recorded]
    diff = recording_differences(recorded, expected, keys)
    if not diff:
        return None
    if diff == ["point"]:
        return (f"was trained on {recorded['point']}-activation recordings, and {network} is read at point "
                f"{expected['point']!r}: it would read a different signal than it learned")
    what = ", ".join(f"{k} (VAE: {recorded.get(k)!r}, {network}: {expected.get(k)!r})" for k in diff)
    return f"was not trained on {network}'s activations: its recording differs in {what}"


def behaviours_sha256(net: ReactiveNet) -> str:
    """Which behaviours a recording is of: the sha256 of their state dict (its names, dtypes, shapes and
    bytes, :func:`~introspect.loading.module_sha256`, as a Stable-Baselines3 recording names its policy). The
    same for behaviours read from their file and for a network in memory (a sweep passes its runs the
    behaviours it loaded), and unchanged by saving them again."""
    return module_sha256(net)


@dataclass(frozen=True)
class BehavioursUsed:
    """The behaviours a command runs, as the check of its VAE compares them with those whose activations the
    VAE was trained on: how a message names them (their file) and :func:`behaviours_sha256` (None where it
    is not known: nothing is then compared)."""

    name: str
    sha256: str | None


def behaviours_used(net: ReactiveNet, name: str | Path | None = None) -> BehavioursUsed:
    """``net`` as the VAE check compares it; ``name``: the file or folder it was read from, as a message names
    it (None: the shipped behaviours' file)."""
    return BehavioursUsed(str(behaviours_file(None) if name is None else name), behaviours_sha256(net))


def info_file_problem(info: VaeInfo, vae_sha256: str | None) -> str | None:
    """Is the VAE file (its sha256; None for a VAE that is no file) the one its info file describes? One line
    or None; an info file written before it recorded the sha256 describes any."""
    if info.vae_sha256 is None or vae_sha256 is None or info.vae_sha256 == vae_sha256:
        return None
    return (f"is not the VAE its info file (the .json beside it) describes: its sha256 is {vae_sha256[:16]}…, the "
            f"info file records {str(info.vae_sha256)[:16]}…; keep a VAE with the info file train-vae wrote for it")


def fe_vae_problem(info: VaeInfo | None, vae: VAE, behaviours: BehavioursUsed,
                   vae_sha256: str | None) -> str | None:
    """Does a VAE (its info file's record, the VAE and its file's sha256, None for a VAE that is no file)
    belong to the behaviours' feature network, and to the ``behaviours`` the command runs? One line or None:
    it must have an info file describing this file (:func:`info_file_problem`), read the FE's
    :data:`INPUT_DIM` activations, its recording must be the feature network's (:func:`recording_problem`
    against :data:`FE_RECORDING`) and of these behaviours (:func:`behaviours_sha256`; a VAE whose info file
    does not record them, made before it did, is accepted)."""
    if vae.input_dim != INPUT_DIM:
        return f"reads {vae.input_dim} activations, not the feature network's {INPUT_DIM}"
    if info is None:
        return ("has no info file (the .json train-vae writes beside it): nothing says whose activations it was "
                "trained on; train it with train-vae on a collect-activations dataset")
    problem = info_file_problem(info, vae_sha256) or recording_problem(
        {**(info.recording or {}), "point": info.recorded_point()}, FE_RECORDING, FE_NETWORK)
    if problem is not None:
        return problem
    recorded = info.behaviours_sha256
    if recorded is None or behaviours.sha256 is None or recorded == behaviours.sha256:
        return None
    return (f"was trained on the activations of other behaviours than {behaviours.name}: its recording's "
            f"behaviours have sha256 {str(recorded)[:16]}…, these {str(behaviours.sha256)[:16]}…; use the behaviours "
            "that recorded its dataset, or train a VAE on activations of these")


def load_any_vae_file(vae_path: str | Path) -> VAE:
    """A trained VAE of any recorded network (its input width read from the file), from a weights-only state
    dict. UsageError naming the problem: not a VAE's state dict, not float32, NaN/inf or a non-positive
    ``input_std``, weights that read an input of ones as NaN/inf."""
    state = safe_torch_load(vae_path, "VAE")
    if isinstance(state, dict) and not any(k in state for k in SCALER_KEYS):  # saved before the scaler existed
        width = state.get("enc1.weight")
        dim = int(width.shape[1]) if isinstance(width, torch.Tensor) and width.ndim == 2 else INPUT_DIM
        state = {**state, **{k: v for k, v in VAE(input_dim=dim).state_dict().items() if k in SCALER_KEYS}}
    try:
        vae = load_vae(state)
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise UsageError(f"VAE {vae_path}: {exc}") from None
    check_state_dict(vae, state, f"VAE {vae_path}")
    return vae


def load_vae_file(vae_path: str | Path, behaviours: BehavioursUsed) -> VAE:
    """The trained VAE of the ``behaviours``' feature network, from a weights-only state dict and its info
    file (its encoder is what the readouts use).

    UsageError naming the problem: not a state dict of this architecture, weights that are not float32 or
    read NaN/inf, a non-positive ``input_std``, or not the VAE of these behaviours' feature network
    (:func:`fe_vae_problem`: no info file, not the file its info file describes, another network's
    recording, pre-ELU recordings, other behaviours' recording)."""
    vae = load_any_vae_file(vae_path)
    problem = fe_vae_problem(vae_info(vae_path), vae, behaviours, file_sha256(vae_path))
    if problem is not None:
        raise UsageError(f"VAE {vae_path} {problem}")
    return vae
